"""How the error of a phone map falls with 0, 2 and 5 anchors.

An anchor is a known position of one scan (an entrance, a landmark read off a plan:
``wifislam fit ... --anchors FILE.csv``). With anchors the odometry map (DGLVM, ``odometry=True``,
the CLI's default on phone walks) comes out in the building's frame, so its error can be measured
with **no alignment at all**; without, only after the best rigid (or similarity) transform.

Anchors are chosen from the ground truth the way a user would pick landmarks: spread over the
floor (farthest-point sampling of the scans with ground truth, from the first scan of the first
walk), one per scan. Data: the 7 IPIN 2023 routes (4 repetitions each, mapped jointly) and the
ILC F4 and F5 floors, as in ``benchmarks/odometry_maps.py``.

Columns: ``abs`` the RMS error with no alignment (only with anchors), ``rigid`` after the best
rigid transform, ``sim`` after the best similarity transform, the no-information level ``nil``.

``--method graphslam`` measures the pose-graph baseline (:class:`wifislam.models.graphslam.GraphSLAM`,
default settings; its anchors are plain residuals of sd 1 m, as the DGLVM's) the same way instead
of the DGLVM; ``--max-iter`` and ``--seed`` do not apply to it (a deterministic fit of ~1 s per
IPIN route). Measured (IPIN 2023, median over the 7 routes, flexible walks, the repeated routes'
3-neighbour closures, step factors held at geometric mean 1): 1.03 m after the best rigid
alignment with no anchor; **1.63 m with 2 anchors and 1.22 m with 5, with no alignment at all**
(before: 1.30 / 1.72 / 1.32 m; with rigid walks and free step factors 1.79 / 2.05 / 1.39 m;
before the PDR's cadence term 2.16 / 2.46 / 1.81 m); ILC F4 / F5 with 2 and 5 anchors 27.3 /
26.3 m and 31.3 / 26.0 m. The DGLVM (default): 1.18 / **1.63 / 1.39 m** (before the 3-neighbour
closures 1.23 / 1.79 / 1.47 m); on ILC F4 / F5 25.7 / 30.8 m rigid with none, 33.3 / 34.9 m with
2 anchors and 29.4 / 31.0 m with 5, no alignment.

Run from the repository root (~15 min on one core for everything)::

    /work/venv/bin/python benchmarks/anchors.py
    /work/venv/bin/python benchmarks/anchors.py --datasets IPIN --counts 0,2,5 --json out.json
    /work/venv/bin/python benchmarks/anchors.py --method graphslam --datasets IPIN   # ~1 min
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from odometry_maps import ate, load_datasets  # noqa: E402

from wifislam.data.anchors import Anchors  # noqa: E402
from wifislam.models.registry import make_model  # noqa: E402


def spread_anchors(trace, k: int) -> Anchors:
    """``k`` anchors at scans with ground truth, far apart (farthest-point sampling)."""
    T = trace.positions
    known = np.flatnonzero(np.isfinite(T).all(axis=1))
    chosen = [int(known[0])]
    d = np.linalg.norm(T[known] - T[chosen[0]], axis=1)
    while len(chosen) < k:
        j = int(known[np.argmax(d)])
        chosen.append(j)
        d = np.minimum(d, np.linalg.norm(T[known] - T[j], axis=1))
    rows = np.array(chosen)
    names = tuple(trace.segment_names[s] for s in trace.segment[rows])
    return Anchors(names, trace.times[rows], T[rows], "benchmark")


def make(method, max_iter, seed):
    """The model measured: the DGLVM with odometry (default) or the pose graph."""
    if method == "graphslam":
        return make_model("graphslam")
    return make_model("dglvm", "recommended", odometry=True, max_iter=max_iter, seed=seed)


def measure(name, trace, counts, max_iter, seed, method="dglvm") -> list[dict]:
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    nil = float(np.sqrt(np.mean(np.sum((T[ok] - T[ok].mean(0)) ** 2, axis=1))))
    rows = []
    for k in counts:
        model = make(method, max_iter, seed)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit(trace, anchors=spread_anchors(trace, k) if k else None)
        X = model.latent_mean_
        sim, rigid = ate(X[ok], T[ok])
        absolute = (float(np.sqrt(np.mean(np.sum((X[ok] - T[ok]) ** 2, axis=1)))) if k
                    else float("nan"))
        rows.append({"data": name, "method": method, "anchors": k, "abs": absolute,
                     "rigid": rigid, "sim": sim, "nil": nil, "fit_s": time.perf_counter() - t0})
        print(f"{name:8s} {k} anchors: abs {absolute:6.2f}  rigid {rigid:6.2f}  sim {sim:6.2f}  "
              f"(nil {nil:.1f} m, {rows[-1]['fit_s']:.0f} s)", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--datasets", default="IPIN,F4,F5", help="IPIN, F4, F5 (comma-separated)")
    ap.add_argument("--counts", default="0,2,5", help="anchor counts (default 0,2,5)")
    ap.add_argument("--method", choices=["dglvm", "graphslam"], default="dglvm",
                    help="dglvm (with odometry; default) or graphslam (the pose graph)")
    ap.add_argument("--max-iter", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="also write the rows here")
    args = ap.parse_args(argv)
    counts = [int(c) for c in args.counts.split(",")]
    data = load_datasets(args.datasets.split(","))
    rows = []
    for name, trace in data.items():
        rows += measure(name, trace, counts, args.max_iter, args.seed, args.method)
    print("\n| data | anchors | no alignment (m) | rigid (m) | similarity (m) | nil (m) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        a = "-" if not np.isfinite(r["abs"]) else f"{r['abs']:.2f}"
        print(f"| {r['data']} | {r['anchors']} | {a} | {r['rigid']:.2f} | {r['sim']:.2f} | "
              f"{r['nil']:.1f} |")
    ipin = [r for r in rows if r["data"].startswith("IPIN")]
    for k in counts:
        vals = [r["abs"] if k else r["rigid"] for r in ipin if r["anchors"] == k]
        if vals:
            what = "no alignment" if k else "rigid alignment"
            print(f"IPIN median over routes, {k} anchors ({what}): {np.median(vals):.2f} m")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
