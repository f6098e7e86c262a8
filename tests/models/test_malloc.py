"""glibc's malloc settings during fits (wifislam.models._malloc), each in a fresh process (they
are set once per process)."""

import os
import platform
import subprocess
import sys

import pytest

CODE = ("from wifislam.models._malloc import keep_freed_memory; "
        "print(keep_freed_memory(), keep_freed_memory())")


def _run(env_extra):
    env = {k: v for k, v in os.environ.items() if k != "WIFISLAM_SYSTEM_MALLOC"}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, env=env,
                         check=True)
    return out.stdout.strip()


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt only")
def test_glibc_keeps_freed_memory_once_per_process():
    assert _run({}) == "True True"


def test_the_environment_variable_leaves_malloc_alone():
    assert _run({"WIFISLAM_SYSTEM_MALLOC": "1"}) == "False False"
