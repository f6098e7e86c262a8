"""Peak memory of ``wifislam info`` and ``wifislam fit`` on a ~100 MB scan file.

Generates an Indoor Location Competition style walk (``<unix_ms>\\tTYPE_...`` lines, gzip): WiFi
scans every 2 s hearing 100 of 400 APs, and accelerometer, gyroscope, rotation vector and
magnetometer lines at 50 Hz, as the competition's phone logs have them, until the decompressed
text reaches ``--mb`` megabytes (default 100: about 1.6 hours of walking, ~2,900 scans, ~1.2
million inertial lines). Then runs, each in a fresh process, measured by ``os.wait4`` (the
child's peak resident set size)::

    wifislam info FILE
    wifislam fit FILE --method graphslam --max-iter 2 --out TMP

``graphslam`` is the fit that stays affordable at this size (a pose graph of the scans and the
PDR steps; no JAX). Each command also runs on a small file of the same kind (~1 MB), whose peak
is the command's fixed cost (Python, numpy, scipy: the imports), and the script prints, per
command, the peak, the fixed cost and the growth (peak - fixed), and checks ``peak <= 3 x`` the
decompressed size (and reports the growth against it too).

Usage: ``python benchmarks/bounded_memory.py [--mb 100] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import gzip
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

T0_MS = 1_700_000_000_000


def generate(path: Path, megabytes: float, seed: int = 0) -> int:
    """Write the walk to ``path`` (gzip); returns its decompressed size in bytes."""
    import numpy as np

    rng = np.random.default_rng(seed)
    aps = [f"02:00:00:{k // 256:02x}:{k % 256:02x}:{seed:02x}" for k in range(400)]
    target = int(megabytes * 1e6)
    size = 0
    with gzip.open(path, "wt", compresslevel=1, newline="\n") as fh:
        def put(text: str) -> None:
            nonlocal size
            fh.write(text)
            size += len(text)

        put(f"#\tstartTime:{T0_MS}\n")
        k = 0  # inertial sample index (50 Hz)
        while size < target:
            block = []
            for _ in range(100):  # 2 s of samples
                t = T0_MS + 20 * k
                s = t / 1000.0
                heading = 0.01 * s
                a = (0.3 * math.sin(12.6 * s), 0.2 * math.cos(12.6 * s),
                     9.81 + 1.5 * math.sin(12.6 * s) + 0.05 * rng.standard_normal())
                g = (0.02 * rng.standard_normal(), 0.02 * rng.standard_normal(),
                     0.01 + 0.02 * rng.standard_normal())
                q = (0.0, 0.0, math.sin(heading / 2))
                m = (20.0 * math.cos(heading), -20.0 * math.sin(heading), -40.0)
                block.append(f"{t}\tTYPE_ACCELEROMETER\t{a[0]:.6f}\t{a[1]:.6f}\t{a[2]:.6f}\t3\n"
                             f"{t}\tTYPE_GYROSCOPE\t{g[0]:.6f}\t{g[1]:.6f}\t{g[2]:.6f}\t3\n"
                             f"{t}\tTYPE_ROTATION_VECTOR\t{q[0]:.6f}\t{q[1]:.6f}\t{q[2]:.6f}\t3\n"
                             f"{t}\tTYPE_MAGNETIC_FIELD\t{m[0]:.4f}\t{m[1]:.4f}\t{m[2]:.4f}\t3\n")
                k += 1
            t = T0_MS + 20 * k
            heard = rng.choice(len(aps), 100, replace=False)
            rssi = rng.integers(-95, -40, size=100)
            block.extend(f"{t}\tTYPE_WIFI\tnet\t{aps[j]}\t{r}\t2437\t{t - 100}\n"
                         for j, r in zip(heard, rssi))
            if k % 1500 == 0:
                block.append(f"{t}\tTYPE_WAYPOINT\t{(k // 1500) % 50:.1f}\t0.0\n")
            put("".join(block))
    return size


def peak_rss(cmd: list[str]) -> tuple[int, float, int]:
    """(exit status, seconds, peak RSS in bytes) of ``cmd`` run in a fresh process."""
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace").strip()
    proc.stderr.close()
    if proc.returncode != 0:
        print(f"  ! {' '.join(cmd[:3])} exited {proc.returncode}: {err[-300:]}")
    return proc.returncode, time.perf_counter() - start, usage.ru_maxrss * 1024


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--mb", type=float, default=100.0, help="decompressed size (MB)")
    parser.add_argument("--keep", help="write the generated files here and keep them")
    args = parser.parse_args(argv)
    tmp = Path(args.keep or tempfile.mkdtemp(prefix="bounded_memory_"))
    tmp.mkdir(parents=True, exist_ok=True)
    exe = str(Path(sys.executable).with_name("wifislam"))
    big, small = tmp / "walk.txt.gz", tmp / "small.txt.gz"
    t = time.perf_counter()
    size = generate(big, args.mb)
    small_size = generate(small, 1.0, seed=1)
    print(f"generated {big} in {time.perf_counter() - t:.0f} s: {size / 1e6:.1f} MB "
          f"decompressed, {big.stat().st_size / 1e6:.1f} MB gzip")
    commands = {
        "info": lambda f: [exe, "info", str(f)],
        "fit graphslam --max-iter 2": lambda f: [
            exe, "fit", str(f), "--method", "graphslam", "--max-iter", "2", "--quiet",
            "--out", tempfile.mkdtemp(dir=tmp)],
    }
    ok = True
    for name, make in commands.items():
        rc0, s0, fixed = peak_rss(make(small))
        rc, s, peak = peak_rss(make(big))
        within = peak <= 3 * size
        ok &= rc == 0 and rc0 == 0 and within
        print(f"{name}: peak {peak / 1e6:.0f} MB in {s:.0f} s (x{peak / size:.2f} the "
              f"decompressed size; limit x3: {'ok' if within else 'EXCEEDED'}); fixed cost "
              f"{fixed / 1e6:.0f} MB ({small_size / 1e6:.1f} MB file, {s0:.0f} s); growth "
              f"{(peak - fixed) / 1e6:.0f} MB = x{(peak - fixed) / size:.2f}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
