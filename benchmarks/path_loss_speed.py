"""Speed of the path-loss placement's residuals and Jacobian, one thread against two.

The path-loss model (:mod:`wifislam.walks.path_loss`) evaluates every heard and every active
missed reading at each step of its trust-region solver. This script builds the model's problem
of a floor the way :func:`~wifislam.walks.path_loss.place_by_path_loss` does (the APs kept, the
misses active at the start, at most ``MAX_MISSES``), starting from each walk's PDR track, and
times one residual + Jacobian evaluation with the readings' elementwise work in one thread
(``wifislam._parts.PARTS = 1``) and split over two (the default), alternating, medians of
``--repeats``. The two give the same residuals and Jacobian bit for bit (checked here). With
``--stage`` it also times the whole stage (``place_by_path_loss``, 75 evaluations) both ways.

Run from the repository root (needs ``../shared/data``)::

    /work/venv/bin/python benchmarks/path_loss_speed.py              # ILC F1 (~1 min)
    /work/venv/bin/python benchmarks/path_loss_speed.py --datasets F1 F4 --stage

Measured numbers: ``benchmarks/README.md``, "path_loss_speed.py".
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402
from odometry_maps import load_datasets  # noqa: E402

import wifislam._parts as parts  # noqa: E402
from wifislam.walks import path_loss as PL  # noqa: E402
from wifislam.walks.odometry import Odometry  # noqa: E402
from wifislam.walks.similarity import levelled_dbm  # noqa: E402


def problem(trace):
    """(the model's problem of its first round with misses, z at the start, rssi, start, seg),
    built as :func:`~wifislam.walks.path_loss.place_by_path_loss` builds them."""
    seg = np.asarray(trace.segment).reshape(-1)
    X0 = Odometry.from_trace(trace).positions()
    R = levelled_dbm(trace.rssi, seg)[0]
    W = int(seg.max()) + 1
    R = R[:, PL._used_aps(R, seg, W, 3)]
    ref = int(np.argmax(np.bincount(seg, minlength=W)))
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    args = (R, X0, seg, ref, PL.EXPONENT, PL.HEIGHT_M)
    rest = (5.0, PL.ROTATION_SD, 50.0)
    prob = PL._Problem(*args, PL.MISS_WEIGHT, *rest, none, PL.OFFSET_SD)
    z = PL._start(prob, R, X0, PL.EXPONENT)
    misses, weight = PL._round_misses(prob, z, PL.MISS_WEIGHT)
    return PL._Problem(*args, weight, *rest, misses, PL.OFFSET_SD), z, trace.rssi, X0, seg


def evaluate(prob, z):
    prob._last = None
    r = prob.residuals(z)
    return r, prob.jacobian(z)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", nargs="+", default=["F1"], help="F1 F2 F4 F5")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--stage", action="store_true",
                    help="also time the whole path-loss stage both ways (~80 s each on F1)")
    args = ap.parse_args(argv)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # as a fit runs: one BLAS thread
        for name, trace in load_datasets(args.datasets).items():
            prob, z, rssi, X0, seg = problem(trace)
            times = {1: [], 2: []}
            out = {}
            for _ in range(args.repeats):
                for k in (1, 2):
                    parts.PARTS = k
                    t = time.perf_counter()
                    out[k] = evaluate(prob, z)
                    times[k].append(time.perf_counter() - t)
            parts.PARTS = 2
            same = (np.array_equal(out[1][0], out[2][0])
                    and np.array_equal(out[1][1].data, out[2][1].data))
            one, two = np.median(times[1]), np.median(times[2])
            print(f"{name}: {prob.hi.size:,} heard + {prob.mi.size:,} missed readings; residuals "
                  f"+ Jacobian: 1 thread {one:.3f} s, 2 threads {two:.3f} s (x{one / two:.2f}, "
                  f"median of {args.repeats}); the same bits: {same}", flush=True)
            if args.stage:
                L = levelled_dbm(rssi, seg)[0]
                for k in (1, 2):
                    parts.PARTS = k
                    t = time.perf_counter()
                    fit = PL.place_by_path_loss(L, X0, seg)
                    print(f"{name}: the stage with {k} thread(s): {time.perf_counter() - t:.1f} s"
                          f" (cost {fit.cost:.0f})", flush=True)
                parts.PARTS = 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
