"""Stochastic variational fitting of the Bayesian GPLVM / DGLVM: minibatches of scans, memory
independent of n.

The collapsed bound (:mod:`..gp.bound`) eliminates q(U) optimally, which couples every scan: each
L-BFGS step touches all n of them. Keeping q(U) explicit (Hensman, Fusi & Lawrence 2013,
"Gaussian processes for big data", eqs. 3-4, applied to the Bayesian GPLVM's psi statistics of
Titsias & Lawrence 2010) makes the bound a sum over scans, which a minibatch estimates without
bias:

    L = sum_{i, j observed} E_{q(x_i)} E_{q(u_j)} E_{p(f | u_j)} log N(y_ij | f_j(x_i), sigma2)
        - sum_j KL(q(u_j) || p(u_j))  -  KL(q(X) || p(X))  [+ lambda log det R - gamma M - P]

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

**Minibatches** (:func:`epoch_batches`) are contiguous stretches of the scans in array order (walks
are contiguous there), ``stretch`` scans long, cut at a random offset each epoch, shuffled, and
grouped ``batch_size / stretch`` to a batch, every batch exactly ``batch_size`` scans (the last
filled with random stretches again), seeded by (seed, epoch). Per batch:

* the data term is scaled by ``n / batch_size``; KL(q(U)) and the prior of the odometry's per-walk
  parameters enter once per step (they are global);
* the dynamics prior (the OU chain, :func:`..gp.priors.kl_dynamics`) and the odometry prior
  (:func:`..odometry.kl_odometry`) are evaluated on the batch's stretches, scaled by ``n / batch``.
  **Approximation:** each stretch is a chain of its own, so the transitions across stretch
  boundaries are dropped. For the OU prior, a stretch's first scan then has the stationary N(0, I)
  marginal, which is the exact marginal prior of the stretch (Markov chain); for the odometry
  random walk, a stretch's first scan gets the walk-start prior N(0, START_SD^2 I) (broad: 100 m).
  About one transition in ``stretch`` is lost per epoch, at a different place every epoch;
* the motion prior (:func:`..gp.priors.motion_penalty`) is the batch's penalty (its mean step length
  from the batch), scaled by ``n / batch``;
* the diversity term is the block estimate of log det R (:func:`..gp.diversity.log_det_R_blocks`)
  on the batch, in blocks of at most 256 of its scans (each block a few contiguous stretches, so
  neighbouring scans repel each other more than under the random blocks of the full-batch fit),
  scaled by ``n / batch``;
* the WiFi loop closures (odometry) count where one of their ends is in the batch, the other end
  held at its current mean, scaled by ``n / batch`` (:class:`..gp.MinibatchClosures`).

These per-batch forms are the terms' own (:meth:`..gp.Objective.for_minibatch`): the batch loss
evaluates the model's :class:`..gp.Objective` with the data term replaced by the expected
log-likelihood under the explicit q(U). The censored likelihood has no such form
(:class:`..gp.Censored`: a :class:`~wifislam.errors.WifiSlamError` says so).

**Optimiser.** Adam (optax's ``scale_by_adam``) on the global model parameters (inducing inputs,
kernel and noise variances, length scales, time scales, the odometry's walk parameters); the local
q(x_i) (means and variances, O(n q) in memory) are updated only when their scan is in the batch,
by a lazy Adam with per-scan moments and step counts (a scan's moments do not decay while it is
not in a batch); q(U) by natural-gradient steps (:func:`_natural_step`, step
:data:`NATURAL_STEP`), started at the optimal q(U) of the initial q(X) (one streaming pass,
:func:`streaming_qu`). Learning rates: :data:`LEARNING_RATE` (global),
:data:`LOCAL_LEARNING_RATE` (local variances) and ``LOCAL_LEARNING_RATE * latent_scale`` (local
means; latent_scale is the spread of the initial means: 1 after PCA, metres with odometry), all
constant for the first half of the epochs, then cosine-decayed to a tenth. As in the full-batch
fit, the noise variance can be held for the first ``warm_epochs`` epochs. Back constraints (an n x
n feature matrix) are not supported.

**Robustness.** A step whose loss or gradient is not finite (a failed Cholesky) changes nothing
(every update is selected away inside the step); every jitter is then multiplied by 10 and the
batch tried again, at most ``max_jitter_raises`` times in all (as :func:`.lbfgs.minimize`),
after which the fit stops at the last parameters reached by finite steps: a returned result
never holds NaN.

:func:`fit_svi` returns a :class:`.records.FitResult` (the objective history has one estimate per
epoch: the mean of that epoch's per-batch estimates of the full objective) and reports a
:class:`.records.FitProgress` after every epoch, whose parameters include the optimiser's state
(keys ``svi/...``), so a resumed fit continues exactly where it stopped.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable

import numpy as np
import optax
from threadpoolctl import threadpool_limits

from ..._jax import jax, jnp
from ...errors import FitError
from ...walks.odometry import START_SD
from .. import odometry
from ..constants import LOG2PI
from .records import FitProgress, FitResult
from ..gp.objective import Objective
from ..gp.parameters import unpack
from ..gp.penalties import MINIBATCH_BLOCK
from ..gp.bound import bound_stats, streaming_stats
from ..gp.kernels import psi1 as _psi1, psi2 as _psi2, rbf_ard

__all__ = ["expected_loglik", "kl_qu", "uncollapsed_bound", "optimal_qu", "streaming_qu",
           "qu_from_chol", "chol_to_raw", "epoch_batches", "batch_links", "SviConfig", "fit_svi",
           "LEARNING_RATE", "LOCAL_LEARNING_RATE", "NATURAL_STEP", "STRETCH", "DEFAULT_BATCH_SIZE", "AUTO_SVI_MIN_SCANS",
           "DIVERSITY_BLOCK"]

#: Adam step size of the global parameters (the local means: times the latent scale)
LEARNING_RATE = 0.01
#: scans per contiguous stretch of a minibatch
STRETCH = 32
#: scans per minibatch
DEFAULT_BATCH_SIZE = 512
#: ``solver="auto"`` uses SVI from this many training scans on: the smallest size where it was
#: measured to win with the defaults. One simulated 60 x 40 m floor (300 APs, walks of 0.8 m/s,
#: ``benchmarks/scale.py``'s), q = 2, seed 0, 2 shared cores, map ATE (m) L-BFGS (400 iterations)
#: against SVI:
#:
#: * DGLVM, recommended preset, WiFi only (kernel metric, similarity): n = 1000: 4.41 (39 s)
#:   against 8.18 (200 epochs); n = 2000: 10.04 (64 s) against 7.18 (400 epochs, the default
#:   max_iter, 33 s); n = 4000: 12.43 (111 s) against 7.38 (200 epochs, 82 s). L-BFGS's maps
#:   from 2000 scans on have one long length scale (5 and 20-34 m): they fold.
#: * DGLVM + odometry (short walks with a simulated IMU, rigid ATE): 931 scans: 2.51 against 2.92;
#:   1833: 2.01 (65 s) against 1.76 (400 epochs, 53 s); 3627: 1.71 (165 s) against 1.32 (200
#:   epochs, 149 s).
#: * Bayesian GPLVM with dynamics, m = 100: n = 1000: 3.85 against 8.03; 2000: 14.99 against 7.37;
#:   4000: 15.82 against 7.55.
#:
#: Other walks on the same floor (trace seed 1; odometry walks seed 2), defaults: DGLVM n = 1000:
#: 12.54 (folded) against 10.34; n = 2000: 13.53 against 9.88; odometry, 1815 scans: 1.94 against
#: 1.40. So from 2000 scans SVI won on both seeds, at 1000 on one of two: 2000 is the conservative
#: choice. One floor; on a 213-scan lap (UW-like) SVI's map was worse (5.0 m against 3.6 m).
#: Rerun: ``benchmarks/scale.py --part crossover``.
AUTO_SVI_MIN_SCANS = 2000
#: the largest block of the diversity estimate within a batch (:class:`..gp.Diversity`)
DIVERSITY_BLOCK = MINIBATCH_BLOCK
_ADAM_B1, _ADAM_B2, _ADAM_EPS = 0.9, 0.999, 1e-8
#: Adam step size of the local q(x_i) (the means: times the latent scale); larger than the
#: global one because each scan's q(x_i) is updated once per epoch only
LOCAL_LEARNING_RATE = 0.05
#: natural-gradient step size of q(U) (decayed with the learning rate)
NATURAL_STEP = 0.1
_LOCAL_KEYS = ("mu", "S")


# ----------------------------------------------------------------------------- q(U)


def _chol_kuu(Z, variance, lengthscales, kuu_jitter):
    """Lower Cholesky factor of ``Kuu + kuu_jitter I`` (as :mod:`..gp.bound` uses)."""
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
    :func:`..gp.bound.collapsed_bound` and equals it at the optimal q(U) without a mask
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
    (see :func:`_optimal_from_stats`), from :func:`..gp.bound.bound_stats`. Shapes as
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
    (:func:`..gp.bound.streaming_stats`): memory O(chunk (m + p) + p m^2) whatever n is (Y, mu, S may
    be numpy arrays; NaN in Y where ``mask`` is 0 are ignored). ``offset`` (n, p) or (n,) with
    ``heard`` (n, p): the signals are ``Y - offset * heard`` (the odometry's signal offsets,
    :func:`..odometry.offset_signals`), formed chunk by chunk."""
    st = streaming_stats(Y, mu, S, Z, variance, lengthscales, mask, chunk, offset, heard)
    L = _chol_kuu(jnp.asarray(Z), variance, lengthscales, kuu_jitter)
    if mask is None:
        return _optimal_from_stats(L, noise, st.t.T, st.p2)
    # sum_i n_i psi2_i = sum_j sum_{i observed in j} psi2_i
    return _optimal_from_stats(L, noise, st.t.T, st.p2, jnp.sum(st.p2, axis=0), Y.shape[1])


# ----------------------------------------------------------------------------- minibatches


def epoch_batches(n: int, batch_size: int, stretch: int, seed: int, epoch: int) -> np.ndarray:
    """The minibatches of one epoch: an (n_steps, batch_size) int array of scan indices.

    The scans (in array order: each walk contiguous, in time order) are cut into stretches of
    ``stretch`` scans at a random offset (the cover wraps round from the last scan to the first,
    so every scan is in exactly one stretch, a few near the wrap in two), the stretches shuffled
    and grouped into batches of ``batch_size // stretch``; the last batch is filled with randomly
    chosen stretches. Seeded by ``(seed, epoch)``: the same epoch has the same batches.
    """
    rng = np.random.default_rng([int(seed), int(epoch), 0x5B1])
    b = int(batch_size)
    if b >= n:
        return np.arange(n)[None, :]
    stretch = max(1, min(int(stretch), b))
    per = b // stretch
    n_str = -(-n // stretch)
    start = int(rng.integers(stretch))
    starts = (start + stretch * np.arange(n_str)) % n
    starts = starts[rng.permutation(n_str)]
    n_steps = -(-n_str // per)
    fill = n_steps * per - n_str
    if fill:
        starts = np.concatenate([starts, starts[rng.choice(n_str, fill, replace=fill > n_str)]])
    idx = (starts[:, None] + np.arange(stretch)[None, :]) % n  # (n_steps * per, stretch)
    idx = idx.reshape(n_steps, per * stretch)
    if per * stretch < b:  # batch_size not a multiple of stretch: top up with random scans
        extra = rng.integers(n, size=(n_steps, b - per * stretch))
        idx = np.concatenate([idx, extra], axis=1)
    return idx


def batch_links(idx, segment):
    """(b,) bool: scan ``idx[k]`` directly follows ``idx[k-1]`` in the same walk (the batch's
    chains break everywhere else)."""
    prev = jnp.concatenate([idx[:1] - 2, idx[:-1]])
    seg = segment[idx]
    seg_prev = jnp.concatenate([seg[:1] - 1, seg[:-1]])
    return (idx == prev + 1) & (seg == seg_prev)


def _batch_times_segment(idx, times, segment):
    """Times and segment ids of a batch for the chain priors: one chain per run of linked scans
    (:func:`batch_links`), times continuous along each (a break has dt = 0)."""
    link = batch_links(idx, segment)
    t = times[idx]
    dt = jnp.where(link, t - jnp.concatenate([t[:1], t[:-1]]), 0.0)
    return jnp.cumsum(dt), jnp.cumsum(~link), link


def _batch_odometry(arrays, idx, link):
    """The odometry arrays of :func:`..odometry.odometry_arrays` restricted to a batch: a scan
    whose predecessor is not just before it in the batch starts a chain (the walk-start prior)."""
    cont = link & (arrays["step"][idx] > 0) & (arrays["prev"][idx] == jnp.concatenate(
        [idx[:1] - 1, idx[:-1]]))
    b = idx.shape[0]
    out = {"d": arrays["d"][idx], "walk": arrays["walk"][idx], "tau": arrays["tau"][idx],
           "v": jnp.where(cont, arrays["v"][idx], START_SD**2),
           "prev": jnp.where(cont, jnp.arange(b) - 1, 0), "step": cont.astype(jnp.float64)}
    if "anchor_index" in arrays:  # the anchors whose scan is in the batch, at their batch row
        hit = idx[:, None] == arrays["anchor_index"][None, :]  # (b, k)
        out["anchor_index"] = jnp.argmax(hit, axis=0)
        out["anchor_xy"] = arrays["anchor_xy"]
        out["anchor_weight"] = jnp.any(hit, axis=0).astype(jnp.float64)
    return out


# ----------------------------------------------------------------------------- the batch loss


def _batch_data(idx, batch, data, mu_all):
    """The arrays the terms of the objective read on batch ``idx``: ``times``, ``segment``
    (one chain per run of linked scans, :func:`_batch_times_segment`), ``index`` (b,) and
    ``mu_all`` (n, q) every scan's current mean (the other ends of the WiFi closures,
    :class:`..gp.MinibatchClosures`) and, where the fit has them, the odometry's arrays
    restricted to the batch (:func:`_batch_odometry`) with the batch's ``heard`` rows."""
    times, seg, link = _batch_times_segment(idx, data["times"], data["segment"])
    out = {"times": times, "segment": seg, "index": idx, "mu_all": mu_all}
    if "odometry" in data:
        arrays = _batch_odometry(data["odometry"], idx, link)
        if "heard" in batch:
            arrays["heard"] = batch["heard"]
        out["odometry"] = arrays
    return out


def _batch_objective(glob, loc, qa, Sv, idx, batch, data, objective, s, masked, mu_all):
    """Estimate of the full objective from the batch ``idx`` (module docstring): ``(loss,
    objective)``, loss = -objective / (n p).

    glob : global raw model parameters; loc : raw ``mu``, ``S`` rows of the batch (b, q);
    qa (m, p), Sv (m, m) : q(U) (whitened means, shared covariance); batch : the batch's rows of
    the (n, p) arrays, gathered on the host (:func:`_host_batch`: ``Y``, ``mask``, ``heard``);
    data : the O(n) arrays (times, segment, odometry); objective : the
    :class:`..gp.Objective` for a minibatch (:meth:`..gp.Objective.for_minibatch`): its latent
    prior and penalties are evaluated on the batch (:meth:`..gp.Objective.prior_value`), its
    likelihood's data term as the expected log-likelihood under q(U), scaled by n / b; s :
    traced scalars (fix_noise, n, jm); masked : static. The data term is returned for the
    natural-gradient step of q(U); mu_all : (n, q) every scan's mean (no gradient).
    """
    P = unpack({**glob, **loc}, None, s["fix_noise"])
    objective = objective.scaled_jitter(s["jm"])
    n, b = s["n"], idx.shape[0]
    bdata = _batch_data(idx, batch, data, jax.lax.stop_gradient(mu_all))
    Y = batch["Y"]
    if objective.likelihood.walk_offsets:
        Y = odometry.offset_signals(Y, bdata["odometry"], P)
    r = n / b
    ell = r * _expected_loglik_cov(Y, P["mu"], P["S"], P["Z"], P["variance"], P["lengthscales"],
                                   P["noise"], objective.likelihood.jitter * P["variance"], qa,
                                   Sv, batch["mask"] if masked else None)
    m_, n_out = qa.shape
    # KL(q(U)) held out of the gradient: the gradient with respect to (qa, Sv) is then that of
    # the data term, which the natural-gradient step needs (and nothing else depends on q(U))
    qa0, Sv0 = jax.lax.stop_gradient(qa), jax.lax.stop_gradient(Sv)
    logdet_Sv = 2.0 * jnp.sum(jnp.log(jnp.diag(jnp.linalg.cholesky(Sv0))))
    klu = 0.5 * (n_out * jnp.trace(Sv0) + jnp.sum(qa0**2) - n_out * m_ - n_out * logdet_Sv)
    obj = ell - klu + objective.prior_value(objective.prior_terms(P, bdata), r)
    return -obj / (n * qa.shape[1]), obj


def _expected_loglik_cov(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, qa, Sv, mask):
    """:func:`expected_loglik` with q(U)'s shared covariance given as S_v itself (m, m)."""
    return expected_loglik(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, qa, None,
                           mask, Sv=Sv)


def _lazy_adam(x, m, v, c, g, lr):
    """One Adam step on the rows of a batch (x, m, v: (b, q); c: (b,) the rows' step counts
    after this step)."""
    m = _ADAM_B1 * m + (1.0 - _ADAM_B1) * g
    v = _ADAM_B2 * v + (1.0 - _ADAM_B2) * g**2
    mh = m / (1.0 - _ADAM_B1 ** c[:, None])
    vh = v / (1.0 - _ADAM_B2 ** c[:, None])
    return x - lr * mh / (jnp.sqrt(vh) + _ADAM_EPS), m, v


_ADAM = optax.scale_by_adam(b1=_ADAM_B1, b2=_ADAM_B2, eps=_ADAM_EPS)


def _natural_step(qa, prec, g_a, g_S, rho):
    """Natural-gradient step of q(U) (Hensman, Fusi & Lawrence 2013 sec. 3.1; the shared
    covariance as p tied copies) from the gradients of the batch's data term with respect to the
    means (m, p) and to S_v (m, m).

    With ``Lhat = I - 2 g_S / p`` (the batch's precision estimate) the natural parameters move
    by ``rho`` towards their batch optimum: ``Lambda <- (1 - rho) Lambda + rho Lhat``,
    ``Lambda a <- (1 - rho) Lambda a + rho (g_a + (Lhat - I) a)``. Without a mask this is
    Hensman et al.'s update (``rho = 1`` on the full batch gives the optimal q(U)); with one its
    fixed point is still every AP's optimal mean (the gradient is zero there), and the shared
    precision that of :func:`_optimal_from_stats`.
    """
    m, n_out = qa.shape
    eye = jnp.eye(m, dtype=qa.dtype)
    g_S = 0.5 * (g_S + g_S.T)
    Lhat = eye - 2.0 * g_S / n_out
    theta1 = (1.0 - rho) * (prec @ qa) + rho * (g_a + (Lhat - eye) @ qa)
    prec_new = (1.0 - rho) * prec + rho * Lhat
    Lc = jnp.linalg.cholesky(prec_new)
    return jax.scipy.linalg.cho_solve((Lc, True), theta1), prec_new


def _prec_to_cov(prec):
    m = prec.shape[0]
    Lc = jnp.linalg.cholesky(prec)
    Li = _tri(Lc, jnp.eye(m, dtype=prec.dtype))
    return Li.T @ Li


def _step(state, idx, batch, data, objective, s, lr, lr_local, rho, masked):
    """One SVI step on batch ``idx``: (new state, objective estimate, finite). Adam on the
    global parameters, lazy Adam on the batch's q(x_i), a natural-gradient step on q(U)."""
    loc = {k: state[k][idx] for k in _LOCAL_KEYS}
    Sv = _prec_to_cov(state["qu_prec"])
    (_, obj), (g_glob, g_loc, g_a, g_S) = jax.value_and_grad(
        _batch_objective, argnums=(0, 1, 2, 3), has_aux=True)(
            state["glob"], loc, state["qu_mean"], Sv, idx, batch, data, objective, s, masked,
            state["mu"])
    to_nats = -s["n"] * state["qu_mean"].shape[1]  # d objective = -(n p) d loss
    qa, prec = _natural_step(state["qu_mean"], state["qu_prec"], to_nats * g_a, to_nats * g_S,
                             rho)
    finite = jnp.isfinite(obj) & jnp.all(jnp.isfinite(qa)) & jnp.all(jnp.isfinite(prec))
    for leaf in jax.tree_util.tree_leaves((g_glob, g_loc)):
        finite = finite & jnp.all(jnp.isfinite(leaf))
    keep = lambda a, b: jnp.where(finite, a, b)  # noqa: E731  (a non-finite step changes nothing)
    upd, opt = _ADAM.update(g_glob, state["opt"])
    glob = jax.tree_util.tree_map(lambda p, u: p - lr * u, state["glob"], upd)
    c_old = state["count"][idx]
    c = c_old + 1.0
    new = dict(state, glob=jax.tree_util.tree_map(keep, glob, state["glob"]),
               opt=jax.tree_util.tree_map(keep, opt, state["opt"]), qu_mean=keep(qa, state["qu_mean"]),
               qu_prec=keep(prec, state["qu_prec"]), count=state["count"].at[idx].set(keep(c, c_old)))
    for k in _LOCAL_KEYS:  # only the batch's rows are written (in place: the state is donated)
        rate = lr_local[1] if k == "mu" else lr_local[0]
        m_old, v_old = state["m_" + k][idx], state["v_" + k][idx]
        x, m, v = _lazy_adam(loc[k], m_old, v_old, c, g_loc[k], rate)
        new[k] = state[k].at[idx].set(keep(x, loc[k]))
        new["m_" + k] = state["m_" + k].at[idx].set(keep(m, m_old))
        new["v_" + k] = state["v_" + k].at[idx].set(keep(v, v_old))
    return new, obj, finite


#: the state is donated: the batch's rows are written in place (without donation every step
#: copied the O(n q) local arrays, which made an epoch O(n^2 / batch))
_step_jit = jax.jit(_step, static_argnames=("masked",), donate_argnums=(0,))


# ----------------------------------------------------------------------------- the driver


@dataclasses.dataclass(frozen=True)
class SviConfig:
    """Settings of :func:`fit_svi`: the optimiser and the batches (the model is the
    :class:`..gp.Objective` given beside)."""

    batch_size: int = DEFAULT_BATCH_SIZE
    stretch: int = STRETCH
    learning_rate: float = LEARNING_RATE
    local_learning_rate: float = LOCAL_LEARNING_RATE
    natural_step: float = NATURAL_STEP
    latent_scale: float = 1.0
    warm_epochs: int = 0
    max_jitter_raises: int = 4


def _progress_params(state, jm, model_keys):
    """The checkpoint parameters: the model's (as the full-batch fit's) and ``svi/...``."""
    out = {k: np.asarray(v) for k, v in state["glob"].items()}
    out.update({k: np.asarray(state[k]) for k in _LOCAL_KEYS})
    out = {k: out[k] for k in model_keys if k in out}
    for k in ("qu_mean", "qu_prec", "count", "m_mu", "v_mu", "m_S", "v_S"):
        out["svi/" + k] = np.asarray(state[k])
    for i, leaf in enumerate(jax.tree_util.tree_leaves(state["opt"])):
        out[f"svi/opt/{i}"] = np.asarray(leaf)
    out["svi/jitter"] = np.asarray(float(jm))
    return out


def _initial_state(params0, host, data, objective, n, masked):
    """The optimiser state at the start, or continued from ``svi/...`` entries of params0."""
    # copies: the state's buffers are donated to the steps, the caller's arrays must survive
    params0 = {k: jnp.array(v, dtype=jnp.float64, copy=True) for k, v in params0.items()}
    glob = {k: v for k, v in params0.items()
            if k not in _LOCAL_KEYS and not k.startswith("svi/")}
    jm = float(params0["svi/jitter"]) if "svi/jitter" in params0 else 1.0
    state = {"glob": glob, "mu": params0["mu"], "S": params0["S"]}
    if "svi/qu_mean" in params0:
        state["qu_mean"], state["qu_prec"] = params0["svi/qu_mean"], params0["svi/qu_prec"]
    else:  # the optimal q(U) for the starting q(X), in one streaming pass
        P = unpack({**glob, "mu": params0["mu"], "S": params0["S"]}, None, False)
        offset = None
        lik = objective.likelihood
        if lik.walk_offsets and "heard" in host and "odo_offset" in P:
            offset = np.asarray(odometry.signal_offsets(P))[np.asarray(data["odometry"]["walk"])]
        qm, qc = streaming_qu(host["Y"], P["mu"], P["S"], P["Z"], P["variance"],
                              P["lengthscales"], P["noise"], lik.jitter * jm * P["variance"],
                              host["mask"] if masked else None, offset=offset,
                              heard=host.get("heard"))
        Ci = _tri(qc, jnp.eye(qc.shape[0], dtype=qc.dtype))
        state["qu_mean"], state["qu_prec"] = qm, Ci.T @ Ci
    opt = _ADAM.init(glob)
    if "svi/opt/0" in params0:
        leaves, treedef = jax.tree_util.tree_flatten(opt)
        opt = jax.tree_util.tree_unflatten(
            treedef, [params0[f"svi/opt/{i}"].astype(np.asarray(leaf).dtype)
                      for i, leaf in enumerate(leaves)])
    state["opt"] = opt
    for k in ("m_mu", "v_mu", "m_S", "v_S"):  # separate buffers (the state is donated)
        state[k] = params0.get("svi/" + k, jnp.zeros_like(params0["mu"]))
    state["count"] = params0.get("svi/count", jnp.zeros(n))
    return state, jm


def _learning_rate(cfg, epoch, max_epochs):
    """Constant for the first half of the epochs, then a cosine decay to a tenth."""
    half = 0.5 * max_epochs
    if epoch < half or max_epochs <= 1:
        f = 1.0
    else:
        f = 0.1 + 0.45 * (1.0 + math.cos(math.pi * (epoch - half) / max(half, 1.0)))
    return cfg.learning_rate * f


def fit_svi(*args, **kwargs) -> FitResult:
    """:func:`_fit_svi` (documented there) with BLAS held to one thread: jaxlib's CPU triangular
    solves call the BLAS (``dtrsm``), and with OpenBLAS's own threads on a busy 2-core machine
    one m = 50 solve took 20 ms instead of 0.2 ms (as :func:`.lbfgs.minimize` does)."""
    with threadpool_limits(1, "blas"):
        return _fit_svi(*args, **kwargs)


_HOST_KEYS = ("Y", "mask", "heard")


def _host_and_device(data: dict) -> tuple[dict, dict]:
    """Split a fit's data: the (n, p) arrays (``Y``, ``mask``, the odometry's ``heard``) stay in
    host memory as they are (no copy of a numpy array) and only each batch's rows go to the
    device (:func:`_host_batch`); the O(n) arrays (times, segment, odometry) go to the device.
    NaN in ``Y`` marks a missing reading when no ``mask`` is given (the mask is then derived, as
    a bool array: 1/8 of Y)."""
    Y = np.asarray(data["Y"])
    host = {"Y": Y}
    if "mask" in data:
        host["mask"] = np.asarray(data["mask"])
    elif np.isnan(Y).any():
        host["mask"] = ~np.isnan(Y)
    device = {k: (v if k == "odometry" else jnp.asarray(v)) for k, v in data.items()
              if k not in _HOST_KEYS}
    if "odometry" in data:
        odo = dict(data["odometry"])
        heard = data.get("heard", odo.pop("heard", None))
        if heard is not None:
            host["heard"] = np.asarray(heard)
        device["odometry"] = odo
    elif "heard" in data:
        raise FitError("data has 'heard' (the readings a walk's signal offset applies to) "
                       "but no 'odometry'")
    return host, device


def _host_batch(host: dict, idx: np.ndarray, masked: bool) -> dict:
    """The batch's rows of the host arrays as device arrays: ``Y`` (b, p) with 0 where not
    observed, ``mask`` (b, p) 0/1 (``masked`` only), ``heard`` (b, p) 0/1 (with odometry)."""
    Y = host["Y"][idx]
    out = {}
    if masked:
        M = host["mask"][idx]
        out["mask"] = jnp.asarray(M, dtype=jnp.float64)
        Y = np.where(M > 0, Y, 0.0)
    out["Y"] = jnp.asarray(Y, dtype=jnp.float64)
    if "heard" in host:
        out["heard"] = jnp.asarray(host["heard"][idx], dtype=jnp.float64)
    return out


def _fit_svi(
    params0: dict,
    data: dict,
    objective: Objective,
    cfg: SviConfig,
    *,
    max_epochs: int,
    seed: int = 0,
    time_budget: float | None = None,
    callback: Callable[[int, float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    checkpoint: Callable[[FitProgress], None] | None = None,
    resume: FitProgress | None = None,
) -> FitResult:
    """Stochastic variational fit (module docstring) from the unconstrained ``params0`` (the
    full-batch fit's parameter dict: ``mu``, ``S``, ``Z``, ``variance``, ``lengthscales``,
    ``noise``, optionally ``timescale`` and the odometry's walk parameters).

    data : ``Y`` (n, p) (0 or NaN where missing), optional ``mask`` (n, p), ``times``,
        ``segment`` (n,), optional ``odometry`` (:func:`..odometry.odometry_arrays`) and its
        ``heard`` (n, p) (inside it or beside it). The (n, p) arrays stay in host memory, only
        each batch's rows are sent to the device (:func:`_host_and_device`)
    objective : the model (:class:`..gp.Objective`, as the full-batch fit's); a term without a
        minibatch form raises a :class:`~wifislam.errors.WifiSlamError` here
        (:meth:`..gp.Objective.check_minibatch`)
    max_epochs : epochs in all (a resumed fit continues to this many)
    time_budget : seconds for this call; the fit stops after the epoch that exceeds it
    callback : ``callback(epoch, objective)`` after every epoch (a progress bar)
    should_stop : polled after every epoch; True ends the fit (e.g. Ctrl-C)
    checkpoint : gets a :class:`.records.FitProgress` after every epoch (parameters include the
        optimiser's state, ``svi/...``)
    resume : a FitProgress from ``checkpoint`` (or from a full-batch fit: q(U) is then
        initialised optimally) to continue

    Returns a :class:`.records.FitResult` whose params are the model's (no ``svi/`` entries) and
    whose ``objective_history`` holds the estimate before the first epoch and one per epoch (the
    mean of its per-batch estimates), continuing the resumed history.
    """
    objective.check_minibatch()
    t0 = time.perf_counter()
    host, data = _host_and_device(data)
    n, p = host["Y"].shape
    masked = "mask" in host
    start_params = resume.params if resume is not None else params0
    model_keys = [k for k in params0 if not k.startswith("svi/")]
    state, jm = _initial_state(start_params, host, data, objective, n, masked)
    history = list(resume.objective_history) if resume is not None else []
    time_before = float(resume.wall_time) if resume is not None else 0.0
    epoch0 = max(len(history) - 1, 0)
    b = min(int(cfg.batch_size), n)
    batch_objective = objective.for_minibatch(b)

    def scalars(epoch):
        return {"fix_noise": jnp.asarray(epoch < cfg.warm_epochs), "n": jnp.asarray(float(n)),
                "jm": jnp.asarray(jm)}

    good = state
    message, raises = "maximum number of iterations reached", 0
    epoch = epoch0
    stop = False
    while epoch < max_epochs and not stop:
        batches = epoch_batches(n, b, cfg.stretch, seed, epoch)
        lr = _learning_rate(cfg, epoch, max_epochs)
        decay = lr / cfg.learning_rate
        rho = cfg.natural_step * decay
        lr_loc = (cfg.local_learning_rate * decay, cfg.local_learning_rate * decay * cfg.latent_scale)
        objs = []
        k = 0
        while k < batches.shape[0]:
            s = scalars(epoch)
            new, obj, finite = _step_jit(good, jnp.asarray(batches[k]),
                                         _host_batch(host, batches[k], masked), data,
                                         batch_objective, s, lr, lr_loc, rho, masked)
            good = new  # a non-finite step left every value as it was (see _step)
            if not bool(finite):
                if raises >= cfg.max_jitter_raises:
                    message = (f"non-finite evaluation at jitter x{jm:g}; stopped at the last "
                               "finite point")
                    stop = True
                    break
                raises += 1
                jm *= 10.0
                continue
            if not history:  # the estimate before the first step
                history.append(float(obj))
            objs.append(float(obj))
            k += 1
        if stop:
            break
        epoch += 1
        history.append(float(np.mean(objs)))
        if checkpoint is not None:
            checkpoint(FitProgress(_progress_params(good, jm, model_keys), list(history),
                                   time_before + time.perf_counter() - t0))
        if callback is not None:
            callback(epoch, history[-1])
        if time_budget is not None and time.perf_counter() - t0 > time_budget:
            message, stop = "time budget reached", True
        elif should_stop is not None and should_stop():
            message, stop = "stopped on request", True
    final = _progress_params(good, jm, model_keys)
    params = {k: final[k] for k in model_keys}
    if not all(np.isfinite(v).all() for v in params.values()):
        raise FitError("the stochastic fit produced non-finite parameters")
    if not history:
        history = [float("nan")]
    return FitResult(params=params, objective_history=history, n_iter=epoch - epoch0,
                     wall_time=time_before + time.perf_counter() - t0, converged=False,
                     message=message, jitter_multiplier=jm)
