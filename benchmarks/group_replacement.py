"""Where a dense floor's joint map loses between its closure groups, and re-placing the groups.

On a floor of many short walks the WiFi closures that the fitted map agrees with (4 m,
:mod:`wifislam.evaluation.diagnosis`) join the walks into many small groups; the groups sit
relative to each other only where the radio model put them. For each floor's default fit
(``wifislam fit FOLDER --out RUN``, run once into ``--runs`` and reused, as
:mod:`isolated_walks` does) this script prints

* ``groups``: the number of closure groups, and ``offsets``: the share of the map's squared
  error (after the floor's best similarity, no mirror, against the raw waypoints) that is the
  groups' mean offsets from the truth (the rest is their own shapes);
* ``re-placed``: the map's ATE over the no-information level after every group but the largest
  is re-placed out of model: the groups split into ``--folds`` folds; per fold the path-loss
  model (:func:`wifislam.walks.path_loss.place_by_path_loss`) fitted on the other walks held
  where the map has them; each group of the fold searched on it as one body
  (:func:`~wifislam.walks.path_loss.search_on_model`) and moved where its cost falls by at least
  ``--gate`` of its cost where it is (0: wherever the search puts it).

The truth is used for scoring only. Run from the repository root::

    /work/venv/bin/python benchmarks/group_replacement.py --runs /tmp/iso_runs --gate 0.14

Measured: ``docs/decisions.md``, "The error is where the closure groups sit".
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import floor_plan as fp  # noqa: E402
from isolated_walks import add_run_arguments  # noqa: E402

from wifislam.evaluation.metrics import absolute_trajectory_error  # noqa: E402
from wifislam.walks.closures import ACCEPT_SDS, CLOSURE_SD, walk_components, wifi_closures  # noqa: E402
from wifislam.walks.path_loss import place_by_path_loss, search_on_model  # noqa: E402
from wifislam.walks.radio_links import main_radio_group  # noqa: E402
from wifislam.walks.similarity import levelled_dbm  # noqa: E402


def load_floor(floor: str, run: Path, method: str):
    """``(rssi (n, p), segment (n,), map (n, 2), truth (n, 2))`` of a floor's default fit."""
    from wifislam.cli._common import load_run
    from wifislam.data.loaders import load_many
    from wifislam.data.trace import concatenate

    sr = fp.scorer(None)
    folder = fp.DATA / fp.FLOORS[floor] / "imu_wifi"
    fp.fit_cli(folder, run, method)
    _, names, times, _ = fp.read_latent(run / "latent.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = concatenate(load_many([folder], skipped=[]))
    X = np.asarray(load_run(run).latent_mean_[:, :2], float)
    if X.shape[0] != trace.n_scans:
        raise SystemExit(f"{run}: {X.shape[0]} rows in the model, {trace.n_scans} scans in {folder}")
    return np.asarray(trace.rssi, float), np.asarray(trace.segment), X, fp.truth_at(sr, folder,
                                                                                  names, times)


def groups_of(rssi, seg, X) -> np.ndarray:
    """(n,) the closure group of every scan: walks joined by the WiFi closures the map ``X``
    agrees with (0 = the group with most scans)."""
    pairs, _ = wifi_closures(rssi, seg)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    agreed = np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1) <= ACCEPT_SDS * CLOSURE_SD
    return walk_components(pairs, agreed, seg)[seg]


def replace_groups(rssi, seg, X, group, folds: int, gate: float):
    """``(X, moved, groups tried)``: the groups but the largest (and but those with a walk
    outside the floor's main radio group) re-placed out of model (module docstring)."""
    X = np.array(X, float)
    levelled = levelled_dbm(rssi, seg)[0]
    linked = main_radio_group(rssi, seg)[seg]
    sizes = np.bincount(group)
    order = [g for g in np.argsort(-sizes, kind="stable") if sizes[g] and linked[group == g].all()]
    moved = 0
    for fold in (order[1:][k::folds] for k in range(folds)):
        out = np.isin(group, fold) | ~linked
        walks, sub = np.unique(seg[~out], return_inverse=True)
        held = int(np.searchsorted(walks, seg[group == order[0]][0]))
        fit = place_by_path_loss(levelled[~out], X[~out], sub, rotation_sd=1e-4, start_sd=1e-3,
                                 anchor=held)
        for g in fold:
            rows = np.flatnonzero(group == g)
            t, best, here = search_on_model(fit, levelled[rows], X[rows], with_costs=True)
            if here - best > gate * here:
                X[rows] += t
                moved += 1
    return X, moved, len(order) - 1


def _ate(X, T) -> dict:
    """:func:`~wifislam.evaluation.metrics.absolute_trajectory_error` (similarity, no mirror) of
    the rows with truth, and those rows (n,) bool."""
    ok = np.isfinite(T).all(1)
    return absolute_trajectory_error(X[ok], T[ok], allow_reflection=False), ok


def ratio(X, T) -> float:
    """The map's ATE after its best similarity (no mirror) over the no-information level."""
    ate, ok = _ate(X, T)
    return ate["rmse"] / float(np.sqrt(np.mean(np.sum((T[ok] - T[ok].mean(0)) ** 2, 1))))


def offset_share(X, T, group) -> float:
    """The share of the map's squared error (after its best similarity) that is the groups'
    mean offsets."""
    ate, ok = _ate(X, T)
    E, g = ate["aligned"] - T[ok], group[ok]
    mean = np.stack([np.bincount(g, E[:, k]) / np.maximum(np.bincount(g), 1) for k in (0, 1)], 1)
    return float(np.sum(mean[g] ** 2) / np.sum(E**2))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_run_arguments(ap)
    ap.add_argument("--folds", type=int, default=3)
    ap.add_argument("--gate", type=float, default=0.14)
    args = ap.parse_args(argv)
    print("floor  ATE/nil  groups  offsets  re-placed  moved     s")
    for floor in [f.strip() for f in args.floors.split(",") if f.strip()]:
        run = Path(args.runs) / f"{args.method}_{floor}"
        rssi, seg, X, T = load_floor(floor, run, args.method)
        group = groups_of(rssi, seg, X)
        t0 = time.perf_counter()
        Y, moved, tried = replace_groups(rssi, seg, X, group, args.folds, args.gate)
        print(f"{floor:5s}  {ratio(X, T):7.3f}  {group.max() + 1:6d}  {offset_share(X, T, group):7.2f}"
              f"  {ratio(Y, T):9.3f}  {moved:2d}/{tried:<3d} {time.perf_counter() - t0:5.0f}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
