"""The Bayesian GPLVM and the Diversified Generative Latent Variable Model (DGLVM).

The DGLVM objective (DGLVM paper eq. 6, with the bound of its eqs. 18-26; the terms of
:mod:`.gp`, composed once per fit by :meth:`DGLVM.build_objective`) is

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  +  lambda * log det R(q(X))  [- gamma * M(mu)]

* ``sum_j F_j``: the collapsed sparse-GP bound (:func:`.gp.bound.collapsed_bound`);
* ``p(X)``: standard normal (DGLVM paper eq. 22) or the dynamics prior over scan times
  (:func:`.gp.priors.kl_dynamics`);
* ``log det R``: the diversity prior (DGLVM paper eq. 13, :func:`.gp.diversity.log_det_R`);
  ``lambda = 0`` gives the plain Bayesian GPLVM (:class:`BayesianGPLVM`);
* ``M``: optional, not in the paper: the motion prior on the mean walk
  (:func:`.gp.priors.motion_penalty`: few sharp turns, steady pace), weight ``gamma = motion_prior``
  (0 by default).
* odometry (``odometry=True``, q = 2, not in the paper): ``p(X)`` is the odometry prior of
  :mod:`.odometry`: the latent space is the floor in metres, each walk's positions follow its
  phone's dead reckoning, rotated by a per-walk heading offset, scaled by a per-walk step-length
  factor, with a per-walk heading drift; the objective also subtracts ``P``, the prior of those
  per-walk parameters. The WiFi bound ties the walks together into one map.

Parameters optimised jointly by L-BFGS: the variational means (or back-constraint weights) and
variances, the inducing inputs Z, the kernel variance, ARD length scales, the noise variance and,
with dynamics, the time scales of the prior; with odometry, the per-walk heading offsets, step
factors and heading drifts. Positive quantities go through softplus
(:data:`.gp.parameters.PARAMS`).
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .._jax import jax, jnp
from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..walks.odometry import HEADING_OFFSET_SD, Odometry
from ..walks.placement import PLACEMENTS
from . import dglvm_odometry as odo_fit
from . import gp
from . import odometry as odo_prior
from .base import PreparedData
from .gp import diversity, not_heard
from .gp.bound import SparsePosterior, mask_for_fit, posterior_from_stats, predict_f, signal_stats
from .gp.objective import streamed_terms, terms_at
from .gp.parameters import unconstrain, unpack_jit
from .fit import lbfgs
from .fit.records import FitResult
from .gp_base import GPLatentModel, initial_variances
from .init import check_init, initial_latents, kmeans_inducing
from .stages import stage

__all__ = ["DGLVM", "BayesianGPLVM"]

#: above this many scans the diversity term uses the minibatch (block) estimate of log det R
EXACT_LOGDET_MAX_N = 600
#: ``odometry_placement`` values: "pose_graph" (the default) is "path_loss" with the pose graph
#: refining the vote's map where the vote joined every walk (:func:`wifislam.walks.graph.refine_placement`)
ODOMETRY_PLACEMENTS = ("pose_graph",) + PLACEMENTS


_posterior_from_stats_jit = jax.jit(posterior_from_stats)
_predict_jit = jax.jit(predict_f)


#: ``preprocessing="auto"`` of an odometry model treats an AP not heard as a censored reading up
#: to this many APs, and as a -92 dBm reading above (the per-AP bound keeps one m x m psi2 and
#: Cholesky per AP; its cost: docs/decisions.md, "Preprocessing")
MISSING_MAX_APS = 500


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
    preprocessing : a :class:`~wifislam.data.Preprocessing` or its method name; "auto"
        (default): "censored" with odometry on at most :data:`MISSING_MAX_APS` APs (an AP not
        heard is a reading below the walk's sensitivity, or one the scan missed:
        :mod:`.gp.not_heard`; "missing" where the stochastic solver fits), else "uw-classic"
    jitter : Kuu jitter relative to the kernel variance (``Kuu + jitter * variance * I``)
    diversity_jitter : added to the unit diagonal of R before its Cholesky
    diversity_block_size : None = exact log det R when n <= 600 (``EXACT_LOGDET_MAX_N``), else
        random blocks of 256 scans (exact costs O(n^3)); an int forces blocks of that size; 0
        forces the exact term
    max_iter, time_budget, tol : L-BFGS limits (iterations, seconds, relative reduction)
    n_restarts : fits from seeds ``seed .. seed + n_restarts - 1``, the highest objective kept
    seed : seeds k-means of the inducing inputs, the small perturbation of the initial latents,
        and the diversity blocks
    min_ap_scans : drop APs heard in fewer training scans
    motion_prior : gamma, weight of the motion prior on the mean walk (not in the paper; 0 = off):
        ``gamma * (total turning / mean step + sum (step / mean step - 1)^2)``, see
        :func:`.gp.priors.motion_penalty`
    odometry : the odometry prior (:mod:`.odometry`, needs ``latent_dim=2`` and inertial streams
        for every walk, ``trace.inertial``): latent positions in metres that follow each walk's
        pedestrian dead reckoning (:mod:`wifislam.walks.pdr`), with a learned heading offset,
        step-length factor and heading drift per walk. It replaces the dynamics prior (the
        ``dynamics`` setting is then ignored); diversity and motion priors still apply. The
        latent means start at the PDR tracks, placed relative to each other by WiFi similarity
        (``odometry_placement``; a string ``init`` is ignored, an init array is taken in
        metres, not rescaled), the length scales at :data:`.odometry.LENGTHSCALE` metres, and
        the fixed-noise first stage is skipped (``init_noise_iters`` is ignored).
        Each walk also gets a signal offset on every AP (:data:`.odometry.AP_OFFSET_SD`), and the
        WiFi loop closures between walks enter the objective (``closure_weight``).
    odometry_noise : multiplier of the PDR displacement variances (1 = the PDR noise model of
        :func:`wifislam.walks.pdr.displacements_at`, whose heading error of 0.25 rad per scan
        interval was fitted with each walk only rigidly aligned, so it counts the slowly varying
        heading error that the per-walk offset and drift now model)
    closure_weight : with odometry, the weight of the WiFi loop closures' robust likelihood in
        the objective (:class:`.gp.Closures`: the pose graph's closures, Cauchy loss,
        sd 2 m; evaluated at the latent means; the "svi" solver estimates it per batch,
        :class:`.gp.MinibatchClosures`); 1 = the likelihood as it is, 0 = none
    odometry_placement : how the walks are placed before the fit
        (:func:`wifislam.walks.placement.place_walks_for_fit`): "pose_graph" (default): the WiFi-similarity
        vote; where it joined every walk (its closures connect them all: the repetitions of a
        route), then the pose graph of the WiFi closures (:func:`wifislam.walks.graph.refine_placement`;
        not with ``closure_weight=0``, which leaves the fit without closures), else each walk
        moved rigidly by a log-distance path-loss model with unknown APs; "path_loss" (the same
        without the pose graph) or "place_walks" (the vote alone)

    solver : "lbfgs" (the collapsed bound, full batch, L-BFGS), "svi" (stochastic variational
        fitting with minibatches of contiguous stretches of walks and an explicit q(U), memory
        independent of n: :mod:`.fit.svi`; ``max_iter`` and ``init_noise_iters`` then count epochs;
        no back constraints) or "auto" (default): "svi" from
        :data:`.fit.svi.AUTO_SVI_MIN_SCANS` training scans on unless back constraints are on,
        else "lbfgs"
    batch_size : scans per minibatch of the "svi" solver (None: :data:`.fit.svi.DEFAULT_BATCH_SIZE`)

    With odometry, the fitted attributes ``heading_offset_`` (radians), ``step_scale_``,
    ``heading_drift_`` (rad/s), each one per walk (segment id), and ``odometry_`` (the
    :class:`wifislam.walks.odometry.Odometry` used) are set; without, they are None. ``transform`` and
    ``localize`` of a trace with inertial streams infer its walks jointly under their own odometry
    (each with its own heading offset, step factor and drift); without them, scans are inferred
    independently under a Gaussian with the training map's mean and spread.

    The objective a fit maximises is composed from these settings by :meth:`build_objective`
    (a :class:`.gp.Objective`; a subclass may add terms there) and optimised by the solvers of
    :mod:`.fit`. The measurements behind the defaults: docs/decisions.md.

    ``fit(trace, *, checkpoint=None, should_stop=None, resume=None, callback=None)`` honours all
    four hooks: a ``checkpoint`` gets a :class:`~.fit.records.FitProgress` after every iteration,
    which ``resume`` continues (:attr:`supports_resume`); ``callback(iteration, objective)`` is
    called after every L-BFGS iteration (every epoch of the "svi" solver).
    """

    method = "dglvm"
    supports_resume = True
    supports_callback = True
    supports_anchors = True  # with odometry=True (:mod:`.odometry`)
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
        preprocessing="auto",
        jitter: float = 1e-6,
        diversity_jitter: float = diversity.DIVERSITY_JITTER,
        diversity_block_size: int | None = None,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        n_restarts: int = 1,
        seed: int = 0,
        min_ap_scans: int = 1,
        motion_prior: float = 0.0,
        odometry: bool = False,
        odometry_noise: float = 0.1,
        odometry_placement: str = "pose_graph",
        closure_weight: float = 1.0,
        solver: str = "auto",
        batch_size: int | None = None,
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
        self.min_ap_scans = min_ap_scans
        self.motion_prior = motion_prior
        self.odometry = odometry
        self.odometry_noise = odometry_noise
        self.odometry_placement = odometry_placement
        self.closure_weight = closure_weight
        self.solver = solver
        self.batch_size = batch_size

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
        if self.odometry and int(self.latent_dim) != 2:
            raise WifiSlamError(f"odometry needs latent_dim=2 (the latent space is the floor in "
                                f"metres), got latent_dim={self.latent_dim}")
        if not float(self.closure_weight) >= 0:
            raise WifiSlamError(f"closure_weight must be >= 0, got {self.closure_weight}")
        if not float(self.odometry_noise) > 0:
            raise WifiSlamError(f"odometry_noise must be positive, got {self.odometry_noise}")
        if self.odometry_placement not in ODOMETRY_PLACEMENTS:
            raise WifiSlamError(f"unknown odometry_placement {self.odometry_placement!r}; choose "
                                f"one of {', '.join(ODOMETRY_PLACEMENTS)}")
        if self.solver not in ("auto", "lbfgs", "svi"):
            raise WifiSlamError(f"unknown solver {self.solver!r}; choose 'auto', 'lbfgs' or 'svi'")
        if self.solver == "svi" and self.back_constraints:
            raise WifiSlamError("solver='svi' does not support back constraints (an n x n "
                                "feature matrix); use solver='lbfgs'")
        if self.batch_size is not None and int(self.batch_size) < 2:
            raise WifiSlamError(f"batch_size must be at least 2, got {self.batch_size}")

    @property
    def _dynamics_on(self) -> bool:
        """Whether the dynamics prior is used (odometry replaces it)."""
        return bool(self.dynamics) and not self.odometry

    def _solver_for(self, n: int) -> str:
        """The solver a fit of ``n`` scans uses ("auto" resolved, see the class docstring)."""
        if self.solver != "auto":
            return self.solver
        from .fit.svi import AUTO_SVI_MIN_SCANS

        return "svi" if n >= AUTO_SVI_MIN_SCANS and not self.back_constraints else "lbfgs"

    @property
    def solver_used_(self) -> str:
        """The solver that fitted this model: "lbfgs" or "svi" (``solver="auto"`` resolved by the
        number of training scans, :data:`.fit.svi.AUTO_SVI_MIN_SCANS`)."""
        self._check_fitted()
        return self._solver_for(int(np.shape(self.latent_mean_)[0]))

    def _blocks(self, n, seed):
        b = self.diversity_block_size
        if self.diversity <= 0 or b == 0 or (b is None and n <= EXACT_LOGDET_MAX_N):
            return None
        b = 256 if b is None else int(b)
        return None if b >= n else jnp.asarray(diversity.block_partition(n, b, seed))

    # ------------------------------------------------------------------ fitting
    def fit_with_odometry(self, trace: ScanTrace, odometry: Odometry, *, anchors=None,
                          checkpoint=None, should_stop=None, resume=None, callback=None):
        """:meth:`fit` (``odometry=True``) with the given :class:`wifislam.walks.odometry.Odometry` of
        ``trace``'s scans (displacements and variances) instead of the PDR of
        ``trace.inertial``: another dead-reckoning source, or a simulation. Returns self."""
        if not self.odometry:
            raise WifiSlamError("fit_with_odometry needs a model with odometry=True")
        if not isinstance(odometry, Odometry):
            raise WifiSlamError(f"odometry must be an Odometry, got {type(odometry).__name__}")
        return self._fit_with(trace, {"anchors": anchors, "odometry": odometry},
                              checkpoint=checkpoint, should_stop=should_stop, resume=resume,
                              callback=callback)

    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume, callback=None,
             anchors=None, odometry=None):
        """The fit (see :meth:`.base.LatentModel.fit`); with ``n_restarts`` the highest objective
        is kept. ``resume`` continues its stage: the fit goes on to ``max_iter`` iterations in
        all, with one continuous objective history. ``odometry``: from
        :meth:`fit_with_odometry`."""
        odo = odo_fit.training_odometry(trace, anchors, odometry) if self.odometry else None
        prep = self._fit_preprocessing(trace)
        X_odo = None
        if odo is not None:
            odo, X_odo = self._place_walks(trace, odo, resume)
        K_np = self._fit_back_constraint(prep.Y)
        K_bc = None if K_np is None else jnp.asarray(K_np)
        start = time.perf_counter()
        with stage(f"fitting the {type(self).__name__} ({self._solver_for(prep.Y.shape[0])}, "
                   f"{prep.Y.shape[0]} scans x {prep.Y.shape[1]} APs)"):
            hooks = {"callback": callback, "checkpoint": checkpoint, "should_stop": should_stop}
            best = self._restarts(prep, K_bc, start, hooks, resume, odo, X_odo)
        self._set_fitted(*best)

    def _restarts(self, prep, K_bc, start, hooks, resume, odo, X_odo):
        """The fit from ``n_restarts`` seeds: ``(result, aux, seed)`` of the highest objective."""
        best = None
        for r in range(max(1, int(self.n_restarts))):
            seed = int(self.seed) + r
            budget = None if self.time_budget is None else self.time_budget - (time.perf_counter() - start)
            res, aux = self._fit_once(prep, seed, K_bc, budget, hooks,
                                      resume if r == 0 else None, odo=odo, X_odo=X_odo)
            if best is None or res.objective_history[-1] > best[0].objective_history[-1]:
                best = (res, aux, seed)
        return best

    def _place_walks(self, trace: ScanTrace, odo: Odometry, resume):
        """``(odo with its WiFi closures, (means, heading offsets))``: where the walks start
        (:func:`.dglvm_odometry.starting_walks`); sets :attr:`placement_`."""
        rssi = trace.select_aps(self.ap_ids_).rssi
        with stage("WiFi loop closures between the walks"):
            odo = odo_fit.with_wifi_closures(rssi, odo, self.closure_weight)
        with stage("placing the walks (similarity vote, then radio model or pose graph)"):
            X, heading, summary = odo_fit.starting_walks(
                rssi, odo, self.odometry_placement, self.init, resume=resume,
                n_restarts=self.n_restarts)
        if summary is not None:
            self.placement_ = summary
        if isinstance(self.init, str):
            self.placement_ += odo_fit.describe_terms(odo, self.closure_weight,
                                                    self.preprocessing_.method, self._censored)
        return odo, (X, heading)

    def _resolved_preprocessing(self, n_aps: int | None = None, n_scans: int | None = None):
        """``preprocessing="auto"``: with odometry on at most :data:`MISSING_MAX_APS` APs
        (``n_aps``; None, before the fit, counts as at most), "censored" (:mod:`.gp.not_heard`), or
        "missing" where the stochastic solver fits ``n_scans`` scans (it has no censored
        term); else "uw-classic"."""
        spec = self.preprocessing
        if isinstance(spec, str) and spec == "auto":
            if not self.odometry or (n_aps is not None and n_aps > MISSING_MAX_APS):
                return "uw-classic"
            svi = n_scans is not None and self._solver_for(n_scans) == "svi"
            return "missing" if svi else "censored"
        return spec

    def _initial_params(self, prep: PreparedData, seed: int, K_bc, X_odo=None, n_walks=0):
        Y = prep.Y
        n, p = Y.shape
        q = int(self.latent_dim)
        m = min(int(self.num_inducing), n)
        rng = np.random.default_rng(seed)
        X_start = initial_latents(Y, q, self.init) if X_odo is None else X_odo[0]
        X0 = X_start + 0.01 * rng.standard_normal((n, q))
        Z0 = kmeans_inducing(X0, m, seed)
        with warnings.catch_warnings():  # every reading NaN: no spread (a unit start)
            warnings.simplefilter("ignore", RuntimeWarning)
            yvar, noise = initial_variances(np.nanvar(Y), lambda v: v / float(self.init_snr))
        ell = 1.0 if X_odo is None else odo_prior.LENGTHSCALE
        n_ell = q if X_odo is None else 1  # odometry: one length scale, the floor is isotropic
        values = {"S": np.full((n, q), self.init_variance), "Z": Z0, "variance": yvar,
                  "lengthscales": np.full(n_ell, ell), "noise": noise}
        if K_bc is None:
            values["mu"] = X0
        else:
            values["A"] = self.back_constraint_.initial_weights(np.asarray(K_bc), X0)
        if self._dynamics_on and self.dynamics_timescale is None:
            dur = max(float(np.ptp(prep.times)), 1.0)
            values["timescale"] = np.full(q, dur * float(self.init_timescale))
        params = unconstrain(values)
        if self._censored and np.isnan(prep.Y).any():  # the miss rate's logit (nothing to
            # learn it from, and no censored term, where every scan heard every AP)
            eps = not_heard.INITIAL_MISS_RATE
            params[not_heard.PARAM] = np.log(eps / (1.0 - eps))
        if X_odo is not None:  # raw per-walk parameters: factor 1, no drift, no signal offset
            params.update(odo_prior.initial_walk_params(n_walks, Y.shape[1]))
            params["odo_heading"] = np.asarray(X_odo[1], float) / HEADING_OFFSET_SD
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
            d["mask"] = mask_for_fit(mask)  # blocks of scans where they pay (many APs)
            if self._censored:  # each walk's sensitivity (.not_heard)
                d["censor_s"] = jnp.asarray(not_heard.sensitivities(Y, prep.segment))
                if Y.shape[1] > MISSING_MAX_APS:  # the local censored bound's cells
                    d["censor_cells"] = not_heard.local_cells(mask)
        return d

    @property
    def _censored(self) -> bool:
        """Whether the fit reads "not heard" as a censored reading (preprocessing "censored",
        :mod:`.gp.not_heard`)."""
        prep = getattr(self, "preprocessing_", None)
        return prep is not None and prep.method == "censored"

    def build_objective(self, *, odometry=None, blocks=None, fixed_timescale=None,
                        censored: bool = False, n_aps: int = 0) -> gp.Objective:
        """The objective this model fits (DGLVM paper eq. 6): where its settings become terms.

        * likelihood: where ``censored`` (preprocessing "censored" and readings not heard),
          :class:`.gp.Censored`, or above :data:`MISSING_MAX_APS` APs (``n_aps``) its local
          bound (:class:`.gp.CensoredAugmented` with :data:`.gp.not_heard.FAR_DEPTH`: the cost of
          the dense bound); else :class:`.gp.Gaussian`; with ``odometry``, each walk's signal
          offsets are taken out of its readings;
        * latent prior: :class:`.gp.Odometry` with ``odometry`` (its frame fixed by two or more
          anchors), else :class:`.gp.Dynamics` (``dynamics``; ``fixed_timescale`` (q,) or None),
          else :class:`.gp.StandardNormal`;
        * penalties: :class:`.gp.Diversity` (``diversity`` > 0; ``blocks`` (k, b) or None:
          exact), :class:`.gp.Motion` (``motion_prior``, reported at 0 too) and, with
          ``odometry`` that has closures and ``closure_weight`` > 0, :class:`.gp.Closures`.

        odometry : the fit's :class:`wifislam.walks.odometry.Odometry` (with its closures), or None

        A subclass may extend the result (:meth:`.gp.Objective.with_penalty`) to fit more terms.
        """
        walk_offsets = odometry is not None
        jitter = jnp.asarray(float(self.jitter))
        if censored and int(n_aps) > MISSING_MAX_APS:
            likelihood = gp.CensoredAugmented(jitter, walk_offsets,
                                              local_depth=not_heard.FAR_DEPTH)
        else:
            likelihood = (gp.Censored if censored else gp.Gaussian)(jitter, walk_offsets)
        if odometry is not None:
            fixed = odometry.n_anchors >= 2  # the map is in the building's frame
            prior = gp.Odometry(centre_scale=not fixed, free_rotation=fixed)
        elif self._dynamics_on:
            prior = gp.Dynamics(fixed_timescale)
        else:
            prior = gp.StandardNormal()
        penalties = []
        if float(self.diversity) > 0:
            penalties.append(gp.Diversity(jnp.asarray(float(self.diversity)),
                                          jnp.asarray(float(self.diversity_jitter)), blocks))
        penalties.append(gp.Motion(jnp.asarray(float(self.motion_prior))))
        closures = None if odometry is None else gp.Closures.of(odometry, self.closure_weight)
        if closures is not None:
            penalties.append(closures)
        return gp.Objective(likelihood, prior, tuple(penalties))

    def _full_data(self, prep, odo, heard):
        """The device arrays of the full-batch objective (what the terms of
        :meth:`build_objective` read)."""
        data = self._data_dict(prep)
        if odo is not None:
            data["odometry"] = odo_prior.odometry_arrays(odo, self.odometry_noise, heard)
        return data

    def _fit_once(self, prep, seed, K_bc, budget, hooks: dict, resume=None, odo=None, X_odo=None):
        """One fit from ``seed`` by the model's solver: ``(result, aux)`` (:meth:`_fitted_aux`);
        ``hooks``: ``callback``, ``checkpoint``, ``should_stop`` (see :meth:`fit`)."""
        n, p = prep.Y.shape
        heard = None if odo is None else odo_prior.heard_mask(self.preprocessing_, prep.Y)
        blocks = self._blocks(n, seed)
        fixed_tau = (None if self.dynamics_timescale is None or not self._dynamics_on
                     else jnp.full(int(self.latent_dim), float(self.dynamics_timescale)))
        objective = self.build_objective(
            odometry=odo, blocks=blocks, fixed_timescale=fixed_tau,
            censored=self._censored and bool(np.isnan(prep.Y).any()), n_aps=p)
        if self._solver_for(n) == "svi":
            small = self._latent_data(prep, odo)
            res = self._fit_svi(prep, small, odo, heard, seed, budget, hooks, resume, X_odo,
                                objective)
            return res, self._streamed_aux(res, prep, small, odo, heard, objective, fixed_tau)
        data = self._full_data(prep, odo, heard)
        params0 = None if resume is not None else self._initial_params(
            prep, seed, K_bc, X_odo, 0 if odo is None else odo.n_walks)
        # with odometry the latent points have their shape from the start: no fixed-noise stage
        # (docs/decisions.md, "The odometry model's settings")
        warm = 0 if odo is not None else min(int(self.init_noise_iters), int(self.max_iter))
        res = lbfgs.fit_in_stages(
            objective, data, params0, scale=float(n * p), max_iter=int(self.max_iter),
            warm_iters=warm, K_bc=K_bc, time_budget=budget, tol=self.tol,
            fixed=lambda P0: odo_fit.fixed_offsets(P0, odo, heard, self._censored), resume=resume,
            **hooks)
        return res, self._fitted_aux(res, data, objective, K_bc, fixed_tau, odo)

    def _fitted_aux(self, res, data, objective, K_bc, fixed_tau, odo):
        """What :meth:`_set_fitted` needs besides the result: the terms of the objective at the
        fitted parameters (the collapsed bound, whichever solver fitted them)."""
        params = {k: jnp.asarray(v) for k, v in res.params.items()}
        terms = terms_at(objective.scaled_jitter(res.jitter_multiplier), params, data, K_bc)
        return {"terms": {k: float(v) for k, v in terms.items()}, "K_bc": K_bc,
                "fixed_tau": fixed_tau, "odometry": odo}

    def _latent_data(self, prep, odo) -> dict:
        """The O(n) arrays of the objective's terms besides the data term (times, segment, the
        odometry's arrays without ``heard``), on the device."""
        small = {"times": jnp.asarray(prep.times), "segment": jnp.asarray(prep.segment)}
        if odo is not None:
            small["odometry"] = odo_prior.odometry_arrays(odo, self.odometry_noise, None)
        return small

    def _streamed_aux(self, res, prep, small, odo, heard, objective, fixed_tau):
        """:meth:`_fitted_aux` of a stochastic fit without the (n, p) signals on the device
        (:func:`.gp.objective.streamed_terms`); ``small``: :meth:`_latent_data`."""
        P = unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, None)
        terms = streamed_terms(objective.scaled_jitter(res.jitter_multiplier), P, prep.Y, small,
                               heard)
        return {"terms": {k: float(v) for k, v in terms.items()}, "K_bc": None,
                "fixed_tau": fixed_tau, "odometry": odo}

    def _fit_svi(self, prep, small, odo, heard, seed, budget, hooks, resume, X_odo, objective):
        """The stochastic variational fit (:func:`.fit.svi.fit_svi`) from the same starting point as
        the L-BFGS fit; ``max_iter`` and ``init_noise_iters`` count epochs. The (n, p) signals
        (NaN where missing) and ``heard`` stay in host memory: only batches reach the device."""
        from .fit import svi

        params0 = self._initial_params(prep, seed, None, X_odo, 0 if odo is None else odo.n_walks)
        svi_data = {"Y": prep.Y, **small}  # small: _latent_data
        if odo is not None:
            svi_data["heard"] = heard
        mu0 = np.asarray(params0["mu"])
        cfg = svi.SviConfig(
            batch_size=int(self.batch_size or svi.DEFAULT_BATCH_SIZE),
            latent_scale=float(np.sqrt(np.mean(mu0.var(0)))) or 1.0,
            warm_epochs=0 if X_odo is not None else min(int(self.init_noise_iters),
                                                         int(self.max_iter)))
        return svi.fit_svi(params0, svi_data, objective, cfg, max_epochs=int(self.max_iter),
                           seed=seed, time_budget=budget, resume=resume, **hooks)

    def _set_fitted(self, res: FitResult, aux, seed):
        P = unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, aux["K_bc"])
        self.params_ = {k: np.asarray(v) for k, v in res.params.items()}
        self.latent_mean_ = np.asarray(P["mu"])
        self.latent_var_ = np.asarray(P["S"])
        self.inducing_ = np.asarray(P["Z"])
        self.kernel_variance_ = float(P["variance"])
        self.lengthscales_ = np.asarray(P["lengthscales"])
        self.noise_variance_ = float(P["noise"])
        self.timescale_ = None
        if self._dynamics_on:
            tau = P["timescale"] if aux["fixed_tau"] is None else aux["fixed_tau"]
            self.timescale_ = np.asarray(tau)
        self.odometry_ = aux.get("odometry")
        vars(self).update(odo_fit.fitted_walks(P, self.odometry_))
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
        """The optimal q(U) given the training q(X) (computed once, on demand); with odometry, of
        the training signals less each walk's signal offset (:attr:`signal_offset_`)."""
        self._check_fitted()
        if getattr(self, "_posterior", None) is None:
            Y = self.train_signals_
            offset = heard = None
            if getattr(self, "signal_offset_", None) is not None:
                heard = odo_prior.heard_mask(self.preprocessing_, Y)
                offset = self.signal_offset_[self.train_segment_]
            # streamed over chunks of scans: no (n, p) array on the device, whatever n is
            st = signal_stats(Y, self.latent_mean_, self.latent_var_, jnp.asarray(self.inducing_),
                              self.kernel_variance_, jnp.asarray(self.lengthscales_), offset, heard)
            self._posterior = _posterior_from_stats_jit(
                st, jnp.asarray(self.inducing_), self.kernel_variance_,
                jnp.asarray(self.lengthscales_), self.noise_variance_,
                self.effective_jitter_ * self.kernel_variance_)
        return self._posterior

    @property
    def miss_rate_(self) -> float | None:
        """With preprocessing "censored": the learned rate at which a scan misses an AP it
        would hear (:mod:`.gp.not_heard`); else None, and None too where every training scan heard
        every AP (nothing was censored, so there was nothing to learn it from)."""
        self._check_fitted()
        raw = self.params_.get(not_heard.PARAM)
        return None if raw is None else float(not_heard.miss_rate(jnp.asarray(raw)))

    def _predict_f(self, X):
        mean, var = _predict_jit(self.posterior_, jnp.asarray(X))
        return np.asarray(mean) + not_heard.signal_level(self), np.asarray(var)

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update(odo_fit.save_arrays(self))
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        model._posterior = None
        vars(model).update(odo_fit.load_attributes(arrays))
        return model

    # ------------------------------------------------------------------ new scans
    def _prepare(self, trace: ScanTrace, warn: bool = False) -> PreparedData:
        """As :meth:`.base.LatentModel._prepare`; for a fitted odometry model, with the trace's
        own odometry when every walk has inertial streams."""
        data = super()._prepare(trace, warn)
        if getattr(self, "odometry_", None) is not None and trace.has_inertial:
            data = odo_fit.OdometryData(**vars(data), odometry=Odometry.from_trace(trace))
        return data

    def _infer(self, data: PreparedData, joint: bool | None = None, max_iter: int = 150):
        """Test-time inference of q(x*) with the model fixed (see :func:`.inference.infer_latents`;
        an odometry model: :func:`.inference.infer_latents_odometry`)."""
        from .inference import infer_latents, infer_latents_odometry

        if getattr(self, "odometry_", None) is not None:
            odo = getattr(data, "odometry", None) if joint is not False else None
            return infer_latents_odometry(self, data, odo, max_iter=max_iter)

        return infer_latents(self, data, joint=self._dynamics_on if joint is None else joint,
                             max_iter=max_iter)

    def transform(self, trace: ScanTrace, joint: bool | None = None):
        """Infer q(x*) for each scan of ``trace``: (mean, var), each (k, q).

        joint : infer the whole trace jointly under the dynamics prior (default: when the model
            has one); False treats scans independently (vectorised with ``vmap``). An odometry
            model infers a trace with inertial streams jointly under its own odometry (unless
            ``joint=False``), else scan by scan.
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
        preprocessing="auto",
        jitter: float = 1e-6,
        diversity_jitter: float = diversity.DIVERSITY_JITTER,
        diversity_block_size: int | None = None,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        n_restarts: int = 1,
        seed: int = 0,
        min_ap_scans: int = 1,
        motion_prior: float = 0.0,
        odometry: bool = False,
        odometry_noise: float = 0.1,
        odometry_placement: str = "pose_graph",
        closure_weight: float = 1.0,
        solver: str = "auto",
        batch_size: int | None = None,
    ):
        settings = dict(locals())
        settings.pop("self")
        settings.pop("__class__", None)  # the cell of super()
        super().__init__(**settings)
