"""Stochastic variational fitting of the Bayesian GPLVM / DGLVM: minibatches of scans, memory
independent of n.

The collapsed bound (:mod:`..gp.bound`) eliminates q(U) optimally, which couples every scan: each
L-BFGS step touches all n of them. Keeping q(U) explicit (Hensman, Fusi & Lawrence 2013,
"Gaussian processes for big data", eqs. 3-4, applied to the Bayesian GPLVM's psi statistics of
Titsias & Lawrence 2010) makes the bound a sum over scans, which a minibatch estimates without
bias:

    L = sum_{i, j observed} E_{q(x_i)} E_{q(u_j)} E_{p(f | u_j)} log N(y_ij | f_j(x_i), sigma2)
        - sum_j KL(q(u_j) || p(u_j))  -  KL(q(X) || p(X))  [+ lambda log det R - gamma M - P]

**q(U)**, whitened and shared by every AP, and the batch's expected log-likelihood are
:mod:`..gp.uncollapsed`'s (:func:`..gp.uncollapsed.expected_loglik`).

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
:func:`..gp.uncollapsed.streaming_qu`). Learning rates: :data:`LEARNING_RATE` (global),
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
from .records import FitProgress, FitResult
from ..gp.objective import Objective
from ..gp.parameters import unpack
from ..gp.penalties import MINIBATCH_BLOCK
from ..gp.uncollapsed import expected_loglik, streaming_qu

__all__ = ["epoch_batches", "batch_links", "SviConfig", "fit_svi",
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
    """:func:`..gp.uncollapsed.expected_loglik` with q(U)'s shared covariance given as S_v itself (m, m)."""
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
    precision that of :func:`..gp.uncollapsed.optimal_qu`.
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
    Li = jax.scipy.linalg.solve_triangular(Lc, jnp.eye(m, dtype=prec.dtype), lower=True)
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
        Ci = jax.scipy.linalg.solve_triangular(qc, jnp.eye(qc.shape[0], dtype=qc.dtype),
                                               lower=True)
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


def _epoch(state, host, data, objective, cfg, epoch, max_epochs, seed, jm, raises, history):
    """The steps of one epoch, on the batches of :func:`epoch_batches`, from ``state``:
    ``(state, the batches' objective estimates, jm, raises, finished)``.

    A non-finite step changes nothing (:func:`_step`): the jitter multiplier ``jm`` is raised
    tenfold and the batch tried again, ``raises`` counting the raises of the whole fit; once
    ``cfg.max_jitter_raises`` are spent the epoch ends unfinished. ``objective``: the model's
    :meth:`..gp.Objective.for_minibatch`; ``history``, the fit's objective history, gets the
    first estimate where it is empty (the estimate before the first step)."""
    n = host["Y"].shape[0]
    masked = "mask" in host
    batches = epoch_batches(n, min(int(cfg.batch_size), n), cfg.stretch, seed, epoch)
    lr = _learning_rate(cfg, epoch, max_epochs)
    decay = lr / cfg.learning_rate
    rho = cfg.natural_step * decay
    lr_loc = (cfg.local_learning_rate * decay, cfg.local_learning_rate * decay * cfg.latent_scale)
    objs, k = [], 0
    while k < batches.shape[0]:
        s = {"fix_noise": jnp.asarray(epoch < cfg.warm_epochs), "n": jnp.asarray(float(n)),
             "jm": jnp.asarray(jm)}
        state, obj, finite = _step_jit(state, jnp.asarray(batches[k]),
                                       _host_batch(host, batches[k], masked), data, objective, s,
                                       lr, lr_loc, rho, masked)
        if not bool(finite):
            if raises >= cfg.max_jitter_raises:
                return state, objs, jm, raises, False
            raises += 1
            jm *= 10.0
            continue
        if not history:
            history.append(float(obj))
        objs.append(float(obj))
        k += 1
    return state, objs, jm, raises, True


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
    n = host["Y"].shape[0]
    start_params = resume.params if resume is not None else params0
    model_keys = [k for k in params0 if not k.startswith("svi/")]
    good, jm = _initial_state(start_params, host, data, objective, n, "mask" in host)
    history = list(resume.objective_history) if resume is not None else []
    time_before = float(resume.wall_time) if resume is not None else 0.0
    epoch0 = epoch = max(len(history) - 1, 0)
    batch_objective = objective.for_minibatch(min(int(cfg.batch_size), n))
    message, raises = "maximum number of iterations reached", 0
    while epoch < max_epochs:
        good, objs, jm, raises, finished = _epoch(good, host, data, batch_objective, cfg, epoch,
                                                  max_epochs, seed, jm, raises, history)
        if not finished:
            message = f"non-finite evaluation at jitter x{jm:g}; stopped at the last finite point"
            break
        epoch += 1
        history.append(float(np.mean(objs)))
        if checkpoint is not None:
            checkpoint(FitProgress(_progress_params(good, jm, model_keys), list(history),
                                   time_before + time.perf_counter() - t0))
        if callback is not None:
            callback(epoch, history[-1])
        if time_budget is not None and time.perf_counter() - t0 > time_budget:
            message = "time budget reached"
            break
        if should_stop is not None and should_stop():
            message = "stopped on request"
            break
    final = _progress_params(good, jm, model_keys)
    params = {k: final[k] for k in model_keys}
    if not all(np.isfinite(v).all() for v in params.values()):
        raise FitError("the stochastic fit produced non-finite parameters")
    if not history:
        history = [float("nan")]
    return FitResult(params=params, objective_history=history, n_iter=epoch - epoch0,
                     wall_time=time_before + time.perf_counter() - t0, converged=False,
                     message=message, jitter_multiplier=jm)
