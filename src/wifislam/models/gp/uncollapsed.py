"""The uncollapsed sparse-GP bound: q(U) explicit, whitened, one covariance shared by every AP.

The collapsed bound (:mod:`.bound`) eliminates q(U) optimally, which couples every scan. Keeping
q(U) explicit (Hensman, Fusi & Lawrence 2013, "Gaussian processes for big data", eqs. 3-4,
applied to the Bayesian GPLVM's psi statistics of Titsias & Lawrence 2010) makes the bound a sum
over scans, which a minibatch estimates without bias (the stochastic solver, :mod:`..fit.svi`):

    L = sum_{i, j observed} E_{q(x_i)} E_{q(u_j)} E_{p(f | u_j)} log N(y_ij | f_j(x_i), sigma2)
        - sum_j KL(q(u_j) || p(u_j))

**q(U), whitened.** ``u_j = L v_j`` with ``Kuu = L L^T`` (m, m) and ``q(v_j) = N(a_j, S_v)``:
means ``a`` (m, p), one covariance ``S_v = C C^T`` (m, m) shared by every AP (``C`` lower
triangular, its diagonal through ``exp``). ``p(v_j) = N(0, I)``, so ``KL(q(U) || p(U)) =
0.5 (p tr S_v + ||a||^2 - p m - p log|S_v|)``, whatever the kernel parameters. Without a mask
the optimal q(v_j) of the collapsed bound has one covariance ``(I + Psi2~ / sigma2)^-1`` for every
AP, so the shared S_v loses nothing: at the optimal q(U) this bound *equals* the collapsed one
(tested). With a mask (phones hear subsets of the APs) the optimal covariances differ per AP; a
shared S_v is then a restriction (the bound is looser than with per-AP covariances), chosen
because per-AP covariances cost ``batch * p * m^2`` more per step and ``p m^2`` parameters more;
the means stay per AP. Prediction never uses S_v: after the fit the estimators recompute the
optimal collapsed q(U) (per AP under a mask) from the fitted q(X) (:attr:`..dglvm.DGLVM.posterior_`).

**The expected log-likelihood** of a batch B (:func:`expected_loglik`), with the batch's psi
statistics ``psi1_B`` (b, m) and ``psi2_i`` (m, m) per scan, ``Psi2~_i = L^-1 psi2_i L^-T`` and
``E[f_ij] = psi1_i L^-T a_j``::

    E[(y_ij - f_ij)^2] = y_ij^2 - 2 y_ij E[f_ij] + psi0_i - tr(Psi2~_i)
                         + a_j^T Psi2~_i a_j + tr(Psi2~_i S_v)

Summed over the batch without a mask this needs only ``sum_i psi2_i`` (m, m) (computed in chunks,
:func:`..gp.kernels.psi2`); with a mask, ``sum_i M_ij psi2_i`` per AP (p, m, m), ``batch * p * m^2``
flops, and ``sum_i n_i psi2_i`` (``n_i`` the APs scan i heard) for the S_v term. Memory per step:
O(batch * m + p * m^2) (plus the chunk of psi2 rows), independent of n.
"""

from __future__ import annotations

from ..._jax import jax, jnp
from ..constants import LOG2PI
from .bound import bound_stats, streaming_stats
from .kernels import psi1 as _psi1, psi2 as _psi2, rbf_ard

__all__ = ["expected_loglik", "kl_qu", "uncollapsed_bound", "optimal_qu", "streaming_qu",
           "qu_from_chol", "chol_to_raw"]


def _chol_kuu(Z, variance, lengthscales, kuu_jitter):
    """Lower Cholesky factor of ``Kuu + kuu_jitter I`` (as :mod:`.bound` uses)."""
    Kuu = rbf_ard(Z, Z, variance, lengthscales)
    return jnp.linalg.cholesky(Kuu + kuu_jitter * jnp.eye(Z.shape[0], dtype=Kuu.dtype))


def _tri(L, B):
    return jax.scipy.linalg.solve_triangular(L, B, lower=True)


def _whiten_stack(L, P):
    """L^-1 P_k L^-T for every P_k in P (k, m, m), by triangular solves against the one L."""
    from ..batched import solve_lower_shared

    X = solve_lower_shared(L, P)
    return solve_lower_shared(L, jnp.swapaxes(X, 1, 2))


def qu_from_chol(raw):
    """The lower Cholesky factor C (m, m) of S_v from its raw parameter: strict lower triangle
    as it is, diagonal through ``exp``."""
    return jnp.tril(raw, -1) + jnp.diag(jnp.exp(jnp.diag(raw)))


def chol_to_raw(C):
    """The inverse of :func:`qu_from_chol` (numpy or JAX)."""
    C = jnp.asarray(C)
    return jnp.tril(C, -1) + jnp.diag(jnp.log(jnp.diag(C)))


def kl_qu(q_mean, q_chol, p=None):
    """KL(q(U) || p(U)) = sum_j KL(N(a_j, S_v) || N(0, I)) in the whitened coordinates.

    q_mean : (m, p) means a_j; q_chol : (m, m) lower Cholesky factor C of the shared S_v = C C^T.
    """
    m, n_out = q_mean.shape
    logdet = 2.0 * jnp.sum(jnp.log(jnp.abs(jnp.diag(q_chol))))
    return 0.5 * (n_out * jnp.sum(q_chol**2) + jnp.sum(q_mean**2) - n_out * m - n_out * logdet)


def expected_loglik(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, q_mean, q_chol,
                    mask=None, Sv=None):
    """``sum_{i, j} M_ij E_q log N(y_ij | f_j(x_i), sigma2)`` over a batch (module docstring).

    Parameters
    ----------
    Y : (b, p) signals of the batch (anything where ``mask`` is 0)
    mu, S : (b, q) means and variances of q(x_i)
    Z : (m, q) inducing inputs; variance, lengthscales (q,), noise : kernel and noise
    kuu_jitter : float, added to the diagonal of Kuu
    q_mean : (m, p) whitened means a_j of q(v_j); q_chol : (m, m) lower factor of the shared S_v
    mask : (b, p) of 0/1, optional; 1 where observed
    Sv : (m, m), optional: S_v itself instead of its factor ``q_chol`` (which is then ignored)

    Returns a scalar. Without a mask: O(b m^2 + b m p) time, the psi2 sum in chunks; with one,
    O(b p m^2) for the per-AP psi2 sums (p, m, m).
    """
    b, p = Y.shape
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    p1 = _psi1(mu, S, Z, variance, lengthscales)  # (b, m)
    A1 = _tri(L, p1.T)  # (m, b): L^-1 psi1^T
    F = A1.T @ q_mean  # (b, p): E[f_ij]
    Sv = q_chol @ q_chol.T if Sv is None else Sv
    if mask is None:
        p2 = _psi2(mu, S, Z, variance, lengthscales)  # (m, m), summed over the batch
        T = _tri(L, _tri(L, p2).T)  # L^-1 psi2 L^-T
        quad = jnp.sum(T * (q_mean @ q_mean.T)) + p * jnp.sum(T * Sv) - p * jnp.trace(T)
        sq = jnp.sum(Y**2) - 2.0 * jnp.sum(Y * F) + p * b * variance + quad
        return -0.5 * b * p * (LOG2PI + jnp.log(noise)) - 0.5 * sq / noise
    M = mask.astype(Y.dtype)
    Ym = jnp.where(M > 0, Y, 0.0)
    n_i = jnp.sum(M, axis=1)  # (b,) APs heard per scan
    n_obs = jnp.sum(n_i)
    p2n = _psi2(mu, S, Z, variance, lengthscales, weights=n_i[:, None])[0]  # sum_i n_i psi2_i
    Tn = _tri(L, _tri(L, p2n).T)
    W = jax.scipy.linalg.solve_triangular(L.T, q_mean, lower=False)  # (m, p): L^-T a_j
    p2j = _psi2(mu, S, Z, variance, lengthscales, weights=M)  # (p, m, m): sum_i M_ij psi2_i
    quad_mean = jnp.einsum("jab,aj,bj->", p2j, W, W)
    sq = (jnp.sum(Ym**2) - 2.0 * jnp.sum(M * Ym * F) + variance * n_obs - jnp.trace(Tn)
          + quad_mean + jnp.sum(Tn * Sv))
    return -0.5 * n_obs * (LOG2PI + jnp.log(noise)) - 0.5 * sq / noise


def uncollapsed_bound(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, q_mean, q_chol,
                      mask=None):
    """The data term of the uncollapsed bound over all scans given: expected log-likelihood minus
    KL(q(U) || p(U)) (Hensman, Fusi & Lawrence 2013 eq. 4 with psi statistics). It is at most
    :func:`.bound.collapsed_bound` and equals it at the optimal q(U) without a mask
    (:func:`optimal_qu`). Shapes as :func:`expected_loglik`."""
    return (expected_loglik(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, q_mean,
                            q_chol, mask) - kl_qu(q_mean, q_chol))


def _optimal_from_stats(L, noise, p1y, p2, p2n=None, n_out=None):
    """The optimal whitened q(U) (means (m, p), lower factor (m, m)) from summed statistics.

    p1y : (m, p) ``psi1^T (M * Y)``; p2 : (m, m) ``sum_i psi2_i`` without a mask, or (p, m, m)
    ``sum_i M_ij psi2_i`` with one; p2n : (m, m) ``sum_i n_i psi2_i`` (mask only).

    Means: ``a_j = (I + L^-1 P_j L^-T / sigma2)^-1 L^-1 psi1^T y_j / sigma2`` with ``P_j`` the
    AP's psi2 sum (optimal for any S_v). Shared covariance: ``S_v^-1 = I + L^-1 P L^-T / sigma2``
    without a mask (optimal); with one, the best shared one, ``I + L^-1 (sum_i n_i psi2_i) L^-T /
    (p sigma2)``.
    """
    from .. import batched

    m = L.shape[0]
    eye = jnp.eye(m, dtype=L.dtype)
    rhs = _tri(L, p1y) / noise  # (m, p)
    if p2.ndim == 2:
        B = eye + _tri(L, _tri(L, p2).T) / noise
        LB = jnp.linalg.cholesky(B)
        mean = jax.scipy.linalg.cho_solve((LB, True), rhs)
        prec = B
    else:
        Bj = eye[None] + _whiten_stack(L, p2) / noise  # (p, m, m)
        LBj = batched.cholesky(Bj)
        half = batched.solve_lower(LBj, rhs.T[:, :, None])  # (p, m, 1)
        mean = jax.lax.map(lambda ab: jax.scipy.linalg.solve_triangular(ab[0].T, ab[1], lower=False),
                           (LBj, half))[..., 0].T  # (m, p)
        prec = eye + _tri(L, _tri(L, p2n).T) / (n_out * noise)
    Lp = jnp.linalg.cholesky(prec)
    # S_v = prec^-1 = Lp^-T Lp^-1; its lower factor: the Cholesky of that
    Lp_inv = _tri(Lp, eye)
    Sv = Lp_inv.T @ Lp_inv
    return mean, jnp.linalg.cholesky(0.5 * (Sv + Sv.T))


def optimal_qu(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None):
    """The optimal whitened q(U) for q(X) over all scans given: ``(q_mean (m, p), q_chol (m, m))``
    (see :func:`_optimal_from_stats`), from :func:`.bound.bound_stats`. Shapes as
    :func:`expected_loglik`."""
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    st = bound_stats(Y, mu, S, Z, variance, lengthscales,
                     None if mask is None else jnp.asarray(mask))
    if mask is None:
        return _optimal_from_stats(L, noise, st.t.T, st.p2)
    return _optimal_from_stats(L, noise, st.t.T, st.p2, jnp.sum(st.p2, axis=0), Y.shape[1])


def streaming_qu(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None,
                 chunk: int = 2048, offset=None, heard=None):
    """:func:`optimal_qu` in one streaming pass over chunks of ``chunk`` scans
    (:func:`.bound.streaming_stats`): memory O(chunk (m + p) + p m^2) whatever n is (Y, mu, S may
    be numpy arrays; NaN in Y where ``mask`` is 0 are ignored). ``offset`` (n, p) or (n,) with
    ``heard`` (n, p): the signals are ``Y - offset * heard`` (the odometry's signal offsets,
    :func:`..odometry.offset_signals`), formed chunk by chunk."""
    st = streaming_stats(Y, mu, S, Z, variance, lengthscales, mask, chunk, offset, heard)
    L = _chol_kuu(jnp.asarray(Z), variance, lengthscales, kuu_jitter)
    if mask is None:
        return _optimal_from_stats(L, noise, st.t.T, st.p2)
    # sum_i n_i psi2_i = sum_j sum_{i observed in j} psi2_i
    return _optimal_from_stats(L, noise, st.t.T, st.p2, jnp.sum(st.p2, axis=0), Y.shape[1])
