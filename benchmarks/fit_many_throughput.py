"""Throughput of ``wifislam fit-many`` on a LocalCluster against fitting the floors one after
another.

Eight simulated floors (the package's simulator: loop, two-loop and grid layouts, 30 APs,
310-580 scans each) are fitted with ``wifislam fit``'s defaults (DGLVM, recommended preset, 400
iterations; ``--max-iter`` changes that):

* **sequential**: one Python process fits them one after another, through the same task function
  as ``fit-many`` (:func:`wifislam.workflow.fit_many.fit_floor`: the same code path as
  ``wifislam fit``, report included);
* **fit-many**: ``wifislam fit-many MANIFEST --out DIR --workers 2 --force``.

Each pass is a fresh process (``python benchmarks/fit_many_throughput.py --sequential ...`` and
``python -m wifislam fit-many ...``), so both pay their start-up (importing JAX; for
``fit-many`` also the cluster and its workers' imports) and both compile every model; the JAX
disk cache is off (``WIFISLAM_JAX_CACHE=0``) so that neither profits from the other's
compilations. The passes alternate, ``--repeats`` times (default 3). Reported: each pass's wall
time, the medians, the throughput ratio (sequential / fit-many; target ~2x with 2 workers) and
the largest difference between the latent means (``latent.csv`` ``z`` columns) of the same floor
in the two passes (target: 0, "same results as fitting each alone").

The ratio depends on how busy the machine is: the load average is printed after each pass, and
two numbers that do not depend on it as much: the CPU seconds of each pass (fit-many's overhead
in work) and how busy fit-many's workers were (summed task time / (workers x wall time); near
100 % means the floors kept both workers busy, so on an idle machine the ratio approaches the
number of workers, less the cluster's start-up).
Run from the repository root (~6-8 min on an idle 2-core CPU)::

    /work/venv/bin/python benchmarks/fit_many_throughput.py
    /work/venv/bin/python benchmarks/fit_many_throughput.py --repeats 1 --max-iter 100  # ~1.5 min
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ["WIFISLAM_JAX_CACHE"] = "0"  # neither pass may reuse the other's compilations

import numpy as np  # noqa: E402

#: (layout, laps) of the 8 floors; floor k has seed k (its building and its walk)
FLOORS = (("loop", 1.6), ("two_loops", 1.2), ("loop", 2.0), ("grid", 0.8), ("loop", 2.4),
          ("two_loops", 1.6), ("loop", 2.8), ("grid", 1.5))


def write_floors(folder: Path, max_iter: int | None) -> Path:
    """The 8 floors as wide CSV files and their manifest; returns the manifest's path."""
    from wifislam.data.export import write_wide_csv
    from wifislam.data.simulator import make_floor, simulate

    folder.mkdir(parents=True, exist_ok=True)
    rows = ["name,paths,seed,max_iter"]
    for k, (layout, laps) in enumerate(FLOORS):
        name = f"floor-{k + 1}"
        write_wide_csv(simulate(make_floor(layout, seed=k), laps=laps, seed=k),
                       folder / f"{name}.csv")
        rows.append(f"{name},{name}.csv,0,{max_iter or ''}")
    (folder / "manifest.csv").write_text("\n".join(rows) + "\n")
    return folder / "manifest.csv"


def sequential(manifest: str, out: str) -> None:
    """The sequential pass (run in its own process): every floor, one after another."""
    from wifislam.workflow.fit_many import fit_floor, read_manifest, write_summary

    results = []
    for spec in read_manifest(manifest):
        results.append(fit_floor(spec, str(Path(out).resolve())))
        if results[-1].status != "done":
            sys.exit(f"{spec.name}: {results[-1].error}")
    write_summary(out, results)


def timed(cmd: list[str]) -> tuple[float, float]:
    """``(wall s, CPU s)`` of running ``cmd`` (CPU: user + system of it and its children)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def task_seconds(out: Path) -> float:
    """The summed wall time of the floors' tasks of a pass (its ``summary.csv``)."""
    with open(out / "summary.csv", newline="") as fh:
        return sum(float(r["wall_time_s"]) for r in csv.DictReader(fh))


def latent_means(folder: Path) -> np.ndarray:
    with open(folder / "latent.csv") as fh:
        header = fh.readline().strip().split(",")
    cols = [k for k, c in enumerate(header) if c.startswith("z")]
    return np.loadtxt(folder / "latent.csv", delimiter=",", skiprows=1, usecols=cols)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3, help="passes of each kind (default 3)")
    ap.add_argument("--workers", type=int, default=2, help="fit-many's workers (default 2)")
    ap.add_argument("--max-iter", type=int, help="iterations per fit (default: fit's, 400)")
    ap.add_argument("--work", help="folder for the data and the runs (default: a temporary one)")
    ap.add_argument("--json", help="also write the numbers to this file")
    ap.add_argument("--sequential", nargs=2, metavar=("MANIFEST", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sequential:
        return sequential(*args.sequential)

    work = Path(args.work or tempfile.mkdtemp(prefix="fit-many-bench-"))
    manifest = write_floors(work / "data", args.max_iter)
    load_before = os.getloadavg()
    print(f"8 floors in {manifest}; {os.cpu_count()} CPUs; load average before "
          f"{load_before[0]:.2f}", flush=True)
    seq_cmd = [sys.executable, __file__, "--sequential", str(manifest), str(work / "sequential")]
    par_cmd = [sys.executable, "-m", "wifislam", "fit-many", str(manifest), "--out",
               str(work / "fit-many"), "--workers", str(args.workers), "--force", "--quiet"]
    times = {"sequential": [], "fit-many": []}
    cpu = {"sequential": [], "fit-many": []}
    busy = []  # fit-many: summed task time / (workers x wall): how busy the workers were
    for rep in range(args.repeats):
        order = [("sequential", seq_cmd), ("fit-many", par_cmd)]
        for kind, cmd in order if rep % 2 == 0 else order[::-1]:
            wall, cpu_s = timed(cmd)
            times[kind].append(wall)
            cpu[kind].append(cpu_s)
            note = ""
            if kind == "fit-many":
                busy.append(task_seconds(work / "fit-many") / (args.workers * wall))
                note = f", workers busy {100 * busy[-1]:.0f} % of it"
            print(f"repeat {rep + 1}: {kind} {wall:.1f} s wall, {cpu_s:.1f} s CPU{note}; load "
                  f"average {os.getloadavg()[0]:.2f}", flush=True)

    names = [f"floor-{k + 1}" for k in range(len(FLOORS))]
    diff = max(float(np.abs(latent_means(work / "sequential" / n)
                            - latent_means(work / "fit-many" / n)).max()) for n in names)
    fits = {}
    for n in names:
        fit = json.loads((work / "fit-many" / n / "fit.json").read_text())
        fits[n] = {"scans": fit["data"]["scans"], "iterations": fit["iterations"],
                   "fit_time_s": round(fit["wall_time_s"], 2),
                   "map_ate_m": round(fit["ate_m"]["rmse"], 3)}
    med = {k: statistics.median(v) for k, v in times.items()}
    ratio = med["sequential"] / med["fit-many"]
    load_after = os.getloadavg()
    print(f"\nscans per floor: {', '.join(str(f['scans']) for f in fits.values())}; "
          f"{fits[names[0]]['iterations']} iterations each")
    print(f"sequential (one process): median {med['sequential']:.1f} s "
          f"({', '.join(f'{t:.1f}' for t in times['sequential'])})")
    print(f"fit-many, LocalCluster of {args.workers} workers: median {med['fit-many']:.1f} s "
          f"({', '.join(f'{t:.1f}' for t in times['fit-many'])})")
    print(f"CPU seconds per pass (median): sequential {statistics.median(cpu['sequential']):.1f}"
          f", fit-many {statistics.median(cpu['fit-many']):.1f}; fit-many's workers busy "
          f"{100 * statistics.median(busy):.0f} % of its wall time")
    print(f"throughput ratio: {ratio:.2f}x (target ~2x with 2 workers)")
    print(f"largest difference of the latent means, fit-many vs sequential: {diff:.3g} "
          "(target 0: same seed, same results)")
    print(f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} "
          f"(1 min; {os.cpu_count()} CPUs)")
    if args.json:
        Path(args.json).write_text(json.dumps({
            "times_s": times, "cpu_s": cpu, "workers_busy": busy, "median_s": med, "ratio": ratio, "max_latent_diff": diff,
            "workers": args.workers, "floors": fits, "load_before": load_before,
            "load_after": load_after, "cpus": os.cpu_count()}, indent=2) + "\n")


if __name__ == "__main__":
    main()
