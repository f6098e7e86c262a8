"""Where the DGLVM + odometry's objective has its optimum on the IPIN 2023 routes, and why.

Two diagnostics per route (the 4 repetitions of each of the 7 training routes, as in
``odometry_maps.py``):

* **walk-AP residuals** (``--residuals``, the default runs both): an exact GP per AP
  (scikit-learn, RBF + white noise) fitted from the true positions to the readings of the 15
  most-heard APs, each walk's readings levelled by its median offset. For every walk and AP with
  at least 8 readings, the squared mean residual over ``var / n`` (the residual variance over its
  count): 1 if the noise were independent between a walk's readings. Measured 3-7 (median of each
  route): a walk sees an AP a dB or two off the others' (phone held differently, people, an AP's
  power). That is what the per-walk, per-AP signal offsets of the odometry model take
  (:data:`wifislam.models.odometry.AP_OFFSET_SD`).
* **truth start** (``--fits``): the odometry model (``make_model("dglvm", "recommended",
  odometry=True)`` plus ``--settings``) started at the true positions (turned into the PDR's
  magnetic frame by the walks' mean rotation; scans before the first landmark placed by their
  walk's PDR track rigidly aligned to its truth), and from its own start. How far the fit moves
  from the truth says where the objective's optimum is: a model whose optimum is the truth stays.

Measured (seed 0): with the model of the last stop (``{"preprocessing": "uw-classic",
"closure_weight": 0}`` and no per-AP offsets) the truth start drifted to a median 2.6 m; with
missing readings 1.6 m; with missing readings and the per-AP offsets 1.4 m.

Run from the repository root (~3 min on this 2-core CPU)::

    /work/venv/bin/python benchmarks/odometry_diagnosis.py
    /work/venv/bin/python benchmarks/odometry_diagnosis.py --fits --settings '{"closure_weight": 0}'
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from odometry_maps import DATA, load_datasets  # noqa: E402

from wifislam.evaluation.metrics import absolute_trajectory_error  # noqa: E402
from wifislam.walks.odometry import Odometry  # noqa: E402
from wifislam.models.registry import make_model  # noqa: E402


def walk_ap_ratios(trace, n_aps: int = 15, min_readings: int = 8) -> np.ndarray:
    """Squared mean residual / (var / n) of every (walk, AP) (module docstring)."""
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

    ok = np.isfinite(trace.positions).all(axis=1)
    R, X, seg = trace.rssi[ok], trace.positions[ok], trace.segment[ok]
    heard = np.isfinite(R)
    level = np.nanmedian(R, axis=0)
    offset = np.array([np.nanmedian((R - level)[seg == s]) for s in np.unique(seg)])
    R = R - offset[seg][:, None]
    out = []
    for j in np.argsort(-heard.sum(axis=0))[:n_aps]:
        k = heard[:, j]
        kernel = ConstantKernel(50.0) * RBF(10.0, (0.5, 100.0)) + WhiteKernel(10.0)
        gp = GaussianProcessRegressor(kernel, normalize_y=True).fit(X[k], R[k, j])
        r = R[k, j] - gp.predict(X[k])
        for w in np.unique(seg[k]):
            rw = r[seg[k] == w]
            if len(rw) >= min_readings:
                out.append(rw.mean() ** 2 / (np.var(r) / len(rw)))
    return np.asarray(out)


def truth_start(trace) -> np.ndarray:
    """(n, 2) the true positions in the PDR's magnetic frame (module docstring)."""
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    P = Odometry.from_trace(trace).positions()
    X = np.zeros_like(P)
    angles = []
    for s in np.unique(trace.segment):
        k = trace.segment == s
        tf = absolute_trajectory_error(P[k & ok], T[k & ok], allow_reflection=False,
                                       with_scale=False)["transform"]
        angles.append(np.arctan2(tf.rotation[1, 0], tf.rotation[0, 0]))
        X[k] = P[k] @ tf.rotation.T + tf.translation
        X[k & ok] = T[k & ok]
    a = -np.angle(np.mean(np.exp(1j * np.array(angles))))
    return X @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]).T


def ate(X, T) -> float:
    ok = np.isfinite(T).all(axis=1)
    return absolute_trajectory_error(X[ok], T[ok], allow_reflection=False,
                                     with_scale=True)["rmse"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--residuals", action="store_true", help="only the walk-AP residuals")
    ap.add_argument("--fits", action="store_true", help="only the fits")
    ap.add_argument("--settings", default="{}", help="JSON settings of the odometry model")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    both = not (args.residuals or args.fits)
    settings = json.loads(args.settings)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traces = load_datasets(["IPIN"])
    rows = {"truth": [], "own": []}
    warnings.simplefilter("ignore")  # all-NaN columns of the levelling, sklearn's bounds
    for name, trace in traces.items():
        line = [name]
        if both or args.residuals:
            ratio = walk_ap_ratios(trace)
            line.append(f"walk-AP residual ratio median {np.median(ratio):.1f} "
                        f"(mean {ratio.mean():.1f}; 1 = independent noise)")
        if both or args.fits:
            for start in ("truth", "own"):
                extra = {"init": truth_start(trace)} if start == "truth" else {}
                m = make_model("dglvm", "recommended", odometry=True, seed=args.seed,
                               **settings, **extra).fit(trace)
                rows[start].append(ate(m.latent_mean_, trace.positions))
                line.append(f"{start} start -> {rows[start][-1]:.2f} m")
        print("  ".join(line), flush=True)
    for start, v in rows.items():
        if v:
            print(f"median over the routes, {start} start: {np.median(v):.2f} m")
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
