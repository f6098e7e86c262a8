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
(``o_ij`` the walk's signal offsets, :func:`.odometry.signal_offsets`, zero without odometry):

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
"""

from __future__ import annotations

import numpy as np

from .._jax import jax, jnp
from .bound import BoundStats, posterior_from_stats
from .kernels import _psi2_rows_upper, psi1

__all__ = ["PARAM", "INITIAL_MISS_RATE", "GH_NODES", "sensitivities", "miss_rate", "f_moments",
           "censored_loglik", "new_scan_censoring", "signal_level"]

#: the parameter of the miss rate, ``eps = sigmoid(miss_logit)`` (free, :data:`.gp_base.PARAMS`)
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
    + beta_j^T psi2_i beta_j`` (as :func:`.inference.scan_expected_loglik`)."""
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
    (:attr:`~.bgplvm.DGLVM.signal_offset_`; 0.0 for other models). A new walk is taken to be
    like the average training phone, and its own offsets (with odometry) are relative to that.
    Censored readings need it: the offsets of every walk move together with the GP's level
    (nothing but their prior holds that common part), and with censored readings they do move,
    lifting every threshold (on two simulated walks by ~2.4 model units, 36 dB), so a new scan
    read without them was placed 12 m off."""
    offset = getattr(model, "signal_offset_", None)
    if offset is None or model.preprocessing_.method != "censored":
        return 0.0
    return np.asarray(offset, dtype=np.float64).mean(axis=0)
