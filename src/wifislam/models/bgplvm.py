"""The Bayesian GPLVM and the Diversified Generative Latent Variable Model (DGLVM).

The DGLVM objective (eq. 6 with the bound of eqs. 18-26) is

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  +  lambda * log det R(q(X))  [- gamma * M(mu)]

* ``sum_j F_j``: the collapsed sparse-GP bound (:func:`.bound.collapsed_bound`);
* ``p(X)``: standard normal (eq. 22) or the dynamics prior over scan times
  (:func:`.priors.kl_dynamics`);
* ``log det R``: the diversity prior (eq. 13, :func:`.diversity.log_det_R`); ``lambda = 0`` gives the
  plain Bayesian GPLVM (:class:`BayesianGPLVM`);
* ``M``: optional, not in the paper: the motion prior on the mean walk
  (:func:`.priors.motion_penalty`: few sharp turns, steady pace), weight ``gamma = motion_prior``
  (0 by default).

Parameters optimised jointly by L-BFGS: the variational means (or back-constraint weights) and
variances, the inducing inputs Z, the kernel variance, ARD length scales, the noise variance and,
with dynamics, the time scales of the prior. Positive quantities go through softplus.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._jax import jax, jnp
from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from . import diversity, priors
from .back_constraints import KernelBackConstraint
from .base import LatentModel, PreparedData, params_from_arrays, params_to_arrays
from .bound import SparsePosterior, collapsed_bound, predict_f, sparse_posterior
from .fitting import FitProgress, FitResult, minimize
from .init import check_init, initial_latents, kmeans_inducing
from .transforms import inverse_positive, positive

__all__ = ["DGLVM", "BayesianGPLVM", "dglvm_terms"]

_LOG2PI = 1.8378770664093453
#: smallest noise variance (in squared signal units); keeps the bound away from the degenerate
#: zero-noise solution
NOISE_FLOOR = 1e-6
#: smallest variational variance
VAR_FLOOR = 1e-8
#: above this many scans the diversity term uses the minibatch (block) estimate of log det R
EXACT_LOGDET_MAX_N = 600


def _unpack(params, K_bc, fix_noise=False):
    """Constrained parameters. ``fix_noise`` (a traced bool, so one compilation serves both
    stages of a fit) holds the noise variance: its gradient is zero."""
    mu = params["mu"] if K_bc is None else K_bc @ params["A"]
    noise = jnp.where(fix_noise, jax.lax.stop_gradient(params["noise"]), params["noise"])
    return dict(
        mu=mu,
        S=positive(params["S"], VAR_FLOOR),
        Z=params["Z"],
        variance=positive(params["variance"]),
        lengthscales=positive(params["lengthscales"]),
        noise=positive(noise, NOISE_FLOOR),
        timescale=positive(params["timescale"]) if "timescale" in params else None,
    )


def dglvm_terms(params, data, *, jitter, diversity_jitter, dynamics, use_diversity, blocks=None,
                K_bc=None, fixed_timescale=None, fix_noise=False):
    """The terms of the DGLVM objective at ``params``.

    Returns ``{"data": sum_j F_j, "kl": KL(q||p), "logdet_R": log det R, "motion": M(mu)}``; the
    objective is ``data - kl + lambda * logdet_R - gamma * motion``. ``data`` holds Y, mask
    (optional), times, segment.
    """
    P = _unpack(params, K_bc, fix_noise)
    F = collapsed_bound(
        data["Y"], P["mu"], P["S"], P["Z"], P["variance"], P["lengthscales"], P["noise"],
        jitter * P["variance"], data.get("mask"),
    )
    if dynamics:
        tau = P["timescale"] if fixed_timescale is None else fixed_timescale
        kl = priors.kl_dynamics(P["mu"], P["S"], data["times"], data["segment"], tau)
    else:
        kl = priors.kl_standard_normal(P["mu"], P["S"])
    if not use_diversity:
        ld = jnp.zeros(())
    elif blocks is None:
        ld = diversity.log_det_R(P["mu"], P["S"], diversity_jitter)
    else:
        ld = diversity.log_det_R_blocks(P["mu"], P["S"], blocks, diversity_jitter)
    motion = priors.motion_penalty(P["mu"], data["times"], data["segment"])
    return {"data": F, "kl": kl, "logdet_R": ld, "motion": motion}


#: the terms, compiled (evaluated once after each fit; eager evaluation would compile every
#: primitive separately)
_terms_jit = jax.jit(dglvm_terms, static_argnames=("dynamics", "use_diversity"))


def _negative_objective(params, jm, static, data, hyper, blocks, K_bc, fixed_tau):
    """-(objective) / (n p), the loss L-BFGS minimises.

    static = (dynamics, use_diversity);
    hyper = [jitter, diversity_jitter, lambda, n p, fix_noise (0 or 1), gamma (motion prior)].
    """
    dynamics, use_diversity = static
    t = dglvm_terms(params, data, jitter=hyper[0] * jm, diversity_jitter=hyper[1] * jm,
                    dynamics=dynamics, use_diversity=use_diversity, blocks=blocks, K_bc=K_bc,
                    fixed_timescale=fixed_tau, fix_noise=hyper[4] > 0)
    return -(t["data"] - t["kl"] + hyper[2] * t["logdet_R"] - hyper[5] * t["motion"]) / hyper[3]


_posterior_jit = jax.jit(sparse_posterior)
_unpack_jit = jax.jit(_unpack, static_argnums=(2,))
_predict_jit = jax.jit(predict_f)


class DGLVM(LatentModel):
    """Diversified Generative Latent Variable Model (the paper's section 4).

    Parameters
    ----------
    latent_dim : q, latent dimensions (the paper: 10; 2 makes the latent space directly a map)
    num_inducing : m, inducing points (capped at the number of scans)
    diversity : lambda, weight of ``log det R`` (the paper: 0.01; 0 = Bayesian GPLVM)
    dynamics : use the dynamics prior over scan times instead of N(0, I)
    dynamics_timescale : fixed OU time scale in seconds, or None to learn it per dimension
        (initialised at ``init_timescale`` times the walk's duration)
    back_constraints : latent means as kernel regression on the signals
    init : "pca" or "isomap" initialisation of the latent means, or an (n, q) array of starting
        means, e.g. an earlier map or dead reckoning (see :func:`.init.initial_latents`)
    init_variance : initial variational variances (0.5, as the vargplvm demos)
    init_noise_iters : first L-BFGS iterations with the noise variance held at its initial value,
        as the vargplvm demos do; 0 disables
    init_snr : initial signal-to-noise ratio: noise variance = variance of Y / init_snr
    init_timescale : initial OU time scale as a fraction of the walk's duration
    preprocessing : a :class:`~wifislam.data.Preprocessing` or its method name
    jitter : Kuu jitter relative to the kernel variance (``Kuu + jitter * variance * I``)
    diversity_jitter : added to the unit diagonal of R before its Cholesky
    diversity_block_size : None = exact log det R when n <= 600 (``EXACT_LOGDET_MAX_N``), else
        random blocks of 256 scans (exact costs O(n^3): ~5 ms at n = 215, ~100 ms at n = 1000);
        an int forces blocks of that size; 0 forces the exact term
    max_iter, time_budget, tol : L-BFGS limits (iterations, seconds, relative reduction)
    n_restarts : fits from seeds ``seed .. seed + n_restarts - 1``, the highest objective kept
    seed : seeds k-means of the inducing inputs, the small perturbation of the initial latents,
        and the diversity blocks
    callback : ``callback(iteration, objective)`` after every L-BFGS iteration
    min_ap_scans : drop APs heard in fewer training scans
    motion_prior : gamma, weight of the motion prior on the mean walk (not in the paper; 0 = off):
        ``gamma * (total turning / mean step + sum (step / mean step - 1)^2)``, see
        :func:`.priors.motion_penalty`. 1.0 was chosen on simulated floors (train half, 6 seeds)
    """

    method = "dglvm"

    def __init__(
        self,
        latent_dim: int = 10,
        num_inducing: int = 50,
        diversity: float = 0.01,
        dynamics: bool = True,
        dynamics_timescale: float | None = None,
        back_constraints: bool = False,
        init: str = "pca",
        init_variance: float = 0.5,
        init_noise_iters: int = 100,
        init_snr: float = 100.0,
        init_timescale: float = 0.25,
        preprocessing="uw-classic",
        jitter: float = 1e-6,
        diversity_jitter: float = diversity.DIVERSITY_JITTER,
        diversity_block_size: int | None = None,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        n_restarts: int = 1,
        seed: int = 0,
        callback=None,
        min_ap_scans: int = 1,
        motion_prior: float = 0.0,
    ):
        self.latent_dim = latent_dim
        self.num_inducing = num_inducing
        self.diversity = diversity
        self.dynamics = dynamics
        self.dynamics_timescale = dynamics_timescale
        self.back_constraints = back_constraints
        self.init = init
        self.init_variance = init_variance
        self.init_noise_iters = init_noise_iters
        self.init_snr = init_snr
        self.init_timescale = init_timescale
        self.preprocessing = preprocessing
        self.jitter = jitter
        self.diversity_jitter = diversity_jitter
        self.diversity_block_size = diversity_block_size
        self.max_iter = max_iter
        self.time_budget = time_budget
        self.tol = tol
        self.n_restarts = n_restarts
        self.seed = seed
        self.callback = callback
        self.min_ap_scans = min_ap_scans
        self.motion_prior = motion_prior

    # ------------------------------------------------------------------ settings
    def _validate(self, n):
        if int(self.latent_dim) < 1:
            raise WifiSlamError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if int(self.num_inducing) < 1:
            raise WifiSlamError(f"num_inducing must be >= 1, got {self.num_inducing}")
        if self.diversity < 0:
            raise WifiSlamError(f"diversity must be >= 0, got {self.diversity}")
        if not self.init_variance > 0:
            raise WifiSlamError("init_variance must be positive")
        check_init(self.init)
        if not float(self.motion_prior) >= 0:
            raise WifiSlamError(f"motion_prior must be >= 0, got {self.motion_prior}")

    def _blocks(self, n, seed):
        b = self.diversity_block_size
        if self.diversity <= 0 or b == 0 or (b is None and n <= EXACT_LOGDET_MAX_N):
            return None
        b = 256 if b is None else int(b)
        return None if b >= n else jnp.asarray(diversity.block_partition(n, b, seed))

    # ------------------------------------------------------------------ fitting
    def fit(self, trace: ScanTrace, init_params: dict | None = None, checkpoint=None,
            should_stop=None, resume: FitProgress | None = None):
        """Fit on the scans of ``trace`` (ground truth is ignored). Returns self.

        init_params : unconstrained parameters to start the second (noise-released) stage from
        checkpoint : called with a :class:`~.fitting.FitProgress` after every iteration (the
            parameters, the objective history so far and the time spent)
        should_stop : polled after every iteration; True stops the fit (result not converged)
        resume : a :class:`~.fitting.FitProgress` of an interrupted fit of the same data and
            settings (``--resume``): the fit continues where it stopped, to ``max_iter``
            iterations in all, with one continuous objective history
        """
        prep = self._fit_preprocessing(trace)
        n, p = prep.Y.shape
        self._validate(n)
        best = None
        start = time.perf_counter()
        for r in range(max(1, int(self.n_restarts))):
            seed = int(self.seed) + r
            budget = None if self.time_budget is None else self.time_budget - (time.perf_counter() - start)
            res, aux = self._fit_once(prep, seed, init_params if r == 0 else None, budget,
                                      checkpoint, should_stop, resume if r == 0 else None)
            if best is None or res.objective_history[-1] > best[0].objective_history[-1]:
                best = (res, aux, seed)
        self._set_fitted(prep, *best)
        return self

    def _initial_params(self, prep: PreparedData, seed: int, K_bc):
        Y = prep.Y
        n, p = Y.shape
        q = int(self.latent_dim)
        m = min(int(self.num_inducing), n)
        rng = np.random.default_rng(seed)
        X0 = initial_latents(Y, q, self.init) + 0.01 * rng.standard_normal((n, q))
        Z0 = kmeans_inducing(X0, m, seed)
        yvar = float(np.nanvar(Y)) if np.isfinite(np.nanvar(Y)) and np.nanvar(Y) > 0 else 1.0
        params = {
            "S": inverse_positive(np.full((n, q), self.init_variance), VAR_FLOOR),
            "Z": Z0,
            "variance": inverse_positive(yvar),
            "lengthscales": inverse_positive(np.full(q, 1.0)),
            "noise": inverse_positive(yvar / float(self.init_snr), NOISE_FLOOR),
        }
        if K_bc is None:
            params["mu"] = X0
        else:
            params["A"] = self.back_constraint_.initial_weights(np.asarray(K_bc), X0)
        if self.dynamics and self.dynamics_timescale is None:
            dur = max(float(np.ptp(prep.times)), 1.0)
            params["timescale"] = inverse_positive(np.full(q, dur * float(self.init_timescale)))
        return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}

    def _data_dict(self, prep: PreparedData):
        Y = prep.Y
        mask = ~np.isnan(Y)
        d = {
            "Y": jnp.asarray(np.where(mask, Y, 0.0)),
            "times": jnp.asarray(prep.times),
            "segment": jnp.asarray(prep.segment),
        }
        if not mask.all():
            d["mask"] = jnp.asarray(mask.astype(np.float64))
        return d

    def _fit_once(self, prep, seed, init_params, budget, checkpoint, should_stop, resume=None):
        n, p = prep.Y.shape
        K_bc = None
        if self.back_constraints:
            self.back_constraint_ = KernelBackConstraint().fit(prep.Y)
            K_bc = jnp.asarray(self.back_constraint_.features(prep.Y))
        data = self._data_dict(prep)
        blocks = self._blocks(n, seed)
        fixed_tau = (None if self.dynamics_timescale is None
                     else jnp.full(int(self.latent_dim), float(self.dynamics_timescale)))
        static = (bool(self.dynamics), float(self.diversity) > 0)
        scale = float(n * p)

        def args(fix_noise):
            hyper = jnp.array([self.jitter, self.diversity_jitter, float(self.diversity), scale,
                               float(fix_noise), float(self.motion_prior)])
            return (data, hyper, blocks, K_bc, fixed_tau)

        t0 = time.perf_counter()
        done_before = resume.n_iter if resume is not None else 0
        time_before = float(resume.wall_time) if resume is not None else 0.0
        history = list(resume.objective_history) if resume is not None else []

        def hook():
            """The checkpoint callback of one stage: the stage's history joined to the earlier."""
            if checkpoint is None:
                return None
            prefix = list(history)

            def on_good(params, stage_history):
                full = prefix + stage_history[1:] if prefix else list(stage_history)
                checkpoint(FitProgress({k: np.asarray(v) for k, v in params.items()}, full,
                                       time_before + time.perf_counter() - t0))
            return on_good

        def stage(params0, fix_noise, iters, time_left):
            res = minimize(_negative_objective, params0, args=args(fix_noise), max_iter=iters,
                           time_budget=time_left, static=static, tol=self.tol,
                           callback=self.callback, should_stop=should_stop,
                           on_good_params=hook(), scale=scale)
            history[:] = history + res.objective_history[1:] if history else res.objective_history
            return res

        if resume is not None:
            params0 = resume.params
        elif init_params is not None:
            params0 = init_params
        else:
            params0 = self._initial_params(prep, seed, K_bc)
        params0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params0.items()}
        # Stage 1 (as the vargplvm demos): noise held at its initial value (SNR 100), so that the
        # latent points organise before the noise can explain the data away. Not when starting
        # from given parameters (init_params); a resumed fit finishes the stage it was in.
        n_warm = 0 if init_params is not None else min(int(self.init_noise_iters), int(self.max_iter))
        warm_left = max(n_warm - done_before, 0)
        total_left = int(self.max_iter) - done_before
        last, stopped_early = None, False
        if warm_left > 0 and total_left > 0:
            last = stage(params0, True, min(warm_left, total_left), budget)
            params0 = {k: jnp.asarray(v) for k, v in last.params.items()}
            # the stage stopped before its own limit: budget, should_stop or convergence
            stopped_early = last.n_iter < min(warm_left, total_left) and not last.converged
        left = None if budget is None else max(budget - (time.perf_counter() - t0), 0.0)
        remaining = total_left - (last.n_iter if last is not None else 0)
        jitter_mult = last.jitter_multiplier if last is not None else 1.0
        if remaining > 0 and not stopped_early and (left is None or left > 0):
            last2 = stage(params0, False, remaining, left)
            jitter_mult = max(jitter_mult, last2.jitter_multiplier)
            last = last2
        elif last is not None and remaining > 0 and (stopped_early or (left is not None and left <= 0)):
            last = dataclasses.replace(last, converged=False, message=(
                "time budget reached" if left is not None and left <= 0 else last.message))
        if last is None:  # resumed at or beyond max_iter: nothing left to do
            last = FitResult(params=resume.params, objective_history=history, n_iter=0,
                             wall_time=0.0, converged=False,
                             message="maximum number of iterations reached")
        n_done = len(history) - 1
        res = FitResult(
            params=last.params, objective_history=history, n_iter=n_done,
            wall_time=time_before + time.perf_counter() - t0, converged=last.converged,
            message=last.message, jitter_multiplier=jitter_mult,
            noise_release=n_warm if 0 < n_warm < n_done else None,
        )
        jm = res.jitter_multiplier
        params = {k: jnp.asarray(v) for k, v in res.params.items()}
        terms = _terms_jit(params, data, jitter=self.jitter * jm,
                            diversity_jitter=self.diversity_jitter * jm, dynamics=static[0],
                            use_diversity=static[1], blocks=blocks, K_bc=K_bc,
                            fixed_timescale=fixed_tau)
        return res, {"terms": {k: float(v) for k, v in terms.items()}, "K_bc": K_bc,
                     "fixed_tau": fixed_tau}

    def _set_fitted(self, prep, res: FitResult, aux, seed):
        P = _unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, aux["K_bc"])
        self.params_ = {k: np.asarray(v) for k, v in res.params.items()}
        self.latent_mean_ = np.asarray(P["mu"])
        self.latent_var_ = np.asarray(P["S"])
        self.inducing_ = np.asarray(P["Z"])
        self.kernel_variance_ = float(P["variance"])
        self.lengthscales_ = np.asarray(P["lengthscales"])
        self.noise_variance_ = float(P["noise"])
        if self.dynamics:
            tau = P["timescale"] if aux["fixed_tau"] is None else aux["fixed_tau"]
            self.timescale_ = np.asarray(tau)
        self.relevance_ = 1.0 / self.lengthscales_**2
        self.terms_ = aux["terms"]
        self.elbo_ = float(res.objective_history[-1])
        self.fit_result_ = res
        self.seed_used_ = seed
        self.effective_jitter_ = self.jitter * res.jitter_multiplier
        self._posterior = None

    # ------------------------------------------------------------------ prediction
    @property
    def posterior_(self) -> SparsePosterior:
        """The optimal q(U) given the training q(X) (computed once, on demand)."""
        self._check_fitted()
        if getattr(self, "_posterior", None) is None:
            Y = self._train_signals
            mask = ~np.isnan(Y)
            self._posterior = _posterior_jit(
                jnp.asarray(np.where(mask, Y, 0.0)), jnp.asarray(self.latent_mean_),
                jnp.asarray(self.latent_var_), jnp.asarray(self.inducing_),
                self.kernel_variance_, jnp.asarray(self.lengthscales_), self.noise_variance_,
                self.effective_jitter_ * self.kernel_variance_,
                None if mask.all() else jnp.asarray(mask.astype(float)),
            )
        return self._posterior

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update(params_to_arrays(self.params_))
        arrays["inducing"] = self.inducing_
        arrays["lengthscales"] = self.lengthscales_
        if getattr(self, "timescale_", None) is not None:
            arrays["timescale"] = self.timescale_
        meta["model"] = {
            "kernel_variance": self.kernel_variance_,
            "noise_variance": self.noise_variance_,
            "elbo": self.elbo_,
            "terms": self.terms_,
            "effective_jitter": self.effective_jitter_,
            "seed_used": self.seed_used_,
            "back_constraint_width": getattr(getattr(self, "back_constraint_", None), "width_", None),
        }
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        m = meta["model"]
        model.params_ = params_from_arrays(arrays)
        model.inducing_ = np.asarray(arrays["inducing"], float)
        model.lengthscales_ = np.asarray(arrays["lengthscales"], float)
        if "timescale" in arrays:
            model.timescale_ = np.asarray(arrays["timescale"], float)
        model.kernel_variance_ = float(m["kernel_variance"])
        model.noise_variance_ = float(m["noise_variance"])
        model.elbo_ = float(m["elbo"])
        model.terms_ = dict(m["terms"])
        model.effective_jitter_ = float(m["effective_jitter"])
        model.seed_used_ = int(m["seed_used"])
        if m.get("back_constraint_width") is not None:
            model.back_constraint_ = KernelBackConstraint(
                width_=float(m["back_constraint_width"]), Y_train_=model._train_signals)
        model._posterior = None
        return model

    def predict_signal(self, X, dbm: bool = True):
        """Predictive mean and standard deviation of every AP's reading at latent points X (k, q).

        With ``dbm`` the values are in dBm (through the inverse preprocessing), else model units.
        The standard deviation includes the measurement noise.
        """
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != self.latent_dim_:
            raise WifiSlamError(f"X must be (k, {self.latent_dim_}), got {X.shape}")
        mean, var = _predict_jit(self.posterior_, jnp.asarray(X))
        mean, std = np.asarray(mean), np.sqrt(np.asarray(var) + self.noise_variance_)
        if dbm:
            mean = self.preprocessing_.inverse_transform(mean)
            std = std * self.preprocessing_.dbm_scale()
        return mean, std

    def _infer(self, data: PreparedData, joint: bool | None = None, max_iter: int = 150):
        """Test-time inference of q(x*) with the model fixed (see :func:`infer_latents`)."""
        from .inference import infer_latents

        return infer_latents(self, data, joint=self.dynamics if joint is None else joint,
                             max_iter=max_iter)

    def transform(self, trace: ScanTrace, joint: bool | None = None):
        """Infer q(x*) for each scan of ``trace``: (mean, var), each (k, q).

        joint : infer the whole trace jointly under the dynamics prior (default: when the model
            has one); False treats scans independently (vectorised with ``vmap``).
        """
        self._check_fitted()
        return self._infer(self._prepare(trace), joint=joint)


class BayesianGPLVM(DGLVM):
    """The Bayesian GPLVM (Titsias and Lawrence 2010): the DGLVM with ``diversity = 0``.

    Same parameters as :class:`DGLVM`; by default without the dynamics prior (``dynamics=True``
    gives the dynamical variant).
    """

    method = "bgplvm"

    def __init__(self, latent_dim: int = 10, num_inducing: int = 50, dynamics: bool = False,
                 diversity: float = 0.0, **kwargs):
        super().__init__(latent_dim=latent_dim, num_inducing=num_inducing, diversity=diversity,
                         dynamics=dynamics, **kwargs)
