"""The MAP GPLVM's objective and predictive (Ferris, Fox and Lawrence 2007; DGLVM paper eq. 4).

* :func:`gp_log_marginal`: the exact GP log marginal likelihood of every AP column (DGLVM paper
  eqs. 1-2), per AP over the scans that heard it under a mask;
* :func:`map_objective`: its terms at point estimates X: ``log p(Y | X)`` (exact, or the
  collapsed SGPR bound :func:`.bound.collapsed_bound` with zero latent variances) and
  ``log p(X)`` (the dynamics prior :func:`.priors.dynamics_log_density`, N(0, I) or none);
  :func:`negative_map` the loss :func:`..fit.lbfgs.minimize` minimises;
* :func:`predict`, :func:`negative_predictive`: the GP predictive at new points and the loss of
  placing new scans.

The estimator is :class:`..map_gplvm.GPLVMWiFiSLAM`.
"""

from __future__ import annotations

from typing import NamedTuple

from ..._jax import jax, jnp
from .. import batched
from ..constants import LOG2PI, PREDICTIVE_VAR_FLOOR
from .parameters import PARAMS, constrain, latent_means
from . import priors
from .bound import collapsed_bound
from .kernels import rbf_ard

__all__ = ["gp_log_marginal", "unpack_map", "map_objective", "MapSettings", "negative_map",
           "predict", "negative_predictive"]


def gp_log_marginal(Y, X, variance, lengthscales, noise, jitter, mask=None):
    """``sum_j log N(y_j | 0, K + (noise + jitter) I)`` (DGLVM paper eqs. 1-2), exact, via
    Cholesky.

    Y : (n, p) centred signals (anything where ``mask`` is 0); X : (n, q);
    jitter : absolute diagonal jitter; mask : (n, p) 0/1, optional. With a mask, AP j's Gaussian
    is over its observed scans only: its covariance is ``M_j (K + s I) M_j + (I - M_j)`` with
    ``y_j`` zeroed where missing, which contributes exactly nothing for the missing rows.
    """
    n, p = Y.shape
    C = rbf_ard(X, X, variance, lengthscales) + (noise + jitter) * jnp.eye(n, dtype=X.dtype)
    if mask is None:
        L = jnp.linalg.cholesky(C)
        a = jax.scipy.linalg.solve_triangular(L, Y, lower=True)
        return (-0.5 * n * p * LOG2PI - p * jnp.sum(jnp.log(jnp.diag(L)))
                - 0.5 * jnp.sum(a**2))
    M = mask.astype(X.dtype).T  # (p, n)
    Cj = M[:, :, None] * C[None] * M[:, None, :] + jax.vmap(jnp.diag)(1.0 - M)  # (p, n, n)
    Lj = batched.cholesky(Cj)
    yj = (jnp.where(mask > 0, Y, 0.0).T)[:, :, None]  # (p, n, 1)
    a = batched.solve_lower(Lj, yj)
    logdet = jnp.sum(jnp.log(jnp.diagonal(Lj, axis1=1, axis2=2)))
    return -0.5 * jnp.sum(M) * LOG2PI - logdet - 0.5 * jnp.sum(a**2)


def _lengthscales(raw, tied_scale=None):
    """ARD length scales from their unconstrained values.

    ``tied_scale`` None: ``softplus(raw)`` (:data:`.parameters.PARAMS`), all free. A number g: ``g * exp(raw - mean(raw))``, so
    that their geometric mean is fixed at g and only their ratios are learned (fixes the scale of X,
    see :class:`..map_gplvm.GPLVMWiFiSLAM`).
    """
    if tied_scale is None:
        return PARAMS["lengthscales"].constrain(raw)
    return tied_scale * jnp.exp(raw - jnp.mean(raw))


def unpack_map(params, K_bc, tied_scale=None):
    """Constrained parameters (:func:`.parameters.constrain`), X through the back constraint, the
    length scales tied or free."""
    P = constrain({k: v for k, v in params.items() if k != "lengthscales"})
    P["lengthscales"] = _lengthscales(params["lengthscales"], tied_scale)
    P["X"] = latent_means(P, K_bc, "X")
    P.setdefault("Z", None)
    return P


def map_objective(params, data, *, jitter, sparse, prior, K_bc=None, timescale=None,
                  tied_scale=None):
    """The terms of the MAP objective: ``{"loglik": log p(Y|X) (or its SGPR bound), "prior": log p(X)}``.

    prior : "dynamics" (:func:`.priors.dynamics_log_density` with ``timescale`` (q,)),
        "gaussian" (N(0, I)) or "none".
    """
    P = unpack_map(params, K_bc, tied_scale)
    X, mask = P["X"], data.get("mask")
    if sparse:
        ll = collapsed_bound(data["Y"], X, jnp.zeros_like(X), P["Z"], P["variance"],
                             P["lengthscales"], P["noise"], jitter * P["variance"], mask)
    else:
        ll = gp_log_marginal(data["Y"], X, P["variance"], P["lengthscales"], P["noise"],
                             jitter * P["variance"], mask)
    if prior == "dynamics":
        lp = priors.dynamics_log_density(X, data["times"], data["segment"], timescale)
    elif prior == "gaussian":
        lp = -0.5 * jnp.sum(X**2) - 0.5 * X.size * LOG2PI
    else:
        lp = jnp.zeros(())
    return {"loglik": ll, "prior": lp}


class MapSettings(NamedTuple):
    """The scalar settings of the MAP loss, passed traced (a JAX pytree)."""

    jitter: jnp.ndarray  # Cholesky jitter relative to the kernel variance
    scale: jnp.ndarray  # the number of observed readings: the loss is -objective / scale


def negative_map(params, jm, static, data, settings: MapSettings, K_bc, timescale, tied_scale):
    """-(log p(Y|X) + log p(X)) / (n p); ``jm`` multiplies the jitter. static = (sparse, prior)."""
    sparse, prior = static
    t = map_objective(params, data, jitter=settings.jitter * jm, sparse=sparse, prior=prior,
                      K_bc=K_bc, timescale=timescale, tied_scale=tied_scale)
    return -(t["loglik"] + t["prior"]) / settings.scale


def predict(pred, Xs):
    """GP predictive mean (k, p) and latent variance (k,) at Xs from a predictor dict.

    ``pred``: centres C, weights W, matrix M, variance, lengthscales, so that
    mean = k(Xs, C) W and var = variance - k(Xs, C) M k(C, Xs). Full GP: C = X,
    W = (K + s I)^-1 Y, M = (K + s I)^-1; sparse (Titsias 2009): C = Z, W = Sigma^-1 Kuf Y / s,
    M = Kuu^-1 - Sigma^-1.
    """
    k = rbf_ard(Xs, pred["C"], pred["variance"], pred["lengthscales"])
    mean = k @ pred["W"]
    var = pred["variance"] - jnp.sum((k @ pred["M"]) * k, axis=1)
    return mean, jnp.maximum(var, PREDICTIVE_VAR_FLOOR)


def negative_predictive(params, jm, static, pred, Ys, obs):
    """-sum_i log N(y*_i | mean(x*_i), var(x*_i) + s) over observed APs, / (k p).

    Independent scans: the sum separates, so one L-BFGS run on all of them is k small problems.
    """
    mean, var = predict(pred, params["X"])
    v = var[:, None] + pred["noise"]
    ll = -0.5 * (LOG2PI + jnp.log(v)) - 0.5 * (Ys - mean) ** 2 / v
    return -jnp.sum(jnp.where(obs, ll, 0.0)) / Ys.size
