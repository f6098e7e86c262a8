"""The odometry prior: latent positions in metres that follow each walk's dead reckoning.

With ``q = 2`` the latent space can be the floor itself, in metres. A phone's pedestrian dead
reckoning (PDR, :mod:`wifislam.data.pdr`) gives, for consecutive scans ``i-1, i`` of walk ``w``,
the displacement ``d_i`` (metres, in the magnetic east-north frame) with a variance ``var_i`` that
grows with the steps taken between them (:func:`wifislam.data.pdr.displacements_at`). The prior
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
* ``v_i = odometry_noise * var_i`` (a model setting, default 0.1: the PDR noise model's heading
  error was fitted with each walk only rigidly aligned, so it holds the slowly varying heading
  error that ``theta_w`` and ``omega_w`` now take), at least :data:`VARIANCE_FLOOR`.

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
  on at most :data:`.bgplvm.MISSING_MAX_APS` APs: an AP not heard is a reading below the walk's
  own sensitivity, or one the scan missed (:mod:`.not_heard`), not a -92 dBm reading (the IPIN
  phones differ by ~7 dB, so the fill value would be a phone-dependent reading) and not nothing
  (on simulated floors that lost the map information "not heard" carries); above, the per-AP
  bound costs too much;
* **WiFi loop closures**: the pose graph's closures (:func:`.closures.wifi_closures`) enter the
  objective as a robust likelihood of the latent means (:func:`.closures.closure_penalty`,
  weight ``closure_weight``);
* one GP **length scale** for both axes (the floor is isotropic), initialised at
  :data:`LENGTHSCALE` metres.

Initialisation (:func:`place_walks`): every walk's PDR track (step factor 1), rotated and
translated onto the walks already placed by WiFi similarity; its rotation is the initial
``theta_w``. Test-time inference of new walks with their own odometry:
:func:`infer_latents_odometry`. The estimators are :class:`.bgplvm.DGLVM` and
:class:`.bgplvm.BayesianGPLVM` with ``odometry=True``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import WifiSlamError
from .constants import LOG2PI

__all__ = ["Odometry", "kl_odometry", "expected_neg_log_prior", "neg_log_walk_prior",
           "walk_parameters", "predicted_steps", "offset_signals", "heard_mask", "place_walks",
           "place_walks_with_rotations", "weighted_candidates", "signal_similarity",
           "signal_weights", "weighted_jaccard", "levelled_dbm", "odometry_arrays",
           "rotate", "infer_latents_odometry", "PARAM_NAMES", "HEADING_OFFSET_SD", "STEP_SCALE_SD",
           "HEADING_DRIFT_SD", "OFFSET_SD", "START_SD", "VARIANCE_FLOOR", "LENGTHSCALE", "ANCHOR_SD",
           "align_to_anchors", "frame_fixed", "previous_scan", "AP_OFFSET_SD",
           "initial_walk_params", "signal_offsets", "unheard_ap_offsets"]

#: prior sd of a walk's heading offset theta_w, radians (29 degrees: the magnetic heading is a
#: median 6-12 degrees off the floor frame (reference notes), but on two IPIN 2023 routes the
#: walks of one phone model are 40-55 degrees off those of the other)
HEADING_OFFSET_SD = 0.5
#: prior sd of a walk's log step-length factor (10 %: Weinberg's K differs by ~10 % between the
#: ILC and IPIN walkers)
STEP_SCALE_SD = 0.1
#: prior sd of a walk's heading drift omega_w, rad/s (0.1 degree/s: with the fused heading a gyro
#: bias becomes a constant offset, not a drift; 15 degrees at the ends of a 5-minute walk)
HEADING_DRIFT_SD = math.radians(0.1)
#: prior sd of a walk's first position, metres (broad: the WiFi bound places the walks)
START_SD = 100.0
#: smallest displacement variance used, m^2
VARIANCE_FLOOR = 1e-4
#: initial GP length scale in metres (a GP fitted from xy to RSSI has ~3.5 m, reference notes)
LENGTHSCALE = 4.0
#: sd of an anchor's known position, metres (a landmark's position as a user reads it off a plan)
ANCHOR_SD = 1.0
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


def previous_scan(segment) -> np.ndarray:
    """(n,) index of the previous scan of the same walk (in array order), -1 for a first scan."""
    seg = np.asarray(segment, dtype=np.int64).reshape(-1)
    prev = np.full(seg.shape[0], -1, dtype=np.int64)
    last: dict[int, int] = {}
    for i, s in enumerate(seg.tolist()):
        prev[i] = last.get(s, -1)
        last[s] = i
    return prev


@dataclasses.dataclass(frozen=True, eq=False)
class Odometry:
    """Each scan's displacement from the previous scan of its walk, with a variance.

    displacements : (n, 2) metres, x east, y north (the magnetic frame); 0 for a walk's first scan
    variances : (n,) m^2 per coordinate (ignored for a walk's first scan)
    times : (n,) scan times, seconds; segment : (n,) int walk of each scan
    tracks : the :class:`~wifislam.data.pdr.PdrTrack` of each walk, when made by
        :meth:`from_trace` (else empty)
    anchor_index, anchor_xy : known positions (k, 2) of the scans ``anchor_index`` (k,)
        (:meth:`with_anchors`), or None
    closures : (m, 2) pairs of scans that WiFi says are at one place
        (:func:`.closures.wifi_closures`, :meth:`with_closures`), or None

    The previous scan of a walk is its previous scan in array order (as in
    :func:`~wifislam.data.pdr.displacements_at`).
    """

    displacements: np.ndarray
    variances: np.ndarray
    times: np.ndarray
    segment: np.ndarray
    tracks: tuple = ()
    anchor_index: np.ndarray | None = None
    anchor_xy: np.ndarray | None = None
    closures: np.ndarray | None = None

    def __post_init__(self):
        d = np.array(self.displacements, dtype=np.float64)
        n = d.shape[0] if d.ndim == 2 else -1
        if d.ndim != 2 or d.shape[1] != 2:
            raise WifiSlamError(f"odometry displacements must be (n, 2), got {d.shape}")
        v = np.array(self.variances, dtype=np.float64).reshape(-1)
        t = np.array(self.times, dtype=np.float64).reshape(-1)
        seg = np.array(self.segment, dtype=np.int64).reshape(-1)
        if v.shape != (n,) or t.shape != (n,) or seg.shape != (n,):
            raise WifiSlamError(f"odometry: {n} displacements but {v.shape[0]} variances, "
                                f"{t.shape[0]} times and {seg.shape[0]} segment ids")
        prev = previous_scan(seg)
        step = prev >= 0
        if not (np.isfinite(d).all() and np.isfinite(t).all()):
            raise WifiSlamError("odometry displacements and times must be finite")
        if not (np.isfinite(v[step]).all() and (v[step] > 0).all()):
            bad = sorted({int(s) for s in seg[step & ~(np.isfinite(v) & (v > 0))]})
            raise WifiSlamError(f"odometry variances must be positive and finite (walks {bad[:5]}: "
                                "a walk without inertial streams has no odometry)")
        if (seg < 0).any():
            raise WifiSlamError("odometry segment ids must be non-negative")
        for name, a in (("displacements", d), ("variances", v), ("times", t), ("segment", seg)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        object.__setattr__(self, "tracks", tuple(self.tracks))
        if (self.anchor_index is None) != (self.anchor_xy is None):
            raise WifiSlamError("anchors need both their scan indices and their positions")
        if self.anchor_index is not None:
            idx = np.array(self.anchor_index, dtype=np.int64).reshape(-1)
            xy = np.array(self.anchor_xy, dtype=np.float64).reshape(-1, 2)
            if idx.shape[0] != xy.shape[0] or not np.isfinite(xy).all():
                raise WifiSlamError(f"{idx.shape[0]} anchor scans but {xy.shape[0]} positions "
                                    "(finite x, y each)")
            if idx.size and (idx.min() < 0 or idx.max() >= n):
                raise WifiSlamError(f"anchor scan indices must be in 0..{n - 1}")
            object.__setattr__(self, "anchor_index", idx)
            object.__setattr__(self, "anchor_xy", xy)
        if self.closures is not None:
            pairs = np.array(self.closures, dtype=np.int64).reshape(-1, 2)
            if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
                raise WifiSlamError(f"closure scan indices must be in 0..{n - 1}")
            object.__setattr__(self, "closures", pairs)

    def with_anchors(self, index, xy) -> "Odometry":
        """The same odometry with known positions ``xy`` (k, 2), metres in the building frame,
        of the scans ``index`` (k,) (:class:`~wifislam.data.anchors.Anchors`)."""
        return dataclasses.replace(self, anchor_index=index, anchor_xy=xy)

    def with_closures(self, pairs) -> "Odometry":
        """The same odometry with WiFi loop closures ``pairs`` (m, 2) of scan indices (the
        closure term of the objective, :func:`.closures.closure_penalty`)."""
        return dataclasses.replace(self, closures=pairs)

    @property
    def n_anchors(self) -> int:
        return 0 if self.anchor_index is None else int(self.anchor_index.shape[0])

    @classmethod
    def from_trace(cls, trace, **pdr_options) -> "Odometry":
        """The PDR displacements of every walk of ``trace`` (``trace.inertial``), between its
        scans (:func:`~wifislam.data.pdr.pdr_trace`, :func:`~wifislam.data.pdr.displacements_at`;
        ``pdr_options`` go to :func:`~wifislam.data.pdr.pdr`).

        Raises :class:`~wifislam.errors.WifiSlamError` naming the walks without inertial streams.
        """
        from ..data.inertial import require_inertial
        from ..data.pdr import displacements_at, pdr_trace

        require_inertial(trace, "odometry needs the inertial streams of every walk",
                         "Load the files with their accelerometer, gyroscope and orientation "
                         "samples, or fit without odometry")
        tracks = pdr_trace(trace, **pdr_options)
        d, v = displacements_at(tracks, trace.times, trace.segment)
        return cls(d, v, trace.times, trace.segment, tuple(tracks))

    @property
    def n_scans(self) -> int:
        return self.displacements.shape[0]

    @property
    def n_walks(self) -> int:
        """Walk ids run 0 .. n_walks - 1 (a model has one set of walk parameters per id)."""
        return int(self.segment.max()) + 1 if self.n_scans else 0

    def positions(self) -> np.ndarray:
        """(n, 2) each walk's dead-reckoned track at its scans, from (0, 0) at its first scan."""
        prev = previous_scan(self.segment)
        out = np.zeros((self.n_scans, 2))
        for i in range(self.n_scans):
            if prev[i] >= 0:
                out[i] = out[prev[i]] + self.displacements[i]
        return out


def odometry_arrays(odo: Odometry, noise: float = 1.0, heard=None,
                    closure_weight: float = 1.0) -> dict:
    """The arrays of the odometry prior (JAX), for a model's data dict.

    ``d`` (n, 2), ``v`` (n,) variances (``noise * variances``, :data:`START_SD`^2 at a walk's
    first scan), ``prev`` (n,) previous scan (0 at first scans, masked), ``step`` (n,) 1.0 where
    there is a previous scan, ``walk`` (n,) walk ids, ``tau`` (n,) seconds from the walk's
    midpoint time to the interval's midpoint, and ``heard`` (n, p) 1.0 where a reading was heard
    (where the walk's signal offset applies; given as ``heard``, else none); with anchors
    ``anchor_index``, ``anchor_xy``; with closures ``closure_i``, ``closure_j`` (m,) and
    ``closure_weight`` (the closure term's weight, :func:`.closures.closure_penalty`).
    """
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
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
    if odo.closures is not None and odo.closures.shape[0] and float(closure_weight) > 0:
        out["closure_i"] = jnp.asarray(odo.closures[:, 0])
        out["closure_j"] = jnp.asarray(odo.closures[:, 1])
        out["closure_weight"] = jnp.asarray(float(closure_weight))
    return out


# ----------------------------------------------------------------------------- the prior


def frame_fixed(arrays: dict | None) -> bool:
    """Whether anchors fix the map's frame: two or more of them (:func:`odometry_arrays`). Then
    the map's rotation and scale are the anchors', not magnetic north's and the PDR's: the step
    factors are not centred (:func:`walk_parameters`) and the heading offsets' prior is centred
    on their mean (:func:`neg_log_walk_prior`)."""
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
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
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
    (on the ILC floors 83 % of the W x p offsets; :func:`.fitting.minimize`'s ``fixed``)."""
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
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
    c, s = jnp.cos(phi), jnp.sin(phi)
    return jnp.stack([c * d[:, 0] - s * d[:, 1], s * d[:, 0] + c * d[:, 1]], axis=1)


def predicted_steps(arrays: dict, walk: dict):
    """(n, 2) ``s_w R(theta_w + omega_w tau_i) d_i``: each displacement in the map frame."""
    w = arrays["walk"]
    phi = walk["heading_offset"][w] + walk["heading_drift"][w] * arrays["tau"]
    return walk["step_scale"][w][:, None] * rotate(arrays["d"], phi)


def expected_neg_log_prior(mu, S, arrays: dict, walk: dict):
    """``E_q[-log p(X | theta, s, omega)]`` for q(X) = N(mu, diag S) (module docstring), O(n)."""
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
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
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
    neg_entropy = -0.5 * jnp.sum(LOG2PI + 1.0 + jnp.log(S))
    return neg_entropy + expected_neg_log_prior(mu, S, arrays, walk)


def neg_log_walk_prior(params: dict, arrays: dict | None = None, *,
                       free_rotation: bool | None = None):
    """``-log p(theta, log s, omega)`` of every walk (independent zero-mean Gaussians with the
    module's sds), in terms of the raw standard-normal parameters.

    With two or more anchors (``arrays``, or ``free_rotation=True``) the map's frame is the
    building's, which may be turned any way from magnetic north: the heading offsets are then
    centred on their mean (a common rotation with a flat prior, profiled out) rather than on 0."""
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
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


# ----------------------------------------------------------------------------- initialisation


def signal_similarity(rssi_a, rssi_b) -> np.ndarray:
    """Weighted Jaccard similarity (na, nb) of scans in dBm (NaN = not heard), in [0, 1].

    ``sum_k min(w_ak, w_bk) / sum_k max(w_ak, w_bk)`` with ``w = exp((rssi + 100) / 10)`` (0 when
    not heard): the strong APs dominate, an AP heard in one scan only counts against the pair, and
    no fill value is needed. Computed through the L1 distance (``min = (a + b - |a - b|) / 2``),
    without a (na, nb, p) temporary. On ILC F4 its best match of a scan in another walk was
    closer in truth than the Euclidean distance of the uw-classic signals (module docstring of
    :func:`place_walks`).
    """
    return weighted_jaccard(signal_weights(rssi_a), signal_weights(rssi_b))


def signal_weights(rssi) -> np.ndarray:
    """The weights of :func:`signal_similarity`: (n, p) dBm (NaN = not heard) -> (n, p)
    ``exp((rssi + 100) / 10)``, 0 where not heard."""
    rssi = np.asarray(rssi, float)
    return np.where(np.isnan(rssi), 0.0, np.exp((rssi + 100.0) / 10.0))


def weighted_jaccard(A, B) -> np.ndarray:
    """:func:`signal_similarity` of scans given as weights (:func:`signal_weights`): (na, p) and
    (nb, p) -> (na, nb)."""
    from scipy.spatial.distance import cdist

    l1 = cdist(A, B, "cityblock")
    tot = A.sum(1)[:, None] + B.sum(1)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        sim = (tot - l1) / (tot + l1)
    return np.where(tot > 0, np.clip(sim, 0.0, 1.0), 0.0)


def _candidates(rssi, seg, k):
    """For every scan, its ``k`` most similar scans of every other walk: (index (n, k (W - 1)),
    sim (n, k (W - 1)), -1 where a walk has fewer scans)."""
    n = rssi.shape[0]
    walks = np.unique(seg)
    width = max(1, k * (walks.size - 1))
    index = np.zeros((n, width), dtype=np.int64)
    sim = np.full((n, width), -1.0)
    weights = signal_weights(rssi)
    members = {int(v): np.flatnonzero(seg == v) for v in walks}
    for w in walks:
        rows = members[int(w)]
        S_all = weighted_jaccard(weights[rows], weights)  # (rows, n): one walk against all
        col = 0
        for v in walks:
            if v == w:
                continue
            other = members[int(v)]
            S = S_all[:, other]
            kk = min(k, other.size)
            top = np.argsort(-S, axis=1, kind="stable")[:, :kk]
            index[rows, col:col + kk] = other[top]
            sim[rows, col:col + kk] = np.take_along_axis(S, top, axis=1)
            col += k
    return index, sim


def weighted_candidates(rssi, segment, neighbours: int = 2, quantile: float = 0.5,
                        level: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The weighted matches of :func:`place_walks`: ``(index (n, K), weight (n, K))``, for every
    scan its ``neighbours`` most similar scans of every other walk (:func:`_candidates` of the
    signals, each walk levelled first with ``level``: :func:`levelled_dbm`) and their weights,
    the similarity less the ``quantile`` of all the candidates' (0 below it, and where a walk
    has fewer scans). Shared by both votes (:func:`place_walks_with_rotations`,
    :func:`.walk_pairs.pair_poses`): compute it once and pass it to each as ``candidates``."""
    rssi = np.asarray(rssi, float)
    seg = np.asarray(segment).reshape(-1)
    index, sim = _candidates(levelled_dbm(rssi, seg)[0] if level else rssi, seg, neighbours)
    valid = sim >= 0
    threshold = float(np.quantile(sim[valid], quantile)) if valid.any() else 0.0
    return index, np.where(valid, np.maximum(sim - threshold, 0.0), 0.0)


def levelled_dbm(rssi, segment, target: float | None = None) -> tuple[np.ndarray, float]:
    """dBm (NaN = not heard) with each walk shifted so that its median heard reading is ``target``
    (default: the median of all heard readings). Returns (levelled, target).

    Phones differ by a constant (~6 dB between the two IPIN 2023 phone models); after levelling
    the similarity of two scans no longer depends on it.
    """
    out = np.array(rssi, dtype=float)
    seg = np.asarray(segment).reshape(-1)
    heard = np.isfinite(out)
    if target is None:
        target = float(np.median(out[heard])) if heard.any() else 0.0
    for w in np.unique(seg):
        rows = np.flatnonzero(seg == w)
        values = out[rows][heard[rows]]
        if values.size:
            out[rows] += target - np.median(values)
    return out, float(target)


def _rotation(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _vote(cand, weight, radius):
    """(score, translation) of the kernel vote over translation proposals (k, 2), then mean
    shift from the best proposal."""
    x, y = cand[:, 0], cand[:, 1]  # squared distances coordinate by coordinate: no (k, k, 2)
    d2 = np.subtract.outer(x, x) ** 2
    d2 += np.subtract.outer(y, y) ** 2
    d2 *= -0.5 / radius**2
    score = np.exp(d2, out=d2) @ weight
    b = int(np.argmax(score))
    t = cand[b]
    for _ in range(50):
        kw = weight * np.exp(-0.5 * ((cand - t) ** 2).sum(1) / radius**2)
        t_new = (kw[:, None] * cand).sum(0) / max(kw.sum(), 1e-300)
        done = np.abs(t_new - t).max() < 1e-6
        t = t_new
        if done:
            break
    return float(score[b]), t


def place_walks(rssi, tracks, segment, radius: float = 3.0, neighbours: int = 2,
                quantile: float = 0.5, anchor=None, max_rotation: float = math.radians(90.0),
                rotation_step: float = math.radians(5.0), rotation_sd: float = 1.0,
                level: bool = True):
    """Initial latent means (n, 2) in metres: each walk's own track, rotated and translated into
    one frame.

    rssi : (n, p) dBm, NaN = not heard; tracks : (n, 2) each walk's dead-reckoned position at its
    scans, in one common heading frame (e.g. :meth:`Odometry.positions`); segment : (n,) walks.

    Each scan's ``neighbours`` most similar scans of other walks (:func:`signal_similarity`) are
    candidate matches, weighted by how much their similarity exceeds the ``quantile`` of all the
    candidates' similarities. The walk with the most scans (or ``anchor``) stays where it is.
    Then, repeatedly, the unplaced walk with the largest total weight of matches to the placed
    walks is placed: for every rotation about its first scan within ``max_rotation`` (steps of
    ``rotation_step``), each match proposes the translation that puts the scan onto its partner;
    the rotation and translation that most weighted proposals agree on within ``radius`` metres
    (a kernel vote, times a Gaussian in the angle of sd ``rotation_sd``, default
    :data:`HEADING_OFFSET_SD`; then mean shift) are taken. A walk with no match is centred on the
    placed walks. The rotation is the walk's initial heading offset
    (:func:`place_walks_with_rotations` returns them).

    Cost O(n^2 p) for the similarities; memory O(n k) beyond one walk's similarities.
    """
    return place_walks_with_rotations(rssi, tracks, segment, radius, neighbours, quantile,
                                      anchor, max_rotation, rotation_step, rotation_sd, level)[0]


def place_walks_with_rotations(rssi, tracks, segment, radius=3.0, neighbours=2, quantile=0.5,
                               anchor=None, max_rotation=math.radians(90.0),
                               rotation_step=math.radians(5.0), rotation_sd=1.0, level=True,
                               candidates=None):
    """:func:`place_walks` and the rotation of each walk: ``(X (n, 2), {walk: angle})``.
    ``candidates``: :func:`weighted_candidates` of ``rssi`` (same ``neighbours``, ``quantile``,
    ``level``), when the caller has them already."""
    rssi = np.asarray(rssi, float)
    P = np.asarray(tracks, float)
    seg = np.asarray(segment).reshape(-1)
    walks, counts = np.unique(seg, return_counts=True)
    X = P.copy()
    angles = {int(w): 0.0 for w in walks}
    if walks.size <= 1:
        return X, angles
    sd = float(rotation_sd)
    k_rot = int(np.floor(max_rotation / rotation_step + 1e-9)) if rotation_step > 0 else 0
    grid = rotation_step * np.arange(-k_rot, k_rot + 1)
    index, weight = (weighted_candidates(rssi, seg, neighbours, quantile, level)
                     if candidates is None else candidates)
    placed = np.zeros(seg.shape[0], dtype=bool)
    first = walks[np.argmax(counts)] if anchor is None else anchor
    placed[seg == first] = True
    left = [w for w in walks if w != first]

    def matches(w):
        rows = np.flatnonzero(seg == w)
        r, c = np.nonzero(placed[index[rows]] & (weight[rows] > 0))
        return rows[r], index[rows[r], c], weight[rows[r], c]

    while left:
        totals = [matches(w)[2].sum() for w in left]
        if max(totals) <= 0:  # no walk left shares a match with the placed ones: centre them
            for w in left:
                rows = seg == w
                X[rows] = P[rows] - P[rows].mean(0) + X[placed].mean(0)
            break
        w = left.pop(int(np.argmax(totals)))
        i, j, wt = matches(w)
        rows = seg == w
        origin = P[np.flatnonzero(rows)[0]]
        best = None
        for phi in grid:
            R = _rotation(phi)
            cand = X[j] - (P[i] - origin) @ R.T
            score, t = _vote(cand, wt, radius)
            score *= math.exp(-0.5 * (phi / sd) ** 2)
            if best is None or score > best[0]:
                best = (score, phi, t)
        _, phi, t = best
        X[rows] = (P[rows] - origin) @ _rotation(phi).T + t
        angles[int(w)] = float(phi)
        placed[rows] = True
    return X, angles


def align_to_anchors(X, angles, odo: Odometry):
    """A starting map moved into the anchors' frame: ``(X (n, 2), angles (W,))``.

    One anchor: the map is translated onto it. Two or more: rotated and translated (no scale,
    no mirror: the map is in metres) by the least-squares fit of the anchored scans onto the
    anchors (Umeyama 1991), and every walk's heading offset turned by the same angle.
    """
    X = np.asarray(X, float)
    angles = np.asarray(angles, float)
    if not odo.n_anchors:
        return X, angles
    A, B = X[odo.anchor_index], odo.anchor_xy
    if odo.n_anchors == 1:
        return X + (B[0] - A[0]), angles
    a0, b0 = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((B - b0).T @ (A - a0))
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt  # B ~ R A
    phi = math.atan2(R[1, 0], R[0, 0])
    return (X - a0) @ R.T + b0, angles + phi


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


def _signals_dbm(model, Y):
    """dBm of signals in a model's preprocessing, NaN where not heard (:func:`heard_mask`)."""
    Y = np.asarray(Y, float)
    rssi = np.asarray(model.preprocessing_.inverse_transform(Y), float)
    return np.where(heard_mask(model.preprocessing_, Y), rssi, np.nan)


def infer_latents_odometry(model, data, odo: Odometry | None = None, max_iter: int = 150):
    """q(x*) (mean, var) (k, 2) of new scans under a fitted odometry model, the model fixed.

    With ``odo`` (the new trace's own :class:`Odometry`), its walks are inferred jointly under
    their odometry prior, each with its own heading offset, step factor and drift (optimised
    too, from 0): each walk starts at its PDR track translated onto the training map by WiFi
    similarity (:func:`place_walks` with the training scans as the fixed anchor). Without, each
    scan is inferred on its own under ``N(centre, diag spread)`` (the training map's mean and
    variance: the analogue of N(0, I)), from the training scan nearest in signal space.
    """
    from .._jax import jnp  # here: the walks' numpy code needs no JAX
    from . import gp
    from .back_constraints import nearest_signal
    from .constants import VAR_FLOOR
    from .fitting import minimize
    from .inference import negative_new_bound
    from .transforms import inverse_positive, positive

    post = model.posterior_
    Y = np.asarray(data.Y, float)
    obs = ~np.isnan(Y)
    ok = obs.any(axis=1) & ~np.asarray(data.no_overlap)
    k, p = Y.shape
    X_train = np.asarray(model.latent_mean_, float)
    centre = X_train.mean(0)
    spread = X_train.var(0) + np.asarray(model.latent_var_, float).mean(0)
    nearest = nearest_signal(Y, model.train_signals_)
    var0 = np.asarray(model.latent_var_, float)[nearest]
    with_odometry = odo is not None and k > 1
    if with_odometry:
        if odo.n_scans != k:
            raise ValueError(f"odometry of {odo.n_scans} scans for {k} scans")
        seg = np.asarray(odo.segment)
        anchor = int(seg.max()) + 1
        rssi = np.vstack([_signals_dbm(model, model.train_signals_), _signals_dbm(model, Y)])
        tracks = np.vstack([X_train, odo.positions()])
        X0 = place_walks(rssi, tracks, np.concatenate([np.full(X_train.shape[0], anchor), seg]),
                         anchor=anchor)
        mean0 = X0[X_train.shape[0]:]
    else:
        mean0 = X_train[nearest].copy()
    mean0 = np.where(ok[:, None], mean0, centre)
    var0 = np.where(ok[:, None], var0, spread)
    params0 = {"mu": jnp.asarray(mean0),
               "S": jnp.asarray(inverse_positive(np.maximum(var0, 2e-8), VAR_FLOOR))}
    arrays = None
    if with_odometry:
        arrays = odometry_arrays(odo, getattr(model, "odometry_noise", 1.0),
                                 heard_mask(model.preprocessing_, Y))
        params0.update({k: jnp.asarray(v) for k, v in
                        initial_walk_params(odo.n_walks, Y.shape[1]).items()})
    from .not_heard import new_scan_censoring, signal_level

    Yj = jnp.asarray(np.where(obs, Y - signal_level(model), 0.0))
    obs_j = jnp.asarray(obs & ok[:, None])
    censor = new_scan_censoring(model, Y, data.segment)
    likelihood = gp.Predictive(post, censor, walk_offsets=with_odometry)
    if with_odometry:  # each new walk's own parameters; the fitted map fixes the frame
        prior = gp.Odometry(centre_scale=False, free_rotation=False)
    else:
        prior = gp.DiagonalNormal(jnp.asarray(centre), jnp.asarray(spread))
    new = {"Y": Yj, "obs": obs_j} if arrays is None else {"Y": Yj, "obs": obs_j, "odometry": arrays}
    res = minimize(negative_new_bound, params0, args=(gp.Objective(likelihood, prior), new),
                   max_iter=max_iter, tol=1e-10)
    mean = np.asarray(res.params["mu"])
    var = np.asarray(positive(jnp.asarray(res.params["S"]), VAR_FLOOR))
    return mean, var
