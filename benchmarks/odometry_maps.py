"""Maps of whole floors from many phone walks: WiFi alone, dead reckoning alone, and both.

For each data set, all its walks are mapped jointly (no labels) and the map is compared with the
ground truth of the scans that have it:

* **F4**, **F5**: ILC 2.0 site 2 floors, every trajectory of ``imu_wifi/`` (F5: the one file with
  fewer than 3 scans skipped), one joint map each;
* **IPIN RR**: IPIN 2023 track 3, route RR, its 4 repetitions jointly (ground truth projected about
  the first repetition's rounded origin, the same for all four).

Rows (per data set):

* ``wifi``: WiFi-only DGLVM with q = 2, the CLI default (``make_model("dglvm", "recommended")``,
  400 iterations): latent units, so only the similarity ATE (mirroring allowed) means anything;
* ``pdr/walk``: each walk's PDR track aligned to its own truth by a rigid transform (the shape
  limit: what a perfect placement of undeformed PDR walks would give);
* ``init``: the odometry model's starting map: the PDR tracks rotated and translated onto each
  other by WiFi similarity (:func:`wifislam.walks.vote.place_walks`), no GP;
* ``odometry``: the same DGLVM with ``odometry=True`` (latent space in metres, PDR from
  ``trace.inertial``, per-walk heading offset, step factor, heading drift and signal offset).

Columns: ATE (RMS error) after the best similarity transform and after the best rigid one (no
mirroring for the metric maps), the no-information level ``nil`` (RMS distance of the truth from
its centroid), the ratio ATE(similarity) / nil, ms per L-BFGS iteration (median interval
between iterations: compilation excluded) and ms per objective-and-gradient evaluation (median;
an iteration takes one or more, :class:`EvalTimer`). Targets: IPIN median
over the 7 routes <= 1.5 m; ILC F4/F5 <= 0.5 x nil; odometry iterations at most 20 % slower
(single fits are too noisy for that one: ``odometry_speed.py`` checks it).

Run from the repository root (~6 min on this 2-core CPU)::

    /work/venv/bin/python benchmarks/odometry_maps.py
    /work/venv/bin/python benchmarks/odometry_maps.py --datasets IPIN --json out.json
    /work/venv/bin/python benchmarks/odometry_maps.py --odometry-noise 0.3 --skip-wifi
    /work/venv/bin/python benchmarks/odometry_maps.py --simulated   # ~4 min

``--simulated`` instead fits the odometry model on the simulated phone floors of
``graphslam_maps.py`` (scenarios loops, mall, revisits; 3 seeds each; each walk with its own
device offset) and prints the median similarity ATE per scenario: the check that the simulator's
maps do not get worse when the model changes (run it with the old and the new code).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

import wifislam  # noqa: E402
from wifislam.data.formats import ilc, ipin  # noqa: E402
from wifislam.evaluation.metrics import absolute_trajectory_error  # noqa: E402
from wifislam.walks.odometry import Odometry  # noqa: E402
from wifislam.walks.vote import place_walks  # noqa: E402
from wifislam.models.registry import make_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data"
ROUTES = ("02", "03", "05", "22", "23", "25", "26")
TARGET_IPIN_M, TARGET_ILC_RATIO, TARGET_SLOWDOWN = 1.5, 0.5, 1.2


def load_datasets(names) -> dict:
    """name -> one ScanTrace of all its walks (with inertial streams and ground truth)."""
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for floor, site in (("F4", "ilc2_site2"), ("F5", "ilc2_site2"), ("F1", "ilc1_site1"),
                            ("F2", "ilc1_site1")):
            if floor in names:
                folder = DATA / f"{site}_{floor}" / "imu_wifi"
                out[floor] = wifislam.concatenate(ilc.read_floor(folder, skip_invalid=True),
                                                  name=floor)
        if "IPIN" in names:
            for r in ROUTES:
                files = sorted(glob.glob(str(DATA / "ipin2023_track3" / "logfiles" /
                                             f"IPIN2023_T3_TrainingTrial{r}_*")))
                lm = ipin.read_landmarks(files[0])
                origin = ipin.default_origin(lm.lat[0], lm.lon[0])
                out[f"IPIN{r}"] = wifislam.concatenate(
                    [wifislam.load(p, origin=origin) for p in files], name=f"IPIN{r}")
    return out


def ate(X, T, metric=True) -> tuple[float, float]:
    """(similarity, rigid) ATE; a latent map (metric=False) may be mirrored and has no rigid."""
    sim = absolute_trajectory_error(X, T, allow_reflection=not metric)["rmse"]
    rigid = (absolute_trajectory_error(X, T, allow_reflection=False, with_scale=False)["rmse"]
             if metric else float("nan"))
    return sim, rigid


class Clock:
    """An L-BFGS callback recording when each iteration ended."""

    def __init__(self):
        self.t = []

    def __call__(self, iteration, objective):
        self.t.append(time.perf_counter())

    def ms_per_iter(self) -> float:
        return 1e3 * float(np.median(np.diff(self.t))) if len(self.t) > 2 else float("nan")


class EvalTimer:
    """Times every objective-and-gradient evaluation of the L-BFGS fits run inside it (a
    benchmark's instrument: it wraps ``scipy.optimize.minimize``, which
    :func:`wifislam.models.fit.lbfgs.minimize` calls, and restores it on exit). An L-BFGS
    iteration takes one evaluation or more (its line search), so the time per iteration also
    depends on how hard the problem is; the time per evaluation is what the terms cost."""

    def __init__(self):
        self.calls: list[float] = []  # seconds of each evaluation
        self.ends: list[float] = []  # when each ended (perf_counter)
        self.last = None  # (fun, x, args) of the last evaluation, for :meth:`replay`

    def __enter__(self):
        import scipy.optimize

        self._module, self._minimize = scipy.optimize, scipy.optimize.minimize

        def minimize(fun, x0, *a, **k):
            def timed(x, *aa):
                t0 = time.perf_counter()
                out = fun(x, *aa)
                self.ends.append(time.perf_counter())
                self.calls.append(self.ends[-1] - t0)
                self.last = (fun, np.array(x, copy=True), aa)
                return out
            return self._minimize(timed, x0, *a, **k)

        self._module.minimize = minimize
        return self

    def __exit__(self, *exc):
        self._module.minimize = self._minimize

    def ms_per_eval(self) -> float:
        return 1e3 * float(np.median(self.calls)) if len(self.calls) > 2 else float("nan")

    def evals_per_iter(self, iterations: int) -> float:
        return len(self.calls) / iterations if iterations else float("nan")

    def overhead_ms(self, clock: "Clock") -> float:
        """The optimiser's own ms per iteration: the median over the iterations (the intervals
        between ``clock``'s callbacks) of the interval less the evaluations in it."""
        t, ends, calls = np.asarray(clock.t), np.asarray(self.ends), np.asarray(self.calls)
        if t.size < 3:
            return float("nan")
        inside = [calls[(ends > a) & (ends <= b)].sum() for a, b in zip(t[:-1], t[1:])]
        return 1e3 * float(np.median(np.diff(t) - np.asarray(inside)))

    def replay(self) -> float:
        """Seconds of one more evaluation of the fit's objective and gradient at its last point
        (the fit's own function: the compiled objective and the optimiser's conversions)."""
        fun, x, args = self.last
        t0 = time.perf_counter()
        fun(x, *args)
        return time.perf_counter() - t0


def evaluate(name, trace, args) -> list[dict]:
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    nil = float(np.sqrt(np.mean(np.sum((T[ok] - T[ok].mean(0)) ** 2, axis=1))))
    rows = []

    def row(method, sim, rigid, ms=float("nan"), seconds=float("nan"), extra=None,
            ms_eval=float("nan")):
        rows.append({"data": name, "method": method, "ate_sim": sim, "ate_rigid": rigid,
                     "nil": nil, "ratio": sim / nil, "ms_per_iter": ms, "ms_per_eval": ms_eval,
                     "fit_s": seconds, **(extra or {})})

    o = Odometry.from_trace(trace)
    P = o.positions()
    err = []
    for s in np.unique(trace.segment):
        k = (trace.segment == s) & ok
        if k.sum() >= 2:
            err.append(absolute_trajectory_error(P[k], T[k], allow_reflection=False,
                                                 with_scale=False)["errors"])
    e = np.concatenate(err)
    row("pdr/walk", float("nan"), float(np.sqrt(np.mean(e**2))))
    X0 = place_walks(trace.rssi, P, trace.segment)
    row("init", *ate(X0[ok], T[ok]))
    settings = dict(max_iter=args.max_iter, seed=args.seed)
    if not args.skip_wifi:
        clock = Clock()
        t0 = time.perf_counter()
        with EvalTimer() as timer:
            m = make_model("dglvm", "recommended", **settings).fit(trace, callback=clock)
        row("wifi", ate(m.latent_mean_[ok], T[ok], metric=False)[0], float("nan"),
            clock.ms_per_iter(), time.perf_counter() - t0, ms_eval=timer.ms_per_eval())
    clock = Clock()
    t0 = time.perf_counter()
    with EvalTimer() as timer:
        m = make_model("dglvm", "recommended", odometry=True,
                       odometry_noise=args.odometry_noise, motion_prior=args.motion_prior,
                       **settings, **json.loads(args.settings)).fit(trace, callback=clock)
    row("odometry", *ate(m.latent_mean_[ok], T[ok]), clock.ms_per_iter(),
        time.perf_counter() - t0,
        {"heading_offset_deg": np.degrees(m.heading_offset_).round(1).tolist(),
         "step_scale": m.step_scale_.round(3).tolist(),
         "heading_drift_deg_s": np.degrees(m.heading_drift_).round(3).tolist(),
         "lengthscale_m": float(m.lengthscales_[0])}, ms_eval=timer.ms_per_eval())
    return rows


def fmt(v, digits=2):
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def finish(rows, json_path, t_start) -> None:
    """The closing lines of a benchmark run: the total time, the rows as JSON to ``json_path``."""
    print(f"total {time.perf_counter() - t_start:.0f} s")
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=1))


def simulated(args) -> list[dict]:
    """The odometry model on the simulated phone floors (module docstring)."""
    from graphslam_maps import SCENARIOS, phone_walks

    rows = []
    for scenario in ("loops", "mall", "revisits"):
        errs = []
        for spec, n_walks, laps, radio in SCENARIOS[scenario]:
            for seed in (0, 1, 2):
                tr = phone_walks(spec, seed, n_walks, laps, radio,
                                 sensitivity_dbm=args.sensitivity)
                settings = json.loads(args.settings)
                if args.odometry_noise is not None:  # as on the real data sets
                    settings.setdefault("odometry_noise", args.odometry_noise)
                m = make_model("dglvm", "recommended", odometry=True, max_iter=args.max_iter,
                               seed=args.seed, **settings).fit(tr)
                errs.append(ate(m.latent_mean_, tr.positions)[0])
        rows.append({"scenario": scenario, "ate_sim": float(np.median(errs)), "floors": errs})
        print(f"{scenario:9s} median ATE sim {np.median(errs):.2f} m over {len(errs)} floors "
              f"({', '.join(f'{e:.2f}' for e in errs)})", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F4", "F5", "IPIN"],
                    choices=["F4", "F5", "F1", "F2", "IPIN"])
    ap.add_argument("--max-iter", type=int, default=400)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--odometry-noise", type=float, default=None,
                    help="the model's odometry_noise (default: the model's default)")
    ap.add_argument("--motion-prior", type=float, default=0.0,
                    help="motion prior of the odometry model (default 0; the WiFi-only row "
                         "keeps the preset's 1.0)")
    ap.add_argument("--skip-wifi", action="store_true", help="no WiFi-only fits")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--settings", default="{}",
                    help="JSON settings of the odometry model (e.g. '{\"preprocessing\": "
                         "\"soft-fill\"}')")
    ap.add_argument("--sensitivity", type=float, default=None,
                    help="with --simulated: each phone's sensitivity, dBm (its readings below "
                         "are not heard; default: the simulator's heard set)")
    ap.add_argument("--simulated", action="store_true",
                    help="the odometry model on simulated phone floors instead (docstring)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    if args.simulated:
        finish(simulated(args), args.json, t_start)
        return
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    traces = load_datasets(args.datasets)
    rows = []
    head = (f"{'data':7s} {'method':9s} {'scans':>5s} {'walks':>5s} {'ATE sim':>8s} "
            f"{'ATE rigid':>9s} {'nil':>6s} {'ratio':>6s} {'ms/it':>6s} {'ms/ev':>6s} "
            f"{'fit s':>6s}")
    print(head)
    for name, trace in traces.items():
        for r in evaluate(name, trace, args):
            r.update(scans=trace.n_scans, walks=trace.n_segments)
            rows.append(r)
            print(f"{name:7s} {r['method']:9s} {trace.n_scans:5d} {trace.n_segments:5d} "
                  f"{fmt(r['ate_sim']):>8s} {fmt(r['ate_rigid']):>9s} {fmt(r['nil'], 1):>6s} "
                  f"{fmt(r['ratio']):>6s} {fmt(r['ms_per_iter'], 1):>6s} "
                  f"{fmt(r['ms_per_eval'], 1):>6s} {fmt(r['fit_s'], 1):>6s}", flush=True)
    print()

    def pick(method, prefix):
        return [r for r in rows if r["method"] == method and r["data"].startswith(prefix)]

    ipin_rows = pick("odometry", "IPIN")
    if ipin_rows:
        for method in ("wifi", "init", "odometry"):
            vals = [r["ate_sim"] for r in pick(method, "IPIN")]
            if vals:
                print(f"IPIN median ATE (similarity) {method:9s}: {np.median(vals):.2f} m")
        med = float(np.median([r["ate_sim"] for r in ipin_rows]))
        print(f"target IPIN median <= {TARGET_IPIN_M} m: "
              f"{'PASS' if med <= TARGET_IPIN_M else 'FAIL'} ({med:.2f} m)")
    for floor in ("F4", "F5"):
        for r in pick("odometry", floor):
            print(f"target {floor} ratio <= {TARGET_ILC_RATIO}: "
                  f"{'PASS' if r['ratio'] <= TARGET_ILC_RATIO else 'FAIL'} ({r['ratio']:.2f})")
    for key, what in (("ms_per_iter", "iteration"), ("ms_per_eval", "evaluation")):
        slow = {o["data"]: o[key] / w[key] for o in rows if o["method"] == "odometry"
                for w in rows if w["method"] == "wifi" and w["data"] == o["data"]}
        if not slow:
            continue
        worst = max(slow, key=slow.get)
        v = list(slow.values())
        print(f"odometry / WiFi-only time per {what}: median {np.median(v):.2f} (range "
              f"{min(v):.2f}-{max(v):.2f}, worst {worst}; one fit each, so machine noise: the "
              f"target <= {TARGET_SLOWDOWN} is checked by odometry_speed.py)")
    finish(rows, args.json, t_start)


if __name__ == "__main__":
    main()
