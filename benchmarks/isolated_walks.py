"""Where a phone floor's joint map loses: the walks that share no place with any other walk.

A walk whose scans all lie far from every other walk's scans (in the truth) cannot be joined to
the map by a WiFi closure or a walk-pair vote: only the radio model's extrapolation (the
path-loss model of the start, :mod:`wifislam.walks.path_loss`, then the DGLVM's signal maps)
places it. This script measures how much of a fitted map's error those walks carry, and how far
the floor's walks are from the walks recorded just before and after them (the same phone's
consecutive files), with the truth used for the diagnosis only.

For each floor the default fit is run by the command line (``wifislam fit FOLDER --out RUN``,
kept in ``--runs`` and reused when its ``latent.csv`` is there; ``--method graphslam`` for the
pose graph), its ``latent.csv`` read (``trace, time, z1, z2`` only) and scored against the truth
interpolated from the raw waypoints by the functions of ``../shared/tools/score_raw.py`` (as
:mod:`floor_plan` does). Columns:

* ``iso``: the walks outside the floor's main group (walks joined where a scan of one is within
  ``--radius``, 5 m, of a scan of the other; the main group has the most scans), with ``scans``
  their share of the floor's scans;
* ``sim``: the map's ATE after the best similarity (no mirror) over nil; ``share``: the part of
  its squared error on the isolated walks' scans; ``rest``: the ATE over nil of the other
  walks' scans alone (their own best similarity);
* ``worst5``: the ATE over nil with the five walks of largest error left out (their own
  similarity), to say whether a few walks or the whole map carry the error.

``--succession``: the floor's walks in time order, each walk's last waypoint against the next
walk's first (the files of one phone, none overlapping in time): the gaps between them and the true
distance walked in each gap, by gap.

Run from the repository root::

    /work/venv/bin/python benchmarks/isolated_walks.py --runs /tmp/iso_runs
    /work/venv/bin/python benchmarks/isolated_walks.py --succession

Measured: ``docs/decisions.md``, "Where the dense floors lose: walks that share no place".
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
import floor_plan as fp  # noqa: E402


def walk_rows(names) -> dict:
    """walk name -> its rows."""
    names = np.asarray(names)
    return {w: np.flatnonzero(names == w) for w in np.unique(names)}


def isolated(G, rows: dict, radius: float) -> set:
    """The walks outside the floor's main group: walks are joined where a scan of one is within
    ``radius`` m of a scan of the other (truth ``G`` (n, 2)), and the group with the most scans
    is the main one; the others share no place with it."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    names = sorted(rows)
    walk = np.full(len(G), -1)
    for k, w in enumerate(names):
        walk[rows[w]] = k
    ok = np.isfinite(G).all(axis=1) & (walk >= 0)
    idx = np.flatnonzero(ok)
    pairs = np.array(sorted(cKDTree(G[idx]).query_pairs(radius)), dtype=np.int64).reshape(-1, 2)
    a, b = walk[idx[pairs[:, 0]]], walk[idx[pairs[:, 1]]]
    graph = coo_matrix((np.ones(a.size), (a, b)), shape=(len(names), len(names)))
    _, label = connected_components(graph, directed=False)
    main = np.argmax(np.bincount(label[walk[idx]], minlength=label.max() + 1))
    return {w for k, w in enumerate(names) if label[k] != main}


def ate_over_nil(sr, X, G, keep, nil) -> float:
    """ATE (after the best similarity, no mirror) of the rows ``keep`` over ``nil``."""
    ok = keep & np.isfinite(G).all(axis=1) & np.isfinite(X).all(axis=1)
    return float(np.sqrt(np.mean(sr.align(X[ok], G[ok], False, False) ** 2))) / nil


def diagnose(sr, floor: str, run: Path, method: str, radius: float) -> dict:
    folder = fp.DATA / fp.FLOORS[floor] / "imu_wifi"
    fp.fit_cli(folder, run, method)
    _, names, times, X = fp.read_latent(run / "latent.csv")
    G = fp.truth_at(sr, folder, names, times)
    ok = np.isfinite(G).all(axis=1) & np.isfinite(X).all(axis=1)
    nil = float(np.sqrt(np.mean(np.sum((G[ok] - G[ok].mean(0)) ** 2, axis=1))))
    rows = walk_rows(names)
    iso = isolated(G, rows, radius)
    on_iso = np.isin(np.asarray(names), sorted(iso))
    e = np.zeros(len(X))
    e[ok] = sr.align(X[ok], G[ok], False, False)
    per = {w: float(np.sqrt(np.mean(e[r][ok[r]] ** 2))) for w, r in rows.items() if ok[r].any()}
    worst = sorted(per, key=per.get, reverse=True)[:5]
    return {"floor": floor, "walks": len(rows), "iso": len(iso),
            "scans": float(on_iso[ok].mean()), "sim": float(np.sqrt(np.mean(e[ok] ** 2))) / nil,
            "share": float(np.sum(e[ok & on_iso] ** 2) / np.sum(e[ok] ** 2)),
            "rest": ate_over_nil(sr, X, G, ~on_iso, nil),
            "worst5": ate_over_nil(sr, X, G, ~np.isin(np.asarray(names), worst), nil)}


def succession(sr, floor: str) -> list:
    """(gap s, true distance m) of every walk's last scan to the next walk's first, in time."""
    folder = fp.DATA / fp.FLOORS[floor] / "imu_wifi"
    walks = []
    for path in sorted(folder.glob("*.txt.gz")):
        T = sr.truth_points(str(path))  # (k, 3): time s, x, y of the waypoints
        if len(T) >= 2:
            walks.append((T[0, 0], T[-1, 0], T[0, 1:], T[-1, 1:]))
    walks.sort(key=lambda w: w[0])
    return [(b[0] - a[1], float(np.linalg.norm(b[2] - a[3])))
            for a, b in zip(walks[:-1], walks[1:]) if b[0] >= a[1]]


def add_run_arguments(ap) -> None:
    """``--floors``, ``--method`` and ``--runs`` (the default fits' run folders, METHOD_FLOOR)."""
    ap.add_argument("--floors", default="F1,F2,F4,F5")
    ap.add_argument("--method", default="dglvm", choices=["dglvm", "graphslam"])
    ap.add_argument("--runs", default="/tmp/wifislam_isolated_runs",
                    help="folder of the fits' run folders (METHOD_FLOOR), reused when there")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_run_arguments(ap)
    ap.add_argument("--radius", type=float, default=5.0)
    ap.add_argument("--succession", action="store_true",
                    help="the gaps between consecutive walks and the distance walked in them")
    ap.add_argument("--scorer", default=None)
    args = ap.parse_args(argv)
    sr = fp.scorer(args.scorer)
    floors = [f.strip() for f in args.floors.split(",") if f.strip()]
    if args.succession:
        print("floor  gap s     pairs  jump m: median  max")
        for floor in floors:
            pairs = np.array(succession(sr, floor)).reshape(-1, 2)
            for lo, hi in ((0, 10), (10, 30), (30, 120), (120, np.inf)):
                m = (pairs[:, 0] >= lo) & (pairs[:, 0] < hi)
                if m.any():
                    print(f"{floor:5s}  {lo:>3g}-{hi:<5g} {m.sum():5d}  {np.median(pairs[m, 1]):13.1f}"
                          f"  {pairs[m, 1].max():5.1f}")
        return 0
    print("floor  walks  iso  scans   sim  share  rest  worst5")
    for floor in floors:
        r = diagnose(sr, floor, Path(args.runs) / f"{args.method}_{floor}", args.method,
                     args.radius)
        print(f"{r['floor']:5s}  {r['walks']:5d}  {r['iso']:3d}  {r['scans']:5.2f}  {r['sim']:5.3f}"
              f"  {r['share']:5.2f}  {r['rest']:5.3f}  {r['worst5']:6.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
