"""The RBF-ARD kernel (DGLVM paper eq. 3) and its psi statistics under a diagonal Gaussian q(X)
(DGLVM paper eq. 17).

Notation (shapes in brackets): ``n`` scans, ``m`` inducing points, ``q`` latent dimensions.

* ``k(x, x') = variance * exp(-0.5 * sum_d (x_d - x'_d)^2 / lengthscales_d^2)``; the DGLVM paper's
  ARD weights are ``alpha_d = 1 / lengthscales_d^2``.
* ``q(x_i) = N(mu_i, diag(S_i))``.
* ``psi0 = sum_i <k(x_i, x_i)>``, ``psi1[i, k] = <k(x_i, z_k)>``,
  ``psi2 = sum_i <k(z, x_i) k(x_i, z)>`` (Titsias & Lawrence 2010 eqs. 14-15; DGLVM paper
  eq. 26).

psi2 is never formed as an (n, m, m) array: the per-scan terms are weighted and summed in chunks of
scans (``chunk`` rows at a time), so memory is ``chunk * m^2`` whatever ``n`` is, and only its upper
triangle is computed (it is symmetric). psi1 and psi2 both have the form
``exp(a_i + b_k - sum_d w_id (mu_id - z_kd)^2)``; expanding the square turns the whole exponent into
one matrix product of (n, 2q + 2) by (2q + 2, k) (:func:`_exp_weighted_sqdist`) instead of an
(n, k, q) tensor, and its gradient into two.
"""

from __future__ import annotations

import numpy as np

from ..._jax import jax, jnp

__all__ = ["rbf_ard", "psi0", "psi1", "psi2", "psi2_blocked", "masked_psi_blocked",
           "psi_statistics",
           "PSI2_CHUNK_ELEMENTS"]

#: psi2 sums its per-scan terms in (equal) chunks of at most this many (scan, pair) elements
#: (2^21 float64 = 16 MiB per chunk; measured faster than one pass at n = 4000, m >= 50, and no
#: slower below)
PSI2_CHUNK_ELEMENTS = 2**21


def rbf_ard(X1, X2, variance, lengthscales):
    """Kernel matrix (n1, n2) between X1 (n1, q) and X2 (n2, q) (DGLVM paper eq. 3)."""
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


def _exp_weighted_sqdist(a, b, w, mu, z):
    """(n, k): ``exp(a_i + b_k - sum_d w_id (mu_id - z_kd)^2)`` from one matrix product.

    a : (n,), b : (k,), w : (n, q) positive weights, mu : (n, q), z : (k, q).
    """
    ones_n, ones_k = jnp.ones_like(a)[:, None], jnp.ones_like(b)[:, None]
    A = jnp.concatenate([(a - jnp.sum(w * mu**2, 1))[:, None], ones_n, 2.0 * w * mu, -w], axis=1)
    B = jnp.concatenate([ones_k, b[:, None], z, z**2], axis=1)
    return jnp.exp(A @ B.T)


def psi1(mu, S, Z, variance, lengthscales):
    """(n, m): ``<k(x_i, z_k)>_{q(x_i)}``
    ``= variance prod_d (1 + S_id / l_d^2)^-1/2 exp(-0.5 (mu_id - z_kd)^2 / (l_d^2 + S_id))``."""
    l2 = lengthscales**2
    log_pref = jnp.log(variance) - 0.5 * jnp.sum(jnp.log1p(S / l2), axis=1)  # (n,)
    return _exp_weighted_sqdist(log_pref, jnp.zeros(Z.shape[0], Z.dtype), 0.5 / (l2 + S), mu, Z)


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

    ``variance^2 prod_d (1 + 2 S_id / l_d^2)^-1/2 exp(-(z_kd - z_ld)^2 / (4 l_d^2)
    - (mu_id - zbar_d)^2 / (l_d^2 + 2 S_id))`` with ``zbar = (z_k + z_l) / 2``. psi2 is symmetric,
    so only its upper triangle is computed (half the work of :func:`_psi2_rows`)."""
    l2 = lengthscales**2
    zbar = 0.5 * (Z[iu] + Z[ju])  # (P, q)
    log_pref = 2.0 * jnp.log(variance) - 0.5 * jnp.sum(jnp.log1p(2.0 * S / l2), axis=1)  # (n,)
    log_z = -0.25 * jnp.sum((Z[iu] - Z[ju]) ** 2 / l2, axis=1)  # (P,)
    return _exp_weighted_sqdist(log_pref, log_z, 1.0 / (l2 + 2.0 * S), mu, zbar)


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
        :data:`PSI2_CHUNK_ELEMENTS`, else the fewest equal chunks that fit in that many elements.
    """
    n, m = mu.shape[0], Z.shape[0]
    iu, ju = np.triu_indices(m)
    P = iu.size
    squeeze = weights is None
    W = jnp.ones((n, 1), mu.dtype) if weights is None else weights
    if chunk is None:
        n_chunks = max(1, -(-n * P // PSI2_CHUNK_ELEMENTS))
        chunk = -(-n // n_chunks)  # equal chunks: padding stays below one scan per chunk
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
    out = _symmetric_from_upper(upper, m)
    return out[0] if squeeze else out


def _symmetric_from_upper(upper, m):
    """(k, m, m) symmetric matrices from their upper triangles (k, m (m + 1) / 2), in the order of
    ``np.triu_indices(m)``: one gather (its gradient is one scatter-add)."""
    iu, ju = np.triu_indices(m)
    pos = np.empty((m, m), dtype=np.int32)
    pos[iu, ju] = np.arange(iu.size)
    pos[ju, iu] = pos[iu, ju]
    return upper[:, pos]


def masked_psi_blocked(mu, S, Z, variance, lengthscales, weights, scan_blocks, ap_blocks, Y=None):
    """The per-column statistics of a sparse 0/1 ``weights`` (n, k), summing only the (scan block,
    column) pairs that can be non-zero.

    Returns ``(upper, psi1_y, counts, y2)``:

    * ``upper`` (k, m (m + 1) / 2): the upper triangles (``np.triu_indices(m)`` order) of
      ``psi2(mu, S, Z, variance, lengthscales, weights)``;
    * ``psi1_y`` (k, m): ``(psi1^T (weights * Y))^T``, ``None`` without ``Y``;
    * ``counts`` (k,): ``weights`` summed over scans; ``y2`` (k,): ``weights * Y^2`` summed over
      scans (``None`` without ``Y``).

    scan_blocks : sequence of (b, c) int arrays, the scans of each block (every scan in exactly one
        block; padding entries hold ``n`` or more, read as a scan of weight zero)
    ap_blocks : sequence of (b, K) int arrays (one per array of ``scan_blocks``; K may differ), for
        each block the columns of ``weights`` non-zero in some scan of it (padding entries hold
        ``k`` or more, dropped)

    Each block computes the psi2 terms of its ``c`` scans (their upper triangles) and adds
    ``W[block, cols]^T @ rows`` (one (K, c) by (c, m (m + 1) / 2) product) to the rows ``cols`` of
    the result, and likewise ``(W Y)[block, cols]^T @ psi1[block]``; a column outside a block's
    ``cols`` must be zero on its scans (it would be ignored). Cost ``sum_blocks K c m^2 / 2``
    instead of ``n k m^2 / 2``, and no (n, k) array is formed (the weights and readings of a block
    are gathered). Under ``jax.grad`` the loop body is rematerialised (``jax.checkpoint``): the
    backward pass recomputes each block's psi terms instead of storing them.
    """
    m = Z.shape[0]
    k = weights.shape[1]
    iu, ju = np.triu_indices(m)
    with_y = Y is not None
    mu, S, weights = jnp.asarray(mu), jnp.asarray(S), jnp.asarray(weights)
    Y = jnp.asarray(Y) if with_y else None

    def body(carry, xs):
        scans, cols = xs
        mu_b = mu.at[scans].get(mode="fill", fill_value=0.0)
        S_b = S.at[scans].get(mode="fill", fill_value=1.0)
        Wb = weights.at[scans[:, None], cols[None, :]].get(mode="fill", fill_value=0.0)  # (c, K)
        rows = _psi2_rows_upper(mu_b, S_b, Z, variance, lengthscales, iu, ju)  # (c, P)
        tn = (((0,), (0,)), ((), ()))  # contract the scans: Wb^T @ rows
        acc, cnt = carry[0], carry[1]
        acc = acc.at[cols].add(jax.lax.dot_general(Wb, rows, tn), mode="drop")
        cnt = cnt.at[cols].add(jnp.sum(Wb, axis=0), mode="drop")
        if not with_y:
            return (acc, cnt), None
        Yb = Y.at[scans[:, None], cols[None, :]].get(mode="fill", fill_value=0.0)
        Yb = jnp.where(Wb != 0, Wb * Yb, 0.0)  # missing readings may hold anything (NaN)
        p1 = psi1(mu_b, S_b, Z, variance, lengthscales)  # (c, m)
        acc1 = carry[2].at[cols].add(jax.lax.dot_general(Yb, p1, tn), mode="drop")
        y2 = carry[3].at[cols].add(jnp.sum(Yb * Yb, axis=0), mode="drop")
        return (acc, cnt, acc1, y2), None

    dt = mu.dtype
    carry = (jnp.zeros((k, iu.size), dt), jnp.zeros((k,), dt))
    if with_y:
        carry = carry + (jnp.zeros((k, m), dt), jnp.zeros((k,), dt))
    for scans, cols in zip(scan_blocks, ap_blocks):
        carry, _ = jax.lax.scan(jax.checkpoint(body), carry, (jnp.asarray(scans), jnp.asarray(cols)))
    if with_y:
        return carry[0], carry[2], carry[1], carry[3]
    return carry[0], None, carry[1], None


def psi2_blocked(mu, S, Z, variance, lengthscales, weights, scan_blocks, ap_blocks):
    """``psi2(mu, S, Z, variance, lengthscales, weights)`` (k, m, m) for sparse ``weights``, summing
    only the (scan block, AP) pairs that can be non-zero (:func:`masked_psi_blocked`, whose
    ``scan_blocks`` and ``ap_blocks`` these are; :func:`wifislam.models.gp.bound.mask_blocks` makes
    them for a mask with locality: an AP is heard in one part of the floor, the scans of a block
    are close to each other, so a block touches a fraction of the APs)."""
    upper = masked_psi_blocked(mu, S, Z, variance, lengthscales, weights, scan_blocks,
                               ap_blocks)[0]
    return _symmetric_from_upper(upper, Z.shape[0])


def psi_statistics(mu, S, Z, variance, lengthscales, weights=None):
    """(psi0, psi1, psi2) in one call; see the functions of the same names."""
    return (
        psi0(mu, S, variance, weights),
        psi1(mu, S, Z, variance, lengthscales),
        psi2(mu, S, Z, variance, lengthscales, weights),
    )
