"""A pose-graph baseline: PDR walks joined by WiFi loop closures (method ``graphslam``).

WiFi GraphSLAM (J. Huang, D. Millman, M. Quigley, D. Stavens, S. Thrun and A. Aggarwal,
"Efficient, generalized indoor WiFi GraphSLAM", ICRA 2011) in the simple form of a baseline: a
pose graph whose odometry comes from pedestrian dead reckoning and whose WiFi edges join scans
with similar signals, solved by robust least squares. The pieces are the walks layer's:

* each walk's PDR displacements (:meth:`wifislam.walks.odometry.Odometry.from_trace`);
* the starting map (``init``; :func:`wifislam.walks.prepare.prepare_walks`, the DGLVM's own
  start): the similarity vote, then every walk moved rigidly by a path-loss model;
* the WiFi loop closures: mutual nearest neighbours in the levelled weighted-Jaccard similarity
  (:meth:`wifislam.walks.closures.ClosureConfig.find`: 2 neighbours, 3 where the walks repeat
  one route);
* the walk graph (:mod:`wifislam.walks.graph`): every walk's track up to a rotation, translation,
  step factor and heading drift, with robust closures, anchors and priors written as factors
  (:mod:`wifislam.walks.factors`); then every scan its own pose, tied to the previous scan of its
  walk by the PDR's own displacement variance times ``odometry_noise``
  (:func:`wifislam.walks.pose_graph.relax_walks`).

After the fit a closure is **accepted** when its scans are at most :data:`ACCEPT_SDS`
``closures.sd`` apart; the walks joined by accepted closures form components, the largest (by
scans) is the map, and a walk is ``joined_`` when it is in it.

**New scans** (:meth:`GraphSLAM.transform`, :meth:`~.base.LatentModel.localize`) are placed by
their ``n_neighbors`` most similar training scans (:func:`wifislam.walks.similarity.neighbour_placement`);
a new walk with inertial streams (``localize_pdr``) is then its own PDR track robustly fitted to
those placements (:func:`wifislam.walks.tracks.place_walk_tracks`).

The map is in metres (``latent_mean_`` (n, 2)), in the frame of the reference walk's PDR
(``anchor_walk_``, the walk with the most scans), or, with anchors, in the anchors' (building)
frame. Cost: one n x n similarity matrix, then a few trust-region steps on ``5 W`` unknowns and
5-15 sparse ones on ``2 n``. How it was chosen and what it gives: ``docs/phones.md``, "The pose
graph".
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..walks.closures import ACCEPT_SDS, ClosureConfig, walk_components
from ..walks.floor_plan import check_floor_plan
from ..walks.graph import (ODOMETRY_NOISE, reference_walk, solve_on_plan, solve_walk_graph,
                           start_from_positions, start_table)
from ..walks.odometry import Odometry
from ..walks.placement import PLACEMENTS
from ..walks.prepare import prepare_walks
from ..walks.similarity import levelled_dbm, neighbour_placement, signal_similarity
from ..walks.tracks import VAR_FLOOR, pdr_at_scans, place_walk_tracks
from .base import LatentModel, PreparedData
from .fit.records import FitResult
from .stages import stage

__all__ = ["GraphSLAM"]


# ----------------------------------------------------------------------------- new walks


@dataclasses.dataclass
class _WithTrace(PreparedData):
    """Prepared data with the trace they came from (for the new walks' PDR)."""

    trace: ScanTrace | None = None


#: the settings a saved model may hold one by one -> their :class:`ClosureConfig` field
_FLAT_CLOSURE_SETTINGS = {"closure_neighbors": "neighbors", "min_common_aps": "min_common_aps",
                          "closure_quantile": "quantile", "closure_sd": "sd", "loss": "loss",
                          "within_walk_gap_s": "within_walk_gap_s", "closure_scope": "scope"}


class GraphSLAM(LatentModel):
    """Pose-graph WiFi-SLAM baseline (Huang et al. 2011; module docstring): every walk's PDR
    track, up to a pose, a step factor and a drift, joined to the others by robust WiFi loop
    closures. Needs the inertial streams of every walk (``trace.inertial``; a clear error
    otherwise).

    Parameters
    ----------
    closures : a :class:`~wifislam.walks.closures.ClosureConfig` (or a dict of its fields): how
        the WiFi loop closures are found (mutual nearest neighbours in signal space) and trusted
        (their sd in metres and robust loss); None: its defaults
    step_scale : fit a step-length factor per walk (prior at 1, sd 10 %)
    heading_drift : fit a heading drift per walk (rad/s; bends the walk slightly)
    init : "path_loss" (default: the WiFi-similarity placement of the PDR tracks, then each walk
        moved rigidly by a path-loss model, :func:`wifislam.walks.placement.place_walks_for_fit`),
        "place_walks" (the similarity placement alone) or an (n, 2) array of starting positions
        (each walk's track rigidly fitted to them)
    odometry_noise : after the rigid walk poses, let every scan move, tied to the previous scan
        of its walk with this many times the PDR's displacement variance
        (:func:`~wifislam.walks.pose_graph.relax_walks`); None: the walks stay rigid
    n_neighbors : training scans whose positions place a new scan (module docstring)
    localize_pdr : place a new walk with inertial streams by its own PDR track, rigidly fitted to
        its scans' WiFi placements (:func:`~wifislam.walks.tracks.place_track`); False: WiFi
        alone, scan by scan
    max_iter : function evaluations of the least-squares solver (``max_nfev``), per stage
    preprocessing : how the scans are stored (:class:`~wifislam.data.Preprocessing`); the
        similarities use the heard readings in dBm whatever it is
    min_ap_scans : drop APs heard in fewer training scans
    floor_plan : the floor's plan, a GeoJSON file (:func:`~wifislam.walks.floor_plan.read_floor_plan`)
        or a :class:`~wifislam.walks.floor_plan.FloorPlan`, or None: the map is registered onto
        its walkable space and solved again with every scan held to it
        (:func:`~wifislam.walks.graph.solve_on_plan`), so it comes out in the plan's frame

    Fitted attributes: ``latent_mean_`` (n, 2) map in metres, ``latent_var_``, ``heading_offset_``
    (rad), ``translation_`` (W, 2), ``step_scale_``, ``heading_drift_`` (rad/s) per walk,
    ``closures_`` (m, 2) scan pairs, ``closure_similarity_``, ``closure_distance_`` (m, metres in
    the fitted map), ``closure_accepted_``, ``walk_component_`` (W,), ``joined_`` (W,) bool,
    ``anchor_walk_`` (the reference walk of the gauge), ``pdr_positions_`` (each walk's PDR
    track at its scans), ``odometry_`` (the :class:`~wifislam.walks.odometry.Odometry` of the training scans,
    with the anchors' scans and positions when the fit had anchors).

    ``fit(trace, anchors=...)`` takes :class:`~wifislam.data.anchors.Anchors`: the map then comes
    out in the anchors' (building) frame.
    """

    method = "graphslam"
    supports_anchors = True

    @property
    def map_in_metres(self) -> bool:
        """True: the map is the walks' PDR, in metres."""
        return True

    def __init__(self, closures: ClosureConfig | dict | None = None,
                 step_scale: bool = True, heading_drift: bool = True, init="path_loss", odometry_noise: float | None = ODOMETRY_NOISE,
                 n_neighbors: int = 3, localize_pdr: bool = True, max_iter: int = 100,
                 preprocessing="uw-classic", min_ap_scans: int = 1, floor_plan=None):
        self.closures = closures
        self.step_scale = step_scale
        self.heading_drift = heading_drift
        self.init = init
        self.odometry_noise = odometry_noise
        self.n_neighbors = n_neighbors
        self.localize_pdr = localize_pdr
        self.max_iter = max_iter
        self.preprocessing = preprocessing
        self.min_ap_scans = min_ap_scans
        self.floor_plan = floor_plan

    # ------------------------------------------------------------------ settings
    @property
    def closure_config(self) -> ClosureConfig:
        """``closures`` as a :class:`~wifislam.walks.closures.ClosureConfig`."""
        if self.closures is None:
            return ClosureConfig()
        if isinstance(self.closures, dict):
            try:
                return ClosureConfig(**self.closures)
            except TypeError as e:
                raise WifiSlamError(f"closures: {e}; the fields are "
                                    f"{', '.join(f.name for f in dataclasses.fields(ClosureConfig))}"
                                    ) from None
        if not isinstance(self.closures, ClosureConfig):
            raise WifiSlamError(f"closures must be a ClosureConfig or a dict of its fields, got "
                                f"{type(self.closures).__name__}")
        return self.closures

    def _validate_params(self):
        super()._validate_params()
        self.closure_config.validate()
        check_floor_plan(self.floor_plan)
        for name in ("n_neighbors", "max_iter"):
            if int(getattr(self, name)) < 1:
                raise WifiSlamError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not (self.odometry_noise is None or float(self.odometry_noise) > 0):
            raise WifiSlamError(f"odometry_noise must be positive or None, got "
                                f"{self.odometry_noise}")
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
        if anchors is not None and len(anchors) and self.floor_plan is not None:
            raise WifiSlamError("anchors and a floor plan each fix the map's frame: give one "
                                "of them")
        if anchors is not None:
            if not callable(getattr(anchors, "match", None)):
                raise WifiSlamError(f"anchors must be an Anchors (wifislam.data.anchors), got "
                                    f"{type(anchors).__name__}")
            if len(anchors):
                odo = odo.with_anchors(*anchors.match(trace))
        prep = self._fit_preprocessing(trace)
        n = prep.Y.shape[0]
        seg = np.asarray(trace.segment)
        rssi = self._dbm(prep.Y, prep.heard)
        self.train_heard_ = np.array(prep.heard)
        _, self.level_dbm_ = levelled_dbm(rssi, seg)
        self.pdr_positions_ = odo.positions()
        anchor = reference_walk(seg)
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
            start = start_from_positions(odo, X0, anchor)
        closures = self.closure_config
        with stage("WiFi loop closures"):
            pairs, sim = closures.find(rssi, seg, trace.times)
        solver = {"closure_sd": float(closures.sd), "step_scale": self.step_scale,
                  "heading_drift": self.heading_drift, "loss": closures.loss,
                  "odometry_noise": self.odometry_noise, "max_iter": int(self.max_iter)}
        with stage(f"solving the pose graph of {closures.describe(pairs, seg)}"):
            sol = solve_walk_graph(odo, pairs, anchor, start, **solver)
        if self.floor_plan is not None:
            with stage("putting the map on the floor plan"):
                sol, odo, reg = solve_on_plan(odo, pairs, anchor, sol, self.floor_plan, **solver)
            self.plan_registration_ = {"angle": float(reg.angle), "scale": float(reg.scale)}
            self.placement_ = (f"{getattr(self, 'placement_', '') or ''}; put on the floor plan "
                               f"(rotated {math.degrees(reg.angle):.0f} deg, scale "
                               f"{reg.scale:.3f})").lstrip("; ")
        graph, table, X, history = sol.graph, sol.table, sol.positions, sol.history
        n_eval, converged, message = sol.n_evaluations, sol.converged, sol.message
        dist = graph.closure_distances(X)
        accepted = dist <= ACCEPT_SDS * float(closures.sd)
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
        self.latent_var_ = np.full_like(X, float(closures.sd) ** 2)
        self.relevance_ = np.ones(2)
        self.objective_ = history[-1]  # the last stage's negative cost
        self.fit_result_ = FitResult(
            params={}, objective_history=history, n_iter=n_eval,
            wall_time=time.perf_counter() - start_clock, converged=converged, message=message)

    @classmethod
    def _settings_from_json(cls, settings: dict) -> dict:
        """As :meth:`.base.LatentModel._settings_from_json`, ``closures`` as a
        :class:`~wifislam.walks.closures.ClosureConfig`; a model saved with the closure settings
        one by one (:data:`_FLAT_CLOSURE_SETTINGS`) reads them into it."""
        out = super()._settings_from_json(settings)
        flat = {field: out.pop(name) for name, field in _FLAT_CLOSURE_SETTINGS.items()
                if name in out}
        closures = out.get("closures")
        if closures is None and not flat:  # the defaults
            out["closures"] = None
            return out
        out["closures"] = {**(dataclasses.asdict(closures) if isinstance(closures, ClosureConfig)
                              else dict(closures or {})), **flat}
        out["closures"] = cls(closures=out["closures"]).closure_config  # its clear errors
        return out

    def settings_json(self) -> dict:
        out = super().settings_json()
        if self.closures is not None:
            out["closures"] = dataclasses.asdict(self.closure_config)
        return out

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
        walk of the new trace with inertial streams placed by its PDR track
        (:func:`~wifislam.walks.tracks.place_walk_tracks`)."""
        mean, var = self._wifi_placement(data)
        trace = getattr(data, "trace", None)
        if trace is None or not self.localize_pdr or mean.shape[0] == 0:
            return mean, var
        theta0 = math.atan2(float(np.mean(np.sin(self.heading_offset_))),
                            float(np.mean(np.cos(self.heading_offset_))))
        return place_walk_tracks(pdr_at_scans(trace), mean, var,
                                 ~np.asarray(data.no_overlap, bool), data.segment,
                                 sd=float(self.closure_config.sd), loss=self.closure_config.loss,
                                 scale=float(np.median(self.step_scale_)), theta0=theta0)

    def _wifi_placement(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """The new scans placed by their ``n_neighbors`` most similar training scans (levelled
        to the training median; :func:`~wifislam.walks.similarity.neighbour_placement`)."""
        if data.Y.shape[0] == 0:
            return np.zeros((0, 2)), np.zeros((0, 2))
        train, _ = levelled_dbm(self._dbm(self.train_signals_, self.train_heard_),
                                self.train_segment_, self.level_dbm_)
        new, _ = levelled_dbm(self._dbm(data.Y, data.heard), data.segment, self.level_dbm_)
        mean, spread = neighbour_placement(signal_similarity(new, train), self.latent_mean_,
                                           int(self.n_neighbors))
        return mean, spread + VAR_FLOOR

    # ------------------------------------------------------------------ persistence
    #: the fitted arrays a saved model keeps (name without the trailing _, dtype)
    _SAVED = (("train_heard", bool), ("pdr_positions", float), ("heading_offset", float),
              ("translation", float), ("step_scale", float), ("heading_drift", float),
              ("closures", np.int64), ("closure_similarity", float), ("closure_distance", float),
              ("closure_accepted", bool), ("walk_component", np.int64))

    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update({name: getattr(self, name + "_") for name, _ in self._SAVED})
        if self.odometry_ is not None:
            arrays.update(self.odometry_.to_arrays())
        meta["model"] = {"level_dbm": float(self.level_dbm_), "anchor_walk": int(self.anchor_walk_),
                         "objective": float(self.objective_)}
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        for name, dtype in cls._SAVED:
            setattr(model, name + "_", np.asarray(arrays[name], dtype))
        model.closures_ = model.closures_.reshape(-1, 2)
        model.joined_ = model.walk_component_ == 0
        model.level_dbm_ = float(meta["model"]["level_dbm"])
        model.anchor_walk_ = int(meta["model"]["anchor_walk"])
        model.objective_ = float(meta["model"]["objective"])
        model.odometry_ = Odometry.from_arrays(arrays)  # None in files saved before anchors
        if model.train_heard_.shape != model.train_signals_.shape:
            raise ValueError("heard mask and training signals differ in shape")
        return model
