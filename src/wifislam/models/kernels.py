"""The RBF-ARD kernel (eq. 3) and its psi statistics under a diagonal Gaussian q(X) (eq. 17).

Notation (shapes in brackets): ``n`` scans, ``m`` inducing points, ``q`` latent dimensions.

* ``k(x, x') = variance * exp(-0.5 * sum_d (x_d - x'_d)^2 / lengthscales_d^2)``; the paper's ARD
  weights are ``alpha_d = 1 / lengthscales_d^2``.
* ``q(x_i) = N(mu_i, diag(S_i))``.
* ``psi0 = sum_i <k(x_i, x_i)>``, ``psi1[i, k] = <k(x_i, z_k)>``,
  ``psi2 = sum_i <k(z, x_i) k(x_i, z)>`` (Titsias and Lawrence 2010, eqs. 14-15 there; the
  paper's eq. 26).

psi2 is never formed as an (n, m, m) array: the per-scan terms are weighted and summed in chunks of
scans (``chunk`` rows at a time), so memory is ``chunk * m^2`` whatever ``n`` is, and only its upper
triangle is computed (it is symmetric). The exponent of psi2 is expanded as
``sum_d c_d mu_d^2 - 2 (c mu) . zbar + c . zbar^2`` so that it comes from two matrix products
instead of an (n, m, m, q) tensor.
"""

from __future__ import annotations

import numpy as np

from .._jax import jax, jnp

__all__ = ["rbf_ard", "psi0", "psi1", "psi2", "psi_statistics", "PSI2_CHUNK_ELEMENTS"]

#: psi2 sums its per-scan terms in chunks of at most this many (scan, pair) elements
#: (2^20 float64 = 8 MiB per chunk: cache-friendly; measured 1.6-2x faster than one pass at
#: n = 1000-4000, m = 100)
PSI2_CHUNK_ELEMENTS = 2**20


def rbf_ard(X1, X2, variance, lengthscales):
    """Kernel matrix (n1, n2) between X1 (n1, q) and X2 (n2, q) (eq. 3)."""
    A = X1 / lengthscales
    B = X2 / lengthscales
    sq = jnp.sum(A**2, 1)[:, None] + jnp.sum(B**2, 1)[None, :] - 2.0 * A @ B.T
    return variance * jnp.exp(-0.5 * jnp.maximum(sq, 0.0))


def psi0(mu, S, variance, weights=None):
    """``sum_i <k(x_i, x_i)>`` = ``n * variance`` (or ``weights.T @ 1 * variance`` per column).

    weights: optional (n, k) per-scan weights (e.g. the observed mask of each AP); then (k,).
    """
    if weights is None:
        return mu.shape[0] * variance
    return variance * jnp.sum(weights, axis=0)


def psi1(mu, S, Z, variance, lengthscales):
    """(n, m): ``<k(x_i, z_k)>_{q(x_i)}``."""
    l2 = lengthscales**2
    denom = l2 + S  # (n, q)
    log_pref = -0.5 * jnp.sum(jnp.log1p(S / l2), axis=1)  # (n,)
    # sum_d (mu_id - z_kd)^2 / denom_id, expanded to matrix products
    inv = 1.0 / denom
    quad = (
        jnp.sum(mu**2 * inv, 1)[:, None] - 2.0 * (mu * inv) @ Z.T + inv @ (Z**2).T
    )
    return variance * jnp.exp(log_pref[:, None] - 0.5 * quad)


def _psi2_rows(mu, S, Z, variance, lengthscales):
    """(n, m*m): the per-scan terms ``<k(z_k, x_i) k(x_i, z_l)>`` flattened over (k, l)."""
    m = Z.shape[0]
    l2 = lengthscales**2
    zbar = 0.5 * (Z[:, None, :] + Z[None, :, :]).reshape(m * m, -1)  # (m^2, q)
    zdiff2 = ((Z[:, None, :] - Z[None, :, :]) ** 2).reshape(m * m, -1)  # (m^2, q)
    c = 1.0 / (l2 + 2.0 * S)  # (n, q)
    log_pref = -0.5 * jnp.sum(jnp.log1p(2.0 * S / l2), axis=1)  # (n,)
    quad = jnp.sum(c * mu**2, 1)[:, None] - 2.0 * (c * mu) @ zbar.T + c @ (zbar**2).T
    log_z = -0.25 * jnp.sum(zdiff2 / l2, axis=1)  # (m^2,)
    return variance**2 * jnp.exp(log_pref[:, None] - quad + log_z[None, :])


def _psi2_rows_upper(mu, S, Z, variance, lengthscales, iu, ju):
    """(n, P): the per-scan terms of psi2 for the P = m (m + 1) / 2 pairs (iu[k], ju[k]), k <= l.

    psi2 is symmetric, so only its upper triangle is computed (half the work of
    :func:`_psi2_rows`)."""
    l2 = lengthscales**2
    zbar = 0.5 * (Z[iu] + Z[ju])  # (P, q)
    zdiff2 = (Z[iu] - Z[ju]) ** 2  # (P, q)
    c = 1.0 / (l2 + 2.0 * S)  # (n, q)
    log_pref = -0.5 * jnp.sum(jnp.log1p(2.0 * S / l2), axis=1)  # (n,)
    quad = jnp.sum(c * mu**2, 1)[:, None] - 2.0 * (c * mu) @ zbar.T + c @ (zbar**2).T
    log_z = -0.25 * jnp.sum(zdiff2 / l2, axis=1)  # (P,)
    return variance**2 * jnp.exp(log_pref[:, None] - quad + log_z[None, :])


def psi2(mu, S, Z, variance, lengthscales, weights=None, chunk: int | None = None):
    """``sum_i w_i <k(z, x_i) k(x_i, z)>``.

    Parameters
    ----------
    mu, S : (n, q)
    Z : (m, q)
    weights : (n, k), optional
        Per-scan weights, one column per output group (e.g. the mask of each AP for the
        missing-data bound). Without weights the result is (m, m); with them (k, m, m).
    chunk : int, optional
        Scans per chunk. Default: all scans at once when ``n * m (m + 1) / 2`` is at most
        :data:`PSI2_CHUNK_ELEMENTS`, else as many scans as fit in that many elements.
    """
    n, m = mu.shape[0], Z.shape[0]
    iu, ju = np.triu_indices(m)
    P = iu.size
    squeeze = weights is None
    W = jnp.ones((n, 1), mu.dtype) if weights is None else weights
    if chunk is None:
        chunk = n if n * P <= PSI2_CHUNK_ELEMENTS else max(1, PSI2_CHUNK_ELEMENTS // P)
    if chunk >= n:
        upper = W.T @ _psi2_rows_upper(mu, S, Z, variance, lengthscales, iu, ju)  # (k, P)
    else:
        n_chunks = -(-n // chunk)
        pad = n_chunks * chunk - n
        # Padded scans get weight zero (and harmless mean/variance values).
        mu_p = jnp.pad(mu, ((0, pad), (0, 0))).reshape(n_chunks, chunk, -1)
        S_p = jnp.pad(S, ((0, pad), (0, 0)), constant_values=1.0).reshape(n_chunks, chunk, -1)
        W_p = jnp.pad(W, ((0, pad), (0, 0))).reshape(n_chunks, chunk, -1)

        def body(acc, xs):
            mu_c, S_c, W_c = xs
            rows = _psi2_rows_upper(mu_c, S_c, Z, variance, lengthscales, iu, ju)
            return acc + W_c.T @ rows, None

        init = jnp.zeros((W.shape[1], P), mu.dtype)
        upper, _ = jax.lax.scan(jax.checkpoint(body), init, (mu_p, S_p, W_p))
    # symmetric (k, m, m) from the upper triangle
    out = jnp.zeros((upper.shape[0], m, m), mu.dtype).at[:, iu, ju].set(upper)
    out = out + jnp.swapaxes(out, 1, 2) - out * jnp.eye(m, dtype=mu.dtype)[None]
    return out[0] if squeeze else out


def psi_statistics(mu, S, Z, variance, lengthscales, weights=None):
    """(psi0, psi1, psi2) in one call; see the functions of the same names."""
    return (
        psi0(mu, S, variance, weights),
        psi1(mu, S, Z, variance, lengthscales),
        psi2(mu, S, Z, variance, lengthscales, weights),
    )
