"""Which stage of a phone floor's map loses most: the start, the closures or the objective?

For each floor (``odometry_maps.py``'s data sets: ILC site 1 F1, F2, site 2 F4, F5; every walk
jointly), the pose graph (``graphslam``, the defaults) is fitted from its own start and from an
**oracle start**: every walk's PDR track moved rigidly onto its ground truth (the best rotation
and translation, no scale, no mirror). Printed per floor, each as ATE after a similarity (no
mirror) over the no-information level (the RMS distance of the truth from its centroid):

* ``oracle``: the oracle start itself: what is left is the PDR's own shape error (the floor
  below which no placement of rigid walks can go);
* ``vote`` and ``start``: the WiFi-similarity vote, and the fit's start (the vote, then the
  path-loss model where the vote did not join every walk);
* ``fit``: the pose graph from its own start (the default fit);
* ``fit@oracle``: the pose graph from the oracle start. Close to ``oracle``: the closures and the
  objective keep a right map, and what loses is the start; far above it: the closures (wrong
  ones pulling walks together) or the objective move a right map away;
* the closures' precision: the share of the WiFi closures the fit accepted whose two scans are
  within 5 m in truth, and the fit's joined walks.

``--path-loss``: instead, the path-loss model (:func:`wifislam.walks.path_loss.place_by_path_loss`,
the defaults) from the oracle start against the default placement (the walk pairs' start, the
path-loss model, the re-placement: :func:`wifislam.walks.placement.place_walks_for_fit`): each
map's ratio and the model's final cost (0.5 x the robust sum of squares; lower: the model prefers
that map). A lower cost from the oracle says the default loses in the search, not the objective.

``--dglvm``: the same question for the DGLVM with odometry (``make_model("dglvm",
"recommended", odometry=True)``): its fit from its own start (the package's placement) and from
the **truth start** (:func:`odometry_diagnosis.truth_start`: every walk's PDR track rigidly on
its truth, the floor turned into the PDR's magnetic frame), each map's ratio, rigid ATE and the
objective it ends at (the ELBO; higher: the model prefers that map). A truth start that stays
near the oracle says the objective holds a right map and the start loses; the ELBO ranks these
two fits only (other wrong maps can score higher than the truth's: ``benchmarks/README.md``).

A diagnostic, not a method: the oracle uses the labels. Run from the repository root::

    /work/venv/bin/python benchmarks/floor_stages.py                  # F1 F2 F4 F5 (~20 min)
    /work/venv/bin/python benchmarks/floor_stages.py --datasets F2
    /work/venv/bin/python benchmarks/floor_stages.py --datasets F2 F5 --path-loss  # ~6 min
    /work/venv/bin/python benchmarks/floor_stages.py --datasets F4 F5 --dglvm      # ~4 min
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

from wifislam.evaluation.metrics import absolute_trajectory_error, umeyama  # noqa: E402
from wifislam.walks.odometry import Odometry  # noqa: E402
from wifislam.walks.vote import place_walks  # noqa: E402
from wifislam.walks.path_loss import place_by_path_loss  # noqa: E402
from wifislam.walks.placement import place_walks_for_fit  # noqa: E402
from wifislam.walks.similarity import levelled_dbm  # noqa: E402
from wifislam.walks.steps import Steps  # noqa: E402
from wifislam.models.registry import make_model  # noqa: E402


def oracle_start(tracks, truth, seg) -> np.ndarray:
    """Every walk's track (n, 2) moved rigidly (no scale, no mirror) onto its truth."""
    X = np.array(tracks, dtype=float)
    for w in np.unique(seg):
        rows = np.flatnonzero((seg == w) & np.isfinite(truth).all(1))
        if rows.size < 2:
            continue
        fit = umeyama(X[rows], truth[rows], with_scale=False, allow_reflection=False)
        every = seg == w
        X[every] = fit.apply(X[every])
    return X


def _floor(trace):
    """``(truth (n, 2), nil m, segment (n,), ratio(X), PDR tracks (n, 2), oracle start (n, 2))``
    of a floor; ``ratio(X)``: the ATE of map ``X`` after a similarity (no mirror) over nil."""
    T = np.asarray(trace.positions, float)
    ok = np.isfinite(T).all(1)
    nil = float(np.sqrt(np.mean(np.sum((T[ok] - T[ok].mean(0)) ** 2, 1))))
    seg = np.asarray(trace.segment)

    def ratio(X):
        return absolute_trajectory_error(X[ok], T[ok], allow_reflection=False)["rmse"] / nil

    tracks = Odometry.from_trace(trace).positions()
    return T, nil, seg, ratio, tracks, oracle_start(tracks, T, seg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F1", "F2", "F4", "F5"],
                    choices=["F1", "F2", "F4", "F5"])
    ap.add_argument("--path-loss", action="store_true",
                    help="the path-loss model from the oracle start against the default placement")
    ap.add_argument("--dglvm", action="store_true",
                    help="the DGLVM with odometry from its own start and from the truth start")
    args = ap.parse_args(argv)
    if args.path_loss:
        return path_loss_from_oracle(args.datasets)
    if args.dglvm:
        return dglvm_from_truth(args.datasets)
    print("floor  walks  nil m  oracle  vote   start  fit    fit@oracle  closures ok  joined  s")
    for name, trace in load_datasets(args.datasets).items():
        T, nil, seg, ratio, tracks, oracle = _floor(trace)
        vote = place_walks(trace.rssi, tracks, seg)
        start = place_walks_for_fit(trace.rssi, tracks, seg)[0]
        t0 = time.perf_counter()
        own = make_model("graphslam", "recommended").fit(trace)
        seconds = time.perf_counter() - t0
        at_oracle = make_model("graphslam", "recommended", init=oracle).fit(trace)
        X = own.latent_mean_
        pairs, accepted = own.closures_, own.closure_accepted_
        good = np.linalg.norm(T[pairs[:, 0]] - T[pairs[:, 1]], axis=1) <= 5.0
        precision = float(good[accepted].mean()) if accepted.any() else float("nan")
        joined = int(np.sum(own.joined_))
        print(f"{name:5s}  {trace.n_segments:5d}  {nil:5.1f}  {ratio(oracle):6.2f}  "
              f"{ratio(vote):5.2f}  {ratio(start):5.2f}  {ratio(X):5.2f}  "
              f"{ratio(at_oracle.latent_mean_):10.2f}  {precision:6.2f} of "
              f"{int(accepted.sum()):4d}  {joined:3d}/{trace.n_segments:<3d} {seconds:4.0f}",
              flush=True)
    return 0


def path_loss_from_oracle(datasets) -> int:
    """Print, per floor, the default placement's start, its path-loss map's cost and its final
    map, and the path-loss model from the oracle start: its map and cost."""
    print("floor  oracle  start  default (cost)        path-loss from oracle (cost)   s")
    for name, trace in load_datasets(datasets).items():
        _, _, seg, ratio, tracks, oracle = _floor(trace)
        t0 = time.perf_counter()
        steps = Steps()
        X = place_walks_for_fit(trace.rssi, tracks, seg, steps=steps)[0]
        if steps.get("path_loss") is None:
            print(f"{name:5s}  the vote joined every walk: no path-loss model", flush=True)
            continue
        fit = place_by_path_loss(levelled_dbm(trace.rssi, seg)[0], oracle, seg)
        print(f"{name:5s}  {ratio(oracle):6.3f}  {ratio(steps.get('start')['X']):5.3f}  "
              f"{ratio(X):5.3f} ({float(steps.get('path_loss')['cost']):12.0f})  "
              f"{ratio(fit.positions):5.3f} ({fit.cost:12.0f})          "
              f"{time.perf_counter() - t0:4.0f}", flush=True)
    return 0


def dglvm_from_truth(datasets) -> int:
    """Print, per floor, the DGLVM with odometry (the defaults) from its own start and from the
    truth start: ratio, rigid ATE (m), ELBO and seconds of each."""
    from odometry_diagnosis import truth_start

    print("floor  start  ratio  rigid m  ELBO           s")
    for name, trace in load_datasets(datasets).items():
        T, _, _, ratio, _, _ = _floor(trace)
        ok = np.isfinite(T).all(1)
        for start in ("own", "truth"):
            extra = {"init": truth_start(trace)} if start == "truth" else {}
            t0 = time.perf_counter()
            m = make_model("dglvm", "recommended", odometry=True, **extra).fit(trace)
            X = m.latent_mean_
            rigid = absolute_trajectory_error(X[ok], T[ok], allow_reflection=False,
                                              with_scale=False)["rmse"]
            print(f"{name:5s}  {start:5s}  {ratio(X):5.3f}  {rigid:7.1f}  {m.elbo_:13.1f}  "
                  f"{time.perf_counter() - t0:4.0f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
