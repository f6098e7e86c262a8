"""One run of the experiment: fit a method on one lap, localize the other, score both (the score
blocks: :mod:`wifislam.evaluation.run_scores`).

Ground truth is used only in the scores, never by a label-free fit.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ...data.trace import ScanTrace
from ...errors import WifiSlamError
from ...evaluation.metrics import align_trajectory
from ...evaluation.run_scores import ate_block, corner_block, nn_error_block
from .specs import GP_METHODS, METHODS, MethodSpec

__all__ = ["run_one", "load_experiment_trace"]


def _labelled(spec: MethodSpec, train: ScanTrace, test: ScanTrace, seed: int):
    from ...data.preprocess import Preprocessing
    from ...models.fingerprinting import GPRegressionFingerprinting, KNNFingerprinting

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
    return {"nn_error_m": nn_error_block(errors), "errors": errors.tolist(),
            "fit_time_s": fit_time, "corners_test": corner_block(pred, test.positions)}


def run_one(key: str, train: ScanTrace, test: ScanTrace, seed: int, quick: bool = False,
            keep_figure_data: bool = False, max_iter: int | None = None,
            preprocessing: str | None = None) -> dict:
    """Fit method ``key`` on ``train`` and evaluate it on ``test`` (``max_iter``: L-BFGS budget
    of the iterative models, None = their default; ``preprocessing``: that of the GP models,
    None = their default). The models' warnings (unknown APs and the like, expected when one lap
    is localized on the other) are silenced for this run only."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return _run_one(key, train, test, seed, quick, keep_figure_data, max_iter, preprocessing)


def _run_one(key, train, test, seed, quick, keep_figure_data, max_iter, preprocessing) -> dict:
    spec = METHODS[key]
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
    mirror = model.allows_mirror  # a map in metres is never scored as its mirror image
    out = {
        "nn_error_m": nn_error_block(errors),
        "errors": errors.tolist(),
        "ate_train_m": ate_block(model.latent_map(), train.positions, mirror),
        "ate_test_m": ate_block(model.latent_map(loc.latent_mean), test.positions, mirror),
        "ate_train_metric_m": ate_block(model.latent_map(metric=True), train.positions, mirror),
        "ate_test_metric_m": ate_block(model.latent_map(loc.latent_mean, metric=True), test.positions, mirror),
        "corners_train": corner_block(model.latent_map(), train.positions),
        "corners_train_metric": corner_block(model.latent_map(metric=True), train.positions),
        "corners_test": corner_block(model.latent_map(loc.latent_mean), test.positions),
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
    heard = np.isfinite(model.train_signals_).sum(0)
    strength = np.nanmean(model.train_signals_, 0)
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


def load_experiment_trace(data, simulated):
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


