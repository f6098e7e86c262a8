"""Test-time inference: q(x*) for new scans with the fitted model held fixed.

For a new scan ``y*`` (observed APs ``O``) and ``q(x*) = N(m*, diag(s*))``, with q(U) fixed at the
training optimum (``beta``, ``Kuu_inv``, ``Sigma_inv`` of :class:`.gp.bound.SparsePosterior`), the
bound is

    L(m*, s*) = sum_{j in O} E_{q(x*)} E_{q(u_j)} E_{p(f|u_j)} log N(y*_j | f, sigma2)  -  KL

where, with the single-scan psi statistics (psi0*, psi1*, psi2*),

    E[(y_j - f)^2] = y_j^2 - 2 y_j psi1* beta_j + beta_j^T psi2* beta_j
                     + psi0* - tr(Kuu_inv psi2*) + tr(Sigma_inv_j psi2*).

The KL is against N(0, I) for independent scans (every scan's problem is separate; the per-scan
bound is vectorised with ``vmap``) or against the dynamics prior for a whole new trace inferred
jointly (with the model's motion prior, if it has one). The bound is a :class:`.gp.Objective`
(likelihood :class:`.gp.Predictive`, the latent prior, the penalties) and
:func:`negative_new_bound` the loss, shared with the odometry model's inference
(:func:`.odometry.infer_latents_odometry`). Each scan starts at the training scan nearest in
signal space (its q(x)), or at the back-constrained mean when the model has back constraints.
The maximiser is L-BFGS.
"""

from __future__ import annotations

import numpy as np

from .._jax import jax, jnp
from . import gp
from .back_constraints import nearest_signal
from .gp import not_heard
from .gp.bound import SparsePosterior
from .constants import LOG2PI, VAR_FLOOR
from .fit.lbfgs import minimize
from .gp.kernels import _psi2_rows, psi1
from .transforms import inverse_positive, positive

__all__ = ["scan_expected_loglik", "expected_loglik", "negative_new_bound", "infer_latents"]


def scan_expected_loglik(post: SparsePosterior, y, obs, m, s, threshold=None, eps=None):
    """Expected log-likelihood of one scan y (p,) with observed mask obs (p,) at q(x) = N(m, s);
    with ``threshold`` (p,) and ``eps`` (preprocessing "censored"), the APs not heard count too,
    as readings below ``threshold`` or missed (:func:`.gp.not_heard.censored_loglik`)."""
    p1 = psi1(m[None], s[None], post.Z, post.variance, post.lengthscales)[0]  # (k,)
    k = post.Z.shape[0]
    p2 = _psi2_rows(m[None], s[None], post.Z, post.variance, post.lengthscales)[0].reshape(k, k)
    B = post.beta  # (k, p)
    quad = jnp.sum((p2 @ B) * B, axis=0)  # beta_j^T psi2 beta_j, (p,)
    tr_kuu = jnp.sum(post.Kuu_inv * p2)
    if post.Sigma_inv.ndim == 2:
        tr_sig = jnp.sum(post.Sigma_inv * p2)
    else:
        tr_sig = jnp.einsum("pab,ab->p", post.Sigma_inv, p2)
    mean = p1 @ B
    ef2 = quad + post.variance - tr_kuu + tr_sig  # E f^2
    sq = y**2 - 2.0 * y * mean + ef2
    ll = -0.5 * (LOG2PI + jnp.log(post.noise)) - 0.5 * sq / post.noise
    out = jnp.sum(jnp.where(obs, ll, 0.0))
    if threshold is None:
        return out
    var = jnp.maximum(ef2 - mean**2, 0.0)
    return out + not_heard.censored_loglik(mean, var, threshold, obs.astype(mean.dtype),
                                           post.noise, eps)


def expected_loglik(post: SparsePosterior, Y, obs, m, s, censor=None):
    """:func:`scan_expected_loglik` summed over the scans (k, p) of ``Y``; ``censor``: None or
    ``{"threshold": (k, p), "eps": ()}`` (:func:`.gp.not_heard.new_scan_censoring`)."""
    if censor is None:
        per_scan = jax.vmap(scan_expected_loglik, in_axes=(None, 0, 0, 0, 0))
        return jnp.sum(per_scan(post, Y, obs, m, s))
    per_scan = jax.vmap(scan_expected_loglik, in_axes=(None, 0, 0, 0, 0, 0, None))
    return jnp.sum(per_scan(post, Y, obs, m, s, censor["threshold"], censor["eps"]))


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
