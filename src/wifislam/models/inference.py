"""Test-time inference: q(x*) for new scans with the fitted model held fixed.

The bound of new scans is the expected log-likelihood under the fitted q(U)
(:func:`.gp.predictive.expected_loglik`, the likelihood :class:`.gp.Predictive`) minus the KL of
q(x*): against N(0, I) for independent scans (every scan's problem is separate; the per-scan
bound is vectorised with ``vmap``) or against the dynamics prior for a whole new trace inferred
jointly (with the model's motion prior, if it has one) (:func:`infer_latents`); an odometry model
infers new walks under their own odometry (:func:`infer_latents_odometry`). The bound is a
:class:`.gp.Objective` and :func:`negative_new_bound` the loss. Each scan starts at the training
scan nearest in signal space (its q(x)), or at the back-constrained mean when the model has back
constraints. The maximiser is L-BFGS (:func:`.fit.lbfgs.minimize`).
"""

from __future__ import annotations

import numpy as np

from .._jax import jnp
from ..walks.odometry import Odometry
from ..walks.vote import place_walks
from . import gp
from .back_constraints import nearest_signal
from .constants import VAR_FLOOR
from .fit.lbfgs import minimize
from .gp import not_heard
from .odometry import heard_mask, initial_walk_params, odometry_arrays
from .transforms import inverse_positive, positive

__all__ = ["negative_new_bound", "infer_latents", "infer_latents_odometry"]


def _initial_guess(model, Y):
    nearest = nearest_signal(Y, model.train_signals_)
    if model.back_constraint_ is not None:
        mu0 = model.back_constraint_.features(Y) @ model.params_["A"]
        return mu0, model.latent_var_[nearest]
    return model.latent_mean_[nearest].copy(), model.latent_var_[nearest].copy()


def negative_new_bound(params, jm, static, objective: gp.Objective, data: dict):
    """-(bound of new scans) / (k p), the loss of test-time inference: ``params`` raw ``mu``,
    ``S`` (k, q) (softplus above :data:`.constants.VAR_FLOOR`) and any walk parameters of the
    new walks, ``objective`` the new scans' (:class:`.gp.Predictive` likelihood), ``data`` its
    arrays (``Y`` (k, p), ``obs`` (k, p), ``times``, ``segment``, ...). ``jm`` and ``static`` are
    unused (no jitter: q(U) is fixed)."""
    del jm, static
    P = dict(params, S=positive(params["S"], VAR_FLOOR))
    Y = data["Y"]
    return -objective.grouped_value(P, data) / (Y.shape[0] * Y.shape[1])


def infer_latents(model, data, joint: bool = False, max_iter: int = 150):
    """q(x*) for the scans of ``data`` (a :class:`~.base.PreparedData`): (mean, var) (k, q).

    joint : use the dynamics prior over the new scans' times (the model must have dynamics)
    """
    post = model.posterior_
    Y = np.asarray(data.Y, float)
    obs = ~np.isnan(Y)
    censor = not_heard.new_scan_censoring(model, Y, data.segment)
    ok = obs.any(axis=1) & ~data.no_overlap
    mean0, var0 = _initial_guess(model, Y)
    mean0 = np.where(ok[:, None], mean0, 0.0)
    var0 = np.where(ok[:, None], var0, 1.0)
    Yj = jnp.asarray(np.where(obs, Y - not_heard.signal_level(model), 0.0))
    obs_j = jnp.asarray(obs & ok[:, None])
    n, p = Y.shape
    joint = bool(joint and getattr(model, "timescale_", None) is not None and n > 1)
    tau = jnp.asarray(model.timescale_) if joint else None
    params0 = {"mu": jnp.asarray(mean0),
               "S": jnp.asarray(inverse_positive(np.maximum(var0, 2e-8), VAR_FLOOR))}
    if joint:  # the dynamics prior over the new scans' times, with the model's motion prior
        motion_weight = jnp.asarray(float(getattr(model, "motion_prior", 0.0) or 0.0))
        objective = gp.Objective(gp.Predictive(post, censor), gp.Dynamics(tau),
                                 (gp.Motion(motion_weight),))
    else:
        objective = gp.Objective(gp.Predictive(post, censor), gp.StandardNormal())
    data = {"Y": Yj, "obs": obs_j, "times": jnp.asarray(data.times),
            "segment": jnp.asarray(data.segment)}
    res = minimize(negative_new_bound, params0, args=(objective, data), max_iter=max_iter,
                   tol=1e-10)
    mean = np.asarray(res.params["mu"])
    var = np.asarray(positive(jnp.asarray(res.params["S"]), VAR_FLOOR))
    return mean, var


def _signals_dbm(model, Y):
    """dBm of signals in a model's preprocessing, NaN where not heard (:func:`.odometry.heard_mask`)."""
    Y = np.asarray(Y, float)
    rssi = np.asarray(model.preprocessing_.inverse_transform(Y), float)
    return np.where(heard_mask(model.preprocessing_, Y), rssi, np.nan)


def infer_latents_odometry(model, data, odo: Odometry | None = None, max_iter: int = 150):
    """q(x*) (mean, var) (k, 2) of new scans under a fitted odometry model, the model fixed.

    With ``odo`` (the new trace's own :class:`~wifislam.walks.odometry.Odometry`), its walks are inferred jointly under
    their odometry prior, each with its own heading offset, step factor and drift (optimised
    too, from 0): each walk starts at its PDR track translated onto the training map by WiFi
    similarity (:func:`wifislam.walks.vote.place_walks` with the training scans as the fixed anchor). Without, each
    scan is inferred on its own under ``N(centre, diag spread)`` (the training map's mean and
    variance: the analogue of N(0, I)), from the training scan nearest in signal space.
    """
    post = model.posterior_
    Y = np.asarray(data.Y, float)
    obs = ~np.isnan(Y)
    ok = obs.any(axis=1) & ~np.asarray(data.no_overlap)
    k, p = Y.shape
    X_train = np.asarray(model.latent_mean_, float)
    centre = X_train.mean(0)
    spread = X_train.var(0) + np.asarray(model.latent_var_, float).mean(0)
    nearest = nearest_signal(Y, model.train_signals_)
    var0 = np.asarray(model.latent_var_, float)[nearest]
    with_odometry = odo is not None and k > 1
    if with_odometry:
        if odo.n_scans != k:
            raise ValueError(f"odometry of {odo.n_scans} scans for {k} scans")
        seg = np.asarray(odo.segment)
        anchor = int(seg.max()) + 1
        rssi = np.vstack([_signals_dbm(model, model.train_signals_), _signals_dbm(model, Y)])
        tracks = np.vstack([X_train, odo.positions()])
        X0 = place_walks(rssi, tracks, np.concatenate([np.full(X_train.shape[0], anchor), seg]),
                         anchor=anchor)
        mean0 = X0[X_train.shape[0]:]
    else:
        mean0 = X_train[nearest].copy()
    mean0 = np.where(ok[:, None], mean0, centre)
    var0 = np.where(ok[:, None], var0, spread)
    params0 = {"mu": jnp.asarray(mean0),
               "S": jnp.asarray(inverse_positive(np.maximum(var0, 2e-8), VAR_FLOOR))}
    arrays = None
    if with_odometry:
        arrays = odometry_arrays(odo, getattr(model, "odometry_noise", 1.0),
                                 heard_mask(model.preprocessing_, Y))
        params0.update({k: jnp.asarray(v) for k, v in
                        initial_walk_params(odo.n_walks, Y.shape[1]).items()})
    Yj = jnp.asarray(np.where(obs, Y - not_heard.signal_level(model), 0.0))
    obs_j = jnp.asarray(obs & ok[:, None])
    censor = not_heard.new_scan_censoring(model, Y, data.segment)
    likelihood = gp.Predictive(post, censor, walk_offsets=with_odometry)
    if with_odometry:  # each new walk's own parameters; the fitted map fixes the frame
        prior = gp.Odometry(centre_scale=False, free_rotation=False)
    else:
        prior = gp.DiagonalNormal(jnp.asarray(centre), jnp.asarray(spread))
    new = {"Y": Yj, "obs": obs_j} if arrays is None else {"Y": Yj, "obs": obs_j, "odometry": arrays}
    res = minimize(negative_new_bound, params0, args=(gp.Objective(likelihood, prior), new),
                   max_iter=max_iter, tol=1e-10)
    mean = np.asarray(res.params["mu"])
    var = np.asarray(positive(jnp.asarray(res.params["S"]), VAR_FLOOR))
    return mean, var
