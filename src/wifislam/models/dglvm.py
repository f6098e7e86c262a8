"""The Bayesian GPLVM and the Diversified Generative Latent Variable Model (DGLVM).

The DGLVM objective (DGLVM paper eq. 6, with the bound of its eqs. 18-26; the terms of
:mod:`.gp`, composed once per fit by :meth:`DGLVM.build_objective`) is

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  +  lambda * log det R(q(X))  [- gamma * M(mu)]

* ``sum_j F_j``: the collapsed sparse-GP bound (:func:`.gp.bound.collapsed_bound`);
* ``p(X)``: standard normal (DGLVM paper eq. 22) or the dynamics prior over scan times
  (:func:`.gp.priors.kl_dynamics`);
* ``log det R``: the diversity prior (DGLVM paper eq. 13, :func:`.gp.diversity.log_det_R`);
  ``lambda = 0`` gives the plain Bayesian GPLVM (:class:`.bgplvm.BayesianGPLVM`);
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

import numpy as np

from .._jax import jax, jnp
from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..walks.floor_plan import WALKABLE_CAP_M, WALKABLE_WEIGHT
from ..walks.odometry import Odometry
from . import dglvm_fitting as fitting
from . import dglvm_odometry as odo_fit
from . import dglvm_setup as setup
from . import gp
from .prepared import PreparedData
from .dglvm_setup import (  # noqa: F401 (documented here)
    EXACT_LOGDET_MAX_N, MISSING_MAX_APS, ODOMETRY_PLACEMENTS,
)
from .gp import diversity, not_heard
from .gp.bound import SparsePosterior, predict_f
from .gp_base import GPLatentModel
from .stages import stage

__all__ = ["DGLVM"]


_predict_jit = jax.jit(predict_f)

#: starting values that were constructor settings once, now fixed (:mod:`.dglvm_setup`)
RETIRED_SETTINGS = {"init_variance": setup.INIT_VARIANCE, "init_snr": setup.INIT_SNR,
                    "init_timescale": setup.INIT_TIMESCALE,
                    "diversity_jitter": diversity.DIVERSITY_JITTER}


class DGLVM(GPLatentModel):
    """Diversified Generative Latent Variable Model (DGLVM paper section 4).

    Parameters
    ----------
    latent_dim : q, latent dimensions (the paper: 10; 2 makes the latent space a map)
    num_inducing : m, inducing points (at most the number of scans)
    diversity : lambda, weight of ``log det R`` (the paper: 0.01; 0 = Bayesian GPLVM)
    dynamics : the dynamics prior over scan times instead of N(0, I)
    dynamics_timescale : fixed OU time scale (s), or None to learn one per dimension
    back_constraints : latent means as kernel regression on the signals ("lbfgs" only)
    init : "pca", "isomap" or an (n, q) array of starting means (:func:`.init.initial_latents`;
        the other starting values: :mod:`.dglvm_setup`)
    init_noise_iters : first iterations (epochs for "svi") with the noise variance held at its
        initial value; 0 disables
    preprocessing : a :class:`~wifislam.data.Preprocessing` or its method name; "auto": with
        odometry on at most :data:`MISSING_MAX_APS` APs "censored" (:mod:`.gp.not_heard`;
        "missing" where the "svi" solver fits), else "uw-classic"
    jitter : Kuu jitter relative to the kernel variance (R's: :data:`.gp.diversity.DIVERSITY_JITTER`)
    diversity_block_size : None: exact log det R up to :data:`EXACT_LOGDET_MAX_N` scans, else
        random blocks of 256 scans; an int: blocks of that size; 0: exact
    max_iter, time_budget, tol : solver limits (iterations, seconds, relative reduction)
    n_restarts : fits from seeds ``seed .. seed + n_restarts - 1``, the highest objective kept
    seed : seeds the inducing inputs' k-means, the initial latents' perturbation, the blocks
    min_ap_scans : drop APs heard in fewer training scans
    motion_prior : gamma, weight of the motion prior on the mean walk
        (:func:`.gp.priors.motion_penalty`; not in the paper; 0 = off)
    odometry : the odometry prior (:mod:`.odometry`; needs ``latent_dim=2`` and every walk's
        inertial streams): latent positions in metres following each walk's dead reckoning
        (:mod:`wifislam.walks.pdr`) with a learned heading offset, step factor, heading drift
        and per-AP signal offset per walk, and the WiFi loop closures between walks in the
        objective. It replaces the dynamics prior; the means start at the placed PDR tracks
        (``odometry_placement``; a string ``init`` is ignored, an array is in metres), the length
        scale at :data:`.odometry.LENGTHSCALE` metres, without the fixed-noise stage
    odometry_noise : multiplier of the PDR displacement variances
        (:func:`wifislam.walks.pdr.displacements_at`)
    closure_weight : weight of the WiFi loop closures' robust likelihood (:class:`.gp.Closures`;
        per batch with "svi", :class:`.gp.MinibatchClosures`); 0 = none. The defaults of this and
        ``odometry_noise`` (10, 0.05) were chosen together on the IPIN 2023 development routes,
        the ILC floors and the simulated phone floors (``docs/decisions.md``)
    odometry_placement : how the walks are placed before the fit
        (:func:`wifislam.walks.placement.place_walks_for_fit`): "pose_graph" (default: the
        WiFi-similarity vote, a path-loss model where the vote did not join every walk, then
        the pose graph of the closures), "path_loss" (without the pose graph) or "place_walks"
        (the vote alone)
    solver : "lbfgs" (collapsed bound, full batch), "svi" (minibatches, explicit q(U), memory
        independent of n: :mod:`.fit.svi`) or "auto": "svi" from
        :data:`.fit.svi.AUTO_SVI_MIN_SCANS` scans unless back constraints are on
    batch_size : scans per "svi" minibatch (None: :data:`.fit.svi.DEFAULT_BATCH_SIZE`)
    floor_plan : with odometry, the floor's plan (a GeoJSON file or a
        :class:`~wifislam.walks.floor_plan.FloorPlan`), or None: the placed walks are put on
        it (:func:`.dglvm_odometry.walks_on_plan`) and the objective holds every scan to its
        walkable space (:class:`.gp.Walkable`), so the map comes out in the plan's frame

    With odometry, ``heading_offset_`` (rad), ``step_scale_``, ``heading_drift_`` (rad/s), one per
    walk, ``signal_offset_`` (walks, APs) and ``odometry_`` are set; without, None. ``transform`` of
    a trace with inertial streams infers its walks jointly under their own odometry; without,
    scan by scan.

    :meth:`build_objective` composes the objective from these settings (a subclass may add
    terms there); :mod:`.fit` optimises it. ``fit`` honours ``checkpoint`` (a
    :class:`~.fit.records.FitProgress` per iteration), ``resume``, ``should_stop`` and
    ``callback(iteration, objective)``. The defaults' measurements: docs/decisions.md.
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
        init_noise_iters: int = 100,
        preprocessing="auto",
        jitter: float = 1e-6,
        diversity_block_size: int | None = None,
        max_iter: int = 1000,
        time_budget: float | None = None,
        tol: float = 1e-9,
        n_restarts: int = 1,
        seed: int = 0,
        min_ap_scans: int = 1,
        motion_prior: float = 0.0,
        odometry: bool = False,
        odometry_noise: float = 0.05,
        odometry_placement: str = "pose_graph",
        closure_weight: float = 10.0,
        solver: str = "auto",
        batch_size: int | None = None,
        floor_plan=None,
    ):
        settings = dict(locals())  # scikit-learn's contract: each setting an attribute, as given
        settings.pop("self")
        vars(self).update(settings)

    # ------------------------------------------------------------------ settings
    def _validate_params(self):
        super()._validate_params()
        setup.validate(self)

    @classmethod
    def _settings_from_json(cls, settings: dict) -> dict:
        """As :meth:`.base.LatentModel._settings_from_json`, without the starting values that
        were settings once (:data:`RETIRED_SETTINGS`) where a saved model holds them at the
        value they now have; another value cannot be honoured and is refused."""
        out = super()._settings_from_json(settings)
        for name, value in RETIRED_SETTINGS.items():
            if name in out and out.pop(name) != value:
                raise WifiSlamError(f"this model was saved with {name}={settings[name]!r}, a "
                                    f"setting the DGLVM no longer takes (now fixed at {value})")
        return out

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
            odo, X_odo = odo_fit.place_walks(self, trace, odo, resume)
        K_np = self._fit_back_constraint(prep.Y)
        K_bc = None if K_np is None else jnp.asarray(K_np)
        start = time.perf_counter()
        with stage(f"fitting the {type(self).__name__} ({self._solver_for(prep.Y.shape[0])}, "
                   f"{prep.Y.shape[0]} scans x {prep.Y.shape[1]} APs)"):
            hooks = {"callback": callback, "checkpoint": checkpoint, "should_stop": should_stop}
            best = fitting.restarts(self, prep, K_bc, start, hooks, resume, odo, X_odo)
        fitting.set_fitted(self, *best)

    def _resolved_preprocessing(self, n_aps: int | None = None, n_scans: int | None = None):
        """``preprocessing="auto"`` resolved (:func:`.dglvm_setup.resolved_preprocessing`)."""
        return setup.resolved_preprocessing(self, n_aps, n_scans)

    @property
    def _censored(self) -> bool:
        """Whether the fit reads "not heard" as a censored reading (preprocessing "censored",
        :mod:`.gp.not_heard`)."""
        prep = getattr(self, "preprocessing_", None)
        return prep is not None and prep.method == "censored"

    def build_objective(self, *, odometry=None, blocks=None, fixed_timescale=None,
                        censored: bool = False, n_aps: int = 0, plan=None) -> gp.Objective:
        """The objective this model fits (DGLVM paper eq. 6): where its settings become terms.

        * likelihood: where ``censored`` (preprocessing "censored" and readings not heard),
          :class:`.gp.Censored`, or above :data:`MISSING_MAX_APS` APs (``n_aps``) its local
          bound (:class:`.gp.CensoredAugmented` with :data:`.gp.not_heard.FAR_DEPTH`: the cost of
          the dense bound); else :class:`.gp.Gaussian`; with ``odometry``, each walk's signal
          offsets are taken out of its readings;
        * latent prior: :class:`.gp.Odometry` with ``odometry`` (its frame fixed by two or more
          anchors, or its rotation and translation by a ``plan``, its scale the plan
          registration's), else :class:`.gp.Dynamics` (``dynamics``; ``fixed_timescale`` (q,) or None),
          else :class:`.gp.StandardNormal`;
        * penalties: :class:`.gp.Diversity` (``diversity`` > 0; ``blocks`` (k, b) or None:
          exact), :class:`.gp.Motion` (``motion_prior``, reported at 0 too) and, with
          ``odometry`` that has closures and ``closure_weight`` > 0, :class:`.gp.Closures`;
          with a ``plan`` (a :class:`~wifislam.walks.floor_plan.FloorPlan`), :class:`.gp.Walkable`.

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
            # the map keeps the PDR's scale, anchors or not (docs/decisions.md)
            prior = gp.Odometry(centre_scale=True, free_rotation=fixed or plan is not None)
        elif self._dynamics_on:
            prior = gp.Dynamics(fixed_timescale)
        else:
            prior = gp.StandardNormal()
        penalties = []
        if float(self.diversity) > 0:
            penalties.append(gp.Diversity(jnp.asarray(float(self.diversity)),
                                          jnp.asarray(diversity.DIVERSITY_JITTER), blocks))
        penalties.append(gp.Motion(jnp.asarray(float(self.motion_prior))))
        closures = None if odometry is None else gp.Closures.of(odometry, self.closure_weight)
        if closures is not None:
            penalties.append(closures)
        if plan is not None:
            penalties.append(gp.Walkable.of(plan, WALKABLE_CAP_M, WALKABLE_WEIGHT))
        return gp.Objective(likelihood, prior, tuple(penalties))

    # ------------------------------------------------------------------ prediction
    @property
    def posterior_(self) -> SparsePosterior:
        """The optimal q(U) given the training q(X) (computed once, on demand); with odometry, of
        the training signals less each walk's signal offset (:attr:`signal_offset_`)."""
        self._check_fitted()
        if getattr(self, "_posterior", None) is None:
            self._posterior = fitting.training_posterior(self)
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



def __getattr__(name):
    """``wifislam.models.dglvm.BayesianGPLVM``, where it was defined before
    :mod:`.bgplvm`."""
    if name == "BayesianGPLVM":
        from .bgplvm import BayesianGPLVM

        return BayesianGPLVM
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
