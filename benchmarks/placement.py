"""Starting maps of phone floors: the similarity vote, the walk pairs' tree, the path-loss model.

For each data set (``odometry_maps.py``'s: ILC 2.0 site 2 F4, F5, every walk jointly; IPIN 2023
track 3, each route's 4 repetitions jointly), every walk's PDR track is placed by
:func:`wifislam.walks.vote.place_walks` (the vote) and by
:func:`wifislam.walks.placement.place_walks_for_fit` (``"path_loss"``, the default start of the
DGLVM's odometry model and of ``graphslam``), and each map is compared with the ground truth:
ATE after the best similarity transform (no mirroring) over the no-information level (``nil``),
ATE after the best rigid transform, the similarity's scale (1: the map is in metres), the
number of walk groups the vote's closures form (1: the vote stands, nothing moves), the
path-loss model's median exponent and the seconds taken; and the map after every walk is
re-placed by the vote against all the others (:func:`wifislam.walks.vote.replace_walks`, the last
step of ``place_walks_for_fit``), after the model's second solve and a second re-placement as
``place_walks_for_fit`` does them (``--again 0``: one solve; the tables below were measured so,
with 75 evaluations). No label is used by any placement.

Measured on this repository's 2-core CPU (under load; the seconds are the path-loss model and
the re-placement together). ``--start tree`` (the default; ratios of nil), with each walk's
reading offset in the radio model (``path_loss.OFFSET_SD`` = 6 dB; ``--offset-sd 1e-6`` without,
the numbers before it in brackets; ``--rotation-sd 0.15 --evaluations 60``: the re-placed F1
0.160, F2 0.529, F4 0.287, F5 0.356, F1 78 s against 83 s alone, not kept: README of benchmarks)::

    data    walks  nil    vote   tree   path-loss      re-placed (the start of a fit now)  s
    F4      26     68.4   0.61   0.605  0.32 (0.371)   0.29 (0.363)                        30
    F5      42     59.5   0.75   0.621  0.42 (0.520)   0.39 (0.428)                        45
    F1      104    60.5   0.42   0.325  0.16 (0.178)   0.16 (0.174)                        84
    F2      96     56.6   0.79   0.598  0.49 (0.490)   0.51 (0.507)                        77
    IPIN    7 x 4  6.6-16.6  unchanged: every route is one group (the vote stands)

``--start vote`` (the path-loss model from the one-at-a-time vote, the start before the walk
pairs' tree; measured before the walk offsets)::

    data    walks  nil    vote ratio  path-loss ratio  rigid   scale  groups  exponent  s
    F4      26     68.4   0.61        0.39             27.0    1.03   13       1.7       ~60
    F5      42     59.5   0.75        0.49             30.4    0.87   24       1.7       ~80
    F1      104    60.5   0.42        0.24             15.0    0.93   44      2.25      105
    F2      96     56.6   0.79        0.69             43.7    0.68   41      1.72      121

Run from the repository root::

    /work/venv/bin/python benchmarks/placement.py                 # F4, F5, IPIN (~3 min)
    /work/venv/bin/python benchmarks/placement.py --datasets F5
    /work/venv/bin/python benchmarks/placement.py --datasets F1 F2 --max-misses 2000000
    /work/venv/bin/python benchmarks/placement.py --datasets F1 F2 F4 F5 --start vote  # before
    /work/venv/bin/python benchmarks/placement.py --datasets F1 F2 F4 F5 --evaluations 100
    /work/venv/bin/python benchmarks/placement.py --datasets F1 F2 F4 F5 --offset-sd 1e-6  # no offsets
    /work/venv/bin/python benchmarks/placement.py --datasets F1 F2 F4 F5 --rotation-sd 0.15 --evaluations 60
    /work/venv/bin/python benchmarks/placement.py --datasets F4 F5 F1 F2 --drop-walks 3  # noise band

The pipeline here keeps every walk in the path-loss model; the package's start leaves out the
walks that share no strong AP with the floor's main radio group and searches them on the
fitted model afterwards (since 2026-12-25; :func:`wifislam.walks.placement.place_walks_for_fit`). ``--drop-apart`` measures that: each floor
placed again without those walks, scored against the full start over the same scans.

``--drop-walks K``: each floor placed K more times, each time with one walk left out (drawn by
``--seed``; never the walk with the most scans), and each such start scored against the full
start over the same scans: how far a one-walk change to the input moves the start, the noise
band against which a change to the method is read (measured: ``benchmarks/README.md``,
"placement.py").
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from odometry_maps import load_datasets  # noqa: E402

from wifislam.evaluation.diagnosis import radio_groups  # noqa: E402
from wifislam.evaluation.metrics import absolute_trajectory_error, umeyama  # noqa: E402
from wifislam.walks.odometry import Odometry  # noqa: E402
from wifislam.walks.pairs import pair_poses, spanning_tree_start  # noqa: E402
from wifislam.walks.path_loss import AGAIN_EVALUATIONS, place_by_path_loss  # noqa: E402
from wifislam.walks.placement import walk_groups  # noqa: E402
from wifislam.walks.similarity import levelled_dbm, weighted_candidates  # noqa: E402
from wifislam.walks.vote import place_walks, replace_walks  # noqa: E402


def _place(rssi, tracks, seg, args):
    """The starts of one set of walks: ``(vote X0, tree Xt, groups, path-loss fit or None,
    re-placed X or None, seconds of the path-loss model and the re-placement)``."""
    X0 = place_walks(rssi, tracks, seg)
    groups = int(walk_groups(rssi, X0, seg).max()) + 1
    Xt = spanning_tree_start(tracks, seg, pair_poses(rssi, tracks, seg,
                                                     top_matches=args.top_matches))[0]
    if groups == 1:
        return X0, Xt, groups, None, None, 0.0
    t0 = time.perf_counter()
    more = {} if args.evaluations is None else {"max_iter": int(args.evaluations)}
    if args.offset_sd is not None:
        more["offset_sd"] = float(args.offset_sd)
    if args.rotation_sd is not None:
        more["rotation_sd"] = float(args.rotation_sd)
    levelled, candidates = levelled_dbm(rssi, seg)[0], weighted_candidates(rssi, seg)
    fit = place_by_path_loss(levelled, X0 if args.start == "vote" else Xt, seg, **more)
    X, _ = replace_walks(fit.positions, tracks, seg, candidates)
    if args.again:  # both again, as place_walks_for_fit does: the model from its first APs
        more["max_iter"] = int(args.again)
        again = place_by_path_loss(levelled, X, seg, radio=fit, **more)
        X, _ = replace_walks(again.positions, tracks, seg, candidates)
    return X0, Xt, groups, fit, X, time.perf_counter() - t0


def _ratio(X, T, ok, nil) -> float:
    return absolute_trajectory_error(X[ok], T[ok], allow_reflection=False)["rmse"] / nil


def _without(name, trace, tracks, X_full, nil, args, left_out) -> float | None:
    """The start again without the walks ``left_out``, scored against the full start ``X_full``
    over the same scans: its ratio minus the full start's (printed), or None where the vote
    joins the other walks (no path-loss start to compare)."""
    T = trace.positions
    seg = np.asarray(trace.segment)
    rows = np.flatnonzero(~np.isin(seg, left_out))
    _, sub = np.unique(seg[rows], return_inverse=True)
    X = _place(trace.rssi[rows], tracks[rows], sub, args)[4]
    if X is None:
        return None
    ok = np.isfinite(T[rows]).all(axis=1)
    mine, full = _ratio(X, T[rows], ok, nil), _ratio(X_full[rows], T[rows], ok, nil)
    print(f"{name:8s} without walk(s) {', '.join(str(int(w)) for w in left_out)}: re-placed "
          f"{mine:5.3f} (the full start on the same scans {full:5.3f}, {mine - full:+.3f})")
    return mine - full


def _drop_walks(name, trace, tracks, X_full, nil, args) -> None:
    """The start again with one walk left out, ``args.drop_walks`` times (walks drawn with
    ``args.seed``; never the walk with the most scans, the gauge): each left-out map's ratio
    against the full map's over the same scans. Their spread is the noise band of a one-floor
    comparison: a change to the start moves it about as much as leaving out one walk does."""
    seg = np.asarray(trace.segment)
    walks, counts = np.unique(seg, return_counts=True)
    choices = walks[walks != walks[np.argmax(counts)]]
    rng = np.random.default_rng(args.seed)
    diffs = [_without(name, trace, tracks, X_full, nil, args, [w])
             for w in rng.choice(choices, size=min(args.drop_walks, choices.size), replace=False)]
    diffs = [d for d in diffs if d is not None]
    if diffs:
        print(f"{name:8s} leaving out one walk moves the start by {min(diffs):+.3f} to "
              f"{max(diffs):+.3f} of nil (median {np.median(diffs):+.3f}, {len(diffs)} walks)")


def _drop_apart(name, trace, tracks, X_full, nil, args) -> None:
    """The start again without the walks outside the floor's radio group
    (:func:`wifislam.evaluation.diagnosis.radio_groups`: the walks the fit says it cannot
    place), against the full start over the same scans."""
    apart = np.flatnonzero(radio_groups(trace.rssi, trace.segment) != 0)
    if not apart.size:
        print(f"{name:8s} every walk in one radio group: nothing to leave out")
        return
    _without(name, trace, tracks, X_full, nil, args, apart)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F4", "F5", "IPIN"],
                    choices=["F4", "F5", "F1", "F2", "IPIN"])
    ap.add_argument("--max-misses", type=int, help="path_loss.MAX_MISSES for this run")
    ap.add_argument("--evaluations", type=int, default=None,
                    help="the path-loss model's function evaluations in all (default "
                         "path_loss.MAX_EVALUATIONS)")
    ap.add_argument("--again", type=int, default=AGAIN_EVALUATIONS,
                    help="evaluations of the model's second solve after the re-placement, "
                         "then a second re-placement (default path_loss.AGAIN_EVALUATIONS, as "
                         "place_walks_for_fit; 0: one solve, the start before 2026-12-25)")
    ap.add_argument("--start", choices=["vote", "tree"], default="tree",
                    help="the path-loss model's start: the one-at-a-time vote, or the walk "
                         "pairs' spanning tree (the default of place_walks_for_fit where it "
                         "does not join every walk)")
    ap.add_argument("--rotation-sd", type=float, default=None,
                    help="the walks' rotation prior, rad (default path_loss.ROTATION_SD)")
    ap.add_argument("--offset-sd", type=float, default=None,
                    help="the path-loss model's walk-offset prior sd, dB (default "
                         "path_loss.OFFSET_SD; 1e-6 holds the offsets at 0, the model before)")
    ap.add_argument("--top-matches", type=int, default=None,
                    help="pair_poses' top_matches for the tree (default: every candidate votes)")
    ap.add_argument("--drop-walks", type=int, default=0,
                    help="also place each floor this many times with one walk left out: the "
                         "noise band of a one-floor comparison")
    ap.add_argument("--seed", type=int, default=0, help="which walks --drop-walks leaves out")
    ap.add_argument("--drop-apart", action="store_true",
                    help="also place each floor without the walks outside its radio group "
                         "(those the fit says it cannot place)")
    args = ap.parse_args(argv)
    if args.max_misses:
        import wifislam.walks.path_loss as path_loss
        path_loss.MAX_MISSES = args.max_misses
    t_all = time.perf_counter()
    print(f"start: {args.start}")
    print("data     walks   nil   vote  tree   path-loss  re-placed  rigid m  scale  groups  "
          "exponent  s")
    for name, trace in load_datasets(args.datasets).items():
        T = trace.positions
        ok = np.isfinite(T).all(axis=1)
        nil = float(np.sqrt(np.mean(np.sum((T[ok] - T[ok].mean(0)) ** 2, axis=1))))
        seg = np.asarray(trace.segment)
        tracks = Odometry.from_trace(trace).positions()
        X0, Xt, groups, fit, X, seconds = _place(trace.rssi, tracks, seg, args)
        vote, tree = _ratio(X0, T, ok, nil), _ratio(Xt, T, ok, nil)
        if groups == 1:
            print(f"{name:8s} {trace.n_segments:5d} {nil:5.1f}  {vote:5.2f}  {tree:5.2f}  (one "
                  f"group: the vote stands)")
            continue
        pl = _ratio(fit.positions, T, ok, nil)
        rigid = absolute_trajectory_error(X[ok], T[ok], allow_reflection=False,
                                          with_scale=False)["rmse"]
        scale = umeyama(X[ok], T[ok], with_scale=True, allow_reflection=False).scale
        print(f"{name:8s} {trace.n_segments:5d} {nil:5.1f}  {vote:5.2f}  {tree:5.2f}  "
              f"{pl:9.2f}  {_ratio(X, T, ok, nil):9.2f}  "
              f"{rigid:7.1f}  {scale:5.2f}  {groups:6d}  {fit.exponent:8.2f}  {seconds:4.0f}")
        if args.drop_walks:
            _drop_walks(name, trace, tracks, X, nil, args)
        if args.drop_apart:
            _drop_apart(name, trace, tracks, X, nil, args)
    print(f"total {time.perf_counter() - t_all:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
