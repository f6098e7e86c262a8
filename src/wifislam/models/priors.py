"""Priors on the latent positions X and their terms in the bound.

* :func:`kl_standard_normal`: ``KL(q(X) || N(0, I))`` (eq. 22).
* Dynamics: a stationary Ornstein-Uhlenbeck (Gauss-Markov) prior along the scan times, one
  independent chain per walk (segment) and per latent dimension. With time scale ``tau_d``,
  ``x_1 ~ N(0, 1)`` and ``x_k | x_{k-1} ~ N(a_k x_{k-1}, 1 - a_k^2)``, ``a_k = exp(-dt_k / tau_d)``:
  the marginal of every scan is N(0, 1), as under eq. 22, but consecutive scans are close, and
  irregular intervals are respected through ``dt_k``. :func:`kl_dynamics` is its closed-form KL
  against the diagonal q(X) in O(n q); :func:`dynamics_log_density` is ``log p(X)`` at a point
  (for the MAP GPLVM). The OU process is the Markov case of the GP dynamics prior of the
  Bayesian GPLVM literature (exponential covariance ``exp(-|t - t'| / tau)``).
* Diversity (eqs. 7-13): ``log det R`` with ``R_ij`` the normalised probability product kernel
  (rho = 1) between ``q(x_i)`` and ``q(x_j)``, prior kernel ``pi = 1`` (a constant ``pi`` only adds
  ``n log pi`` and does not change the optimum). :func:`log_det_R` is exact (O(n^3));
  :func:`log_det_R_blocks` is the minibatch estimate for large ``n``.
"""

from __future__ import annotations

import numpy as np

from .._jax import jax, jnp

__all__ = [
    "kl_standard_normal",
    "ou_coefficients",
    "kl_dynamics",
    "dynamics_log_density",
    "log_R",
    "log_det_R",
    "log_det_R_blocks",
    "block_partition",
    "DIVERSITY_JITTER",
]

_LOG2PI = 1.8378770664093453

#: Default jitter added to the unit diagonal of R before its Cholesky. R is near-singular when many
#: q(x_i) overlap (q = 2, dense scans); the jitter then bounds log det R below by ~ n log(jitter).
DIVERSITY_JITTER = 1e-6


def kl_standard_normal(mu, S):
    """KL(q(X) || N(0, I)) for diagonal q: 0.5 sum(mu^2 + S - log S - 1) (eq. 22)."""
    return 0.5 * jnp.sum(mu**2 + S - jnp.log(S) - 1.0)


def ou_coefficients(times, segment, timescale):
    """Transition coefficients ``a`` (n, q) of the OU chain.

    ``a[k, d] = exp(-(t_k - t_{k-1}) / tau_d)`` when scans k-1 and k belong to the same walk, and 0
    at the first scan of every walk (which then has the N(0, 1) marginal).

    times : (n,) seconds; segment : (n,) int walk ids (scans of a walk contiguous, in time order);
    timescale : (q,) tau in seconds.
    """
    dt = jnp.diff(times, prepend=times[:1])
    same = jnp.concatenate([jnp.zeros(1, bool), segment[1:] == segment[:-1]])
    a = jnp.exp(-dt[:, None] / timescale[None, :])
    return jnp.where(same[:, None], a, 0.0)


def _ou_expected_log_density(mu, S, a):
    """E_q[log p(X)] under the OU chain with coefficients a (n, q)."""
    v = 1.0 - a**2  # conditional variances (1 at chain starts)
    mu_prev = jnp.concatenate([jnp.zeros_like(mu[:1]), mu[:-1]], axis=0)
    S_prev = jnp.concatenate([jnp.zeros_like(S[:1]), S[:-1]], axis=0)
    sq = (mu - a * mu_prev) ** 2 + S + a**2 * S_prev
    return jnp.sum(-0.5 * (_LOG2PI + jnp.log(v)) - 0.5 * sq / v)


def kl_dynamics(mu, S, times, segment, timescale):
    """KL(q(X) || p_OU(X)) in closed form, O(n q).

    KL = E_q[log q] - E_q[log p] with E_q[log q] = -0.5 sum log(2 pi e S) and, per step,
    E_q[(x_k - a x_{k-1})^2] = (mu_k - a mu_{k-1})^2 + S_k + a^2 S_{k-1}.
    """
    a = ou_coefficients(times, segment, timescale)
    neg_entropy = -0.5 * jnp.sum(_LOG2PI + 1.0 + jnp.log(S))
    return neg_entropy - _ou_expected_log_density(mu, S, a)


def dynamics_log_density(X, times, segment, timescale):
    """log p_OU(X) at a point X (n, q) (the MAP GPLVM's dynamics prior)."""
    a = ou_coefficients(times, segment, timescale)
    return _ou_expected_log_density(X, jnp.zeros_like(X), a)


def log_R(mu, S):
    """Elementwise log of R (eq. 13), (n, n); the diagonal is exactly 0.

    log R_ij = sum_d [ 0.5 log(2 sqrt(S_id S_jd) / (S_id + S_jd)) - 0.5 (mu_id - mu_jd)^2 / (S_id + S_jd) ]
    """
    n, q = mu.shape
    logS = jnp.log(S)
    # the parts that separate over i and j: 0.5 q log 2 + 0.25 (sum_d log S_id + sum_d log S_jd)
    half = 0.25 * jnp.sum(logS, axis=1)
    out = 0.5 * q * np.log(2.0) + half[:, None] + half[None, :]
    if n * n * q <= 2**24 and q <= 16:
        # one (n, n, q) pass; sum_d log(s_d) = log(prod_d s_d) (no underflow for q <= 16, s > 1e-8)
        s = S[:, None, :] + S[None, :, :]
        out = out - 0.5 * jnp.log(jnp.prod(s, axis=-1))
        out = out - 0.5 * jnp.sum((mu[:, None, :] - mu[None, :, :]) ** 2 / s, axis=-1)
    else:  # large n or q: one n x n temporary per dimension
        for d in range(q):
            s = S[:, d][:, None] + S[:, d][None, :]
            out = out - 0.5 * jnp.log(s) - 0.5 * (mu[:, d][:, None] - mu[:, d][None, :]) ** 2 / s
    return out * (1.0 - jnp.eye(n, dtype=mu.dtype))


@jax.custom_vjp
def _logdet_spd(R):
    return 2.0 * jnp.sum(jnp.log(jnp.diag(jnp.linalg.cholesky(R))))


def _logdet_fwd(R):
    L = jnp.linalg.cholesky(R)
    Linv = jax.scipy.linalg.solve_triangular(L, jnp.eye(R.shape[0], dtype=R.dtype), lower=True)
    return 2.0 * jnp.sum(jnp.log(jnp.diag(L))), Linv


def _logdet_bwd(Linv, g):
    return (g * (Linv.T @ Linv),)  # d log det R / dR = R^-1 (R symmetric)


_logdet_spd.defvjp(_logdet_fwd, _logdet_bwd)


def log_det_R(mu, S, jitter=DIVERSITY_JITTER):
    """log det(R + jitter I), exact, via Cholesky; the gradient reuses the forward Cholesky.

    Returns NaN when the Cholesky fails (the fitting loop then raises the jitter).
    """
    R = jnp.exp(log_R(mu, S))
    return _logdet_spd(R + jitter * jnp.eye(R.shape[0], dtype=R.dtype))


def block_partition(n, block_size, seed=0):
    """A random partition of range(n) into blocks of (almost) equal size <= block_size.

    Returns an (n_blocks, size) int array padded with -1.
    """
    n_blocks = -(-n // block_size)
    perm = np.random.default_rng(seed).permutation(n)
    size = -(-n // n_blocks)
    out = -np.ones(n_blocks * size, dtype=np.int64)
    out[:n] = perm
    return out.reshape(n_blocks, size)


def log_det_R_blocks(mu, S, blocks, jitter=DIVERSITY_JITTER):
    """Minibatch estimate of log det R: ``sum_b log det R[B_b, B_b]`` over a fixed random partition.

    By Fischer's inequality this is an upper bound on the exact ``log det R`` (equal when one block
    holds every scan); it keeps the repulsion between scans of the same block. Cost
    O(n * block_size^2) instead of O(n^3). ``blocks`` comes from :func:`block_partition`; padding
    entries (-1) get an isolated unit diagonal, contributing ``log(1 + jitter)``, removed here.
    """
    mu, S, blocks = jnp.asarray(mu), jnp.asarray(S), jnp.asarray(blocks)
    valid = blocks >= 0
    idx = jnp.where(valid, blocks, 0)

    def one(ix, ok):
        m_b, S_b = mu[ix], S[ix]
        R = jnp.exp(log_R(m_b, S_b))
        keep = ok[:, None] & ok[None, :]
        R = jnp.where(keep, R, jnp.eye(R.shape[0], dtype=R.dtype))
        ld = _logdet_spd(R + jitter * jnp.eye(R.shape[0], dtype=R.dtype))
        return ld - jnp.sum(~ok) * jnp.log1p(jitter)

    return jnp.sum(jax.vmap(one)(idx, valid))
