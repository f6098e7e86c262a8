"""The likelihood of an AP not heard: preprocessing ``"censored"``.

A phone that does not hear an AP says something about where it is (far from that AP), but less
than a reading does. The two classic treatments are the ends of one scale:

* ``"uw-classic"`` fills "not heard" with -92 dBm as if it were a reading, with the readings'
  noise: far from an AP the GP is pulled to exactly -92 dBm, and a phone that hears less (the two
  IPIN 2023 models differ by ~7 dB; the weaker hears 1-3 fewer APs per scan) reads -92 where the
  other reads -85;
* ``"missing"`` leaves it out: the map loses what "not heard" says (on simulated floors, where
  "not heard" is a clean threshold, that cost 0.03-0.5 m of map error).

``"censored"`` says what "not heard" is: the reading the phone would have made fell below its
sensitivity, or the scan missed the AP. With ``y_ij = f_j(x_i) + o_ij + e``, ``e ~ N(0, sigma2)``
(``o_ij`` the walk's signal offsets, :func:`..odometry.signal_offsets`, zero without odometry):

    p(not heard_ij) = eps + (1 - eps) Phi((s_i - o_ij - f_j(x_i)) / sigma)
    p(y_ij heard)   = (1 - eps) N(y_ij | f_j(x_i) + o_ij, sigma2)

with ``s_i`` the sensitivity of scan ``i``'s phone: the weakest reading its walk reported
(:func:`sensitivities`), and ``eps`` the rate at which a scan misses an AP it would hear (learned,
the parameter ``miss_logit``, ``eps = sigmoid(miss_logit)``; without ``eps`` one AP missed by a
scan next to it would cost the map tens of nats).

**The signals' level.** Only the offsets' prior holds the part of every walk's offsets that
they share against the GP's level; with censored readings that part moves (on two simulated
walks by ~36 dB: the GP then falls far below every threshold away from its AP). Measured
instead, and worse: the offsets held at a mean of zero over the walks (simulated loops 0.79 m
against 0.54 m), and a free signal level per AP besides (IPIN 2023 median 1.65 m against
1.30 m; both against free offsets with 16 Gauss-Hermite nodes, which with 32 give 0.53 m and
1.17 m). So the offsets stay free, and new scans are read as the average training phone's
(:func:`signal_level`).

The bound: with ``q(U)`` the optimum of the heard readings (the collapsed missing-data bound,
:mod:`.bound`), the ELBO of all readings is that bound plus
``sum_{not heard} E_q[log p(not heard_ij | f)] + N_heard log(1 - eps)`` (any ``q(U)`` gives a
lower bound; this is the collapsed one's). ``f_j(x_i)`` under ``q(x_i) q(U)`` is replaced by a
Gaussian of its exact mean and variance (:func:`f_moments`; the psi statistics give both) and
the expectation of the log is a Gauss-Hermite sum (:data:`GH_NODES` nodes). Cost: one psi2 per
scan against every AP's ``Sigma_j^-1`` (``n p m^2 / 2``), the posterior q(U) (a second per-AP
factorisation besides the bound's) and ``GH_NODES`` normal CDFs (by ``erfc``) per (scan, AP),
each with its gradient: measured on IPIN25 (365 scans, 73 APs), alone on a 2-core CPU, 68-70 ms
per evaluation against 15 ms with the missing-data bound alone (107-111 ms with ``log_ndtr`` in
place of ``erfc``).

**Many APs.** That cost grows as ``n p m^2``, and no form of this bound escapes it: the
heard readings' ``q(U_j)`` has a covariance of its own per AP, and the variance of ``f_j(x_i)``
under ``q(x_i)`` has the per-(scan, AP) term ``beta_j^T psi2_i beta_j``. The forms for floors
with thousands of APs share one ``q(U)`` covariance, that of the completed matrix (every
not-heard reading a latent one with a variational q: :func:`augmented_bound`, a lower bound on
the same model), so ``E f`` costs one (n, m) by (m, p) product and the variances cancel from the
not-heard terms. :func:`local_bound` (``augmented_bound(sweeps=1, refit=False)`` with the
not-heard cells far from where their AP was heard held at a fixed q, :func:`local_cells`) does
per-cell work on the cells near the heard ones alone: at ``n p`` ~ 4e6 with 14 % heard about 27 %
of the cells, and one dense product, as the -92 dBm fill's bound
(``benchmarks/censored_many_aps.py`` times them). They are :class:`..gp.CensoredAugmented`.
"""

from __future__ import annotations

import numpy as np

from ..._jax import jax, jnp
from .bound import BoundStats, _chol_kuu, _tri, posterior_from_stats
from ..constants import LOG2PI
from .kernels import _psi2_rows_upper, psi1, psi2

__all__ = ["PARAM", "INITIAL_MISS_RATE", "GH_NODES", "AUGMENTED_SWEEPS", "FAR_DEPTH",
           "sensitivities", "miss_rate", "f_moments", "censored_loglik", "augmented_bound",
           "local_cells", "local_bound", "new_scan_censoring", "signal_level"]

#: the parameter of the miss rate, ``eps = sigmoid(miss_logit)`` (free, :data:`.parameters.PARAMS`)
PARAM = "miss_logit"

#: eps at the start of a fit
INITIAL_MISS_RATE = 0.05

#: the smallest miss rate the likelihood uses: eps + (1 - eps) Phi(z) is then never below it, so
#: Phi's underflow (z < -37) cannot reach the log (a learned eps is ~0.05-0.5)
MISS_RATE_FLOOR = 1e-12

#: the smallest variance of f used by the quadrature, in model units (signals have variance ~1)
VAR_FLOOR = 1e-12

#: Gauss-Hermite nodes of ``E[log p(not heard | f)]`` (relative error ~1e-4 where the miss
#: rate bends the integrand, measured against adaptive quadrature: 1e-3 with 16 nodes)
GH_NODES = 32

#: :func:`local_bound`: how far below its threshold, in noise standard deviations, the q of a
#: not-heard reading far from where its AP was heard is centred
FAR_DEPTH = 1.0

#: sweeps of :func:`augmented_bound`: each one moves every not-heard reading's q towards its
#: coordinate-ascent optimum (any number gives a lower bound; more is tighter and costs two
#: (n, m) by (m, p) products more)
AUGMENTED_SWEEPS = 1


def sensitivities(Y, segment) -> np.ndarray:
    """(n,) the sensitivity ``s_i`` of every scan's phone, in model signals: the weakest heard
    reading (``Y`` not NaN) of its walk (``segment``); a walk with no reading gets the weakest
    reading of all."""
    Y = np.asarray(Y, dtype=np.float64)
    segment = np.asarray(segment)
    overall = float(np.nanmin(Y)) if np.isfinite(Y).any() else 0.0
    out = np.full(Y.shape[0], overall)
    for w in np.unique(segment):
        rows = segment == w
        vals = Y[rows]
        if np.isfinite(vals).any():
            out[rows] = float(np.nanmin(vals))
    return out


def miss_rate(raw):
    """eps = sigmoid(raw): the rate at which a scan misses an AP it would hear."""
    return jax.nn.sigmoid(raw)


def f_moments(st: BoundStats, mu, S, Z, variance, lengthscales, noise, kuu_jitter):
    """(mean, var), each (n, p): the mean and variance of ``f_j(x_i)`` under ``q(x_i) q(U_j)``,
    ``q(U)`` the optimum of the heard readings' statistics ``st`` (per AP, :mod:`.bound`):
    ``E f = psi1_i beta_j``, ``E f^2 = psi0 - tr(Kuu^-1 psi2_i) + tr(Sigma_j^-1 psi2_i)
    + beta_j^T psi2_i beta_j`` (as :func:`.predictive.scan_expected_loglik`)."""
    post = posterior_from_stats(st, Z, variance, lengthscales, noise, kuu_jitter)
    m = Z.shape[0]
    mean = psi1(mu, S, Z, variance, lengthscales) @ post.beta  # (n, p)
    # E f^2 - psi0 = tr(C_j psi2_i), C_j = Sigma_j^-1 + beta_j beta_j^T - Kuu^-1: one product of
    # the psi2 rows' upper triangles (n, P) with C's (off-diagonal entries doubled) (P, p)
    Sinv = post.Sigma_inv if post.Sigma_inv.ndim == 3 else post.Sigma_inv[None]
    C = Sinv + jnp.einsum("ap,bp->pab", post.beta, post.beta) - post.Kuu_inv[None]
    iu, ju = np.triu_indices(m)
    C_upper = C[:, iu, ju] * jnp.asarray(np.where(iu == ju, 1.0, 2.0))  # (p, P)
    rows = _psi2_rows_upper(mu, S, Z, variance, lengthscales, iu, ju)  # (n, P)
    var = variance + rows @ C_upper.T - mean**2
    return mean, jnp.maximum(var, 0.0)


def censored_loglik(mean, var, threshold, heard, noise, eps):
    """``sum_{not heard} E[log(eps + (1 - eps) Phi((t_ij - f) / sigma))] + N_heard log(1 - eps)``
    with ``f ~ N(mean, var)`` (each (n, p)), ``t_ij`` = ``threshold`` (n, p), ``heard`` (n, p)
    0/1; by Gauss-Hermite quadrature."""
    x, w = np.polynomial.hermite.hermgauss(GH_NODES)
    # var >= VAR_FLOOR: sqrt's gradient is finite where f is certain
    sd = jnp.sqrt(2.0 * jnp.maximum(var, VAR_FLOOR))
    f = mean[..., None] + sd[..., None] * jnp.asarray(x)  # (n, p, K)
    # Phi(z) = erfc(-z / sqrt 2) / 2: three times cheaper than log_ndtr with its gradient, and
    # as exact here, since eps >= MISS_RATE_FLOOR keeps the log away from Phi's deep tail
    phi = 0.5 * jax.scipy.special.erfc((f - threshold[..., None]) / jnp.sqrt(2.0 * noise))
    eps = jnp.maximum(eps, MISS_RATE_FLOOR)
    logp = jnp.log(eps + (1.0 - eps) * phi)
    expected = logp @ jnp.asarray(w / np.sqrt(np.pi))  # (n, p)
    return jnp.sum((1.0 - heard) * expected) + jnp.sum(heard) * jnp.log1p(-eps)


def _two_piece(a, threshold, sigma, eps):
    """The normaliser and moments of ``q(y) ∝ N(y | a, sigma^2) (eps + (1 - eps) 1[y < t])``:
    ``(log Z, mean, var, r)`` with ``z = (t - a) / sigma``, ``Z = eps + (1 - eps) Phi(z)``,
    ``r = (1 - eps) phi(z) / Z``, ``mean = a - sigma r``, ``var = sigma^2 (1 - r z - r^2)``
    (the moments of a normal truncated above, mixed with its upper tail at weight ``eps``)."""
    z = (threshold - a) / sigma
    Phi = 0.5 * jax.scipy.special.erfc(-z / np.sqrt(2.0))
    Z = eps + (1.0 - eps) * Phi
    r = (1.0 - eps) * jnp.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi) / Z
    var = sigma**2 * (1.0 - r * z - r**2)  # >= 0; rounding can take it below where z >> 1
    return jnp.log(Z), a - sigma * r, jnp.maximum(var, 0.0), r


def _log_Z(a, threshold, sigma, eps):
    """``log Z`` of :func:`_two_piece` alone: ``log(eps + (1 - eps) Phi((t - a) / sigma))``."""
    Phi = 0.5 * jax.scipy.special.erfc((a - threshold) / (np.sqrt(2.0) * sigma))
    return jnp.log(eps + (1.0 - eps) * Phi)


def _collapsed_factors(mu, S, Z, variance, lengthscales, noise, kuu_jitter):
    """The factors of the collapsed bound that every AP shares: ``psi1`` (n, m), ``L`` =
    chol(Kuu) (m, m), ``A`` = L^-1 psi2 L^-T / noise (m, m), ``LB`` = chol(I + A) (m, m) and
    ``G`` = LB^-1 L^-1 psi1^T (m, n)."""
    m = Z.shape[0]
    p1 = psi1(mu, S, Z, variance, lengthscales)  # (n, m)
    L = _chol_kuu(Z, variance, lengthscales, kuu_jitter)
    A = _tri(L, _tri(L, psi2(mu, S, Z, variance, lengthscales)).T) / noise
    LB = jnp.linalg.cholesky(jnp.eye(m, dtype=mu.dtype) + A)
    G = _tri(LB, _tri(L, p1.T))  # (m, n)
    return p1, L, A, LB, G


def augmented_bound(Y, heard, threshold, mu, S, Z, variance, lengthscales, noise, kuu_jitter,
                    eps, sweeps: int = AUGMENTED_SWEEPS, refit: bool = True):
    """The censored readings' ELBO by data augmentation: a lower bound on the same model as
    :func:`censored_loglik` with the collapsed bound (module docstring), at the cost of the
    dense, unmasked bound (the -92 dBm fill's form) plus a few (n, m) by (m, p) products.

    Every AP a scan did not hear has a latent reading ``y*_ij = f_j(x_i) + e`` (``e ~ N(0,
    sigma2)``, offsets taken out) with ``p(not heard | y*) = eps + (1 - eps) 1[y* < t_ij]``:
    integrating ``y*`` out gives this module's ``eps + (1 - eps) Phi((t - f) / sigma)``. With a
    variational ``q(y*_ij)`` for each not-heard (scan, AP) (the augmentation of Albert & Chib
    1993 for probit and of Chib 1992 for Tobit models, used variationally with GP priors by
    Girolami & Rogers 2006, Neural Computation 18(8)), Jensen's inequality gives

        log p(Y_heard, not heard) >= E_q(y*)[ F(Y_heard, y*) ] + E_q log p(not heard | y*)
                                     + H[q(y*)] + N_heard log(1 - eps)

    where ``F`` is the collapsed bound (Titsias & Lawrence 2010) of the *completed* matrix, every
    (scan, AP) a reading: one shared psi2, no per-AP factorisation. ``F`` is quadratic in the
    readings, so with ``q`` independent over cells of mean ``ybar`` and variance ``v``,
    ``E_q F(Y) = F(Ybar) - sum v / (2 sigma2) + sum_ij v_ij g_i / (2 sigma2^2)``, with
    ``g_i = ||L_B^-1 L^-1 psi1_i^T||^2`` (``Kuu = L L^T``, ``B = I + L^-1 psi2 L^-T / sigma2 =
    L_B L_B^T``, as :func:`.bound.bound_from_stats`). The family of ``q``: given a Gaussian
    ``q(f)``, the coordinate-ascent optimum of ``q(y*_ij)`` is
    ``N(y | a_ij, sigma2) (eps + (1 - eps) 1[y < t_ij]) / Z_ij`` with ``a_ij = E f_ij``, for which
    ``E_q log p(not heard | y*) + H[q] = log Z_ij + log(2 pi sigma2) / 2 + E_q (y - a)^2 /
    (2 sigma2)`` (:func:`_two_piece` gives ``log Z``, the mean and the variance). So, per
    not-heard cell, with ``r`` of :func:`_two_piece`,

        F(Ybar) + sum_{not heard} [ log Z_ij + log(2 pi sigma2) / 2 + r_ij^2 / 2
                                    + v_ij g_i / (2 sigma2^2) ] + N_heard log(1 - eps).

    ``a`` is the mean of ``f`` under the collapsed ``q(U)`` of the completed matrix,
    ``E f = psi1 Sigma^-1 psi1^T Ybar / sigma2 = G^T G Ybar / sigma2`` (``G = L_B^-1 L^-1
    psi1^T``), found by ``sweeps`` fixed-point sweeps from the fill ``Ybar = t`` (each sweep a
    coordinate-ascent step of the uncollapsed ELBO in ``q(y*)`` followed by the optimal
    ``q(U)``: the bound does not decrease from one sweep to the next); ``a`` is a function of the
    parameters and the gradient goes through the sweeps, so the objective is one smooth lower
    bound for any ``sweeps >= 1``. The bound is looser than the per-AP one (``q(y*)`` is
    independent of ``q(f)``, where the per-AP bound integrates ``y*`` exactly), and its ``q(U)``
    is the completed matrix's, not the heard readings' alone.

    ``refit=False``: the last sweep's ``q(y*)`` is kept but ``q(U)`` is not re-optimised for it;
    it stays the collapsed optimum ``q_0(U)`` of the previous readings ``Y_0`` (the fill ``t``
    at ``sweeps = 1``). The uncollapsed ELBO at a fixed ``q_0(U)`` is quadratic in the readings
    with Hessian ``-I / sigma2`` and equals ``F(Y_0)`` at ``Y_0``, and ``q(y*)`` is its optimum
    at ``q_0(U)``, so the bound is

        F(Y_0) + sum_{not heard} [ log Z_ij + log(2 pi sigma2) / 2
                                   + (y_0,ij - a_ij)^2 / (2 sigma2) ] + N_heard log(1 - eps),

    ``a = E f`` under ``q_0(U)``: a lower bound on the same marginal likelihood, below the
    ``refit=True`` one with the same ``sweeps`` (which maximises over ``q(U)`` where this fixes
    it), and cheaper by one (m, n) by (n, p) product and by the moments of ``q(y*)`` (only
    ``log Z``: one ``erfc`` and one ``log`` per not-heard cell). Far below the threshold
    (``a_ij << t_ij``) a cell costs nothing (``log Z -> 0`` and the last term cancels the cell's
    squared error in ``F(Y_0)``); above it, ``log Z`` is the probit penalty of a not-heard AP.

    Y : (n, p) readings (anything where not heard), offsets taken out
    heard : (n, p) 0/1
    threshold : (n, p) ``t_ij``, each scan's sensitivity less its offsets
    mu, S, Z, variance, lengthscales, noise, kuu_jitter : as :func:`.bound.collapsed_bound`
    eps : the miss rate (floored at :data:`MISS_RATE_FLOOR`)
    sweeps : >= 1
    refit : re-optimise ``q(U)`` after the last sweep (above)

    Cost: psi1, one psi2 (m, m), and ``2 sweeps + 1`` (``refit``) or ``2 sweeps`` products of
    (m, n) by (n, p) and (n, m) by (m, p); one ``erfc`` and ``log`` per (scan, AP), and an
    ``exp`` per (scan, AP) and sweep but the last without ``refit``.
    """
    if sweeps < 1:
        raise ValueError("augmented_bound needs sweeps >= 1")
    n, p = Y.shape
    m = Z.shape[0]
    heard = jnp.asarray(heard, dtype=Y.dtype)
    eps = jnp.maximum(eps, MISS_RATE_FLOOR)
    sigma = jnp.sqrt(noise)
    p1, L, A, LB, G = _collapsed_factors(mu, S, Z, variance, lengthscales, noise, kuu_jitter)
    is_heard = heard > 0
    Yh = jnp.where(is_heard, Y, 0.0)
    Ybar = jnp.where(is_heard, Yh, threshold)
    c = (G @ Ybar) / noise  # (m, p): L_B^-1 L^-1 psi1^T Ybar / sigma2
    for s in range(sweeps):
        a = G.T @ c  # E f under the completed matrix's q(U)
        if s == sweeps - 1 and not refit:
            break
        logZ, mean, var, r = _two_piece(a, threshold, sigma, eps)
        Ybar = jnp.where(is_heard, Yh, mean)
        c = (G @ Ybar) / noise
    N = n * p
    F = (-0.5 * N * (LOG2PI + jnp.log(noise)) - 0.5 * jnp.sum(Ybar**2) / noise
         - 0.5 * variance * N / noise + 0.5 * jnp.sum(c**2)
         - p * jnp.sum(jnp.log(jnp.diag(LB))) + 0.5 * p * jnp.trace(A))
    if refit:
        g = jnp.sum(G**2, axis=0)  # (n,)
        cell = (logZ + 0.5 * (LOG2PI + jnp.log(noise)) + 0.5 * r**2
                + var * g[:, None] / (2.0 * noise**2))
    else:
        cell = (_log_Z(a, threshold, sigma, eps) + 0.5 * (LOG2PI + jnp.log(noise))
                + (Ybar - a) ** 2 / (2.0 * noise))
    return F + jnp.sum(jnp.where(is_heard, 0.0, cell)) + jnp.sum(heard) * jnp.log1p(-eps)


def _cells_value(a, t, w, sigma, eps):
    """``sum w (log Z + z^2 / 2)``, ``z = (t - a) / sigma``, ``Z = eps + (1 - eps) Phi(z)``."""
    z = (t - a) / sigma
    return jnp.sum(w * (jnp.log(eps + (1.0 - eps) * 0.5 * jax.scipy.special.erfc(
        -z / np.sqrt(2.0))) + 0.5 * z**2))


@jax.custom_vjp
def _cells_sum(a, t, w, sigma, eps):
    """:func:`_cells_value`, its gradient by hand: one pass over the cells gives the value and
    ``d/dz = (1 - eps) phi(z) / Z + z``, kept for the backward pass (``t`` may be broadcast
    along the last axis, ``w`` is data: no gradient)."""
    return _cells_value(a, t, w, sigma, eps)


def _cells_sum_fwd(a, t, w, sigma, eps):
    z = (t - a) / sigma
    Phi = 0.5 * jax.scipy.special.erfc(-z / np.sqrt(2.0))
    Zc = eps + (1.0 - eps) * Phi
    value = jnp.sum(w * (jnp.log(Zc) + 0.5 * z**2))
    dz = w * ((1.0 - eps) * jnp.exp(-0.5 * z**2) / np.sqrt(2.0 * np.pi) / Zc + z)
    d_eps = jnp.sum(w * (1.0 - Phi) / Zc)
    d_sigma = -jnp.sum(dz * z) / sigma
    return value, (dz / sigma, d_sigma, d_eps, t.shape, w)


def _cells_sum_bwd(res, g):
    da_neg, d_sigma, d_eps, t_shape, w = res
    dt = g * da_neg
    if t_shape != da_neg.shape:
        axes = tuple(k for k, (a, b) in enumerate(zip(t_shape, da_neg.shape)) if a != b)
        dt = jnp.sum(dt, axis=axes, keepdims=True)
    return -g * da_neg, dt, jnp.zeros_like(w), g * d_sigma, g * d_eps


_cells_sum.defvjp(_cells_sum_fwd, _cells_sum_bwd)


def local_cells(heard, block: int | None = None) -> dict:
    """The near and far not-heard cells of :func:`local_bound` from a concrete ``heard`` (n, p)
    0/1, made once per data set (a pytree of arrays, an argument of the jitted objective):
    ``scan_blocks``, ``ap_blocks`` (per bucket, as :func:`.bound.mask_blocks` with ``block``
    scans per block: each block's scans, padded with n, and the APs heard in it, padded with p),
    ``near`` (per bucket (b, s, K) 0/1: the block's not-heard cells, 0 on the padding),
    ``kind`` (n, p) int8 (0 heard, 1 near, 2 far: not heard and outside its scan's block) and
    the counts ``n_heard``, ``n_far``."""
    from .bound import mask_blocks

    H = np.asarray(heard, dtype=np.float64) != 0
    n, p = H.shape
    blocks = mask_blocks(H, block)
    nh = np.pad(~H, ((0, 1), (0, 1))).astype(np.float64)
    inside = np.zeros((n + 1, p + 1), dtype=bool)
    near = []
    for sb, ab in zip(blocks.scan_blocks, blocks.ap_blocks):
        idx = (np.asarray(sb)[:, :, None], np.asarray(ab)[:, None, :])
        inside[idx] = True
        near.append(jnp.asarray(nh[idx]))
    kind = np.where(H, 0, np.where(inside[:n, :p], 1, 2)).astype(np.int8)
    return {"scan_blocks": blocks.scan_blocks, "ap_blocks": blocks.ap_blocks,
            "near": tuple(near), "kind": jnp.asarray(kind),
            "n_heard": jnp.asarray(float(H.sum())), "n_far": jnp.asarray(float((kind == 2).sum()))}


def local_bound(Y, threshold, mu, S, Z, variance, lengthscales, noise, kuu_jitter, eps, cells,
                depth: float = FAR_DEPTH):
    """:func:`augmented_bound` with ``sweeps=1, refit=False``, each not-heard reading's
    ``q(y*)`` adapted only near where its AP was heard: a lower bound on the same marginal
    likelihood whose per-(scan, AP) work beyond the dense bound's is on the near cells alone.

    ``cells`` (:func:`local_cells`) cuts the scans into blocks of consecutive scans, each with
    the APs heard in it. A not-heard cell inside its scan's block (the AP heard by a scan close
    by) is *near*: its ``q(y*)`` is :func:`augmented_bound`'s, ``N(y | a_ij, sigma2) (eps +
    (1 - eps) 1[y < t_ij]) / Z_ij`` with ``a = E f`` under ``q_0(U)``. Every other not-heard
    cell is *far*: its ``q(y*)`` is the same two-piece density centred ``depth`` noise standard
    deviations below its threshold, ``b_ij = t_ij - depth sigma``, whatever the map says there
    (any ``q(y*)`` gives a lower bound). ``q_0(U)`` is the collapsed optimum of ``Y_0``: the
    heard readings, ``t_ij`` at near cells and the far ``q``'s mean ``t_ij - sigma (depth + r)``
    at far ones (``r`` of :func:`_two_piece` at ``z = depth``). With ``F`` the collapsed bound of
    the completed matrix,

        F(Y_0) + sum_{near} [ log Z_ij + log(2 pi sigma2) / 2 + (t_ij - a_ij)^2 / (2 sigma2) ]
               + N_far [ log Z(depth) + log(2 pi sigma2) / 2 + r^2 / 2 ] + N_heard log(1 - eps),

    ``Z(depth) = eps + (1 - eps) Phi(depth)``: a far cell is a reading of ``F(Y_0)`` at its
    ``q``'s mean plus a constant (its ``q``'s variance cancels: the uncollapsed ELBO at a fixed
    ``q_0(U)`` has Hessian ``-I / sigma2`` in the readings). Where every not-heard cell is near
    this is :func:`augmented_bound` (``sweeps=1, refit=False``). Far cells pull the map towards
    ``t - sigma (depth + r)``, as the -92 dBm fill pulls it to -92 dBm; near ones only below ``t``.

    Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, eps : as :func:`augmented_bound`
    threshold : (n,) each scan's threshold, shared by its APs, or (n, p)
    cells : :func:`local_cells` of the heard readings' mask (n, p)
    depth : the far cells' ``(t - b) / sigma`` (:data:`FAR_DEPTH`)

    Cost: the dense bound of ``Y_0`` (psi1, one psi2, one (m, n) by (n, p) product) plus, on
    the blocks' cells, ``E f`` (an (s, m) by (m, K) product per block) and one ``erfc`` and one
    ``log`` per cell.
    """
    n, p = Y.shape
    m = Z.shape[0]
    eps = jnp.maximum(eps, MISS_RATE_FLOOR)
    sigma = jnp.sqrt(noise)
    p1, L, A, LB, G = _collapsed_factors(mu, S, Z, variance, lengthscales, noise, kuu_jitter)
    per_scan = threshold.ndim == 1
    t_full = threshold[:, None] if per_scan else threshold
    kind = cells["kind"]
    logZ_far, _, _, r_far = _two_piece(-depth * sigma, 0.0, sigma, eps)
    Y0 = jnp.where(kind == 0, Y, jnp.where(kind == 2, t_full - sigma * (depth + r_far), t_full))
    c = (G @ Y0) / noise  # (m, p)
    N = n * p
    F = (-0.5 * N * (LOG2PI + jnp.log(noise)) - 0.5 * jnp.sum(Y0**2) / noise
         - 0.5 * variance * N / noise + 0.5 * jnp.sum(c**2)
         - p * jnp.sum(jnp.log(jnp.diag(LB))) + 0.5 * p * jnp.trace(A))
    Gp = jnp.concatenate([G, jnp.zeros((m, 1), G.dtype)], axis=1).T  # (n + 1, m)
    cp = jnp.concatenate([c, jnp.zeros((m, 1), c.dtype)], axis=1).T  # (p + 1, m)
    tp = jnp.pad(threshold, (0, 1)) if per_scan else jnp.pad(threshold, ((0, 1), (0, 1)))
    near_sum, n_near = 0.0, 0.0
    for sb, ab, w in zip(cells["scan_blocks"], cells["ap_blocks"], cells["near"]):
        a = jnp.einsum("bsm,bkm->bsk", Gp[sb], cp[ab])  # E f of the block's cells
        t = tp[sb][:, :, None] if per_scan else tp[sb[:, :, None], ab[:, None, :]]
        near_sum = near_sum + _cells_sum(a, t, w, sigma, eps)  # log Z + (t - a)^2 / (2 sigma2)
        n_near = n_near + jnp.sum(w)
    half_log = 0.5 * (LOG2PI + jnp.log(noise))
    return (F + near_sum + n_near * half_log
            + cells["n_far"] * (logZ_far + half_log + 0.5 * r_far**2)
            + cells["n_heard"] * jnp.log1p(-eps))


def new_scan_censoring(model, Y, segment):
    """What test-time inference needs to censor the APs new scans did not hear, for a model
    fitted with preprocessing "censored": ``{"threshold": (k, p), "eps": ()}`` (each new walk's
    own sensitivity, :func:`sensitivities`, and the learned miss rate); None for other models.
    A short new walk's weakest reading overstates its phone's sensitivity, which only makes its
    "not heard" count for less."""
    raw = getattr(model, "params_", {}).get(PARAM)
    if raw is None or model.preprocessing_.method != "censored":
        return None
    Y = np.asarray(Y, dtype=np.float64)
    s = sensitivities(Y, segment)[:, None] - signal_level(model)
    return {"threshold": jnp.asarray(np.broadcast_to(s, Y.shape)),
            "eps": miss_rate(jnp.asarray(raw))}


def signal_level(model) -> np.ndarray | float:
    """(p,) what a new phone's readings are less, for a model fitted with preprocessing
    "censored": the mean over the training walks of their signal offsets
    (:attr:`~..dglvm.DGLVM.signal_offset_`; 0.0 for other models). A new walk is taken to be
    like the average training phone, and its own offsets (with odometry) are relative to that.
    Censored readings need it: the offsets of every walk move together with the GP's level
    (nothing but their prior holds that common part), and with censored readings they do move,
    lifting every threshold (on two simulated walks by ~2.4 model units, 36 dB), so a new scan
    read without them was placed 12 m off."""
    offset = getattr(model, "signal_offset_", None)
    if offset is None or model.preprocessing_.method != "censored":
        return 0.0
    return np.asarray(offset, dtype=np.float64).mean(axis=0)
