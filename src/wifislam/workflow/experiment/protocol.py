"""The paper's experiment (section 5), rerunnable on any trace with ground truth.

Train on lap 1 (the trace's ``train`` split: UW scans 1-215, or the first half of a .slam file),
test on lap 2, and the reverse direction; every method, ``runs`` seeds (0 .. runs-1). For every
run:

* ``nn_error_m``: the paper's protocol: each test scan's latent point is matched to the nearest
  training latent point, whose ground-truth position is the estimate (mean / median / p90);
* ``ate_train_m``: absolute trajectory error of the training lap's 2-D latent map (the two most
  relevant ARD dimensions when q > 2) after the best similarity transform onto the ground truth:
  the SLAM view, how good the map is;
* ``ate_test_m``: the same for the test lap's inferred latent trajectory;
* ``fit_time_s``.

Ground truth is used only in these metrics, never by a label-free fit. The labelled references
(kNN fingerprinting, GP regression signals -> xy) do train on ground truth: they are the ceiling.
Deterministic methods (kNN, GP regression with fixed restarts, Isomap) give the same result for
every seed, so they run once per direction.

Writes ``results.json``, ``results.md`` and the figures ``fig1_signal_map.png``,
``fig2_latent_priors.png``, ``fig3_trajectories.png`` (and ``fig3_trajectories_metric.png``, the
maps in the kernel's metric), ``fig4_errors.png``, ``fig_error_cdf.png``.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import multiprocessing
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from ... import __version__
from ...defaults import DEFAULT_MAX_ITER
from ...data.preprocess import PREPROCESSING_METHODS, Preprocessing
from ...data.trace import ScanTrace
from ...errors import WifiSlamError
from ...io import write_json, write_text
from ...evaluation.corners import corner_angles
from ...evaluation.metrics import absolute_trajectory_error, align_trajectory, error_stats

__all__ = ["METHODS", "MethodSpec", "paired_verdict", "run_experiment", "run_one"]


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One row of the comparison."""

    label: str
    kind: str  # "model" (label-free latent model) or "knn" / "gpr" (labelled references)
    method: str = ""
    settings: tuple = ()
    deterministic: bool = False

    @property
    def label_free(self) -> bool:
        return self.kind == "model"


def _s(**kw):
    return tuple(sorted(kw.items()))


#: The methods of the comparison, in table order. Settings the paper gives are kept (DGLVM:
#: q = 10, lambda = 0.01); the rest are the package defaults, chosen on training or simulated data.
METHODS = {
    "knn1": MethodSpec("kNN k=1 (labelled)", "knn", settings=_s(k=1), deterministic=True),
    "knn5": MethodSpec("kNN k=5 (labelled)", "knn", settings=_s(k=5), deterministic=True),
    "gpr": MethodSpec("GP regression (labelled)", "gpr", deterministic=True),
    "isomap": MethodSpec("Isomap", "model", "isomap", deterministic=True),
    "gplvm": MethodSpec("GPLVM WiFi-SLAM (Ferris et al.)", "model", "gplvm"),
    "bgplvm": MethodSpec("Bayesian GPLVM q=10", "model", "bgplvm",
                         _s(latent_dim=10, dynamics=False)),
    "bgplvm-dyn": MethodSpec("Bayesian GPLVM + dynamics q=10", "model", "bgplvm",
                             _s(latent_dim=10, dynamics=True)),
    "dglvm": MethodSpec("DGLVM q=10 (paper)", "model", "dglvm",
                        _s(latent_dim=10, diversity=0.01, dynamics=True)),
    "bgplvm-q2": MethodSpec("Bayesian GPLVM q=2", "model", "bgplvm",
                            _s(latent_dim=2, dynamics=False)),
    "bgplvm-dyn-q2": MethodSpec("Bayesian GPLVM + dynamics q=2", "model", "bgplvm",
                                _s(latent_dim=2, dynamics=True)),
    "dglvm-q2": MethodSpec("DGLVM q=2", "model", "dglvm",
                           _s(latent_dim=2, diversity=0.01, dynamics=True)),
    "dglvm-q2-motion": MethodSpec("DGLVM q=2 + motion prior", "model", "dglvm",
                                  _s(latent_dim=2, diversity=0.01, dynamics=True,
                                     motion_prior=1.0)),
}

#: fig. 2 (the priors): without priors, with dynamics only, with dynamics and diversity
FIG2 = (("bgplvm-q2", "(a) no dynamics, no diversity"), ("bgplvm-dyn-q2", "(b) dynamics prior"),
        ("dglvm-q2", "(c) dynamics + diversity"))
#: fig. 3: aligned trajectories
FIG3 = ("isomap", "gplvm", "dglvm", "dglvm-q2", "dglvm-q2-motion")


# ---------------------------------------------------------------------------- one run
def _labelled(spec: MethodSpec, train: ScanTrace, test: ScanTrace, seed: int):
    from ...data.preprocess import Preprocessing
    from ...slam.fingerprinting import GPRegressionFingerprinting, KNNFingerprinting

    pre = Preprocessing("uw-classic")
    aps = [a for a in train.ap_ids if train.heard[:, train.ap_ids.index(a)].any()]
    Ytr = pre.transform(train.select_aps(aps).rssi)
    Yte = pre.transform(test.select_aps(aps).rssi)
    if spec.kind == "knn":
        est = KNNFingerprinting(**dict(spec.settings))
    else:
        est = GPRegressionFingerprinting(seed=seed)
    t0 = time.perf_counter()
    est.fit(Ytr, train.positions)
    pred = est.predict(Yte)
    fit_time = time.perf_counter() - t0
    errors = np.linalg.norm(pred - test.positions, axis=1)
    return {"nn_error_m": _stats(errors), "errors": errors.tolist(), "fit_time_s": fit_time,
            "corners_test": _corners(pred, test.positions)}


def _stats(errors):
    s = error_stats(errors)
    return {k: float(s[k]) for k in ("mean", "median", "p90")}


def _ate(latent, truth):
    ok = np.isfinite(latent).all(1) & np.isfinite(truth).all(1)
    a = absolute_trajectory_error(latent[ok], truth[ok])
    return {k: float(a[k]) for k in ("rmse", "mean", "median", "p90")}


def _corners(latent, truth):
    """Corner-angle error of the aligned map (:func:`.corners.corner_angles`), None if no corners."""
    ok = np.isfinite(latent).all(1) & np.isfinite(truth).all(1)
    aligned = align_trajectory(latent[ok], truth[ok])[0]
    c = corner_angles(aligned, truth[ok])
    if c["n_corners"] == 0:
        return None
    return {"mean_abs_error_deg": float(c["mean_abs_error_deg"]), "n_corners": int(c["n_corners"]),
            "n_within_20deg": int(c["n_within_20deg"]),
            "true_deg": c["true_deg"].round(1).tolist(),
            "estimated_deg": c["estimated_deg"].round(1).tolist()}


#: the methods whose preprocessing ``reproduce --preprocessing`` sets (the GP latent models; the
#: labelled references and Isomap need filled signals and keep theirs)
GP_METHODS = ("gplvm", "bgplvm", "dglvm")


def run_one(key: str, train: ScanTrace, test: ScanTrace, seed: int, quick: bool = False,
            keep_figure_data: bool = False, max_iter: int | None = None,
            preprocessing: str | None = None) -> dict:
    """Fit method ``key`` on ``train`` and evaluate it on ``test`` (``max_iter``: L-BFGS budget
    of the iterative models, None = their default; ``preprocessing``: that of the GP models,
    None = their default)."""
    spec = METHODS[key]
    warnings.simplefilter("ignore")
    if not spec.label_free:
        return _labelled(spec, train, test, seed)
    from ...models.registry import make_model

    settings = dict(spec.settings)
    if spec.method != "isomap":
        settings["seed"] = seed
        if quick:
            settings["max_iter"] = 60
        elif max_iter is not None:
            settings["max_iter"] = int(max_iter)
    if preprocessing is not None and spec.method in GP_METHODS:
        settings["preprocessing"] = preprocessing
    model = make_model(spec.method, **settings)
    t0 = time.perf_counter()
    model.fit(train)
    loc = model.localize(test)
    fit_time = time.perf_counter() - t0
    errors = loc.errors
    i, j = model.map_dims_
    out = {
        "nn_error_m": _stats(errors),
        "errors": errors.tolist(),
        "ate_train_m": _ate(model.latent_map(), train.positions),
        "ate_test_m": _ate(model.latent_map(loc.latent_mean), test.positions),
        "ate_train_metric_m": _ate(model.latent_map(metric=True), train.positions),
        "ate_test_metric_m": _ate(model.latent_map(loc.latent_mean, metric=True), test.positions),
        "corners_train": _corners(model.latent_map(), train.positions),
        "corners_train_metric": _corners(model.latent_map(metric=True), train.positions),
        "corners_test": _corners(model.latent_map(loc.latent_mean), test.positions),
        "fit_time_s": fit_time,
        "iterations": int(model.fit_result_.n_iter),
        "converged": bool(model.fit_result_.converged),
        "objective": float(model.fit_result_.objective_history[-1])
        if model.fit_result_.objective_history else None,
        "map_dims": [int(i), int(j)],
    }
    if keep_figure_data:
        out["figure"] = _figure_data(model, train)
    return out


def _figure_data(model, train: ScanTrace) -> dict:
    latent = model.latent_map()
    aligned_metric = align_trajectory(model.latent_map(metric=True), train.positions)[0]
    i, j = model.map_dims_
    aligned, transform, _ = align_trajectory(latent, train.positions)
    data = {
        "latent": latent.tolist(),
        "latent_var": model.latent_var_[:, [i, j]].tolist(),
        "times": train.times.tolist(),
        "aligned": aligned.tolist(),
        "aligned_metric": aligned_metric.tolist(),
    }
    if hasattr(model, "predict_signal") and model.latent_dim_ == 2:
        data["signal_map"] = _signal_map_in_metres(model, train, transform)
    return data


def _signal_map_in_metres(model, train, transform, resolution: int = 70) -> dict:
    """Fig. 1: one AP's predictive mean/std over the floor, via the latent->metres alignment."""
    pos = train.positions
    lo, hi = pos.min(0) - 3.0, pos.max(0) + 3.0
    gx = np.linspace(lo[0], hi[0], resolution)
    gy = np.linspace(lo[1], hi[1], resolution)
    XX, YY = np.meshgrid(gx, gy)
    P = np.column_stack([XX.ravel(), YY.ravel()])
    # invert x_metres = s R z + t  =>  z = R^T (x - t) / s
    Z = (P - transform.translation) @ transform.rotation / transform.scale
    mean, std = model.predict_signal(Z)
    heard = np.isfinite(model._train_signals).sum(0)
    strength = np.nanmean(model._train_signals, 0)
    k = int(np.argmax(strength + 1e-6 * heard))
    return {"gx": gx.tolist(), "gy": gy.tolist(), "ap": model.ap_ids_[k],
            "mean": mean[:, k].reshape(len(gy), len(gx)).tolist(),
            "std": std[:, k].reshape(len(gy), len(gx)).tolist()}


def _task(args):
    key, direction, seed, train, test, quick, keep, max_iter, preprocessing = args
    from ..._jax import enable_compilation_cache

    enable_compilation_cache()
    t0 = time.perf_counter()
    res = run_one(key, train, test, seed, quick=quick, keep_figure_data=keep, max_iter=max_iter,
                  preprocessing=preprocessing)
    res["wall_s"] = time.perf_counter() - t0
    return key, direction, seed, res


# ---------------------------------------------------------------------------- experiment
def _load(data, simulated):
    if simulated:
        from ...data.simulator import simulate

        trace = simulate(seed=0)
    else:
        from ...data import load

        trace = load(data)
        if isinstance(trace, list):
            raise WifiSlamError(f"{data}: a folder of traces; reproduce needs one trace with ground truth")
    if trace.positions is None:
        raise WifiSlamError(f"{trace.source or trace.name}: reproduce needs ground truth positions")
    if not {"train", "test"} <= set(trace.splits):
        trace = trace.with_halves()
    return trace


#: L-BFGS iterations per fit in the experiment: the package's default, the same as ``wifislam
#: fit`` (``wifislam.defaults.DEFAULT_MAX_ITER``).
REPRODUCE_MAX_ITER = DEFAULT_MAX_ITER


def _preprocessing_note(settings) -> str:
    pp = settings.get("preprocessing")  # absent in results.json files of earlier versions
    if not pp or pp["gp_models"] == pp["others"]:
        return ""
    return (f"; GP models with `{pp['gp_models']}` preprocessing (Isomap and the labelled "
            f"references with `{pp['others']}`)")


def run_experiment(data=None, out="results", runs: int = 6, methods=None, simulated=False,
                   quick=False, verbose=True, workers: int | None = None,
                   max_iter: int | None = REPRODUCE_MAX_ITER,
                   preprocessing: str | None = None) -> dict:
    """Run the comparison and write results.json, results.md and the figures into ``out``
    (``preprocessing``: that of the GP models, :data:`GP_METHODS`; None = their default)."""
    if runs < 1:
        raise WifiSlamError("--runs must be at least 1")
    if preprocessing is not None and preprocessing not in PREPROCESSING_METHODS:
        raise WifiSlamError(f"unknown preprocessing '{preprocessing}'; choose one of "
                            f"{', '.join(PREPROCESSING_METHODS)}")
    keys = list(methods) if methods else list(METHODS)
    unknown = [k for k in keys if k not in METHODS]
    if unknown:
        raise WifiSlamError(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    trace = _load(data, simulated)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lap1, lap2 = trace.train, trace.test
    directions = {"forward": (lap1, lap2), "reverse": (lap2, lap1)}
    fig_keys = {k for k, _ in FIG2} | set(FIG3)
    tasks = []
    for key in keys:
        n_runs = 1 if METHODS[key].deterministic else runs
        for direction, (tr, te) in directions.items():
            for seed in range(n_runs):
                keep = direction == "forward" and seed == 0 and key in fig_keys
                tasks.append((key, direction, seed, tr, te, quick, keep, max_iter, preprocessing))
    # seed by seed (each worker meets a new model size once, and the other worker then finds its
    # compilation in the persistent cache), the slowest methods first within a round
    order = {"dglvm": 0, "dglvm-q2": 1, "dglvm-q2-motion": 1, "bgplvm-dyn": 2, "bgplvm": 3,
             "gplvm": 4}
    tasks.sort(key=lambda t: (t[2], order.get(t[0], 9), t[1]))
    workers = workers or max(1, min(2, os.cpu_count() or 1))
    t_start = time.perf_counter()
    results: dict = {}
    if verbose:
        print(f"{trace.name}: train {lap1.n_scans} scans / test {lap2.n_scans} scans; "
              f"{len(tasks)} fits on {workers} worker(s)")
    if workers == 1:
        done = map(_task, tasks)
        executor = None
    else:
        executor = cf.ProcessPoolExecutor(max_workers=workers,
                                          mp_context=multiprocessing.get_context("spawn"))
        done = (f.result() for f in cf.as_completed([executor.submit(_task, t) for t in tasks]))
    try:
        for k, (key, direction, seed, res) in enumerate(done, 1):
            results.setdefault(key, {}).setdefault(direction, {})[seed] = res
            if verbose:
                print(f"  [{k}/{len(tasks)}] {METHODS[key].label:36s} {direction:8s} seed {seed}: "
                      f"{res['nn_error_m']['mean']:.2f} m ({res['wall_s']:.1f} s)", flush=True)
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    total = time.perf_counter() - t_start
    summary = _summarise(results, keys, runs)
    payload = {
        "data": trace.summary() | {"train_scans": lap1.n_scans, "test_scans": lap2.n_scans},
        "settings": {
            "runs": runs, "seeds": list(range(runs)), "quick": quick, "workers": workers,
            "max_iter": None if quick else max_iter,
            "preprocessing": {"gp_models": preprocessing or Preprocessing().method,
                              "others": Preprocessing().method},
            "methods": {k: {"label": METHODS[k].label, "method": METHODS[k].method or METHODS[k].kind,
                            **dict(METHODS[k].settings)} for k in keys},
            "protocol": "train on lap 1 (forward) or lap 2 (reverse), localize the other lap; "
                        "nn_error_m = nearest training latent point's ground truth (paper sec. 5); "
                        "ate = 2-D latent trajectory after Umeyama similarity alignment",
        },
        "methods": summary,
        "total_time_s": total,
        "wifislam_version": __version__,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    write_json(out / "results.json", payload)
    write_text(out / "results.md", _markdown(payload, keys))
    _figures(out, results, summary, lap1, keys)
    if verbose:
        print(f"done in {total:.0f} s; wrote {out / 'results.json'}, {out / 'results.md'} and figures")
    return payload


def _agg(values):
    v = np.asarray([x for x in values if x is not None], float)
    return {"mean": float(v.mean()), "std": float(v.std()), "runs": v.tolist()} if v.size else None


def _summarise(results, keys, runs):
    out = {}
    for key in keys:
        spec = METHODS[key]
        entry = {"label": spec.label, "label_free": spec.label_free,
                 "deterministic": spec.deterministic}
        for direction, by_seed in results.get(key, {}).items():
            rs = [by_seed[s] for s in sorted(by_seed)]
            d = {
                "nn_error_m": _agg([r["nn_error_m"]["mean"] for r in rs]),
                "nn_median_m": _agg([r["nn_error_m"]["median"] for r in rs]),
                "nn_p90_m": _agg([r["nn_error_m"]["p90"] for r in rs]),
                "fit_time_s": _agg([r["fit_time_s"] for r in rs]),
                "per_run": [{k: v for k, v in r.items() if k not in ("errors", "figure")} for r in rs],
            }
            d["corners_test_deg"] = _agg([r["corners_test"]["mean_abs_error_deg"]
                                          if r.get("corners_test") else None for r in rs])
            if spec.label_free:
                for k in ("ate_train_m", "ate_test_m", "ate_train_metric_m", "ate_test_metric_m"):
                    d[k] = _agg([r[k]["rmse"] for r in rs])
                for k in ("corners_train", "corners_train_metric"):
                    d[k + "_deg"] = _agg([r[k]["mean_abs_error_deg"] if r.get(k) else None
                                          for r in rs])
                d["objective"] = _agg([r.get("objective") for r in rs])
            entry[direction] = d
        out[key] = entry
    return out


def _pm(d, digits=2):
    if not d:
        return "—"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}" if d["std"] > 0 else f"{d['mean']:.{digits}f}"


def _markdown(payload, keys) -> str:
    m = payload["methods"]
    data = payload["data"]
    runs = payload["settings"]["runs"]
    lines = [
        f"# wifislam reproduce: {data['name']}",
        "",
        f"{data['scans']} scans x {data['aps']} APs; train {data['train_scans']} / test "
        f"{data['test_scans']} scans; {runs} runs (seeds 0-{runs - 1}); "
        f"{payload['total_time_s']:.0f} s on {payload['machine']['cpus']} CPUs"
        + (" — QUICK MODE (few iterations): not the real numbers" if payload["settings"]["quick"] else "")
        + _preprocessing_note(payload["settings"]),
        "",
        "Metrics (metres, mean ± std over runs). **NN**: the paper's protocol (nearest training "
        "latent point's ground truth), mean error over the test scans. **ATE**: RMS absolute "
        "trajectory error of the 2-D latent trajectory (for q > 2 the two dimensions that "
        "spread the scans most in the kernel's metric: ARD weight x variance) after the best "
        "similarity transform onto the ground truth (train = the fitted lap; test = the inferred "
        "other lap). **ATE metric**: the same for the map in the "
        "kernel's metric (each dimension divided by its ARD length scale). **Corners**: mean "
        "absolute error (degrees) of the turn angles of the aligned training map at the corners "
        "of the ground-truth path (turns of at least 50 degrees between lines fitted to the 6 m "
        "before and after; `wifislam.evaluation.corners`), for the map and the map in the kernel "
        "metric; fig. 3 marks the corner scans on the truth and on each map. **Corners test**: "
        "the same for the other lap (the inferred latent trajectory, or the labelled methods' "
        "position estimates; kNN's are training positions, which lie on the true corridors). "
        "Labelled methods train on ground truth (the ceiling).",
        "",
        "| method | NN fwd | NN median fwd | NN p90 fwd | ATE train fwd | ATE metric train fwd "
        "| corners ° fwd | corners ° metric fwd | ATE test fwd | corners ° test fwd | NN rev "
        "| ATE train rev | fit s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k in keys:
        e = m[k]
        f, r = e.get("forward", {}), e.get("reverse", {})
        lines.append(
            f"| {e['label']} | {_pm(f.get('nn_error_m'))} | {_pm(f.get('nn_median_m'))} | "
            f"{_pm(f.get('nn_p90_m'))} | {_pm(f.get('ate_train_m'))} | "
            f"{_pm(f.get('ate_train_metric_m'))} | {_pm(f.get('corners_train_deg'), 0)} | "
            f"{_pm(f.get('corners_train_metric_deg'), 0)} | {_pm(f.get('ate_test_m'))} | "
            f"{_pm(f.get('corners_test_deg'), 0)} | "
            f"{_pm(r.get('nn_error_m'))} | {_pm(r.get('ate_train_m'))} | "
            f"{_pm(f.get('fit_time_s'), 1)} |"
        )
    free = [k for k in keys if m[k]["label_free"] and "forward" in m[k]]
    if free:
        best_nn = min(free, key=lambda k: m[k]["forward"]["nn_error_m"]["mean"])
        best = {f: min(free, key=lambda k: m[k]["forward"][f]["mean"])
                for f in ("ate_train_m", "ate_train_metric_m")}
        lines += ["", f"Best label-free method by NN error (forward): **{m[best_nn]['label']}** "
                      f"({_pm(m[best_nn]['forward']['nn_error_m'])} m); by map ATE: "
                      f"**{m[best['ate_train_m']]['label']}** "
                      f"({_pm(m[best['ate_train_m']]['forward']['ate_train_m'])} m); by map ATE in "
                      f"the kernel metric: **{m[best['ate_train_metric_m']]['label']}** "
                      f"({_pm(m[best['ate_train_metric_m']]['forward']['ate_train_metric_m'])} m)."]
        if "dglvm" in m and "bgplvm-dyn" in m and "forward" in m["dglvm"]:
            d, b = m["dglvm"]["forward"], m["bgplvm-dyn"]["forward"]
            verdict = paired_verdict(d["nn_error_m"]["runs"], b["nn_error_m"]["runs"])
            lines += ["", f"DGLVM (q=10) vs the Bayesian GPLVM with the same dynamics prior: NN "
                          f"{_pm(d['nn_error_m'])} vs {_pm(b['nn_error_m'])} m, ATE "
                          f"{_pm(d['ate_train_m'])} vs {_pm(b['ate_train_m'])} m: by NN error "
                          f"the diversity prior is {verdict}."]
        if "dglvm-q2-motion" in m and "dglvm-q2" in m and "forward" in m["dglvm-q2"]:
            a, b = m["dglvm-q2-motion"]["forward"], m["dglvm-q2"]["forward"]
            nn = paired_verdict(a["nn_error_m"]["runs"], b["nn_error_m"]["runs"])
            ate = paired_verdict(a["ate_train_metric_m"]["runs"], b["ate_train_metric_m"]["runs"])
            lines += ["", f"DGLVM q=2 with the motion prior (not in the paper) vs without: NN "
                          f"{_pm(a['nn_error_m'])} vs {_pm(b['nn_error_m'])} m: {nn}; map ATE in "
                          f"the kernel metric {_pm(a['ate_train_metric_m'])} vs "
                          f"{_pm(b['ate_train_metric_m'])} m: {ate}; corners "
                          f"{_pm(a.get('corners_train_metric_deg'), 0)} vs "
                          f"{_pm(b.get('corners_train_metric_deg'), 0)} degrees."]
    lines += ["", "Figures: fig1_signal_map.png, fig2_latent_priors.png, fig3_trajectories.png, "
                  "fig3_trajectories_metric.png, "
                  "fig4_errors.png, fig_error_cdf.png.", ""]
    return "\n".join(lines)


def paired_verdict(errors_a, errors_b) -> str:
    """Whether method a's per-seed errors are lower than b's, by a paired comparison.

    The runs are paired by seed (same seed, same split). With differences ``d = a - b``: "**better**"
    when ``mean(d) < -2 SE``, "**worse**" when ``mean(d) > 2 SE`` (``SE = std(d) / sqrt(k)``, ddof 1,
    about a 95 % interval), otherwise "**no different** within the seed spread". Returns the words
    with the mean difference and its SE.
    """
    a, b = np.asarray(errors_a, float), np.asarray(errors_b, float)
    k = min(a.size, b.size)
    if k == 0:
        return "**not compared** (no runs)"
    d = a[:k] - b[:k]
    if k < 2:
        return f"**not judged** (one run; difference {d[0]:+.2f} m)"
    se = float(d.std(ddof=1) / np.sqrt(k))
    mean = float(d.mean())
    words = ("**better**" if mean < -2 * se else "**worse**" if mean > 2 * se
             else "**no different** within the seed spread")
    return f"{words} (paired over {k} seeds: {mean:+.2f} ± {se:.2f} m)"


def _figures(out: Path, results, summary, lap1: ScanTrace, keys):
    from .. import figures

    def fig_data(key):
        r = results.get(key, {}).get("forward", {}).get(0)
        return None if r is None else r.get("figure")

    sig = fig_data("dglvm-q2") or fig_data("bgplvm-dyn-q2")
    if sig and "signal_map" in sig:
        s = sig["signal_map"]
        fig = figures.plot_signal_map(
            np.array(s["gx"]), np.array(s["gy"]), np.array(s["mean"]), np.array(s["std"]),
            lap1.positions, title="GP signal map (DGLVM q=2, latent plane aligned to metres)",
            ap_label=s["ap"], xlabel="x (m)", ylabel="y (m)", segment=lap1.segment)
        figures.save_figure(fig, out / "fig1_signal_map.png")
    panels = []
    for key, title in FIG2:
        d = fig_data(key)
        if d:
            t = np.array(d["times"])
            panels.append((title, np.array(d["latent"]), t - t[0], np.array(d["latent_var"])))
    if panels:
        figures.save_figure(figures.plot_latent_panels(panels), out / "fig2_latent_priors.png")
    ok = np.isfinite(lap1.positions).all(axis=1)  # fig. 3 marks the true corners of lap 1
    true_corners = None
    if ok.sum() >= 3:
        truth = lap1.positions[ok]
        true_corners = np.flatnonzero(ok)[corner_angles(truth, truth)["corners"]]
    for suffix, field, fname in (("", "ate_train_m", "fig3_trajectories.png"),
                                 ("_metric", "ate_train_metric_m", "fig3_trajectories_metric.png")):
        trajs, errs, corners = {}, {}, {}
        for key in FIG3:
            d = fig_data(key)
            if d:
                label = METHODS[key].label + (" (metric)" if suffix else "")
                run0 = summary[key]["forward"]["per_run"][0]
                trajs[label] = np.array(d["aligned" + suffix])
                errs[label] = run0[field]["rmse"]
                c = run0.get("corners_train" + suffix)
                corners[label] = c["mean_abs_error_deg"] if c else None
        if trajs:
            fig = figures.plot_aligned_trajectories(lap1.positions, trajs, errs, corners=corners,
                                                    corner_scans=true_corners)
            figures.save_figure(fig, out / fname)
    bars = {summary[k]["label"]: summary[k]["forward"]["nn_error_m"] for k in keys
            if "forward" in summary[k] and summary[k]["label_free"]}
    refs = {summary[k]["label"]: summary[k]["forward"]["nn_error_m"]["mean"] for k in keys
            if "forward" in summary[k] and not summary[k]["label_free"]}
    if bars:
        figures.save_figure(figures.plot_method_errors(bars, reference_lines=refs or None,
                                                       title="lap 1 -> lap 2, paper protocol"),
                            out / "fig4_errors.png")
    cdf = {}
    for k in keys:
        r = results.get(k, {}).get("forward", {}).get(0)
        if r is not None:
            cdf[METHODS[k].label] = np.array(r["errors"])
    if cdf:
        figures.save_figure(figures.plot_error_cdf(cdf, title="error CDF, lap 1 -> lap 2 (seed 0)"),
                            out / "fig_error_cdf.png")
