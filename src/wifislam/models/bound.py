"""The collapsed variational bound of the Bayesian GPLVM (Titsias & Lawrence 2010).

DGLVM paper eqs. 20-26: with q(U) optimally eliminated, each output (AP) column ``y_j``
contributes

    F_j = log N(y_j | 0, sigma2 I + psi1 Kuu^-1 psi1^T) (in its collapsed, psi-statistic form)
          - psi0 / (2 sigma2) + tr(Kuu^-1 psi2) / (2 sigma2),

and the bound is ``sum_j F_j - KL(q(X) || p(X))`` (the KL lives in :mod:`.priors`). Here it is
written the Cholesky way (as GPflow's ``BayesianGPLVM.elbo``): with ``Kuu = L L^T``,
``A = L^-1 psi2 L^-T / sigma2``, ``B = I + A = L_B L_B^T`` and
``c = L_B^-1 L^-1 psi1^T Y / sigma2``,

    sum_j F_j = -n p/2 log(2 pi sigma2) - p/2 log|B| - ||Y||^2 / (2 sigma2) + ||c||^2 / 2
                - p psi0 / (2 sigma2) + p tr(A) / 2.

Missing readings: with a mask ``M`` (n, p), column ``j`` uses only the scans that heard AP ``j``
(psi0, psi2 and ``n`` per column; one m x m Cholesky per AP). This is the exact bound for a model
whose likelihood factorises over observed entries.

``kuu_jitter`` is added to the diagonal of Kuu (absolute; the estimators pass their ``jitter``
setting times the kernel variance, see :class:`.bgplvm.DGLVM`).
"""

from __future__ import annotations

import dataclasses

from .._jax import jax, jnp
from . import batched
from .constants import LOG2PI, PREDICTIVE_VAR_FLOOR
from .kernels import psi0 as _psi0, psi1 as _psi1, psi2 as _psi2, rbf_ard

__all__ = ["collapsed_bound", "SparsePosterior", "sparse_posterior", "predict_f"]


def _chol_kuu(Z, variance, lengthscales, kuu_jitter):
    m = Z.shape[0]
    Kuu = rbf_ard(Z, Z, variance, lengthscales) + kuu_jitter * jnp.eye(m, dtype=Z.dtype)
    return jnp.linalg.cholesky(Kuu)


def _tri(L, B):
    return jax.scipy.linalg.solve_triangular(L, B, lower=True)


def _batched_whiten(L, P):
    """L^-1 P_k L^-T for every P_k in P (k, m, m), by triangular solves."""
    X = batched.solve_lower_shared(L, P)
    return batched.solve_lower_shared(L, jnp.swapaxes(X, 1, 2))


def collapsed_bound(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None):
    """The data term ``sum_j F_j`` of the collapsed bound (DGLVM paper eqs. 21-26), without the KL.

    Parameters
    ----------
    Y : (n, p) signals (missing entries may hold anything when ``mask`` is given)
    mu, S : (n, q) variational means and variances of q(X)
    Z : (m, q) inducing inputs
    variance, lengthscales, noise : kernel signal variance, (q,) length scales, noise variance
    kuu_jitter : float, added to the diagonal of Kuu
    mask : (n, p) of 0/1, optional; 1 where ``Y`` is observed.
    """
    n, p = Y.shape
    m = Z.shape[0]
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    p1 = _psi1(mu, S, Z, variance, lengthscales)  # (n, m)
    eye = jnp.eye(m, dtype=Y.dtype)
    if mask is None:
        p0 = _psi0(mu, S, variance)
        p2 = _psi2(mu, S, Z, variance, lengthscales)  # (m, m)
        A = _tri(L, _tri(L, p2).T) / noise
        LB = jnp.linalg.cholesky(eye + A)
        c = _tri(LB, _tri(L, p1.T @ Y)) / noise  # (m, p)
        return (
            -0.5 * n * p * (LOG2PI + jnp.log(noise))
            - p * jnp.sum(jnp.log(jnp.diag(LB)))
            - 0.5 * jnp.sum(Y**2) / noise
            + 0.5 * jnp.sum(c**2)
            - 0.5 * p * p0 / noise
            + 0.5 * p * jnp.trace(A)
        )
    M = mask.astype(Y.dtype)
    Ym = jnp.where(M > 0, Y, 0.0)
    n_j = jnp.sum(M, axis=0)  # (p,)
    p0 = _psi0(mu, S, variance, M)  # (p,)
    p2 = _psi2(mu, S, Z, variance, lengthscales, weights=M)  # (p, m, m)
    A = _batched_whiten(L, p2) / noise  # (p, m, m)
    LB = batched.cholesky(eye[None] + A)
    rhs = _tri(L, p1.T @ Ym).T[:, :, None]  # (p, m, 1)
    c = batched.solve_lower(LB, rhs)[..., 0] / noise  # (p, m)
    logdet_B = 2.0 * jnp.sum(jnp.log(jnp.diagonal(LB, axis1=1, axis2=2)), axis=1)  # (p,)
    per_ap = (
        -0.5 * n_j * (LOG2PI + jnp.log(noise))
        - 0.5 * logdet_B
        - 0.5 * jnp.sum(Ym**2, axis=0) / noise
        + 0.5 * jnp.sum(c**2, axis=1)
        - 0.5 * p0 / noise
        + 0.5 * jnp.trace(A, axis1=1, axis2=2)
    )
    return jnp.sum(per_ap)


@dataclasses.dataclass(frozen=True)
class SparsePosterior:
    """The optimal q(U) of the collapsed bound, in the form prediction needs.

    With ``Sigma = Kuu + psi2 / sigma2`` (per AP under a mask):
    ``beta = Sigma^-1 psi1^T Y / sigma2`` (m, p) gives predictive means ``k(x, Z) beta``;
    ``Kuu_inv`` (m, m) and ``Sigma_inv`` ((m, m) or (p, m, m)) give predictive variances
    ``k(x, x) - k(x, Z) (Kuu_inv - Sigma_inv) k(Z, x)``.
    """

    Z: jnp.ndarray
    variance: jnp.ndarray
    lengthscales: jnp.ndarray
    noise: jnp.ndarray
    beta: jnp.ndarray
    Kuu_inv: jnp.ndarray
    Sigma_inv: jnp.ndarray


jax.tree_util.register_dataclass(
    SparsePosterior,
    data_fields=["Z", "variance", "lengthscales", "noise", "beta", "Kuu_inv", "Sigma_inv"],
    meta_fields=[],
)


def sparse_posterior(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None):
    """Compute :class:`SparsePosterior` from the training q(X) (Cholesky throughout)."""
    m = Z.shape[0]
    eye = jnp.eye(m, dtype=Y.dtype)
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    Linv = _tri(L, eye)
    p1 = _psi1(mu, S, Z, variance, lengthscales)
    if mask is None:
        p2 = _psi2(mu, S, Z, variance, lengthscales)[None]
        Ym = Y
    else:
        M = mask.astype(Y.dtype)
        p2 = _psi2(mu, S, Z, variance, lengthscales, weights=M)
        Ym = jnp.where(M > 0, Y, 0.0)
    # Sigma = L (I + A) L^T  =>  Sigma^-1 = L^-T (I + A)^-1 L^-1
    A = _batched_whiten(L, p2) / noise
    LB = batched.cholesky(eye[None] + A)
    LBinv_Linv = batched.solve_lower(LB, jnp.broadcast_to(Linv, A.shape))
    Sigma_inv = jnp.swapaxes(LBinv_Linv, 1, 2) @ LBinv_Linv  # (k, m, m)
    rhs = p1.T @ Ym / noise  # (m, p)
    if mask is None:
        beta = Sigma_inv[0] @ rhs
        Sigma_inv = Sigma_inv[0]
    else:
        beta = jnp.einsum("pab,bp->ap", Sigma_inv, rhs)
    return SparsePosterior(Z, variance, lengthscales, noise, beta, Linv.T @ Linv, Sigma_inv)


def predict_f(post: SparsePosterior, Xnew):
    """Predictive mean and variance of the latent signal f at points Xnew (k, q).

    Returns (mean (k, p), var (k, p)); add ``post.noise`` to the variance for a new reading.
    """
    Kxu = rbf_ard(Xnew, post.Z, post.variance, post.lengthscales)  # (k, m)
    mean = Kxu @ post.beta
    q_kuu = jnp.sum((Kxu @ post.Kuu_inv) * Kxu, axis=1)  # (k,)
    if post.Sigma_inv.ndim == 2:
        q_sig = jnp.sum((Kxu @ post.Sigma_inv) * Kxu, axis=1)[:, None]
    else:
        q_sig = jnp.einsum("ka,pab,kb->kp", Kxu, post.Sigma_inv, Kxu)
    var = post.variance - q_kuu[:, None] + q_sig
    return mean, jnp.maximum(var, PREDICTIVE_VAR_FLOOR) * jnp.ones_like(mean)
