"""The Bayesian GPLVM and the Diversified Generative Latent Variable Model (DGLVM).

The DGLVM objective (DGLVM paper eq. 6, with the bound of its eqs. 18-26;
:mod:`.dglvm_objective`) is

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  +  lambda * log det R(q(X))  [- gamma * M(mu)]

* ``sum_j F_j``: the collapsed sparse-GP bound (:func:`.bound.collapsed_bound`);
* ``p(X)``: standard normal (DGLVM paper eq. 22) or the dynamics prior over scan times
  (:func:`.priors.kl_dynamics`);
* ``log det R``: the diversity prior (DGLVM paper eq. 13, :func:`.diversity.log_det_R`);
  ``lambda = 0`` gives the plain Bayesian GPLVM (:class:`BayesianGPLVM`);
* ``M``: optional, not in the paper: the motion prior on the mean walk
  (:func:`.priors.motion_penalty`: few sharp turns, steady pace), weight ``gamma = motion_prior``
  (0 by default).

Parameters optimised jointly by L-BFGS: the variational means (or back-constraint weights) and
variances, the inducing inputs Z, the kernel variance, ARD length scales, the noise variance and,
with dynamics, the time scales of the prior. Positive quantities go through softplus
(:data:`.gp_base.PARAMS`).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .._jax import jax, jnp
from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from . import diversity
from .base import PreparedData
from .bound import SparsePosterior, predict_f, sparse_posterior
from .dglvm_objective import (ObjectiveSettings, _negative_objective, _terms_jit, _unpack_jit,
                              dglvm_terms)
from .fitting import FitProgress, FitResult, minimize
from .gp_base import GPLatentModel, unconstrain
from .init import check_init, initial_latents, kmeans_inducing

__all__ = ["DGLVM", "BayesianGPLVM", "ObjectiveSettings", "dglvm_terms"]

#: above this many scans the diversity term uses the minibatch (block) estimate of log det R
EXACT_LOGDET_MAX_N = 600


_posterior_jit = jax.jit(sparse_posterior)
_predict_jit = jax.jit(predict_f)


class DGLVM(GPLatentModel):
    """Diversified Generative Latent Variable Model (DGLVM paper section 4).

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

    ``fit(trace, *, checkpoint=None, should_stop=None, resume=None)`` honours all three hooks: a
    ``checkpoint`` gets a :class:`~.fitting.FitProgress` after every iteration, which ``resume``
    continues (:attr:`supports_resume`).
    """

    method = "dglvm"
    supports_resume = True
    _saved_results = (("kernel_variance", float), ("noise_variance", float), ("elbo", float),
                      ("terms", dict), ("effective_jitter", float), ("seed_used", int))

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
    def _validate_params(self):
        super()._validate_params()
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
    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume):
        """The fit (see :meth:`.base.LatentModel.fit`); with ``n_restarts`` the highest objective
        is kept. ``resume`` continues its stage: the fit goes on to ``max_iter`` iterations in
        all, with one continuous objective history."""
        prep = self._fit_preprocessing(trace)
        K_np = self._fit_back_constraint(prep.Y)
        K_bc = None if K_np is None else jnp.asarray(K_np)
        best = None
        start = time.perf_counter()
        for r in range(max(1, int(self.n_restarts))):
            seed = int(self.seed) + r
            budget = None if self.time_budget is None else self.time_budget - (time.perf_counter() - start)
            res, aux = self._fit_once(prep, seed, K_bc, budget, checkpoint, should_stop,
                                      resume if r == 0 else None)
            if best is None or res.objective_history[-1] > best[0].objective_history[-1]:
                best = (res, aux, seed)
        self._set_fitted(*best)

    def _initial_params(self, prep: PreparedData, seed: int, K_bc):
        Y = prep.Y
        n, p = Y.shape
        q = int(self.latent_dim)
        m = min(int(self.num_inducing), n)
        rng = np.random.default_rng(seed)
        X0 = initial_latents(Y, q, self.init) + 0.01 * rng.standard_normal((n, q))
        Z0 = kmeans_inducing(X0, m, seed)
        yvar = float(np.nanvar(Y)) if np.isfinite(np.nanvar(Y)) and np.nanvar(Y) > 0 else 1.0
        values = {"S": np.full((n, q), self.init_variance), "Z": Z0, "variance": yvar,
                  "lengthscales": np.full(q, 1.0), "noise": yvar / float(self.init_snr)}
        if K_bc is None:
            values["mu"] = X0
        else:
            values["A"] = self.back_constraint_.initial_weights(np.asarray(K_bc), X0)
        if self.dynamics and self.dynamics_timescale is None:
            dur = max(float(np.ptp(prep.times)), 1.0)
            values["timescale"] = np.full(q, dur * float(self.init_timescale))
        return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in unconstrain(values).items()}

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

    def _fit_once(self, prep, seed, K_bc, budget, checkpoint, should_stop, resume=None):
        n, p = prep.Y.shape
        data = self._data_dict(prep)
        blocks = self._blocks(n, seed)
        fixed_tau = (None if self.dynamics_timescale is None
                     else jnp.full(int(self.latent_dim), float(self.dynamics_timescale)))
        static = (bool(self.dynamics), float(self.diversity) > 0)
        scale = float(n * p)

        def args(fix_noise):
            settings = ObjectiveSettings.of(
                jitter=self.jitter, diversity_jitter=self.diversity_jitter,
                diversity=self.diversity, scale=scale, fix_noise=fix_noise,
                motion_prior=self.motion_prior)
            return (data, settings, blocks, K_bc, fixed_tau)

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

        params0 = resume.params if resume is not None else self._initial_params(prep, seed, K_bc)
        params0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params0.items()}
        # Stage 1 (as the vargplvm demos): noise held at its initial value (SNR 100), so that the
        # latent points organise before the noise can explain the data away. A resumed fit
        # finishes the stage it was in.
        n_warm = min(int(self.init_noise_iters), int(self.max_iter))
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

    def _set_fitted(self, res: FitResult, aux, seed):
        P = _unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, aux["K_bc"])
        self.params_ = {k: np.asarray(v) for k, v in res.params.items()}
        self.latent_mean_ = np.asarray(P["mu"])
        self.latent_var_ = np.asarray(P["S"])
        self.inducing_ = np.asarray(P["Z"])
        self.kernel_variance_ = float(P["variance"])
        self.lengthscales_ = np.asarray(P["lengthscales"])
        self.noise_variance_ = float(P["noise"])
        self.timescale_ = None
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
            Y = self.train_signals_
            mask = ~np.isnan(Y)
            self._posterior = _posterior_jit(
                jnp.asarray(np.where(mask, Y, 0.0)), jnp.asarray(self.latent_mean_),
                jnp.asarray(self.latent_var_), jnp.asarray(self.inducing_),
                self.kernel_variance_, jnp.asarray(self.lengthscales_), self.noise_variance_,
                self.effective_jitter_ * self.kernel_variance_,
                None if mask.all() else jnp.asarray(mask.astype(float)),
            )
        return self._posterior

    def _predict_f(self, X):
        mean, var = _predict_jit(self.posterior_, jnp.asarray(X))
        return np.asarray(mean), np.asarray(var)

    # ------------------------------------------------------------------ persistence
    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        model._posterior = None
        return model

    # ------------------------------------------------------------------ new scans
    def _infer(self, data: PreparedData, joint: bool | None = None, max_iter: int = 150):
        """Test-time inference of q(x*) with the model fixed (see :func:`.inference.infer_latents`)."""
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
    """The Bayesian GPLVM (Titsias & Lawrence 2010): the DGLVM with ``diversity = 0``.

    Same parameters as :class:`DGLVM`; by default without the dynamics prior (``dynamics=True``
    gives the dynamical variant).
    """

    method = "bgplvm"

    def __init__(
        self,
        latent_dim: int = 10,
        num_inducing: int = 50,
        dynamics: bool = False,
        diversity: float = 0.0,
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
        settings = dict(locals())
        settings.pop("self")
        settings.pop("__class__", None)  # the cell of super()
        super().__init__(**settings)
