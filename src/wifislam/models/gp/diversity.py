"""The diversity prior ``log det R`` (DGLVM paper eqs. 7-13).

``R_ij`` is the normalised probability product kernel (rho = 1) between ``q(x_i) = N(mu_i, S_i)``
and ``q(x_j)``, with the prior kernel ``pi = 1`` (a constant ``pi`` only adds ``n log pi`` and does
not change the optimum). For diagonal Gaussians (DGLVM paper eq. 13)::

    log R_ij = sum_d [ 0.5 log(2 sqrt(S_id S_jd) / (S_id + S_jd)) - 0.5 (mu_id - mu_jd)^2 / (S_id + S_jd) ]

* :func:`log_R` is that formula (one product of the q sums instead of q logs);
* :func:`log_det_R` is ``log det(R + jitter I)``, exact, O(n^3);
* :func:`log_det_R_blocks` is the minibatch estimate for large ``n`` over a fixed random partition
  (:func:`block_partition`).

Both log dets share one kernel, :func:`_masked_log_det_R`, whose gradient is written out (a
``custom_vjp``) because autodiff through the n x n x q pairwise terms is ~4x slower than the
forward pass. With ``W = R^{-1} * R`` (elementwise; ``d log det R / d log R_ij``), ``W~ = W + W^T``,
``s = S_id + S_jd``, ``delta = mu_id - mu_jd``::

    d/d mu_id = -sum_j W~_ij delta / s
    d/d S_id  = 0.25 / S_id sum_j W~_ij - 0.5 sum_j W~_ij / s + 0.5 sum_j W~_ij delta^2 / s^2

Tests check it against plain autodiff through :func:`log_R` and against finite differences.
"""

from __future__ import annotations

import numpy as np

from ..._jax import jax, jnp

__all__ = ["DIVERSITY_JITTER", "block_partition", "log_R", "log_det_R", "log_det_R_blocks"]

#: Default jitter added to the unit diagonal of R before its Cholesky. R is near-singular when many
#: q(x_i) overlap (q = 2, dense scans); the jitter then bounds log det R below by ~ n log(jitter).
DIVERSITY_JITTER = 1e-6

# prod_d (S_id + S_jd) replaces q logs by one while it cannot under- or overflow (S > 1e-8)
_PROD_MAX_Q = 16


def log_R(mu, S):
    """Elementwise log of R (DGLVM paper eq. 13), (n, n); the diagonal is exactly 0.

    mu, S : (n, q) means and variances of the diagonal q(X). One n x n temporary per dimension.
    """
    n, q = mu.shape
    half = 0.25 * jnp.sum(jnp.log(S), axis=1)  # the parts that separate over i and j
    out = 0.5 * q * np.log(2.0) + half[:, None] + half[None, :]
    prod = jnp.ones((n, n), mu.dtype)
    for d in range(q):
        s = S[:, d][:, None] + S[:, d][None, :]
        out = out - 0.5 * (mu[:, d][:, None] - mu[:, d][None, :]) ** 2 / s
        if q <= _PROD_MAX_Q:
            prod = prod * s
        else:
            out = out - 0.5 * jnp.log(s)
    if q <= _PROD_MAX_Q:
        out = out - 0.5 * jnp.log(prod)
    return out * (1.0 - jnp.eye(n, dtype=mu.dtype))


def _R(mu, S, w):
    """R (n, n) with the rows and columns of padding entries (w = 0) replaced by the identity."""
    keep = w[:, None] * w[None, :]
    return keep * jnp.exp(log_R(mu, S)) + (1.0 - keep) * jnp.eye(mu.shape[0], dtype=mu.dtype)


@jax.custom_vjp
def _masked_log_det_R(mu, S, w, jitter):
    """log det(R + jitter I) over the entries with w = 1 (w: (n,) 0/1 floats; 0 marks padding).

    No gradient flows to ``w`` or ``jitter`` (both are settings, not parameters).
    """
    return _masked_log_det_R_fwd(mu, S, w, jitter)[0]


def _masked_log_det_R_fwd(mu, S, w, jitter):
    n = mu.shape[0]
    R = _R(mu, S, w)
    # R is symmetric by construction: skip the symmetrisation (it would evaluate every pair twice)
    L = jax.lax.linalg.cholesky(R + jitter * jnp.eye(n, dtype=R.dtype), symmetrize_input=False)
    ld = 2.0 * jnp.sum(jnp.log(jnp.diag(L))) - jnp.sum(1.0 - w) * jnp.log1p(jitter)
    return ld, (mu, S, w, R, L, jitter)


def _masked_log_det_R_bwd(res, g):
    mu, S, w, R, L, jitter = res
    n, q = mu.shape
    eye = jnp.eye(n, dtype=R.dtype)
    Linv = jax.scipy.linalg.solve_triangular(L, eye, lower=True)
    W = g * (Linv.T @ Linv) * R * (w[:, None] * w[None, :]) * (1.0 - eye)
    Wt = W + W.T
    # all q dimensions at once, (q, n, n): one fused pass of elementwise work and row sums
    St, mt = S.T, mu.T
    r = 1.0 / (St[:, :, None] + St[:, None, :])
    delta = mt[:, :, None] - mt[:, None, :]
    u = Wt[None] * r
    d_mu = -jnp.sum(u * delta, axis=2)
    d_S = (0.25 * jnp.sum(Wt, axis=1)[None] / St - 0.5 * jnp.sum(u, axis=2)
           + 0.5 * jnp.sum(u * r * delta**2, axis=2))
    return d_mu.T, d_S.T, jnp.zeros_like(w), jnp.zeros_like(jitter)


_masked_log_det_R.defvjp(_masked_log_det_R_fwd, _masked_log_det_R_bwd)


def log_det_R(mu, S, jitter=DIVERSITY_JITTER):
    """log det(R + jitter I), exact, via Cholesky (O(n^3)); NaN when the Cholesky fails (the
    fitting loop then raises the jitter)."""
    mu, S = jnp.asarray(mu), jnp.asarray(S)
    return _masked_log_det_R(mu, S, jnp.ones(mu.shape[0], mu.dtype), jnp.asarray(jitter, mu.dtype))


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
    entries (-1) are left out.
    """
    mu, S, blocks = jnp.asarray(mu), jnp.asarray(S), jnp.asarray(blocks)
    w = (blocks >= 0).astype(mu.dtype)
    idx = jnp.where(blocks >= 0, blocks, 0)
    jitter = jnp.asarray(jitter, mu.dtype)
    # one block after the other (lax.map, not vmap): each block's n_b x n_b x q temporaries stay
    # in cache (measured 1.2-1.7x faster at q = 10, n = 1000-4000, and the same at q = 2)
    one = lambda blk: _masked_log_det_R(mu[blk[0]], S[blk[0]], blk[1], jitter)
    return jnp.sum(jax.lax.map(one, (idx, w)))
