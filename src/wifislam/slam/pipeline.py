"""The label-free WiFi-SLAM workflow as functions: make a model, fit it, evaluate it.

>>> import wifislam
>>> trace = wifislam.load("uw-floor.txt")                           # doctest: +SKIP
>>> model = wifislam.DGLVM(latent_dim=2).fit(trace.train)           # doctest: +SKIP
>>> loc = model.localize(trace.test)                                # doctest: +SKIP
>>> wifislam.evaluate(model, trace.test)                            # doctest: +SKIP
"""

from __future__ import annotations

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..evaluation.metrics import absolute_trajectory_error, error_stats

__all__ = ["METHODS", "make_model", "evaluate", "training_ate"]

#: method name -> (class path, default settings). The defaults are the paper's where it gives them.
METHODS = {
    "isomap": ("wifislam.models.isomap:IsomapSLAM", {"latent_dim": 2}),
    "gplvm": ("wifislam.models.map_gplvm:GPLVMWiFiSLAM", {"latent_dim": 2}),
    "bgplvm": ("wifislam.models.bgplvm:BayesianGPLVM", {"latent_dim": 10, "num_inducing": 50}),
    "dglvm": ("wifislam.models.bgplvm:DGLVM",
              {"latent_dim": 10, "num_inducing": 50, "diversity": 0.01, "dynamics": True}),
}


def _class(method: str):
    if method not in METHODS:
        raise WifiSlamError(f"unknown method '{method}'; choose one of {', '.join(METHODS)}")
    import importlib

    mod, name = METHODS[method][0].split(":")
    return getattr(importlib.import_module(mod), name)


def make_model(method: str, **settings):
    """A model of ``method`` with its defaults, overridden by ``settings`` (None = default)."""
    cls = _class(method)
    kw = dict(METHODS[method][1])
    kw.update({k: v for k, v in settings.items() if v is not None})
    try:
        return cls(**kw)
    except TypeError as exc:
        raise WifiSlamError(f"method '{method}' does not take these settings: {exc}") from None


def _ate(latent_2d, truth):
    ok = np.isfinite(latent_2d).all(1) & np.isfinite(truth).all(1)
    if ok.sum() < 3:
        return None
    ate = absolute_trajectory_error(latent_2d[ok], truth[ok])
    return {k: float(ate[k]) for k in ("rmse", "mean", "median", "p90")} | {
        "reflected": bool(ate.get("reflected", False))
    }


def training_ate(model) -> dict | None:
    """ATE of the training latent map (two most relevant dimensions) against the training truth."""
    if model.train_positions_ is None:
        return None
    return _ate(model.latent_map(), model.train_positions_)


def evaluate(model, trace: ScanTrace, localization=None) -> dict:
    """Metrics of ``model`` on a trace with ground truth (the issue's evaluation).

    * ``nn_error_m``: the paper's protocol (nearest training latent point's ground truth);
    * ``ate_m``: absolute trajectory error of the test trace's inferred 2-D latent trajectory
      (the two most relevant dimensions) after the best similarity transform (Umeyama, mirror
      allowed) onto its ground truth;
    * ``train_ate_m``: the same for the training trajectory.
    """
    if trace.positions is None:
        raise WifiSlamError(f"trace '{trace.name}' has no ground truth; evaluate needs it")
    loc = localization if localization is not None else model.localize(trace)
    placed = loc.placed
    errors = loc.errors[placed]
    if model.train_positions_ is None:
        nn = None
    else:
        nn = {k: float(v) for k, v in error_stats(errors).items() if k in ("mean", "median", "p90")}
    i, j = model.map_dims_
    out = {
        "trace": trace.name,
        "method": model.method,
        "n_scans": int(trace.n_scans),
        "n_placed": int(placed.sum()),
        "nn_error_m": nn,
        "ate_m": _ate(loc.latent_mean[:, [i, j]], trace.positions),
        "train_ate_m": training_ate(model),
        "map_dims": [int(i), int(j)],
        "map_note": (f"2-D map = latent dimensions {i + 1} and {j + 1} (the two most relevant "
                     f"of {model.latent_dim_})" if model.latent_dim_ > 2 else "2-D latent space"),
    }
    return out
