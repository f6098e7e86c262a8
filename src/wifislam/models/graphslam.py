"""A pose-graph baseline: PDR walks joined by WiFi loop closures (method ``graphslam``).

The standard alternative to a latent-variable model when the phone also logs its inertial streams:
WiFi GraphSLAM (J. Huang, D. Millman, M. Quigley, D. Stavens, S. Thrun and A. Aggarwal,
"Efficient, generalized indoor WiFi GraphSLAM", ICRA 2011), in the simple form used as a baseline
here. Huang et al. build a pose graph whose odometry edges come from dead reckoning and whose
WiFi edges join poses with similar signal strength, and solve it by least squares. This module
keeps every walk's dead-reckoned track as it is, up to a per-walk pose (a rotation and a
translation, a step factor and a slow heading drift):

* **walk poses.** A walk ``w``'s pedestrian dead reckoning (:mod:`wifislam.walks.pdr`, through
  :meth:`wifislam.walks.odometry.Odometry.from_trace`) gives its displacements ``d_i`` between consecutive scans.
  Its scans are placed at::

      x_i = t_w + s_w sum_{k <= i, k in w} R(theta_w + omega_w tau_k) d_k

  with ``theta_w`` the walk's rotation, ``t_w`` its translation (the position of its first scan),
  ``s_w`` its step-length factor (``step_scale=True``; ``log s_w = r_w - mean_v r_v``, prior
  ``r_w ~ N(0, STEP_SCALE_SD^2)``: the factors' geometric mean is 1, so the map has the PDR's
  scale, as in the DGLVM's odometry prior; with free factors the closures, whose scans are in
  truth a metre or two apart, pulled every walk smaller, to a median 0.89 on the IPIN logs; with
  two or more anchors, which give the scale, the factors are free) and ``omega_w`` an optional
  heading drift (``heading_drift=True``; rad/s, prior
  ``N(0, HEADING_DRIFT_SD^2)``, ``tau_k`` as in :mod:`.odometry`: seconds from the walk's midpoint).
  With neither option a walk is rigid. ``theta_w - theta_anchor ~ N(0, HEADING_OFFSET_SD^2)``
  (the PDR headings are all in the magnetic frame, so walks need only small rotations relative to
  each other); ``t_w`` has a broad prior (sd :data:`~wifislam.walks.odometry.START_SD`) about its starting
  value, which only keeps a walk without closures where it started. The walk with the most scans
  (the reference walk, ``anchor_walk_``) carries the **gauge prior** (sd :data:`GAUGE_SD` on
  its rotation and translation about their starting values): it fixes the frame the problem
  cannot see.
* **WiFi loop closures** (:func:`wifi_closures`). Two scans of different walks (and, with
  ``within_walk_gap_s``, of one walk at least that many seconds apart) are a closure when they are
  **mutual nearest neighbours** in signal space: each is among the ``closure_neighbors`` most
  similar of all the scans the other may close with (``closure_scope="global"``; or, with
  ``"walk_pairs"``, of the scans of the other's walk). Similarity is offset-invariant: every
  walk's readings are shifted so that its median heard reading is the common median (two phone
  models differ by ~6 dB), then compared by the weighted Jaccard similarity of
  :func:`wifislam.walks.similarity.signal_similarity`. A pair needs at least ``min_common_aps`` APs heard in both
  scans, and a similarity at least the ``closure_quantile`` of all the candidate pairs'.
* **Robust least squares.** A closure ``c = (i, j)`` costs ``rho(q_c)`` of its squared
  standardised distance ``q_c = |x_i - x_j|^2 / closure_sd^2``, with ``rho`` the ``loss`` of
  :func:`scipy.optimize.least_squares` (same names and formulas; ``"cauchy"``, ``log(1 + q)``, by
  default: a false closure a few ``closure_sd`` long stops pulling); the priors cost their
  standardised squares. The robust loss acts on the distance, not on each coordinate (so the
  result does not depend on the map's rotation): each closure is the 2-vector residual
  ``(x_i - x_j) / closure_sd * sqrt(rho(q_c) / q_c)``, whose square is ``rho(q_c)``, and
  ``least_squares`` (trust-region reflective, Jacobian in closed form) minimises the plain sum of
  squares. (With the scalar distance as residual and ``least_squares``' own ``loss``, the solver
  crawled for hundreds of evaluations: a residual that stays non-zero at the optimum.)
* **Anchors** (``fit(trace, anchors=...)``, :class:`~wifislam.data.anchors.Anchors`: a few
  known positions, each tied to the scan of its walk nearest in time by
  :meth:`~wifislam.data.anchors.Anchors.match`). As in the DGLVM's odometry model, anchor ``a``
  at scan ``i`` adds the 2-vector residual ``(x_i - a) / ANCHOR_SD`` (:data:`~wifislam.walks.odometry.ANCHOR_SD`,
  1 m), a plain square, **not robustified**: anchors are few and chosen by the user, and with one
  or two of them nothing else fixes the frame, so there is no redundancy a robust loss could use
  to discount a wrong one (it would only make the frame's cost non-convex); a wrong anchor pulls
  the map, as it does the DGLVM's. One anchor drops the gauge prior on the reference walk's
  translation, two or more its rotation too (the map's frame is then the anchors', the
  building's; the walks' heading offsets keep their prior relative to the reference walk, and a
  walk with no closure keeps its broad prior about its start). The start is moved onto the
  anchors first (:func:`wifislam.walks.vote.align_to_anchors`: translated onto one anchor, or the rigid
  least-squares fit of the anchored scans onto two or more, Umeyama 1991).
* **Initialisation** (``init="path_loss"``, the default; :mod:`wifislam.walks.placement`, the same start as
  the DGLVM's odometry prior): :func:`wifislam.walks.vote.place_walks` (each walk's PDR track rotated
  and translated onto the walks already placed by a kernel vote over its matches), then, unless
  that joined every walk, every walk moved rigidly so that one log-distance path-loss model with
  unknown APs explains all the readings, the missed ones included (:mod:`wifislam.walks.path_loss`): on
  floors whose walks share few places the vote misplaces most walks, and the radio model ties
  walks that hear the same APs at any distance. ``init="place_walks"``: the vote alone; or,
  with ``init`` an (n, 2) array, each walk's track rigidly fitted to those positions; with
  anchors, then moved onto them.

* **Flexible walks** (``odometry_noise``, default :data:`ODOMETRY_NOISE` = 1; None: rigid walks
  only). The walk poses cannot undo the PDR's errors *within* a walk (a heading error that comes
  and goes, a stretch of short steps). A second stage therefore gives every scan its own position,
  tied to the previous scan of its walk by an **odometry edge** (Huang et al.'s graph: the fitted
  step ``s_w R(theta_w + omega_w tau_i) d_i`` with the PDR's own variance of that displacement,
  :func:`wifislam.walks.pdr.displacements_at`, times ``odometry_noise``), the same robust closures
  and anchors, started from the first stage's map (:func:`wifislam.walks.pose_graph.relax_walks`; sparse, O(n)
  per iteration). The walk parameters (``heading_offset_``, ``step_scale_``, ...) are the first
  stage's.

After the fit, a closure is **accepted** when its placed scans are at most
:data:`ACCEPT_SDS` ``closure_sd`` apart (where the Cauchy weight has fallen to 1/5). The walks
with accepted closures between them form connected components; the largest (by scans) is the
main map, and a walk is **joined** (``joined_``) when it is in it (a walk with no accepted closure
is a component of its own, joined only when nothing else is larger).

**New scans** (:meth:`GraphSLAM.transform`, :meth:`~.base.LatentModel.localize`) are first
placed by WiFi alone: the similarity-weighted mean of the map positions of their ``n_neighbors``
most similar training scans (the same levelled similarity; a new walk is levelled to the training
median), with the weighted spread of those positions as the variance. **A new walk with inertial
streams** (``localize_pdr=True``, the default) is then placed by its own PDR track, as a walk of
the pose graph is: the track's rotation, translation and step factor (prior at the training
walks' median factor, sd 10 %) robustly fitted to its scans' WiFi placements (:func:`place_track`:
Cauchy IRLS, each placement trusted to ``closure_sd`` plus its own spread), the variance from the
residuals. A walk without inertial streams, whose PDR fails, or with fewer than
:data:`MIN_TRACK_SCANS` WiFi-placed scans keeps the WiFi placements. ``localize`` then follows the
package's protocol (the nearest training scan; its ground truth where the model has it).

Cost: O(n^2 p) for the similarities (one n x n matrix), then a few Gauss-Newton steps on
``5 W`` unknowns and, for the flexible walks, 5-15 sparse ones on ``2 n`` (under a second for
n ~ 300, W = 4; ~10-20 s for the ILC floors, n ~ 400-600 with ~2,000 APs, W = 26-42, plus the
path-loss start's 60-80 s).

The map is in metres (``latent_mean_`` (n, 2)), in the frame of the reference walk's PDR
(``anchor_walk_``, the walk with the most scans: magnetic east-north, rotated by its gauge), or,
with anchors, in the anchors' (building) frame; the metric weights are ones.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..walks.closures import ACCEPT_SDS, CLOSURE_SD, walk_components, wifi_closures
from ..walks.graph import (ODOMETRY_NOISE, WalkGraph, reference_walk, solve_walk_graph,
                           start_table)
from ..walks.odometry import Odometry
from ..walks.placement import PLACEMENTS
from ..walks.pose_graph import LOSSES
from ..walks.prepare import prepare_walks
from ..walks.similarity import levelled_dbm, signal_similarity
from ..walks.tracks import MIN_TRACK_SCANS, VAR_FLOOR, pdr_at_scans, place_track, rigid_fit
from ..walks.vote import align_to_anchors
from .base import LatentModel, PreparedData
from .fit.records import FitResult
from .stages import stage

__all__ = ["GraphSLAM"]



# ----------------------------------------------------------------------------- new walks


@dataclasses.dataclass
class _WithTrace(PreparedData):
    """Prepared data with the trace they came from (for the new walks' PDR)."""

    trace: ScanTrace | None = None


class GraphSLAM(LatentModel):
    """Pose-graph WiFi-SLAM baseline (Huang et al., "Efficient, generalized indoor WiFi
    GraphSLAM", ICRA 2011): every walk's PDR track, rigid up to a rotation and translation (and a
    step factor), joined to the others by WiFi loop closures, robust least squares.

    See the module docstring for the model, the closures and how new scans are placed. Needs the
    inertial streams of every walk (``trace.inertial``; a clear error otherwise).

    Parameters
    ----------
    closure_neighbors : a closure joins mutual ``closure_neighbors``-nearest neighbours (per pair
        of walks) in signal space
    min_common_aps : APs both scans of a closure must have heard
    closure_quantile : keep the candidate closures with a similarity at least this quantile of all
        candidates' (0 keeps every mutual neighbour pair)
    closure_sd : metres; a closure's distance is divided by it (and the robust loss acts at ~1)
    loss : ``scipy.optimize.least_squares`` loss: "cauchy" (default), "soft_l1", "huber",
        "arctan" or "linear"
    step_scale : fit a step-length factor per walk (prior at 1, sd 10 %)
    heading_drift : fit a heading drift per walk (rad/s; bends the walk slightly)
    within_walk_gap_s : also close loops within a walk between scans at least this many seconds
        apart (None: only between walks)
    closure_scope : "global" (mutual neighbours among all the scans a scan may close with) or
        "walk_pairs" (mutual neighbours per pair of walks; :func:`wifi_closures`)
    init : "path_loss" (default: the WiFi-similarity placement of the PDR tracks, then each walk
        moved rigidly by a path-loss model, :func:`wifislam.walks.placement.place_walks_for_fit`),
        "place_walks" (the similarity placement alone) or an (n, 2) array of starting positions
        (each walk's track rigidly fitted to them)
    odometry_noise : after the rigid walk poses, let every scan move, tied to the previous scan
        of its walk with this many times the PDR's displacement variance (module docstring,
        "Flexible walks"); None: the walks stay rigid
    n_neighbors : training scans whose positions place a new scan (module docstring)
    localize_pdr : place a new walk with inertial streams by its own PDR track, rigidly fitted to
        its scans' WiFi placements (:func:`place_track`); False: WiFi alone, scan by scan
    max_iter : function evaluations of the least-squares solver (``max_nfev``), per stage
    preprocessing : how the scans are stored (:class:`~wifislam.data.Preprocessing`); the
        similarities use the heard readings in dBm whatever it is
    min_ap_scans : drop APs heard in fewer training scans

    Fitted attributes: ``latent_mean_`` (n, 2) map in metres, ``latent_var_``, ``heading_offset_``
    (rad), ``translation_`` (W, 2), ``step_scale_``, ``heading_drift_`` (rad/s) per walk,
    ``closures_`` (m, 2) scan pairs, ``closure_similarity_``, ``closure_distance_`` (m, metres in
    the fitted map), ``closure_accepted_``, ``walk_component_`` (W,), ``joined_`` (W,) bool,
    ``anchor_walk_`` (the reference walk of the gauge), ``pdr_positions_`` (each walk's PDR
    track at its scans), ``odometry_`` (the :class:`~wifislam.walks.odometry.Odometry` of the training scans,
    with the anchors' scans and positions when the fit had anchors).

    ``fit(trace, anchors=...)`` takes :class:`~wifislam.data.anchors.Anchors`: the map then comes
    out in the anchors' (building) frame (module docstring).
    """

    method = "graphslam"
    supports_anchors = True

    @property
    def map_in_metres(self) -> bool:
        """True: the map is the walks' PDR, in metres."""
        return True

    def __init__(self, closure_neighbors: int = 2, min_common_aps: int = 3,
                 closure_quantile: float = 0.0, closure_sd: float = CLOSURE_SD, loss: str = "cauchy",
                 step_scale: bool = True, heading_drift: bool = True,
                 within_walk_gap_s: float | None = None, closure_scope: str = "global",
                 init="path_loss", odometry_noise: float | None = ODOMETRY_NOISE,
                 n_neighbors: int = 3, localize_pdr: bool = True, max_iter: int = 100,
                 preprocessing="uw-classic", min_ap_scans: int = 1):
        self.closure_neighbors = closure_neighbors
        self.min_common_aps = min_common_aps
        self.closure_quantile = closure_quantile
        self.closure_sd = closure_sd
        self.loss = loss
        self.step_scale = step_scale
        self.heading_drift = heading_drift
        self.within_walk_gap_s = within_walk_gap_s
        self.closure_scope = closure_scope
        self.init = init
        self.odometry_noise = odometry_noise
        self.n_neighbors = n_neighbors
        self.localize_pdr = localize_pdr
        self.max_iter = max_iter
        self.preprocessing = preprocessing
        self.min_ap_scans = min_ap_scans

    # ------------------------------------------------------------------ settings
    def _validate_params(self):
        super()._validate_params()
        for name in ("closure_neighbors", "n_neighbors", "max_iter"):
            if int(getattr(self, name)) < 1:
                raise WifiSlamError(f"{name} must be >= 1, got {getattr(self, name)}")
        if int(self.min_common_aps) < 0:
            raise WifiSlamError(f"min_common_aps must be >= 0, got {self.min_common_aps}")
        if not 0.0 <= float(self.closure_quantile) < 1.0:
            raise WifiSlamError(f"closure_quantile must be in [0, 1), got {self.closure_quantile}")
        if not float(self.closure_sd) > 0:
            raise WifiSlamError(f"closure_sd must be positive, got {self.closure_sd}")
        if self.loss not in LOSSES:
            raise WifiSlamError(f"unknown loss '{self.loss}'; choose one of {', '.join(LOSSES)}")
        if self.within_walk_gap_s is not None and not float(self.within_walk_gap_s) > 0:
            raise WifiSlamError(f"within_walk_gap_s must be positive or None, "
                                f"got {self.within_walk_gap_s}")
        if self.closure_scope not in ("global", "walk_pairs"):
            raise WifiSlamError(f"closure_scope must be 'global' or 'walk_pairs', "
                                f"got '{self.closure_scope}'")
        if self.odometry_noise is not None and not float(self.odometry_noise) > 0:
            raise WifiSlamError(f"odometry_noise must be positive or None, "
                                f"got {self.odometry_noise}")
        if isinstance(self.init, str) and self.init not in PLACEMENTS:
            raise WifiSlamError(f"init must be one of {', '.join(PLACEMENTS)} or an (n, 2) array,"
                                f" got '{self.init}'")

    # ------------------------------------------------------------------ data
    def _dbm(self, Y, heard):
        """Heard readings in dBm (NaN where not heard) of signals in the model's preprocessing."""
        rssi = np.asarray(self.preprocessing_.inverse_transform(np.asarray(Y, float)), float)
        return np.where(heard, rssi, np.nan)

    @staticmethod
    def _odometry(trace: ScanTrace) -> Odometry:
        from ..data.inertial import require_inertial

        require_inertial(trace, "graphslam needs PDR (the inertial streams: accelerometer, "
                                "gyroscope and orientation) of every walk",
                         "Load the phone files with their inertial lines, or use a WiFi-only "
                         "method (dglvm, isomap)")
        return Odometry.from_trace(trace)

    # ------------------------------------------------------------------ fitting
    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume, anchors=None):
        """Build and solve the pose graph of ``trace`` (its ground truth is ignored), with the
        known positions ``anchors`` (:class:`~wifislam.data.anchors.Anchors`) if given."""
        start_clock = time.perf_counter()
        with stage(f"dead reckoning (PDR) of {trace.n_segments} walk(s)"):
            odo = self._odometry(trace)
        if anchors is not None:
            if not callable(getattr(anchors, "match", None)):
                raise WifiSlamError(f"anchors must be an Anchors (wifislam.data.anchors), got "
                                    f"{type(anchors).__name__}")
            if len(anchors):
                odo = odo.with_anchors(*anchors.match(trace))
        prep = self._fit_preprocessing(trace)
        n = prep.Y.shape[0]
        seg = np.asarray(trace.segment)
        W = int(seg.max()) + 1
        rssi = self._dbm(prep.Y, prep.heard)
        self.train_heard_ = np.array(prep.heard)
        _, self.level_dbm_ = levelled_dbm(rssi, seg)
        P = odo.positions()
        self.pdr_positions_ = P
        walks = np.unique(seg)
        anchor = reference_walk(seg)
        start = np.zeros((W, 5))
        if isinstance(self.init, str):  # "path_loss" or "place_walks"; onto the anchors too
            with stage("placing the walks (similarity vote, then radio model)"):
                setup = prepare_walks(rssi, odo, self.init, anchor=anchor)
            self.placement_ = setup.summary
            start = start_table(setup.start, dict(enumerate(setup.heading)), seg)
        else:
            X0 = np.asarray(self.init, float)
            if X0.shape != (n, 2) or not np.isfinite(X0).all():
                raise WifiSlamError(f"init: expected a finite ({n}, 2) array of starting "
                                    f"positions, got shape {X0.shape}")
            for w in walks:
                rows = np.flatnonzero(seg == w)
                theta, t = rigid_fit(P[rows], X0[rows])
                start[w, 0], start[w, 1:3] = theta, t
        if odo.n_anchors and not isinstance(self.init, str):  # onto the anchors (Umeyama 1991)
            placed = WalkGraph(odo, np.zeros((0, 2), np.int64), anchor, start, 1.0, False, False)
            X_al, start[:, 0] = align_to_anchors(placed.positions(start), start[:, 0], odo)
            for w in walks:
                start[w, 1:3] = X_al[np.flatnonzero(seg == w)[0]]
        with stage("WiFi loop closures"):
            pairs, sim = wifi_closures(rssi, seg, trace.times,
                                       neighbors=int(self.closure_neighbors),
                                       min_common_aps=int(self.min_common_aps),
                                       quantile=float(self.closure_quantile),
                                       within_walk_gap_s=self.within_walk_gap_s,
                                       scope=self.closure_scope)
        with stage(f"solving the pose graph ({len(pairs)} closures)"):
            sol = solve_walk_graph(odo, pairs, anchor, start, closure_sd=float(self.closure_sd),
                                   step_scale=self.step_scale, heading_drift=self.heading_drift,
                                   loss=self.loss, odometry_noise=self.odometry_noise,
                                   max_iter=int(self.max_iter))
        graph, table, X, history = sol.graph, sol.table, sol.positions, sol.history
        n_eval, converged, message = sol.n_evaluations, sol.converged, sol.message
        dist = graph.closure_distances(X)
        accepted = dist <= ACCEPT_SDS * float(self.closure_sd)
        comp = walk_components(pairs, accepted, seg)
        self.heading_offset_ = table[:, 0].copy()
        self.translation_ = table[:, 1:3].copy()
        self.step_scale_ = np.exp(graph.log_scales(table))
        self.heading_drift_ = table[:, 4].copy()
        self.anchor_walk_ = anchor
        self.odometry_ = odo
        self.closures_ = pairs
        self.closure_similarity_ = np.asarray(sim, float)
        self.closure_distance_ = dist
        self.closure_accepted_ = accepted
        self.walk_component_ = comp
        self.joined_ = comp == 0
        self.latent_mean_ = X
        self.latent_var_ = np.full_like(X, float(self.closure_sd) ** 2)
        self.relevance_ = np.ones(2)
        self.objective_ = history[-1]  # the last stage's negative cost
        self.fit_result_ = FitResult(
            params={}, objective_history=history, n_iter=n_eval,
            wall_time=time.perf_counter() - start_clock, converged=converged, message=message)

    # ------------------------------------------------------------------ new scans
    def metric_weights(self) -> np.ndarray:
        """Ones: the map is in metres."""
        self._check_fitted()
        return np.ones(2)

    def _prepare(self, trace: ScanTrace, warn: bool = False) -> PreparedData:
        """As :meth:`.base.LatentModel._prepare`, keeping the trace (its inertial streams) for
        :meth:`_infer`."""
        data = super()._prepare(trace, warn)
        if not getattr(trace, "inertial", ()):
            return data
        return _WithTrace(**vars(data), trace=trace)

    def _infer(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """Each scan placed by WiFi (:meth:`_wifi_placement`); then, with ``localize_pdr``, each
        walk of the new trace with inertial streams and at least :data:`MIN_TRACK_SCANS` placed
        scans replaced by its PDR track rigidly fitted to those placements (:func:`place_track`;
        module docstring)."""
        mean, var = self._wifi_placement(data)
        trace = getattr(data, "trace", None)
        if trace is None or not self.localize_pdr or mean.shape[0] == 0:
            return mean, var
        P = pdr_at_scans(trace)
        seg = np.asarray(data.segment).reshape(-1)
        placed = ~np.asarray(data.no_overlap, bool)
        theta0 = math.atan2(float(np.mean(np.sin(self.heading_offset_))),
                            float(np.mean(np.cos(self.heading_offset_))))
        scale = float(np.median(self.step_scale_))
        for w in np.unique(seg):
            rows = np.flatnonzero(seg == w)
            use = placed[rows] & np.isfinite(P[rows]).all(axis=1)
            if not np.isfinite(P[rows]).all() or use.sum() < MIN_TRACK_SCANS:
                continue  # no track, or too few WiFi placements to fit it to: WiFi alone
            X, v = place_track(P[rows], mean[rows], var[rows], use, sd=float(self.closure_sd),
                               loss=self.loss, scale=scale, theta0=theta0)
            mean[rows], var[rows] = X, v
        return mean, var

    def _wifi_placement(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """Similarity-weighted mean (and spread) of the map positions of the ``n_neighbors``
        most similar training scans (module docstring)."""
        k = data.Y.shape[0]
        if k == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        train, _ = levelled_dbm(self._dbm(self.train_signals_, self.train_heard_),
                                self.train_segment_, self.level_dbm_)
        new, _ = levelled_dbm(self._dbm(data.Y, data.heard), data.segment, self.level_dbm_)
        S = signal_similarity(new, train)
        kk = min(int(self.n_neighbors), S.shape[1])
        top = np.argsort(-S, axis=1, kind="stable")[:, :kk]
        w = np.take_along_axis(S, top, axis=1)
        w = np.where(w.sum(1, keepdims=True) > 0, w, 1.0)
        w = w / w.sum(1, keepdims=True)
        pts = self.latent_mean_[top]  # (k, kk, 2)
        mean = np.einsum("ik,ikd->id", w, pts)
        var = np.einsum("ik,ikd->id", w, (pts - mean[:, None, :]) ** 2) + VAR_FLOOR
        return mean, var

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update(train_heard=self.train_heard_, pdr_positions=self.pdr_positions_,
                      heading_offset=self.heading_offset_, translation=self.translation_,
                      step_scale=self.step_scale_, heading_drift=self.heading_drift_,
                      closures=self.closures_, closure_similarity=self.closure_similarity_,
                      closure_distance=self.closure_distance_,
                      closure_accepted=self.closure_accepted_,
                      walk_component=self.walk_component_)
        odo = self.odometry_
        if odo is not None:
            none = not odo.n_anchors
            arrays.update({"odometry/displacements": odo.displacements,
                           "odometry/variances": odo.variances, "odometry/times": odo.times,
                           "odometry/segment": odo.segment,
                           "odometry/anchor_index": (np.zeros(0, np.int64) if none
                                                     else odo.anchor_index),
                           "odometry/anchor_xy": np.zeros((0, 2)) if none else odo.anchor_xy})
        meta["model"] = {"level_dbm": float(self.level_dbm_), "anchor_walk": int(self.anchor_walk_),
                         "objective": float(self.objective_)}
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        model.train_heard_ = np.asarray(arrays["train_heard"], bool)
        model.pdr_positions_ = np.asarray(arrays["pdr_positions"], float)
        for name in ("heading_offset", "translation", "step_scale", "heading_drift",
                     "closure_similarity", "closure_distance"):
            setattr(model, name + "_", np.asarray(arrays[name], float))
        model.closures_ = np.asarray(arrays["closures"], np.int64).reshape(-1, 2)
        model.closure_accepted_ = np.asarray(arrays["closure_accepted"], bool)
        model.walk_component_ = np.asarray(arrays["walk_component"], np.int64)
        model.joined_ = model.walk_component_ == 0
        model.level_dbm_ = float(meta["model"]["level_dbm"])
        model.anchor_walk_ = int(meta["model"]["anchor_walk"])
        model.objective_ = float(meta["model"]["objective"])
        model.odometry_ = None  # (saved before anchors: no odometry in the file)
        if "odometry/displacements" in arrays:
            model.odometry_ = Odometry(arrays["odometry/displacements"],
                                       arrays["odometry/variances"], arrays["odometry/times"],
                                       arrays["odometry/segment"])
            if np.asarray(arrays["odometry/anchor_index"]).size:
                model.odometry_ = model.odometry_.with_anchors(arrays["odometry/anchor_index"],
                                                               arrays["odometry/anchor_xy"])
        if model.train_heard_.shape != model.train_signals_.shape:
            raise ValueError("heard mask and training signals differ in shape")
        return model
