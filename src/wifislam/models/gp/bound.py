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

Cost of the masked bound (``benchmarks/many_aps.py`` measures it): the per-AP psi2 stack
``M^T psi2_rows`` is ``n p m^2 / 2`` multiply-adds as one dense product. When only a few APs are
heard per scan (a mall: ~200 of 2,000), pass the mask as :class:`MaskBlocks` (made once from the
concrete mask by :func:`mask_blocks`; a concrete mask array is converted here): scans with similar
heard sets are grouped into blocks and each block only touches the APs it heard
(:func:`.kernels.masked_psi_blocked`, the same sums in another order). That loop also accumulates
``psi1^T Y``, the counts and ``||y_j||^2`` per AP from the block's gathered readings, so no
(n, p) array is formed or multiplied densely. Per AP, psi2_j is whitened by ``L`` (two (p m, m)
products) and ``log|B_j|`` and ``c_j`` come from one ``jax.lax.map`` loop (a Cholesky and a
triangular solve per AP, plus a triangular inverse under ``jax.grad``; see :mod:`..batched` for
why a loop) with a hand-written gradient (:func:`_logdet_quad`). Factoring ``Kuu + psi2_j /
sigma2`` directly instead (no whitening, about half the per-AP work) was measured ~1e-9 relative
off the whitened value at cond(Kuu) ~ 2e7, so it is not used.

**Sufficient statistics.** The bound depends on the data and q(X) only through sums over scans
(:class:`BoundStats`: ``psi1^T y_j``, psi2, ``||y_j||^2`` and the counts, per AP under a mask):
:func:`collapsed_bound` is :func:`bound_from_stats` of :func:`bound_stats`, and
:func:`sparse_posterior` is :func:`posterior_from_stats` of the same. Because the statistics add,
:func:`streaming_stats` covers any number of scans in chunks (the device holds one chunk): the
stochastic fit (:mod:`..fit.svi`) evaluates its fitted model and its posterior that way.

``kuu_jitter`` is added to the diagonal of Kuu (absolute; the estimators pass their ``jitter``
setting times the kernel variance, see :class:`..dglvm.DGLVM`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._jax import jax, jnp
from .. import batched
from ..constants import LOG2PI, PREDICTIVE_VAR_FLOOR
from .kernels import psi1 as _psi1, psi2 as _psi2
from .kernels import masked_psi_blocked as _masked_psi_blocked, _symmetric_from_upper
from .kernels import rbf_ard

__all__ = ["collapsed_bound", "BoundStats", "bound_stats", "bound_from_stats", "streaming_stats",
           "MaskBlocks", "mask_blocks", "mask_for_fit", "SparsePosterior", "sparse_posterior",
           "posterior_from_stats", "predict_f", "MASK_BLOCK_SCANS"]

#: scans per block of :func:`mask_blocks` (measured by ``benchmarks/many_aps.py``)
MASK_BLOCK_SCANS = 32


@dataclasses.dataclass(frozen=True)
class MaskBlocks:
    """An observed mask (n, p) with its block structure (:func:`mask_blocks`), accepted as the
    ``mask`` of :func:`collapsed_bound` and :func:`sparse_posterior`. A JAX pytree of arrays, so
    it can be a (traced) argument of a jitted function; the block sizes are its shapes, hence
    static (one compilation per data set)."""

    mask: jnp.ndarray  # (n, p) 0/1
    scan_blocks: tuple  # per bucket: (b, c) int scan indices, padded with n
    ap_blocks: tuple  # per bucket: (b, K) int AP indices heard in the block, padded with p


jax.tree_util.register_dataclass(
    MaskBlocks, data_fields=["mask", "scan_blocks", "ap_blocks"], meta_fields=[])


def mask_blocks(mask, block: int | None = None, buckets: int = 4) -> MaskBlocks:
    """:class:`MaskBlocks` of a concrete mask (n, p).

    The scans are cut, in their given order, into blocks of ``block`` consecutive scans (default
    :data:`MASK_BLOCK_SCANS`): consecutive scans of a walk are neighbours, so they hear similar
    APs (measured on simulated mall floors, 200 of 2,000 APs per scan: blocks of 32 consecutive
    scans hear ~550 APs in all, and ordering the scans by their heard sets, k-d tree or greedy,
    gained <10 % on average but made the largest blocks worse). Smaller blocks are denser (8
    scans: 60 % of a block's (scan, AP) pairs heard, 16: 47 %, 32: 36 %, 48: 30 %) but their
    products are smaller and each block adds its result into the (p, m (m + 1) / 2) accumulator:
    measured at m = 50 (2 shared cores), blocks of 8 took 1.6x and of 16 1.3x the time of blocks
    of 32, and 48 was no faster than 32. Grouping APs instead (Hilbert order of a spectral
    embedding of the APs' co-occurrence, every scan that heard one of a group's APs) was sparser
    still (8 APs: 37 %). Each block keeps the APs heard in
    it; the blocks are sorted by that count into ``buckets`` groups, each padded to its largest
    count, so that a few large blocks do not pad all the others. The bound's value does not depend
    on the blocks (the same sum in another order, equal to rounding)."""
    M = np.asarray(mask, dtype=np.float64)
    n, p = M.shape
    block = MASK_BLOCK_SCANS if block is None else max(1, int(block))
    heard = M != 0
    starts = np.arange(0, n, block)
    cols = [np.flatnonzero(heard[s:s + block].any(axis=0)) for s in starts]
    sizes = np.array([x.size for x in cols])
    order = np.argsort(sizes, kind="stable")
    scan_b, ap_b = [], []
    for part in np.array_split(order, min(max(1, buckets), order.size)):
        K = max(1, int(sizes[part].max()))
        scans = np.full((part.size, block), n, dtype=np.int32)
        aps = np.full((part.size, K), p, dtype=np.int32)
        for r, b in enumerate(part):
            idx = np.arange(starts[b], min(n, starts[b] + block))
            scans[r, :idx.size] = idx
            aps[r, :cols[b].size] = cols[b]
        scan_b.append(jnp.asarray(scans))
        ap_b.append(jnp.asarray(aps))
    return MaskBlocks(jnp.asarray(M), tuple(scan_b), tuple(ap_b))


#: :func:`mask_for_fit` uses the blocks from this many scans on, when their padded area is at most
#: :data:`BLOCKS_MAX_AREA` of the dense n x p: measured (value and gradient, 2 shared cores) on the
#: UW robot data with ``nan-floor`` (n = 394, p = 30: every block hears every AP) the blocks took
#: 1.3x the dense time, on ILC F4 (n = 416, p = 1958, 244 APs per scan) 0.98-1.04x, on a simulated
#: mall floor (n = 5000, p = 2000, 200 APs per scan, padded area 36 %) about half of it
BLOCKS_MIN_SCANS = 2000
BLOCKS_MAX_AREA = 0.5


def mask_for_fit(mask):
    """The mask a fit passes to :func:`collapsed_bound` (as an argument of its jitted objective):
    a :class:`MaskBlocks` where blocks pay (:data:`BLOCKS_MIN_SCANS`, :data:`BLOCKS_MAX_AREA`),
    else the dense 0/1 array (n, p)."""
    M = np.asarray(mask, dtype=np.float64)
    n, p = M.shape
    if n >= BLOCKS_MIN_SCANS:
        blocks = mask_blocks(M)
        area = sum(int(s.shape[0]) * int(s.shape[1]) * int(a.shape[1])
                   for s, a in zip(blocks.scan_blocks, blocks.ap_blocks))
        if area <= BLOCKS_MAX_AREA * n * p:
            return blocks
    return jnp.asarray(M)


def _as_mask(mask):
    """(M, blocks or None): a MaskBlocks as it is; a concrete array made into one; a traced array
    (its structure unknown while tracing) as a dense mask."""
    if isinstance(mask, MaskBlocks):
        return mask.mask, mask
    if isinstance(mask, jax.core.Tracer):
        return mask, None
    blocks = mask_blocks(np.asarray(mask))
    return blocks.mask, blocks


def _chol_and_inverse(B):
    """Lower Cholesky factors and their inverses of a stack (k, m, m), one loop over the stack."""
    eye = jnp.eye(B.shape[-1], dtype=B.dtype)

    def one(Bk):
        Lk = jnp.linalg.cholesky(Bk)
        return Lk, jax.scipy.linalg.solve_triangular(Lk, eye, lower=True)

    return jax.lax.map(one, B)


def _chol_solve_one(B, r):
    """Cholesky factor of one SPD ``B`` (m, m) and ``L^-1 r``."""
    LB = jnp.linalg.cholesky(B)
    return LB, jax.scipy.linalg.solve_triangular(LB, r, lower=True)


@jax.custom_vjp
def _logdet_quad(B, r):
    """``(log|B_k|, r_k^T B_k^-1 r_k)`` (each (k,)) for SPD ``B`` (k, m, m) and ``r`` (k, m), by
    Cholesky, one matrix at a time (``jax.lax.map``, see :mod:`..batched`). Value only: a Cholesky
    factor and one triangular solve per matrix. Gradient by hand: ``d log|B| = B^-1``,
    ``d r^T B^-1 r = -a a^T`` (``dB``) and ``2 a`` (``dr``) with ``a = B^-1 r``: no
    differentiation through the loop."""
    LB, v = jax.lax.map(lambda x: _chol_solve_one(*x), (B, r))
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(LB, axis1=1, axis2=2)), axis=1)
    return logdet, jnp.sum(v**2, axis=1)


def _logdet_quad_fwd(B, r):
    LB, LBinv = _chol_and_inverse(B)
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(LB, axis1=1, axis2=2)), axis=1)
    v = jnp.einsum("kab,kb->ka", LBinv, r)  # L_B^-1 r
    a = jnp.einsum("kba,kb->ka", LBinv, v)  # B^-1 r
    return (logdet, jnp.sum(v**2, axis=1)), (LBinv, a)


def _logdet_quad_bwd(res, g):
    LBinv, a = res
    g_ld, g_q = g
    Binv = jnp.swapaxes(LBinv, 1, 2) @ LBinv
    dB = g_ld[:, None, None] * Binv - g_q[:, None, None] * (a[:, :, None] * a[:, None, :])
    return dB, 2.0 * g_q[:, None] * a


_logdet_quad.defvjp(_logdet_quad_fwd, _logdet_quad_bwd)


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


def _batched_whiten_sym(L, P):
    """L^-1 P_k L^-T for every symmetric P_k in P (k, m, m): ``L^-1`` once (a triangular solve of
    the identity), then two (k m, m) by (m, m) products (``T_k = P_k L^-T``;
    ``T_k^T L^-T = L^-1 P_k L^-T`` as P_k is symmetric). Faster than :func:`_batched_whiten`
    (matrix products instead of triangular solves, also in the gradient); measured equal to it to
    ~1e-13 relative at cond(Kuu) ~ 1e6."""
    k, m, _ = P.shape
    LinvT = _tri(L, jnp.eye(m, dtype=P.dtype)).T
    T = (P.reshape(k * m, m) @ LinvT).reshape(k, m, m)
    return (jnp.swapaxes(T, 1, 2).reshape(k * m, m) @ LinvT).reshape(k, m, m)


@dataclasses.dataclass(frozen=True)
class BoundStats:
    """The sufficient statistics of the collapsed bound over a set of scans, given q(X): every
    field is a sum over the scans, so the statistics of two sets add (:meth:`__add__`), which is
    how :func:`streaming_stats` covers any n in chunks.

    ``t`` (p, m): ``psi1^T y_j`` per AP (observed readings only); ``p2`` (m, m): ``sum_i psi2_i``
    when every reading is observed, else (p, m, m): ``sum_{i observed in j} psi2_i`` per AP;
    ``yy`` (p,): ``||y_j||^2``; ``n_j`` (p,): the observed readings per AP. (``psi0 = sigma_f^2``
    per reading for the RBF kernel, so its sum is ``variance * n_j``.)"""

    t: jnp.ndarray
    p2: jnp.ndarray
    yy: jnp.ndarray
    n_j: jnp.ndarray

    def __add__(self, other: "BoundStats") -> "BoundStats":
        return BoundStats(self.t + other.t, self.p2 + other.p2, self.yy + other.yy,
                          self.n_j + other.n_j)


jax.tree_util.register_dataclass(BoundStats, data_fields=["t", "p2", "yy", "n_j"], meta_fields=[])


def bound_stats(Y, mu, S, Z, variance, lengthscales, mask=None) -> BoundStats:
    """:class:`BoundStats` of the scans given (shapes as :func:`collapsed_bound`)."""
    n, p = Y.shape
    m = Z.shape[0]
    if mask is None:
        p1 = _psi1(mu, S, Z, variance, lengthscales)  # (n, m)
        return BoundStats((p1.T @ Y).T, _psi2(mu, S, Z, variance, lengthscales),
                          jnp.sum(Y**2, axis=0), jnp.full(p, float(n), dtype=Y.dtype))
    M, blocks = _as_mask(mask)
    M = M.astype(Y.dtype)
    if blocks is None:
        p1 = _psi1(mu, S, Z, variance, lengthscales)
        Ym = jnp.where(M > 0, Y, 0.0)
        return BoundStats((p1.T @ Ym).T, _psi2(mu, S, Z, variance, lengthscales, weights=M),
                          jnp.sum(Ym**2, axis=0), jnp.sum(M, axis=0))
    upper, t, n_j, yy = _masked_psi_blocked(mu, S, Z, variance, lengthscales, M,
                                            blocks.scan_blocks, blocks.ap_blocks, Y=Y)
    return BoundStats(t, _symmetric_from_upper(upper, m), yy, n_j)


def bound_from_stats(st: BoundStats, Z, variance, lengthscales, noise, kuu_jitter):
    """``sum_j F_j`` (DGLVM paper eqs. 21-26) from its statistics (module docstring): with
    ``A_j = L^-1 psi2_j L^-T / sigma2``, ``B_j = I + A_j`` and ``c_j = L_Bj^-1 L^-1 t_j / sigma2``,

        sum_j [ -n_j/2 log(2 pi sigma2) - 1/2 log|B_j| - ||y_j||^2 / (2 sigma2) + ||c_j||^2 / 2
                - n_j sigma_f^2 / (2 sigma2) + tr(A_j) / 2 ],

    one ``B`` for every AP when ``st.p2`` is shared (m, m)."""
    m = Z.shape[0]
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    eye = jnp.eye(m, dtype=st.t.dtype)
    N = jnp.sum(st.n_j)
    common = (-0.5 * N * (LOG2PI + jnp.log(noise)) - 0.5 * jnp.sum(st.yy) / noise
              - 0.5 * variance * N / noise)
    if st.p2.ndim == 2:
        p = st.t.shape[0]
        A = _tri(L, _tri(L, st.p2).T) / noise
        LB = jnp.linalg.cholesky(eye + A)
        c = _tri(LB, _tri(L, st.t.T)) / noise  # (m, p)
        return (common - p * jnp.sum(jnp.log(jnp.diag(LB))) + 0.5 * jnp.sum(c**2)
                + 0.5 * p * jnp.trace(A))
    # Whitened by Kuu = L L^T before the per-AP Cholesky factors (B_j = I + A_j has eigenvalues
    # >= 1): factoring Kuu + psi2_j / sigma2 directly instead, and subtracting log|Kuu|, was
    # measured ~1e-9 relative off on a mall floor (cond(Kuu) ~ 2e7), ~1e3 times the rounding of
    # this form.
    A = _batched_whiten_sym(L, st.p2) / noise  # (p, m, m)
    rhs = _tri(L, st.t.T).T  # (p, m): L^-1 psi1^T y_j
    logdet_B, quad = _logdet_quad(eye[None] + A, rhs)  # (p,), (p,): ||c_j||^2 = quad_j / noise^2
    return (common - 0.5 * jnp.sum(logdet_B) + 0.5 * jnp.sum(quad) / noise**2
            + 0.5 * jnp.trace(jnp.sum(A, axis=0)))


def collapsed_bound(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None):
    """The data term ``sum_j F_j`` of the collapsed bound (DGLVM paper eqs. 21-26), without the KL:
    :func:`bound_from_stats` of :func:`bound_stats`.

    Parameters
    ----------
    Y : (n, p) signals (missing entries may hold anything when ``mask`` is given)
    mu, S : (n, q) variational means and variances of q(X)
    Z : (m, q) inducing inputs
    variance, lengthscales, noise : kernel signal variance, (q,) length scales, noise variance
    kuu_jitter : float, added to the diagonal of Kuu
    mask : (n, p) of 0/1, optional; 1 where ``Y`` is observed. Or a :class:`MaskBlocks`
        (:func:`mask_blocks`), which makes the per-AP psi2 cheaper for sparse masks; a concrete
        (not traced) array is made into one here, a traced one is used densely.
    """
    return bound_from_stats(bound_stats(Y, mu, S, Z, variance, lengthscales, mask), Z, variance,
                            lengthscales, noise, kuu_jitter)


_bound_stats_jit = jax.jit(bound_stats)


@jax.jit
def _dense_chunk_stats(Y, w, mu, S, Z, variance, lengthscales) -> BoundStats:
    """:func:`bound_stats` without a mask of a chunk whose rows have weights ``w`` (c,) (0 for
    padding rows, which then count nowhere)."""
    p1 = _psi1(mu, S, Z, variance, lengthscales) * w[:, None]
    p2 = _psi2(mu, S, Z, variance, lengthscales, weights=w[:, None])[0]
    return BoundStats((p1.T @ Y).T, p2, jnp.sum((w[:, None] * Y) ** 2, axis=0),
                      jnp.full(Y.shape[1], jnp.sum(w)))


def streaming_stats(Y, mu, S, Z, variance, lengthscales, mask=None, chunk: int = 2048,
                    offset=None, heard=None) -> BoundStats:
    """:func:`bound_stats` over all n scans in chunks of ``chunk`` rows (the last padded with
    rows that count nowhere, so one compilation serves every chunk): the device holds
    O(chunk (m + p) + p m^2) whatever n is; ``Y``, ``mu``, ``S`` may be host (numpy) arrays, NaN in
    ``Y`` where ``mask`` is 0. ``offset`` (n, p) (or (n,): one per scan) with ``heard`` (n, p):
    the signals are ``Y - offset * heard`` (the odometry's signal offsets of each scan's walk,
    :func:`..odometry.signal_offsets`), formed chunk by chunk.
    Under a mask each chunk's per-AP psi2 is the dense product (``chunk p m^2``)."""
    n, p = Y.shape
    chunk = max(1, min(int(chunk), n))
    total = None
    for start in range(0, n, chunk):
        sl = slice(start, min(start + chunk, n))
        k = sl.stop - sl.start
        pad = chunk - k

        def part(a, fill=0.0):
            a = np.asarray(a[sl], dtype=np.float64)
            return np.pad(a, ((0, pad), (0, 0)), constant_values=fill) if pad else a
        y = part(Y)
        M = None if mask is None else part(mask)
        if M is not None:
            y = np.where(M > 0, y, 0.0)
        if offset is not None and heard is not None:
            o = np.asarray(offset, dtype=np.float64)
            y = y - part(o[:, None] if o.ndim == 1 else o) * part(heard)
        args = (jnp.asarray(part(mu)), jnp.asarray(part(S, 1.0)), jnp.asarray(Z), variance,
                lengthscales)
        if M is None:
            w = jnp.asarray(np.r_[np.ones(k), np.zeros(pad)])
            st = _dense_chunk_stats(jnp.asarray(y), w, *args)
        else:
            st = _bound_stats_jit(jnp.asarray(y), *args, jnp.asarray(M))
        total = st if total is None else total + st
    return total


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



def signal_stats(Y, mu, S, Z, variance, lengthscales, offset=None, heard=None) -> BoundStats:
    """:func:`streaming_stats` of signals ``Y`` (n, p) with NaN where not heard (the mask is
    theirs; none where every reading is there): no (n, p) array on the device."""
    missing = np.isnan(Y)
    mask = ~missing if missing.any() else None
    return streaming_stats(Y, np.asarray(mu), np.asarray(S), Z, variance, lengthscales, mask,
                           offset=offset, heard=heard)

def posterior_from_stats(st: BoundStats, Z, variance, lengthscales, noise, kuu_jitter):
    """:class:`SparsePosterior` from the statistics of the training q(X) (Cholesky throughout):
    ``Sigma_j = Kuu + psi2_j / sigma2 = L (I + A_j) L^T``, ``beta_j = Sigma_j^-1 t_j / sigma2``."""
    m = Z.shape[0]
    eye = jnp.eye(m, dtype=st.t.dtype)
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    Linv = _tri(L, eye)
    shared = st.p2.ndim == 2
    p2 = st.p2[None] if shared else st.p2
    # Sigma = L (I + A) L^T  =>  Sigma^-1 = L^-T (I + A)^-1 L^-1
    A = _batched_whiten(L, p2) / noise
    _, LBinv = _chol_and_inverse(eye[None] + A)
    LBinv_Linv = LBinv @ Linv
    Sigma_inv = jnp.swapaxes(LBinv_Linv, 1, 2) @ LBinv_Linv  # (k, m, m)
    rhs = st.t.T / noise  # (m, p)
    if shared:
        beta = Sigma_inv[0] @ rhs
        Sigma_inv = Sigma_inv[0]
    else:
        beta = jnp.einsum("pab,bp->ap", Sigma_inv, rhs)
    return SparsePosterior(Z, variance, lengthscales, noise, beta, Linv.T @ Linv, Sigma_inv)


def sparse_posterior(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask=None):
    """Compute :class:`SparsePosterior` from the training q(X): :func:`posterior_from_stats` of
    :func:`bound_stats` (shapes as :func:`collapsed_bound`)."""
    return posterior_from_stats(bound_stats(Y, mu, S, Z, variance, lengthscales, mask), Z,
                                variance, lengthscales, noise, kuu_jitter)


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
