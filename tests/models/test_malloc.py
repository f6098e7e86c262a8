"""glibc's malloc settings during fits (wifislam.models.fit._malloc), each in a fresh process (they
are set once per process)."""

import os
import platform
import subprocess
import sys

import pytest

CODE = ("from wifislam.models.fit._malloc import keep_freed_memory; "
        "print(keep_freed_memory(), keep_freed_memory())")


def _run(env_extra, code=CODE):
    """``code``'s output in a fresh Python with ``env_extra`` (and no WIFISLAM_SYSTEM_MALLOC
    from this process)."""
    env = {k: v for k, v in os.environ.items() if k != "WIFISLAM_SYSTEM_MALLOC"}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    return out.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
@pytest.mark.parametrize("env", [{}, {"WIFISLAM_SYSTEM_MALLOC": "0"}], ids=["unset", "zero"])
def test_glibc_keeps_freed_memory_once_per_process(env):
    assert _run(env) == "True True"


def test_the_environment_variable_leaves_malloc_alone():
    assert _run({"WIFISLAM_SYSTEM_MALLOC": "1"}) == "False False"


MMAPPED = """
import ctypes
from wifislam.models.fit._malloc import keep_freed_memory

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
keep_freed_memory()
buffer = bytearray(64 << 20)  # malloc'd: above every mmap threshold
print(libc.mallinfo2().hblkhd >= 64 << 20)
"""


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc"
                    or tuple(int(x) for x in platform.libc_ver()[1].split(".")[:2]) < (2, 33),
                    reason="glibc >= 2.33 (mallinfo2)")
@pytest.mark.parametrize("env,mmapped", [({}, "False"), ({"WIFISLAM_SYSTEM_MALLOC": "1"}, "True")],
                         ids=["kept", "system"])
def test_a_large_buffer_is_mmapped_only_with_the_system_malloc(env, mmapped):
    assert _run(env, MMAPPED) == mmapped
