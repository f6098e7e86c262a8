"""The odometry prior: latent positions in metres that follow each walk's dead reckoning.

With ``q = 2`` the latent space can be the floor itself, in metres. A phone's pedestrian dead
reckoning (PDR, :mod:`wifislam.walks.pdr`) gives, for consecutive scans ``i-1, i`` of walk ``w``,
the displacement ``d_i`` (metres, in the magnetic east-north frame) with a variance ``var_i`` that
grows with the steps taken between them (:func:`wifislam.walks.pdr.displacements_at`). The prior
on the latent positions is a random walk driven by those displacements::

    x_i - x_{i-1} = s_w R(theta_w + omega_w tau_i) d_i + e_i,   e_i ~ N(0, v_i I_2)
    x_{first of w} ~ N(0, START_SD^2 I_2)

* ``R(phi)``: rotation by ``phi``; ``theta_w`` the walk's **heading offset** (the magnetic
  heading is off the floor frame, differently on every walk), ``omega_w`` its **heading drift**
  (rad/s: a gyro bias, a slowly varying disturbance), ``tau_i`` the midpoint of the interval
  ``(t_{i-1} + t_i) / 2`` minus the walk's midpoint time (so that ``theta_w`` is the walk's mean
  heading offset and does not trade off against ``omega_w``);
* ``s_w``: the walk's **step-length factor**, ``s_w = exp(STEP_SCALE_SD (r_w - mean_w r_w))``:
  their geometric mean is 1, the map's scale is the PDR's (the WiFi bound cannot tell a map from
  a scaled copy with scaled length scales; with a free mean the maps shrank to ~0.5 of their size
  on IPIN 2023: deformations cost less in a smaller map);
* ``v_i = odometry_noise * var_i`` (a model setting, default 0.05: the PDR noise model's heading
  error was fitted with each walk only rigidly aligned, so it holds the slowly varying heading
  error that ``theta_w`` and ``omega_w`` now take; chosen with ``closure_weight`` on the IPIN
  2023 development routes, the ILC floors and the simulated floors, ``docs/decisions.md``), at
  least :data:`VARIANCE_FLOOR`.

The per-walk parameters have weak priors (MAP estimates, optimised by the same L-BFGS as
everything else): ``theta_w ~ N(0, HEADING_OFFSET_SD^2)``, ``r_w ~ N(0, 1)``,
``omega_w ~ N(0, HEADING_DRIFT_SD^2)``; the heading offsets' prior also fixes the rotation of the
whole map (the WiFi bound barely sees it), the start priors its translation. They are optimised
as standard-normal raw values (``theta = HEADING_OFFSET_SD * raw``, ...), so that every raw
parameter has unit prior scale for L-BFGS.

In the variational bound (``q(x_i) = N(mu_i, diag S_i)``, independent over scans) the prior
enters through (:func:`kl_odometry`, O(n q): no n x n matrix)::

    KL(q(X) || p(X | theta, s, omega))
        = -0.5 sum_{i,d} log(2 pi e S_id)
          + sum_{i not first} [ (||mu_i - mu_{i-1} - s_w R(.) d_i||^2 + sum_d (S_id + S_{i-1,d}))
                                / (2 v_i) + log(2 pi v_i) ]
          + sum_{i first} [ (||mu_i||^2 + sum_d S_id) / (2 START_SD^2) + log(2 pi START_SD^2) ]

and the objective is ``sum_j F_j - KL - P [+ lambda log det R - gamma M]`` with ``P`` the negative
log prior of the walk parameters (:func:`neg_log_walk_prior`). The odometry prior **replaces** the
KL against N(0, I) or the dynamics prior rather than adding to it: both have unit-variance
marginals, which cannot hold a map in metres, and the odometry random walk already is a dynamics
prior (a first-order Gauss-Markov chain as the OU prior, with a drift known from the phone). The
diversity and motion priors stay available on top.

More changes in the signal model of an odometry model (in the objective's ``data`` term,
:mod:`.gp.likelihoods`, and in the estimator's defaults):

* **signal offsets**: walk ``w``'s heard readings of AP ``j`` are ``f_j(x) + b_w + c_wj +
  noise`` with a per-walk offset ``b_w ~ N(0, OFFSET_SD^2)`` (phones differ by a constant: ~6 dB
  between the two IPIN 2023 phone models) and a per-walk, per-AP offset
  ``c_wj ~ N(0, AP_OFFSET_SD^2)`` (:func:`signal_offsets`; a filled "not heard" value is not
  offset, :func:`heard_mask`). The second is what the real logs asked for: with a GP fitted at
  the true positions of the IPIN 2023 walks, a walk's mean residual on one AP has 3-7 times the
  variance independent noise would give, and without ``c`` the fit explains it by moving the
  walk (started at the truth, it drifted to 2.6 m off, median of 7 routes; with ``c`` 1.4 m);
* **censored readings**: the estimator's ``preprocessing="auto"`` is "censored" with odometry
  on at most :data:`.dglvm.MISSING_MAX_APS` APs: an AP not heard is a reading below the walk's
  own sensitivity, or one the scan missed (:mod:`.gp.not_heard`), not a -92 dBm reading (the IPIN
  phones differ by ~7 dB, so the fill value would be a phone-dependent reading) and not nothing
  (on simulated floors that lost the map information "not heard" carries); above, the per-AP
  bound costs too much;
* **WiFi loop closures**: the pose graph's closures (:func:`wifislam.walks.closures.wifi_closures`) enter the
  objective as a robust likelihood of the latent means (:class:`.gp.Closures`,
  weight ``closure_weight``);
* one GP **length scale** for both axes (the floor is isotropic), initialised at
  :data:`LENGTHSCALE` metres.

Initialisation (:func:`wifislam.walks.vote.place_walks`): every walk's PDR track (step factor 1), rotated and
translated onto the walks already placed by WiFi similarity; its rotation is the initial
``theta_w``. Test-time inference of new walks with their own odometry:
:func:`.inference.infer_latents_odometry`. The estimators are :class:`.dglvm.DGLVM` and
:class:`.bgplvm.BayesianGPLVM` with ``odometry=True``.
"""

from __future__ import annotations

import math

import numpy as np

from .._jax import jnp
from ..walks.odometry import (ANCHOR_SD, HEADING_DRIFT_SD, HEADING_OFFSET_SD, START_SD,
                              STEP_SCALE_SD, VARIANCE_FLOOR, Odometry, previous_scan)
from .constants import LOG2PI

__all__ = ["kl_odometry", "expected_neg_log_prior", "neg_log_walk_prior", "walk_parameters",
           "predicted_steps", "offset_signals", "heard_mask", "odometry_arrays", "rotate",
           "PARAM_NAMES", "OFFSET_SD", "LENGTHSCALE", "AP_OFFSET_SD",
           "frame_fixed", "initial_walk_params", "signal_offsets", "unheard_ap_offsets"]

#: initial GP length scale in metres (a GP fitted from xy to RSSI has ~3.5 m, reference notes)
LENGTHSCALE = 4.0
#: prior sd of a walk's signal offset b_w, in model units (0.4 = 6 dB in the uw-classic
#: preprocessing: the two IPIN 2023 phone models differ by ~6 dB)
OFFSET_SD = 0.4
#: prior sd of a walk's offset on one AP, c_wj, in model units (0.2 = 3 dB at the uw-classic
#: scale). Measured on the IPIN 2023 routes with a GP fitted at the true positions: a walk's
#: mean residual on one AP has 3-7 times the variance that independent noise would give (~1-2 dB:
#: the phone held differently, people, an AP's power). Without c the GP explains those offsets
#: by moving the walk: started at the true positions, the fit moved to a map 2.6 m off (median
#: of the 7 routes), with c 1.4 m; 1.5, 3 and 6 dB gave maps within 0.01 m of each other
AP_OFFSET_SD = 0.2

#: the raw (standard-normal) per-walk parameters in a model's parameter dict: (W,) each, but
#: ``odo_ap_offset`` (W, p)
PARAM_NAMES = ("odo_heading", "odo_log_scale", "odo_drift", "odo_offset", "odo_ap_offset")
_SDS = {"odo_heading": HEADING_OFFSET_SD, "odo_log_scale": STEP_SCALE_SD,
        "odo_drift": HEADING_DRIFT_SD, "odo_offset": OFFSET_SD, "odo_ap_offset": AP_OFFSET_SD}


def initial_walk_params(n_walks: int, n_aps: int) -> dict:
    """The raw per-walk parameters at their prior mean: step factor 1, no heading offset or
    drift, no signal offsets; (W,) each, ``odo_ap_offset`` (W, p)."""
    out = {name: np.zeros(n_walks) for name in PARAM_NAMES}
    out["odo_ap_offset"] = np.zeros((n_walks, n_aps))
    return out


# ----------------------------------------------------------------------------- the data


def odometry_arrays(odo: Odometry, noise: float = 1.0, heard=None) -> dict:
    """The arrays of the odometry prior (JAX), for a model's data dict.

    ``d`` (n, 2), ``v`` (n,) variances (``noise * variances``, :data:`START_SD`^2 at a walk's
    first scan), ``prev`` (n,) previous scan (0 at first scans, masked), ``step`` (n,) 1.0 where
    there is a previous scan, ``walk`` (n,) walk ids, ``tau`` (n,) seconds from the walk's
    midpoint time to the interval's midpoint, and ``heard`` (n, p) 1.0 where a reading was heard
    (where the walk's signal offset applies; given as ``heard``, else none); with anchors
    ``anchor_index``, ``anchor_xy``. (The closures are a term of their own,
    :class:`.gp.Closures`.)
    """
    prev = previous_scan(odo.segment)
    step = prev >= 0
    t = odo.times
    tau = np.zeros(odo.n_scans)
    for s in np.unique(odo.segment):
        idx = np.flatnonzero(odo.segment == s)
        mid = 0.5 * (t[idx].min() + t[idx].max())
        tau[idx] = t[idx] - mid
    tau = np.where(step, 0.5 * (tau + tau[np.maximum(prev, 0)]), 0.0)
    v = np.where(step, np.maximum(float(noise) * odo.variances, VARIANCE_FLOOR), START_SD**2)
    d = np.where(step[:, None], odo.displacements, 0.0)
    out = {"d": jnp.asarray(d), "v": jnp.asarray(v), "prev": jnp.asarray(np.maximum(prev, 0)),
           "step": jnp.asarray(step.astype(np.float64)), "walk": jnp.asarray(odo.segment),
           "tau": jnp.asarray(tau)}
    if heard is not None:
        out["heard"] = jnp.asarray(np.asarray(heard, dtype=np.float64))
    if odo.n_anchors:
        out["anchor_index"] = jnp.asarray(odo.anchor_index)
        out["anchor_xy"] = jnp.asarray(odo.anchor_xy)
    return out


# ----------------------------------------------------------------------------- the prior


def frame_fixed(arrays: dict | None) -> bool:
    """Whether anchors fix the map's frame: two or more of them (:func:`odometry_arrays`). Then
    the map's rotation is the anchors', not magnetic north's: the heading offsets' prior is
    centred on their mean (:func:`neg_log_walk_prior`). Its scale stays the PDR's (the step
    factors centred, :func:`walk_parameters`: two anchors, each held to about 1 m, set a
    scale worse than the PDR's own; ``docs/decisions.md``)."""
    return arrays is not None and "anchor_index" in arrays and arrays["anchor_index"].shape[0] >= 2


def walk_parameters(params: dict, centre_scale: bool = True) -> dict:
    """Physical per-walk parameters from the raw ones: ``heading_offset`` (rad),
    ``step_scale`` (factor), ``heading_drift`` (rad/s), each (W,).

    With ``centre_scale`` the step factors are ``exp(STEP_SCALE_SD (r - mean r))``: their
    geometric mean is 1, so the map's scale is the PDR's (the WiFi bound cannot tell a map from a
    scaled copy with scaled length scales; a free mean let the maps shrink to ~0.5 of their size on
    IPIN 2023, deformations being cheaper in a smaller map). New walks placed on a fitted map are
    not centred (the map fixes their scale).
    """
    r = params["odo_log_scale"]
    if centre_scale:
        r = r - jnp.mean(r)
    return {"heading_offset": HEADING_OFFSET_SD * params["odo_heading"],
            "step_scale": jnp.exp(STEP_SCALE_SD * r),
            "heading_drift": HEADING_DRIFT_SD * params["odo_drift"]}


def signal_offsets(params: dict):
    """(W, p) the signal offset of every walk on every AP, ``b_w + c_wj``: a walk's offset
    ``b_w = OFFSET_SD * raw`` (phones differ by a constant) plus its offset on each AP
    ``c_wj = AP_OFFSET_SD * raw`` ((W, 1) where ``params`` has no ``odo_ap_offset``: a model
    saved before it existed)."""
    b = OFFSET_SD * params["odo_offset"][:, None]
    if "odo_ap_offset" not in params:
        return b
    return b + AP_OFFSET_SD * params["odo_ap_offset"]


def unheard_ap_offsets(heard, walk, n_walks: int) -> np.ndarray:
    """(W, p) True where walk ``w`` heard AP ``j`` in none of its scans (``heard`` (n, p),
    ``walk`` (n,) ids 0..W-1). Such an offset ``c_wj`` offsets no reading
    (:func:`offset_signals`), so unless "not heard" is a censored reading (whose threshold it
    moves) its gradient is zero at its prior mean and it stays there: the fit need not carry it
    (on the ILC floors 83 % of the W x p offsets; :func:`.fit.lbfgs.minimize`'s ``fixed``)."""
    heard = np.asarray(heard, dtype=bool)
    walk = np.asarray(walk)
    out = np.ones((int(n_walks), heard.shape[1]), dtype=bool)
    for w in range(int(n_walks)):
        out[w] = ~heard[walk == w].any(axis=0)
    return out


def offset_signals(Y, arrays: dict, params: dict):
    """``Y - b_w - c_wj`` on the heard readings (``arrays["heard"]``) of every walk ``w`` and AP
    ``j``: the signals the GP explains, with the walks' signal offsets
    (:func:`signal_offsets`) taken out (a filled "not heard" value is not offset)."""
    if "heard" not in arrays or "odo_offset" not in params:
        return Y
    return Y - signal_offsets(params)[arrays["walk"]] * arrays["heard"]


def rotate(d, phi):
    """Rotate rows of ``d`` (n, 2) counter-clockwise by ``phi`` (n,) radians."""
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)


def predicted_steps(arrays: dict, walk: dict):
    """(n, 2) ``s_w R(theta_w + omega_w tau_i) d_i``: each displacement in the map frame."""
    w = arrays["walk"]
    phi = walk["heading_offset"][w] + walk["heading_drift"][w] * arrays["tau"]
    return walk["step_scale"][w][:, None] * rotate(arrays["d"], phi)


def expected_neg_log_prior(mu, S, arrays: dict, walk: dict):
    """``E_q[-log p(X | theta, s, omega)]`` for q(X) = N(mu, diag S) (module docstring), O(n)."""
    step = arrays["step"]
    prev = arrays["prev"]
    pred = step[:, None] * (mu[prev] + predicted_steps(arrays, walk))
    S_prev = step[:, None] * S[prev]
    v = arrays["v"]
    sq = jnp.sum((mu - pred) ** 2 + S + S_prev, axis=1)
    q = mu.shape[1]
    total = jnp.sum(0.5 * sq / v + 0.5 * q * (LOG2PI + jnp.log(v)))
    if "anchor_index" in arrays:  # known positions: x_a ~ N(anchor, ANCHOR_SD^2 I)
        a = arrays["anchor_index"]
        sq_a = jnp.sum((mu[a] - arrays["anchor_xy"]) ** 2 + S[a], axis=1)
        per_anchor = 0.5 * sq_a / ANCHOR_SD**2 + 0.5 * q * (LOG2PI + 2.0 * math.log(ANCHOR_SD))
        # a minibatch (.svi) holds some anchors only: the others weigh 0
        total = total + jnp.sum(arrays.get("anchor_weight", 1.0) * per_anchor)
    return total


def kl_odometry(mu, S, arrays: dict, walk: dict):
    """KL(q(X) || p(X | theta, s, omega)) in closed form (module docstring), O(n q)."""
    neg_entropy = -0.5 * jnp.sum(LOG2PI + 1.0 + jnp.log(S))
    return neg_entropy + expected_neg_log_prior(mu, S, arrays, walk)


def neg_log_walk_prior(params: dict, arrays: dict | None = None, *,
                       free_rotation: bool | None = None):
    """``-log p(theta, log s, omega)`` of every walk (independent zero-mean Gaussians with the
    module's sds), in terms of the raw standard-normal parameters.

    With two or more anchors (``arrays``, or ``free_rotation=True``) the map's frame is the
    building's, which may be turned any way from magnetic north: the heading offsets are then
    centred on their mean (a common rotation with a flat prior, profiled out) rather than on 0."""
    total = 0.0
    if free_rotation is None:
        free_rotation = frame_fixed(arrays)
    for name in PARAM_NAMES:
        if name not in params:
            continue
        r = params[name]
        if name == "odo_heading" and free_rotation:
            r = r - jnp.mean(r)
        total = total + jnp.sum(0.5 * r**2 + 0.5 * LOG2PI + math.log(_SDS[name]))
    return total


# ----------------------------------------------------------------------------- new scans


def heard_mask(preprocessing, Y) -> np.ndarray:
    """(n, p) bool: the readings of signals ``Y`` (a model's preprocessing) that were heard: not
    NaN and, for the preprocessings that fill "not heard" with a value, not that value (a reading
    of exactly the fill value counts as not heard). The readings a walk's signal offset applies
    to, the same at fitting, prediction and test time."""
    Y = np.asarray(Y, float)
    heard = ~np.isnan(Y)
    if preprocessing.method in ("uw-classic", "standardize"):
        for start in range(0, Y.shape[0], 8192):  # in chunks of rows: no (n, p) temporaries
            rows = slice(start, start + 8192)
            rssi = np.asarray(preprocessing.inverse_transform(
                np.where(heard[rows], Y[rows], 0.0)), float)
            heard[rows] &= ~(np.abs(rssi - preprocessing.fill_dbm) < 1e-6)
    return heard
