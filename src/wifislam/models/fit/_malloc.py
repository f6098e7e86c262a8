"""Keep the memory of freed large buffers in the process during fits (glibc only).

Each evaluation of a compiled objective allocates XLA's temporaries (one buffer of tens of MB
for an odometry fit of a mall floor) and frees them again. glibc serves an allocation above its
mmap threshold (at most 32 MB, growing with what was freed) by a fresh ``mmap`` and gives it
back on ``free``, so every evaluation page-faults its temporaries in again, and whether it does
depends on the process's allocation history. Measured on ILC F5 with odometry (578 scans, 1,952
APs, 2 cores, ``benchmarks/odometry_speed.py``, fresh processes): 36-48 ms per evaluation in most
processes and 29-32 ms in some before, 28-30 ms in each of 5 with these settings; the kernel time
of a process fitting F5 twice fell from 5-23 s to 1.1-1.8 s. :func:`keep_freed_memory`
(called by :func:`.lbfgs.minimize`) therefore turns glibc's mmap off (``M_MMAP_MAX = 0``) and
raises its trim threshold (``M_TRIM_THRESHOLD``) to 2 GiB: a fit's process then keeps the memory
of its largest evaluation until it exits (F5: a peak of 945 against 864 MB). Set the environment
variable ``WIFISLAM_SYSTEM_MALLOC=1`` to leave malloc as it is (unset, empty or 0: the settings
apply). Elsewhere than glibc nothing is changed.
"""

from __future__ import annotations

import ctypes
import os

__all__ = ["keep_freed_memory"]

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_MAX = -4
_TRIM_THRESHOLD = 2**31 - 1  # bytes: the largest int mallopt takes

_done: bool | None = None


def keep_freed_memory() -> bool:
    """Apply the settings of the module docstring once per process; True where they are in
    effect (glibc, and ``WIFISLAM_SYSTEM_MALLOC`` unset, empty or 0), else False."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if os.environ.get("WIFISLAM_SYSTEM_MALLOC", "") not in ("", "0"):
        return _done
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError, TypeError):  # no mallopt (macOS; Windows has no CDLL(None))
        return _done
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    # musl's mallopt does nothing and returns 0
    _done = bool(mallopt(_M_MMAP_MAX, 0)) and bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD))
    return _done
