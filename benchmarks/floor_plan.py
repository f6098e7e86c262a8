"""A phone floor's joint map put into the floor plan's frame: its error with no alignment at all.

The ILC floors come with a floor plan (``geojson_map.json``, read by
:func:`wifislam.walks.floor_plan.read_floor_plan` into the waypoints' metre frame). A label-free
map has an arbitrary rotation and translation; registered onto the plan's walkable space
(:func:`wifislam.walks.floor_plan.register_to_plan`: rotation without mirror, translation and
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

``--penalty W`` (a prototype, graphslam only): after the registration, the pose graph's first
stage (walk poses, :func:`wifislam.walks.graph.solve_walk_graph`) is solved again from the
registered map with one more residual per scan, ``sqrt(W) d / sqrt(d^2 + c^2)`` of its distance
``d`` to walkable space (``c`` = 3 m: a robust penalty, at most ``W / 2`` per scan), without the
gauge prior (the plan fixes the frame), and then every scan its own pose as in the default fit
(:func:`wifislam.walks.pose_graph.relax_walks`: ``relaxed`` with no penalty there,
``relax+pen`` with the penalty there too and no gauge prior), from the command line's
graphslam run (its ``model.npz`` holds the odometry, the closures and the walk poses). In these
rows ``rigid`` is that of the map in the plan's frame (after the registration's scale).

Run from the repository root (one fit at a time; graphslam ~3 min a floor on this 2-core
machine, the default DGLVM ~4 min)::

    /work/venv/bin/python benchmarks/floor_plan.py --method graphslam --runs /tmp/fp_runs
    /work/venv/bin/python benchmarks/floor_plan.py --method dglvm --floors F1,F2
    /work/venv/bin/python benchmarks/floor_plan.py --method graphslam --penalty 1,4

Measured: ``benchmarks/README.md``, "floor_plan.py".
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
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

from wifislam.walks.floor_plan import FloorPlan, read_floor_plan, register_to_plan  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT / ".." / "shared"
DATA = SHARED / "data"
FLOORS = {"F1": "ilc1_site1_F1", "F2": "ilc1_site1_F2", "F4": "ilc2_site2_F4",
          "F5": "ilc2_site2_F5"}
#: the robust penalty's scale (metres): about half a corridor's width on these plans
PENALTY_CAP = 3.0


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


def fit_cli(folder: Path, run: Path, method: str) -> float:
    """Run ``wifislam fit`` (defaults) into ``run`` unless its latent.csv exists; seconds."""
    if (run / "latent.csv").is_file():
        return float("nan")
    cmd = [sys.executable, "-m", "wifislam", "fit", str(folder), "--out", str(run)]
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


# -- the prototype: a walkable-space penalty in the pose graph -------------------------------

def plan_graph_class():
    """:class:`~wifislam.walks.graph.WalkGraph` with one walkable-space residual per scan."""
    from wifislam.walks.graph import WalkGraph

    class PlanGraph(WalkGraph):
        def __init__(self, *args, plan: FloorPlan, weight: float, cap: float = PENALTY_CAP, **kw):
            super().__init__(*args, **kw)
            self.plan, self.weight, self.cap = plan, float(weight), float(cap)
            self.gauge = np.zeros(3, bool)  # the plan fixes the frame

        def _penalty(self, X):
            r, dr = self.plan.penalty(X, self.cap)
            a = math.sqrt(self.weight)
            return a * r, a * dr

        def residuals(self, z):
            X = self.positions(self.unpack(z))
            return np.concatenate([super().residuals(z), self._penalty(X)[0]])

        def jacobian(self, z):
            J = super().jacobian(z)
            table = self.unpack(z)
            X, C, D = self._tracks(table)
            w = self.seg
            scale = np.exp(self.log_scales(table))[w][:, None]
            perp = lambda v: np.c_[-v[:, 1], v[:, 0]]  # noqa: E731
            dX = np.zeros((self.n, 5, 2))
            dX[:, 0] = scale * perp(C)
            dX[:, 1, 0] = 1.0
            dX[:, 2, 1] = 1.0
            dX[:, 3] = scale * C
            dX[:, 4] = scale * perp(D)
            dX = dX[:, self.free]
            k = int(self.free.sum())
            _, G = self._penalty(X)
            own = np.einsum("nc,nkc->nk", G, dX)  # (n, k): d r_i / d (own walk's parameters)
            Jp = np.zeros((self.n, self.W * k))
            for col in range(k):
                Jp[np.arange(self.n), w * k + col] = own[:, col]
            if self.centre:
                ls_col = int(np.flatnonzero(np.flatnonzero(self.free) == 3)[0])
                present = np.flatnonzero(self.walks_present)
                Jp[:, present * k + ls_col] -= own[:, ls_col][:, None] / present.size
            return np.vstack([J, Jp])

    return PlanGraph


def relax_on_plan(X0, odo, model, plan: FloorPlan, weight: float, cap: float = PENALTY_CAP):
    """The second stage (every scan its own pose, :func:`wifislam.walks.pose_graph.relax_walks`'
    problem) with the walkable penalty of each scan as well, and no gauge prior: (X, result)."""
    import scipy.sparse as sparse
    from scipy.optimize import least_squares

    from wifislam.walks.graph import FTOL
    from wifislam.walks.odometry import START_SD
    from wifislam.walks.pose_graph import _Relaxation

    prob = _Relaxation(X0, odo.segment, odo.variances, model.closures_,
                       float(model.odometry_noise), float(model.closure_sd), model.loss,
                       int(model.anchor_walk_), np.zeros(0, np.int64), np.zeros((0, 2)))
    prob.first_sd = np.full_like(prob.first_sd, START_SD)  # the plan fixes the frame
    a = math.sqrt(weight)
    n = X0.shape[0]

    def penalty(z):
        r, dr = plan.penalty(z.reshape(n, 2), cap)
        return a * r, a * dr

    def residuals(z):
        return np.concatenate([prob.residuals(z), penalty(z)[0]])

    def jacobian(z):
        G = penalty(z)[1]
        rows = np.repeat(np.arange(n), 2)
        Jp = sparse.csr_matrix((G.reshape(-1), (rows, np.arange(2 * n))), shape=(n, 2 * n))
        return sparse.vstack([prob.jacobian(z), Jp], format="csr")

    res = least_squares(residuals, X0.reshape(-1), jac=jacobian, method="trf", tr_solver="lsmr",
                        max_nfev=int(model.max_iter), x_scale="jac", ftol=FTOL, xtol=FTOL,
                        gtol=FTOL)
    return res.x.reshape(n, 2), res


def penalised_fit(sr, floor: str, run: Path, weights, max_rotation=None,
                  joined_only=False) -> list[dict]:
    """The default GraphSLAM fit of ``run`` (its model.npz: odometry, closures, walk poses),
    registered onto the plan, then re-solved with the walkable penalty of each weight (module
    docstring); rows for the registration alone (penalty 0) and each weight."""
    from scipy.optimize import least_squares

    from wifislam.models.persistence import load_model
    from wifislam.walks.graph import FTOL
    from wifislam.walks.pose_graph import relax_walks

    folder = DATA / FLOORS[floor]
    fit_cli(folder / "imu_wifi", run, "graphslam")
    plan = read_floor_plan(folder / "geojson_map.json")
    model = load_model(run / "model.npz")
    _, names, times, X = read_latent(run / "latent.csv")
    if not np.allclose(X, model.latent_mean_, atol=1e-3):
        raise SystemExit(f"{run}: latent.csv is not the model's map in its scans' order")
    G = truth_at(sr, folder / "imu_wifi", names, times)
    walks = joined_walks(run) if joined_only else None
    reg = register_to_plan(track_points(names, times, X, walks), plan,
                           max_rotation_deg=max_rotation)
    Xr = reg.apply(X)
    base = {"floor": floor, "method": "graphslam"}
    rows = [{**base, "penalty": 0.0, **scores(sr, Xr, G), "walk": float(plan.walkable(Xr).mean())}]
    odo = model.odometry_
    odo = dataclasses.replace(odo, displacements=np.asarray(odo.displacements) * reg.scale,
                              variances=np.asarray(odo.variances) * reg.scale ** 2)
    table = np.c_[model.heading_offset_, model.translation_, np.log(model.step_scale_),
                  model.heading_drift_]
    table[:, 0] += reg.angle
    table[:, 1:3] = reg.apply(table[:, 1:3])
    PlanGraph = plan_graph_class()
    for wgt, cap in weights:
        t0 = time.perf_counter()
        graph = PlanGraph(odo, model.closures_, model.anchor_walk_, table, float(model.closure_sd),
                          model.step_scale, model.heading_drift, model.loss, plan=plan,
                          weight=wgt, cap=cap)
        res = least_squares(graph.residuals, graph.pack(table), jac=graph.jacobian, method="trf",
                            max_nfev=int(model.max_iter), x_scale="jac", ftol=FTOL, xtol=FTOL,
                            gtol=FTOL)
        X1 = graph.positions(graph.unpack(res.x))
        X2 = X1
        if model.odometry_noise is not None:  # every scan its own pose, as the default fit
            X2, _ = relax_walks(X1, graph.seg, odo.variances, model.closures_,
                                noise=float(model.odometry_noise),
                                closure_sd=float(model.closure_sd), loss=model.loss,
                                reference=model.anchor_walk_, max_iter=int(model.max_iter),
                                tol=FTOL)
        X3 = (relax_on_plan(X1, odo, model, plan, wgt, cap)[0] if model.odometry_noise is not None
              else X1)
        s = time.perf_counter() - t0
        for stage, Y in (("walk poses", X1), ("relaxed", X2), ("relax+pen", X3)):
            rows.append({**base, "penalty": wgt, "cap": cap, "stage": stage, **scores(sr, Y, G),
                         "walk": float(plan.walkable(Y).mean()), "pen_s": s, "nfev": int(res.nfev)})
    return rows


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
    ap.add_argument("--penalty", default=None,
                    help="comma-separated penalty weights, each W or W@CAP (metres, default 3): "
                         "the walkable-penalty prototype "
                         "(graphslam, fitted in Python) instead of the registration of CLI runs")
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
    if args.penalty is None:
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
        weights = [(float(w.split("@")[0]), float(w.split("@")[1]) if "@" in w else PENALTY_CAP)
                   for w in args.penalty.split(",")]
        print(f"{'floor':6} {'penalty':>7} {'cap':>4} {'stage':11} {'sim':>6} {'rigid':>6} "
              f"{'abs':>6} "
              f"{'nil':>6} {'walk':>5}")
        for floor in floors:
            run = Path(args.runs) / f"graphslam_{floor}"
            for r in penalised_fit(sr, floor, run, weights, args.max_rotation, args.joined_only):
                out.append(r)
                print(f"{floor:6} {fmt(r['penalty'], 1):>7} {fmt(r.get('cap'), 0):>4} "
                      f"{r.get('stage', 'registered'):11} "
                      f"{fmt(r['sim']):>6} {fmt(r['rigid']):>6} {fmt(r['abs']):>6} "
                      f"{fmt(r['nil']):>6} {fmt(r['walk']):>5}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
