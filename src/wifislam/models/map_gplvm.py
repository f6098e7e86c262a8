"""GPLVM-based WiFi-SLAM (Ferris, Fox and Lawrence, IJCAI 2007): the MAP GPLVM with three constraints.

The latent points X (n, q) are point estimates (maximum a posteriori), found together with the
kernel hyperparameters by maximising

    log p(Y | X, theta) + log p(X)                                 (DGLVM paper eq. 4, MAP)

with the three constraints of Ferris et al. (2007), as the DGLVM paper's section 3 reviews them:

* **location -> signal strength**: the GP likelihood (DGLVM paper eqs. 1-3). Each AP column
  (centred on its training mean) is ``y_j ~ N(0, K + sigma2 I)`` with the RBF-ARD kernel of
  DGLVM paper eq. 3, so
  ``log p(Y | X) = sum_j log N(y_j | 0, K + sigma2 I)`` — exact, through one Cholesky, for
  ``n <= full_gp_max_n``. Above that the Titsias (2009) collapsed SGPR bound replaces it (the
  Bayesian GPLVM bound :func:`.gp.bound.collapsed_bound` with zero latent variances is exactly that
  bound for a deterministic X), with learned inducing inputs Z initialised by k-means.
  Missing readings (NaN-aware preprocessing): each AP's Gaussian is over the scans that heard it
  (one n x n Cholesky per AP: ~0.6 s per evaluation at n = 215, p = 30; the sparse bound is
  much cheaper there).
* **signal strength -> location**: back constraints (Lawrence and Quinonero-Candela 2006),
  ``X = K_y(Y, Y_train) A`` (:class:`.back_constraints.KernelBackConstraint`); the weights A are
  optimised instead of X, and a new scan is placed directly at ``K_y(y*, Y_train) A``.
* **location -> location**: a dynamics prior over the scan times. Ferris et al. put a Gaussian on
  consecutive displacements; here the Gauss-Markov (Ornstein-Uhlenbeck) chain of
  :func:`.gp.priors.dynamics_log_density`, whose increments are, for ``dt << tau``, Gaussian
  displacements with variance ``~ 2 dt / tau`` (a random walk), and whose N(0, 1) marginals fix the
  overall scale of X.

Without dynamics, ``gaussian_prior`` puts the usual GPLVM prior N(0, I) on every latent point.

**Scale of X.** The GP likelihood is unchanged when X and the length scales are scaled together,
so at a point estimate any prior that pulls X towards 0 shrinks the whole map (on the UW lap, X
shrank to a standard deviation ~0.16 with free length scales), and a fixed-variance dynamics prior
then becomes relatively weak: the map is jagged. By default (``latent_lengthscale=0.35``) the
ARD length scales keep a fixed geometric mean and only their ratios are learned, which fixes the
gauge: X keeps about the unit scale of the OU marginals. 0.35 is the length-scale-to-latent-spread
ratio that the unconstrained fit finds on the UW training lap (0.34-0.35). ``None`` learns all
length scales freely (the textbook GPLVM).

The dynamics time scale is **fixed**, not learned: at a point estimate of X, learning it is
degenerate (shrinking X and the length scales together leaves the GP likelihood unchanged, while
``tau -> inf`` makes ``log p(X)`` grow without bound). ``dynamics_timescale=None`` uses the mean
duration of the training walks: the per-step increments then have standard deviation
``sqrt(2 dt / tau)`` (~0.1 for UW, where dt ~ 1.5 s and a lap takes 322 s).

Hyperparameters (kernel variance, ARD length scales, noise variance) are positive through
softplus (:data:`.gp.parameters.PARAMS`); the Cholesky jitter is relative to the kernel variance
(``K + (sigma2 + jitter sf2) I``).
The objective is :mod:`.gp.map_objective`'s; the optimiser L-BFGS (:func:`.fit.lbfgs.minimize`) on
``-(log p(Y|X) + log p(X)) / (n p)``.
"""

from __future__ import annotations

import time

import numpy as np

from .._jax import jax, jnp
from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from .back_constraints import nearest_signal
from .prepared import PreparedData
from .fit.lbfgs import minimize
from .fit.records import FitProgress
from .gp.bound import mask_for_fit, sparse_posterior
from .gp.kernels import rbf_ard
from .gp.map_objective import (MapSettings, map_objective, negative_map, negative_predictive,
                               predict, unpack_map)
from .gp.parameters import unconstrain
from .gp_base import GPLatentModel, initial_variances
from .init import check_init, initial_latents, kmeans_inducing

__all__ = ["GPLVMWiFiSLAM"]


# ---------------------------------------------------------------------------- estimator
# compiled once per shape (evaluated once after each fit; eagerly every primitive would compile)
_map_objective_jit = jax.jit(map_objective, static_argnames=("sparse", "prior"))
_unpack_jit = jax.jit(unpack_map)


class GPLVMWiFiSLAM(GPLatentModel):
    """GPLVM WiFi-SLAM (Ferris, Fox and Lawrence 2007): MAP latent points with three constraints.

    Parameters
    ----------
    latent_dim : q (2: the latent space is directly the map)
    back_constraints : signal -> location constraint, ``X = K_y(Y, Y_train) A``
    dynamics : location -> location constraint, the OU prior over scan times
    dynamics_timescale : fixed OU time scale in seconds; None = the mean duration of the training
        walks (see the module docstring for why it is not learned)
    gaussian_prior : N(0, I) prior on X when ``dynamics`` is off
    latent_lengthscale : geometric mean of the ARD length scales, held fixed (only their ratios
        are learned); None = all free (see "Scale of X" in the module docstring)
    init : "isomap" (default, as in the DGLVM paper's section 5), "pca", or an (n, q) array of starting
        points (see :func:`.init.initial_latents`)
    full_gp_max_n : exact GP likelihood up to this many scans, the SGPR bound above
    num_inducing : inducing points of the SGPR bound (only when n > full_gp_max_n)
    preprocessing : a :class:`~wifislam.data.Preprocessing` or its method name
    jitter : Cholesky jitter relative to the kernel variance
    max_iter, time_budget, tol : L-BFGS limits
    seed : seeds the small perturbation of the initial latents and k-means of Z
    min_ap_scans : drop APs heard in fewer training scans

    ``fit(trace, *, checkpoint=None, should_stop=None, resume=None, callback=None)``:
    ``should_stop``, ``checkpoint`` (a :class:`~.fit.records.FitProgress` after every iteration)
    and ``callback(iteration, objective)`` (after every L-BFGS iteration) are honoured, but a fit
    cannot be resumed (``resume`` raises, :attr:`supports_resume` is False).
    """

    method = "gplvm"
    supports_callback = True
    _saved_results = (("kernel_variance", float), ("noise_variance", float),
                      ("effective_jitter", float), ("objective", float), ("terms", dict),
                      ("sparse", bool))

    def __init__(
        self,
        latent_dim: int = 2,
        back_constraints: bool = True,
        dynamics: bool = True,
        dynamics_timescale: float | None = None,
        gaussian_prior: bool = True,
        latent_lengthscale: float | None = 0.35,
        init: str = "isomap",
        full_gp_max_n: int = 1000,
        num_inducing: int = 100,
        preprocessing="uw-classic",
        jitter: float = 1e-6,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        seed: int = 0,
        min_ap_scans: int = 1,
    ):
        self.latent_dim = latent_dim
        self.back_constraints = back_constraints
        self.dynamics = dynamics
        self.dynamics_timescale = dynamics_timescale
        self.gaussian_prior = gaussian_prior
        self.latent_lengthscale = latent_lengthscale
        self.init = init
        self.full_gp_max_n = full_gp_max_n
        self.num_inducing = num_inducing
        self.preprocessing = preprocessing
        self.jitter = jitter
        self.max_iter = max_iter
        self.time_budget = time_budget
        self.tol = tol
        self.seed = seed
        self.min_ap_scans = min_ap_scans

    def _validate_params(self):
        super()._validate_params()
        check_init(self.init, ("isomap", "pca"))
        if self.dynamics_timescale is not None and not float(self.dynamics_timescale) > 0:
            raise WifiSlamError("dynamics_timescale must be positive")
        if self.latent_lengthscale is not None and not float(self.latent_lengthscale) > 0:
            raise WifiSlamError("latent_lengthscale must be positive (or None)")

    # ------------------------------------------------------------------ fitting
    def _timescale(self, prep: PreparedData) -> float:
        if self.dynamics_timescale is not None:
            return float(self.dynamics_timescale)
        seg = np.asarray(prep.segment)
        total = sum(float(np.ptp(prep.times[seg == s])) for s in np.unique(seg))
        return max(total / len(np.unique(seg)), 1e-6)

    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume, callback=None):
        prep = self._fit_preprocessing(trace)
        Y = prep.Y
        n, p = Y.shape
        q = int(self.latent_dim)
        mask = ~np.isnan(Y)
        # zero-mean GP per AP: centre each column on its training mean (GPmat's "bias")
        counts = mask.sum(0)
        self.y_mean_ = np.where(mask, Y, 0.0).sum(0) / np.maximum(counts, 1)
        Yc = np.where(mask, Y - self.y_mean_, 0.0)
        data = {"Y": jnp.asarray(Yc), "times": jnp.asarray(prep.times, dtype=jnp.float64),
                "segment": jnp.asarray(prep.segment)}
        if not mask.all():
            data["mask"] = jnp.asarray(mask.astype(np.float64))
        self._train_Yc, self._train_mask = Yc, mask

        sparse = n > int(self.full_gp_max_n)
        if sparse and "mask" in data:  # the sparse bound: blocks of scans where they pay
            data["mask"] = mask_for_fit(mask)
        tied = None if self.latent_lengthscale is None else float(self.latent_lengthscale)
        prior = "dynamics" if self.dynamics else ("gaussian" if self.gaussian_prior else "none")
        tau = jnp.full(q, self._timescale(prep)) if self.dynamics else None

        rng = np.random.default_rng(int(self.seed))
        # rounded: scikit-learn's ARPACK Isomap differs across processes at ~1e-15, which 1000
        # L-BFGS iterations amplify; rounding makes fits reproducible from the seed
        X0 = np.round(initial_latents(Y, q, self.init), 9) + 0.01 * rng.standard_normal((n, q))
        yvar, noise = initial_variances(np.mean(Yc[mask] ** 2) if mask.any() else np.nan,
                                        lambda v: 0.1 * v)
        values = {"variance": yvar, "lengthscales": np.ones(q), "noise": noise}
        K_np = self._fit_back_constraint(Y)
        if K_np is None:
            values["X"] = X0
        else:
            values["A"] = self.back_constraint_.initial_weights(K_np, X0)
        if sparse:
            values["Z"] = kmeans_inducing(X0, min(int(self.num_inducing), n), int(self.seed))
        params0 = unconstrain(values)
        if tied is not None:  # only the ratios are free: raw values are log ratios (0 = equal)
            params0["lengthscales"] = np.zeros(q)
        params0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params0.items()}
        K_bc = None if K_np is None else jnp.asarray(K_np)

        scale = float(max(mask.sum(), 1))
        settings = MapSettings(jnp.asarray(float(self.jitter)), jnp.asarray(scale))
        static = (sparse, prior)

        def on_good(params, history):
            checkpoint(FitProgress({k: np.asarray(v) for k, v in params.items()}, list(history),
                                   time.perf_counter() - start))

        start = time.perf_counter()
        res = minimize(negative_map, params0, args=(data, settings, K_bc, tau, tied),
                       static=static, max_iter=int(self.max_iter), time_budget=self.time_budget,
                       tol=self.tol, callback=callback, should_stop=should_stop,
                       on_good_params=None if checkpoint is None else on_good, scale=scale)
        params = {k: jnp.asarray(v) for k, v in res.params.items()}
        terms = _map_objective_jit(params, data, jitter=self.jitter * res.jitter_multiplier,
                                   sparse=sparse, prior=prior, K_bc=K_bc, timescale=tau,
                                   tied_scale=tied)

        P = _unpack_jit(params, K_bc, tied)
        self.params_ = {k: np.asarray(v) for k, v in res.params.items()}
        self.latent_mean_ = np.asarray(P["X"])
        self.latent_var_ = np.zeros_like(self.latent_mean_)
        self.kernel_variance_ = float(P["variance"])
        self.lengthscales_ = np.asarray(P["lengthscales"])
        self.noise_variance_ = float(P["noise"])
        self.inducing_ = None if P["Z"] is None else np.asarray(P["Z"])
        self.timescale_ = None if tau is None else np.asarray(tau)
        self.relevance_ = 1.0 / self.lengthscales_**2
        self.sparse_ = sparse
        self.terms_ = {k: float(v) for k, v in terms.items()}
        self.objective_ = float(res.objective_history[-1])
        self.fit_result_ = res
        self.effective_jitter_ = float(self.jitter * res.jitter_multiplier)
        self.fit_time_ = time.perf_counter() - start
        self._predictor = None

    # ------------------------------------------------------------------ prediction
    @property
    def predictor_(self) -> dict:
        """Arrays of the GP predictive distribution given the training X (see :func:`.gp.map_objective.predict`)."""
        self._check_fitted()
        if getattr(self, "_predictor", None) is None:
            X = jnp.asarray(self.latent_mean_)
            var, ls, s = self.kernel_variance_, jnp.asarray(self.lengthscales_), self.noise_variance_
            jit = self.effective_jitter_ * var
            Y, mask = jnp.asarray(self._train_Yc), self._train_mask
            if self.sparse_:
                post = sparse_posterior(Y, X, jnp.zeros_like(X), jnp.asarray(self.inducing_), var,
                                        ls, s, jit, None if mask.all() else jnp.asarray(mask * 1.0))
                if post.Sigma_inv.ndim == 3:  # per-AP posteriors under a mask: average variance
                    Sig = jnp.mean(post.Sigma_inv, axis=0)
                else:
                    Sig = post.Sigma_inv
                C, W, M = post.Z, post.beta, post.Kuu_inv - Sig
            else:
                n = X.shape[0]
                Kn = rbf_ard(X, X, var, ls) + (s + jit) * jnp.eye(n)
                Kinv = jnp.linalg.inv(Kn)
                Kinv = 0.5 * (Kinv + Kinv.T)
                if mask.all():
                    W = Kinv @ Y
                else:  # per AP: solve on the observed scans only
                    W = jnp.stack([self._masked_weights(Kn, Y[:, j], mask[:, j])
                                   for j in range(Y.shape[1])], axis=1)
                C, M = X, Kinv
            self._predictor = {"C": C, "W": W, "M": M, "variance": jnp.asarray(var),
                               "lengthscales": ls, "noise": jnp.asarray(s)}
        return self._predictor

    @staticmethod
    def _masked_weights(Kn, y, obs):
        idx = np.flatnonzero(obs)
        w = np.zeros(Kn.shape[0])
        if idx.size:
            w[idx] = np.linalg.solve(np.asarray(Kn)[np.ix_(idx, idx)], np.asarray(y)[idx])
        return jnp.asarray(w)

    def _predict_f(self, X):
        """(With missing readings the variance uses all training scans, a small approximation.)"""
        mean, var = predict(self.predictor_, jnp.asarray(X))
        return np.asarray(mean) + self.y_mean_, np.asarray(var)[:, None]

    def _infer(self, data: PreparedData, max_iter: int = 200):
        """Latent points of new scans (latent variance zeros).

        With back constraints: ``x* = K_y(y*, Y_train) A``. Without: maximise the GP predictive
        likelihood of ``y*`` over ``x*`` (all scans at once, L-BFGS), starting at the latent point
        of the nearest training scan in signal space.
        """
        Y = np.asarray(data.Y, float)
        k, q = Y.shape[0], self.latent_dim_
        if k == 0:
            return np.zeros((0, q)), np.zeros((0, q))
        ok = ~data.no_overlap
        if self.back_constraint_ is not None:
            X = self.back_constraint_.features(Y) @ self.params_["A"]
            return X, np.zeros_like(X)
        X0 = self.latent_mean_[nearest_signal(Y, self.train_signals_)].copy()
        obs = ~np.isnan(Y) & ok[:, None]
        Ys = np.where(obs, Y - self.y_mean_, 0.0)
        res = minimize(negative_predictive, {"X": jnp.asarray(X0)},
                       args=(self.predictor_, jnp.asarray(Ys), jnp.asarray(obs)), static=None,
                       max_iter=max_iter, tol=1e-10)
        X = np.where(ok[:, None], np.asarray(res.params["X"]), X0)
        return X, np.zeros_like(X)

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays["y_mean"] = self.y_mean_
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        model.y_mean_ = np.asarray(arrays["y_mean"], float)
        Y = model.train_signals_
        mask = ~np.isnan(Y)
        model._train_Yc, model._train_mask = np.where(mask, Y - model.y_mean_, 0.0), mask
        model._predictor = None
        return model
