"""The DGLVM's setup: how its settings become the starting parameters and the data arrays.

Module functions taking the model (:class:`.dglvm.DGLVM`), as :mod:`.dglvm_odometry`:

* :func:`initial_params`: the unconstrained parameters a fit starts from (latent means from
  :func:`.init.initial_latents` or the placed walks, inducing inputs by k-means, variances from
  the signals' spread: :data:`INIT_SNR`, :data:`INIT_VARIANCE`, :data:`INIT_TIMESCALE`);
* :func:`validate`: the settings' checks (:meth:`.dglvm.DGLVM._validate_params`);
* :func:`data_dict`, :func:`full_data`, :func:`latent_data`: the device arrays the terms of
  :meth:`.dglvm.DGLVM.build_objective` read (full batch, and the O(n) arrays besides the signals);
* :func:`diversity_blocks`: the random blocks of the diversity term's minibatch estimate, or None
  for the exact term.
"""

from __future__ import annotations

import warnings

import numpy as np

from .._jax import jnp
from ..errors import WifiSlamError
from ..walks.odometry import HEADING_OFFSET_SD
from ..walks.floor_plan import check_floor_plan
from ..walks.placement import PLACEMENTS
from . import odometry as odo_prior
from .prepared import PreparedData
from .gp import diversity, not_heard
from .gp.bound import mask_for_fit
from .gp.parameters import unconstrain
from .gp_base import initial_variances
from .init import check_init, initial_latents, kmeans_inducing

__all__ = ["ODOMETRY_PLACEMENTS", "EXACT_LOGDET_MAX_N", "MISSING_MAX_APS", "INIT_VARIANCE", "INIT_SNR", "INIT_TIMESCALE",
           "validate", "resolved_preprocessing", "initial_params", "data_dict", "full_data",
           "latent_data", "diversity_blocks"]

#: ``odometry_placement`` values: "pose_graph" (the default) is "path_loss" with the pose graph
#: of the closures refining the map it ends with (:func:`wifislam.walks.graph.refine_placement`)
ODOMETRY_PLACEMENTS = ("pose_graph",) + PLACEMENTS

#: above this many scans the diversity term uses the minibatch (block) estimate of log det R
EXACT_LOGDET_MAX_N = 600

#: ``preprocessing="auto"`` of an odometry model treats an AP not heard as a censored reading up
#: to this many APs, and as a -92 dBm reading above (the per-AP bound keeps one m x m psi2 and
#: Cholesky per AP; its cost: docs/decisions.md, "Preprocessing")
MISSING_MAX_APS = 500

#: the variational variances a fit starts from (the latent means start at unit variance per
#: dimension, :func:`.init.initial_latents`)
INIT_VARIANCE = 0.5
#: the noise variance a fit starts from: the signals' variance / INIT_SNR
INIT_SNR = 100.0
#: the dynamics prior's OU time scales start at this fraction of the trace's duration
INIT_TIMESCALE = 0.25


def validate(model) -> None:
    """Raise :class:`~wifislam.errors.WifiSlamError` for a bad setting of ``model`` (a
    :class:`.dglvm.DGLVM`; the checks its base class makes come first)."""
    if model.diversity < 0:
        raise WifiSlamError(f"diversity must be >= 0, got {model.diversity}")
    check_init(model.init)
    if not float(model.motion_prior) >= 0:
        raise WifiSlamError(f"motion_prior must be >= 0, got {model.motion_prior}")
    if model.odometry and int(model.latent_dim) != 2:
        raise WifiSlamError(f"odometry needs latent_dim=2 (the latent space is the floor in "
                            f"metres), got latent_dim={model.latent_dim}")
    check_floor_plan(model.floor_plan)
    if model.floor_plan is not None and not model.odometry:
        raise WifiSlamError("a floor plan needs the odometry model (a map in metres): "
                            "odometry=True and latent_dim=2 (on the command line --odometry "
                            "auto or pdr, on walks with inertial streams)")
    if not float(model.closure_weight) >= 0:
        raise WifiSlamError(f"closure_weight must be >= 0, got {model.closure_weight}")
    if not float(model.odometry_noise) > 0:
        raise WifiSlamError(f"odometry_noise must be positive, got {model.odometry_noise}")
    if model.odometry_placement not in ODOMETRY_PLACEMENTS:
        raise WifiSlamError(f"unknown odometry_placement {model.odometry_placement!r}; choose "
                            f"one of {', '.join(ODOMETRY_PLACEMENTS)}")
    if model.solver not in ("auto", "lbfgs", "svi"):
        raise WifiSlamError(f"unknown solver {model.solver!r}; choose 'auto', 'lbfgs' or 'svi'")
    if model.solver == "svi" and model.back_constraints:
        raise WifiSlamError("solver='svi' does not support back constraints (an n x n "
                            "feature matrix); use solver='lbfgs'")
    if model.batch_size is not None and int(model.batch_size) < 2:
        raise WifiSlamError(f"batch_size must be at least 2, got {model.batch_size}")


def resolved_preprocessing(model, n_aps: int | None = None, n_scans: int | None = None):
    """``model.preprocessing``, with "auto" resolved: with odometry on at most
    :data:`MISSING_MAX_APS` APs (``n_aps``; None, before the fit, counts as at most), "censored"
    (:mod:`.gp.not_heard`), or "missing" where the stochastic solver fits ``n_scans`` scans (it
    has no censored term); else "uw-classic"."""
    spec = model.preprocessing
    if isinstance(spec, str) and spec == "auto":
        if not model.odometry or (n_aps is not None and n_aps > MISSING_MAX_APS):
            return "uw-classic"
        svi = n_scans is not None and model._solver_for(n_scans) == "svi"
        return "missing" if svi else "censored"
    return spec


def initial_params(model, prep: PreparedData, seed: int, K_bc, X_odo=None, n_walks=0) -> dict:
    """The unconstrained parameters a fit of ``model`` starts from (float64 device arrays).

    K_bc : the back-constraint kernel matrix (the means are then its weights), or None
    X_odo : with odometry, ``(means (n, 2) in metres, heading offsets (W,))`` of the placed walks
        (:func:`.dglvm_odometry.starting_walks`); ``n_walks`` walks
    """
    Y = prep.Y
    n, p = Y.shape
    q = int(model.latent_dim)
    m = min(int(model.num_inducing), n)
    rng = np.random.default_rng(seed)
    X_start = initial_latents(Y, q, model.init) if X_odo is None else X_odo[0]
    X0 = X_start + 0.01 * rng.standard_normal((n, q))
    Z0 = kmeans_inducing(X0, m, seed)
    with warnings.catch_warnings():  # every reading NaN: no spread (a unit start)
        warnings.simplefilter("ignore", RuntimeWarning)
        yvar, noise = initial_variances(np.nanvar(Y), lambda v: v / INIT_SNR)
    ell = 1.0 if X_odo is None else odo_prior.LENGTHSCALE
    n_ell = q if X_odo is None else 1  # odometry: one length scale, the floor is isotropic
    values = {"S": np.full((n, q), INIT_VARIANCE), "Z": Z0, "variance": yvar,
              "lengthscales": np.full(n_ell, ell), "noise": noise}
    if K_bc is None:
        values["mu"] = X0
    else:
        values["A"] = model.back_constraint_.initial_weights(np.asarray(K_bc), X0)
    if model._dynamics_on and model.dynamics_timescale is None:
        dur = max(float(np.ptp(prep.times)), 1.0)
        values["timescale"] = np.full(q, dur * INIT_TIMESCALE)
    params = unconstrain(values)
    if model._censored and np.isnan(prep.Y).any():  # the miss rate's logit (nothing to
        # learn it from, and no censored term, where every scan heard every AP)
        eps = not_heard.INITIAL_MISS_RATE
        params[not_heard.PARAM] = np.log(eps / (1.0 - eps))
    if X_odo is not None:  # raw per-walk parameters: factor 1, no drift, no signal offset
        params.update(odo_prior.initial_walk_params(n_walks, Y.shape[1]))
        params["odo_heading"] = np.asarray(X_odo[1], float) / HEADING_OFFSET_SD
    return {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}


def data_dict(model, prep: PreparedData) -> dict:
    """The signals (NaN as 0, with their mask where some are missing), times and walk ids on
    the device; with censored readings, each walk's sensitivity (and above
    :data:`MISSING_MAX_APS` APs the local censored bound's cells)."""
    Y = prep.Y
    mask = ~np.isnan(Y)
    d = {
        "Y": jnp.asarray(np.where(mask, Y, 0.0)),
        "times": jnp.asarray(prep.times),
        "segment": jnp.asarray(prep.segment),
    }
    if not mask.all():
        d["mask"] = mask_for_fit(mask)  # blocks of scans where they pay (many APs)
        if model._censored:  # each walk's sensitivity (.not_heard)
            d["censor_s"] = jnp.asarray(not_heard.sensitivities(Y, prep.segment))
            if Y.shape[1] > MISSING_MAX_APS:  # the local censored bound's cells
                d["censor_cells"] = not_heard.local_cells(mask)
    return d


def full_data(model, prep: PreparedData, odo, heard) -> dict:
    """The device arrays of the full-batch objective: :func:`data_dict`, with odometry its
    arrays (:func:`.odometry.odometry_arrays`, ``heard`` (n, p))."""
    data = data_dict(model, prep)
    if odo is not None:
        data["odometry"] = odo_prior.odometry_arrays(odo, model.odometry_noise, heard)
    return data


def latent_data(model, prep: PreparedData, odo) -> dict:
    """The O(n) arrays of the objective's terms besides the data term (times, segment, the
    odometry's arrays without ``heard``), on the device."""
    small = {"times": jnp.asarray(prep.times), "segment": jnp.asarray(prep.segment)}
    if odo is not None:
        small["odometry"] = odo_prior.odometry_arrays(odo, model.odometry_noise, None)
    return small


def diversity_blocks(model, n: int, seed: int):
    """The (k, b) random partition of ``n`` scans for the block estimate of log det R, or None
    for the exact term (no diversity, ``diversity_block_size=0``, or at most
    :data:`EXACT_LOGDET_MAX_N` scans by default; blocks of 256 scans by default)."""
    b = model.diversity_block_size
    if model.diversity <= 0 or b == 0 or (b is None and n <= EXACT_LOGDET_MAX_N):
        return None
    b = 256 if b is None else int(b)
    return None if b >= n else jnp.asarray(diversity.block_partition(n, b, seed))
