"""A phone floor's joint map put into the floor plan's frame: its error with no alignment at all.

The ILC floors come with a floor plan (``geojson_map.json``, read by
:func:`wifislam.walks.floor_plan.read_floor_plan` into the waypoints' metre frame). A label-free
map has an arbitrary rotation and translation; registered onto the plan's walkable space
(:func:`wifislam.walks.plan_registration.register_to_plan`: rotation without mirror, translation and
scale, chosen so that the map's tracks lie on walkable space; no ground truth) it is in the
building's frame, and its error can be measured against the raw waypoints **with no alignment**.

For each floor the default fit is run by the command line (``wifislam fit FOLDER --out RUN
[--method graphslam]``; kept in ``--runs`` and reused when its ``latent.csv`` is there), its
``latent.csv`` read (``trace, time, z1, z2`` only: its ``x_true, y_true`` are never read), its
track points (the scans and the midpoints between consecutive scans of a walk) registered onto
the plan, and the map scored against truth that this script interpolates from the raw
``TYPE_WAYPOINT`` lines with the functions of the independent scorer
``../shared/tools/score_raw.py`` (linear in time between waypoints; scans outside a walk's first
..last waypoint left out). The scorer has no no-alignment mode, so ``abs`` is computed here
from its truth interpolation; ``sim`` and ``rigid`` are its own alignments (no mirror).

Columns: ``sim`` ATE (m) of the fitted map after the best similarity transform, ``rigid`` after
the best rigid one (both need the truth; the fitted map, before the registration's scale),
``abs`` the registered map with no alignment, ``nil`` the
no-information level (RMS distance of the truth from its centroid), ``walk`` the share of the
registered scans on walkable space, ``angle`` and ``scale`` the registration, ``reg_s`` its
seconds. The registered map is written to ``RUN/latent_plan.csv`` (same columns as
``latent.csv`` less the truth), which ``score_raw.py`` also scores. ``--max-rotation`` (default
90 degrees) bounds the rotation searched about the map's own frame, the magnetic one of the
rotation vector (``register_to_plan``'s ``max_rotation_deg``); ``180`` searches all.

``--on-plan``: the fit with the plan, ``wifislam fit FOLDER [--method graphslam]
--floor-plan geojson_map.json`` (the DGLVM: as graphslam's start, then its fit with the
walkable-space term :class:`wifislam.models.gp.Walkable`): the map registered as above, then both stages of the walk graph
solved again with a walkable-space factor on every scan (:class:`wifislam.walks.factors.Walkable`,
``d / sqrt(d^2 + 3^2)`` of its distance ``d`` to walkable space) in place of the gauge
(:func:`wifislam.walks.graph.solve_on_plan`); its ``latent.csv`` is in the plan's frame, scored
with no alignment (``abs``).

Run from the repository root (one fit at a time; graphslam ~3 min a floor on this 2-core
machine, the default DGLVM ~4 min)::

    /work/venv/bin/python benchmarks/floor_plan.py --method graphslam --runs /tmp/fp_runs
    /work/venv/bin/python benchmarks/floor_plan.py --method dglvm --floors F1,F2
    /work/venv/bin/python benchmarks/floor_plan.py --on-plan --runs /tmp/fp_runs
    /work/venv/bin/python benchmarks/floor_plan.py --on-plan --method dglvm --floors F1,F2

Measured: ``benchmarks/README.md``, "floor_plan.py".
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from wifislam.walks.floor_plan import read_floor_plan  # noqa: E402
from wifislam.walks.plan_registration import register_to_plan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared"
DATA = SHARED / "data"
FLOORS = {"F1": "ilc1_site1_F1", "F2": "ilc1_site1_F2", "F4": "ilc2_site2_F4",
          "F5": "ilc2_site2_F5"}


def scorer(path=None):
    """The independent scorer (``../shared/tools/score_raw.py`` by default) as a module."""
    path = Path(path) if path else SHARED / "tools" / "score_raw.py"
    if not path.is_file():
        sys.exit(f"the independent scorer is not available: {path} (give --scorer)")
    spec = importlib.util.spec_from_file_location("score_raw", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def truth_at(sr, folder: Path, names, times) -> np.ndarray:
    """(n, 2) truth at each row (trace name, time in s), NaN outside a walk's waypoints: the
    scorer's matching and interpolation (``score_raw.main``)."""
    truth = {sr.stem(str(p)): sr.truth_points(str(p)) for p in sorted(folder.glob("*.txt.gz"))}
    G = np.full((len(names), 2), np.nan)
    for i, (tr, t) in enumerate(zip(names, times)):
        key = next((k for k in truth if k == tr), None) or next(
            (k for k in truth if tr and (tr in k or k in tr)), None)
        if key is None:
            continue
        T = truth[key]
        if len(T) < 2 or not (T[0, 0] <= t <= T[-1, 0]):
            continue
        G[i] = np.interp(t, T[:, 0], T[:, 1]), np.interp(t, T[:, 0], T[:, 2])
    return G


def scores(sr, X, G) -> dict:
    """ATE (m) with no alignment, after the best rigid and similarity transforms, and nil."""
    ok = np.isfinite(G).all(axis=1) & np.isfinite(X).all(axis=1)
    Xo, Go = X[ok], G[ok]
    rms = lambda e: float(np.sqrt(np.mean(e ** 2)))  # noqa: E731
    return {"abs": rms(np.linalg.norm(Xo - Go, axis=1)),
            "rigid": rms(sr.align(Xo, Go, True, False)),
            "sim": rms(sr.align(Xo, Go, False, False)),
            "nil": rms(np.linalg.norm(Go - Go.mean(0), axis=1)), "n": int(ok.sum())}


def joined_walks(run: Path):
    """The walks the fit joined into its main map (``walks.csv``'s ``joined`` column), or None."""
    path = run / "walks.csv"
    if not path.is_file():
        return None
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows or "joined" not in rows[0]:
        return None
    return {r["walk"] for r in rows if r["joined"] in ("1", "True", "true")}


def track_points(names, times, X, walks=None) -> np.ndarray:
    """The scans and the midpoints between consecutive scans of each walk (of ``walks`` only,
    when given): (m, 2)."""
    names, times = np.asarray(names), np.asarray(times, float)
    out = []
    for w in np.unique(names):
        if walks is not None and w not in walks:
            continue
        rows = np.flatnonzero(names == w)
        P = X[rows[np.argsort(times[rows])]]
        P = P[np.isfinite(P).all(axis=1)]
        out.append(P)
        if len(P) > 1:
            out.append(0.5 * (P[1:] + P[:-1]))
    return np.concatenate(out)


def read_latent(path: Path):
    """(rows, names, times, X) of a run's latent.csv: its trace, time, z1, z2 columns only."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    names = [r["trace"] for r in rows]
    times = np.array([float(r["time"]) for r in rows])
    X = np.array([[float(r["z1"]), float(r["z2"])] for r in rows])
    return rows, names, times, X


def write_latent(path: Path, rows, X) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["trace", "scan", "time", "z1", "z2"])
        for r, x in zip(rows, X):
            w.writerow([r["trace"], r["scan"], r["time"], f"{x[0]:.4f}", f"{x[1]:.4f}"])


def fit_cli(folder: Path, run: Path, method: str, extra=()) -> float:
    """Run ``wifislam fit`` (defaults, plus ``extra``) into ``run`` unless its latent.csv
    exists; seconds."""
    if (run / "latent.csv").is_file():
        return float("nan")
    cmd = [sys.executable, "-m", "wifislam", "fit", str(folder), "--out", str(run), *extra]
    if method != "dglvm":
        cmd += ["--method", method]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def register_run(sr, floor: str, run: Path, method: str, max_rotation=None,
                 joined_only=False, max_scale_change=0.2) -> dict:
    folder = DATA / FLOORS[floor]
    fit_s = fit_cli(folder / "imu_wifi", run, method)
    plan = read_floor_plan(folder / "geojson_map.json")
    rows, names, times, X = read_latent(run / "latent.csv")
    walks = joined_walks(run) if joined_only else None
    t0 = time.perf_counter()
    reg = register_to_plan(track_points(names, times, X, walks), plan,
                           max_rotation_deg=max_rotation, max_scale_change=max_scale_change)
    reg_s = time.perf_counter() - t0
    Xp = reg.apply(X)
    write_latent(run / "latent_plan.csv", rows, Xp)
    G = truth_at(sr, folder / "imu_wifi", names, times)
    # sim and rigid of the map as fitted (the registration's scale changes its rigid ATE)
    out = {"floor": floor, "method": method, **scores(sr, X, G), "abs": scores(sr, Xp, G)["abs"],
           "walk": float(plan.walkable(Xp).mean()), "angle": math.degrees(reg.angle),
           "scale": reg.scale, "reg_s": reg_s, "fit_s": fit_s}
    return out


# -- the fit on the plan: ``wifislam fit [--method graphslam] --floor-plan PLAN`` -----------

def plan_fit(sr, floor: str, run: Path, method: str = "graphslam") -> dict:
    """The fit of ``method`` with the floor plan (the command line's ``--floor-plan``: the map
    registered onto the plan, then the walk graph solved again with every scan held to the
    walkable space, :func:`wifislam.walks.graph.solve_on_plan`; the DGLVM then fits from there
    with the walkable-space term :class:`wifislam.models.gp.Walkable`), scored with no
    alignment."""
    folder = DATA / FLOORS[floor]
    plan_file = folder / "geojson_map.json"
    fit_s = fit_cli(folder / "imu_wifi", run, method, ["--floor-plan", str(plan_file)])
    plan = read_floor_plan(plan_file)
    _, names, times, X = read_latent(run / "latent.csv")
    G = truth_at(sr, folder / "imu_wifi", names, times)
    return {"floor": floor, "method": f"{method} --floor-plan", **scores(sr, X, G),
            "walk": float(plan.walkable(X).mean()), "fit_s": fit_s}


def fmt(v, digits=2):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--floors", default="F1,F2,F4,F5")
    ap.add_argument("--method", default="graphslam", choices=["graphslam", "dglvm"])
    ap.add_argument("--runs", default="/tmp/wifislam_floor_plan_runs",
                    help="folder of the fits' run folders (METHOD_FLOOR), reused when there")
    ap.add_argument("--on-plan", action="store_true",
                    help="fit --method with --floor-plan (the map held to the plan's walkable "
                         "space) instead of registering the default fits")
    ap.add_argument("--scorer", default=None,
                    help="score_raw.py (default: ../shared/tools/score_raw.py)")
    ap.add_argument("--max-rotation", type=float, default=90.0,
                    help="search rotations within this many degrees of the map's own (magnetic) "
                         "frame (default 90; 180: all)")
    ap.add_argument("--joined-only", action="store_true",
                    help="register on the walks the fit joined into its main map only "
                         "(walks.csv's joined column)")
    ap.add_argument("--max-scale-change", type=float, default=0.2,
                    help="the registration's scale within 1 / (1 + this) .. 1 + this")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    if not DATA.is_dir():
        sys.exit(f"the real data is not available: {DATA.resolve()} does not exist")
    sr = scorer(args.scorer)
    floors = [f.strip() for f in args.floors.split(",") if f.strip()]
    out = []
    if not args.on_plan:
        print(f"{'floor':6} {'method':9} {'sim':>6} {'rigid':>6} {'abs':>6} {'nil':>6} "
              f"{'walk':>5} {'angle':>6} {'scale':>6} {'reg_s':>5}")
        for floor in floors:
            r = register_run(sr, floor, Path(args.runs) / f"{args.method}_{floor}", args.method,
                             args.max_rotation, args.joined_only, args.max_scale_change)
            out.append(r)
            print(f"{floor:6} {args.method:9} {fmt(r['sim']):>6} {fmt(r['rigid']):>6} "
                  f"{fmt(r['abs']):>6} {fmt(r['nil']):>6} {fmt(r['walk']):>5} "
                  f"{fmt(r['angle'], 1):>6} {fmt(r['scale'], 3):>6} {fmt(r['reg_s'], 1):>5}",
                  flush=True)
    else:
        print(f"{'floor':6} {'sim':>6} {'rigid':>6} {'abs':>6} {'nil':>6} {'walk':>5} "
              f"{'fit_s':>6}")
        for floor in floors:
            r = plan_fit(sr, floor, Path(args.runs) / f"{args.method}_plan_{floor}", args.method)
            out.append(r)
            print(f"{floor:6} {fmt(r['sim']):>6} {fmt(r['rigid']):>6} {fmt(r['abs']):>6} "
                  f"{fmt(r['nil']):>6} {fmt(r['walk']):>5} {fmt(r['fit_s'], 0):>6}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
