"""The DGLVM's odometry fit (``odometry=True``): what it prepares around the objective.

The odometry prior itself is :mod:`.odometry` (a term of the objective, :class:`.gp.Odometry`);
this module holds the estimator's side of it:

* :func:`training_odometry`: the dead reckoning of the training walks (or the odometry given to
  :meth:`.dglvm.DGLVM.fit_with_odometry`), with the anchors;
* :func:`with_wifi_closures`: the WiFi loop closures between the walks
  (:meth:`wifislam.walks.closures.ClosureConfig.find`, the pose graph's defaults) that
  :class:`.gp.Closures` scores;
* :func:`starting_walks`: the latent means (metres) and heading offsets a fit starts from;
* :func:`place_walks`: both for a model's fit (the closures, then the placement);
* :func:`describe_terms`: the summary line's part about the closures and "not heard";
* :func:`fixed_offsets`: the signal offsets L-BFGS need not carry;
* :func:`fitted_walks`, :func:`save_arrays`, :func:`load_attributes`: the fitted per-walk
  parameters, and their arrays in a saved model;
* :class:`OdometryData`: prepared test data with its own odometry.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..walks.closures import ClosureConfig
from ..walks.floor_plan import as_floor_plan
from ..walks.graph import (onto_plan, reference_walk, refine_placement, solve_walk_graph,
                           start_from_positions)
from ..walks.odometry import HEADING_OFFSET_SD, Odometry
from ..walks.prepare import prepare_walks
from . import odometry as odo_prior
from .prepared import PreparedData
from .stages import stage

__all__ = ["OdometryData", "training_odometry", "with_wifi_closures", "starting_walks",
           "place_walks", "walks_on_plan", "describe_terms", "fixed_offsets", "fitted_walks", "save_arrays",
           "load_attributes", "WALK_ARRAYS"]

#: the fitted per-walk attributes (each ``name + "_"``, one value per walk; signal offsets per
#: walk and AP)
WALK_ARRAYS = ("heading_offset", "step_scale", "heading_drift", "signal_offset")


@dataclasses.dataclass
class OdometryData(PreparedData):
    """Prepared data with the trace's odometry (for test-time inference of an odometry model)."""

    odometry: Odometry | None = None


def training_odometry(trace: ScanTrace, anchors=None, odometry: Odometry | None = None) -> Odometry:
    """The odometry of the training scans: ``odometry`` when given, else the PDR of the trace's
    inertial streams (:meth:`wifislam.walks.odometry.Odometry.from_trace`); tied to ``anchors``
    (:class:`~wifislam.data.anchors.Anchors`) where given."""
    if odometry is None:
        with stage(f"dead reckoning (PDR) of {trace.n_segments} walk(s)"):
            odometry = Odometry.from_trace(trace)
    if odometry.n_scans != trace.n_scans or not np.array_equal(odometry.segment, trace.segment):
        raise WifiSlamError(f"the odometry has {odometry.n_scans} scans (or other walks) but trace "
                            f"'{trace.name}' has {trace.n_scans}: it must be of the same scans")
    if anchors is not None:
        odometry = odometry.with_anchors(*anchors.match(trace))
    return odometry


def with_wifi_closures(rssi, odo: Odometry, closure_weight: float) -> Odometry:
    """``odo`` with the WiFi loop closures between its walks (the pose graph's defaults) of the
    readings ``rssi`` (n, p) when ``closure_weight`` > 0 and there are two or more walks."""
    if not float(closure_weight) > 0 or odo.n_walks < 2:
        return odo
    pairs, _ = ClosureConfig().find(rssi, odo.segment)
    return odo.with_closures(pairs)


def starting_walks(rssi, odo: Odometry, placement: str, init, *, resume=None,
                   n_restarts: int = 1):
    """``(means (n, 2) in metres, heading offsets (W,), summary)`` a fit starts from.

    * a resumed fit of one restart starts where it stopped (the walks are not placed again):
      the checkpoint's means and heading offsets;
    * an ``init`` array (n, 2): as it is, offsets 0, no summary;
    * else the PDR tracks placed by :func:`wifislam.walks.prepare.prepare_walks` from the
      readings ``rssi`` (n, p) with ``placement`` ("pose_graph": "path_loss" refined by the pose
      graph of the closures), offsets the rotations found.
    """
    if (resume is not None and int(n_restarts) <= 1
            and {"mu", "odo_heading"} <= set(resume.params)):
        return (np.asarray(resume.params["mu"], float),
                HEADING_OFFSET_SD * np.asarray(resume.params["odo_heading"], float),
                f"{odo.n_walks} walks where the interrupted fit left them (not placed again)")
    if not isinstance(init, str):
        X = np.array(init, dtype=float)
        if X.shape != (len(rssi), 2):
            raise WifiSlamError(f"the init array has shape {X.shape}, but the fit has "
                                f"{len(rssi)} scans and 2 latent dimensions")
        return X, np.zeros(odo.n_walks), None
    graph = placement == "pose_graph" and odo.closures is not None
    setup = prepare_walks(
        rssi, odo, "path_loss" if placement == "pose_graph" else placement,
        closures=odo.closures,
        refine=(lambda X, a: refine_placement(odo, X, a)) if graph else None)
    return setup.start, setup.heading, setup.summary


def place_walks(model, trace: ScanTrace, odo: Odometry, resume):
    """``(odo with its WiFi closures, (means, heading offsets))``: where the walks of ``model``'s
    fit of ``trace`` start (:func:`with_wifi_closures`, :func:`starting_walks`; with a floor plan
    then :func:`walks_on_plan`, the odometry scaled to the plan); sets ``model.placement_`` (and
    with a plan ``model.floor_plan_``, the :class:`~wifislam.walks.floor_plan.FloorPlan`)."""
    rssi = trace.select_aps(model.ap_ids_).rssi
    plan = None if model.floor_plan is None else as_floor_plan(model.floor_plan)
    if plan is not None and odo.n_anchors:
        raise WifiSlamError("anchors and a floor plan each fix the map's frame: give one of them")
    with stage("WiFi loop closures between the walks"):
        odo = with_wifi_closures(rssi, odo, model.closure_weight)
    with stage("placing the walks (similarity vote, then radio model or pose graph)"):
        X, heading, summary = starting_walks(  # on a plan placed again: the same registration
            rssi, odo, model.odometry_placement, model.init,
            resume=resume if plan is None else None, n_restarts=model.n_restarts)
    if plan is not None:
        with stage("putting the walks on the floor plan"):
            odo, X, heading, reg = walks_on_plan(odo, X, plan)
        note = (f"put on the floor plan (rotated {math.degrees(reg.angle):.0f} deg, scale "
                f"{reg.scale:.3f}; the walkable space a term of the objective)")
        summary = note if summary is None else f"{summary}; {note}"
        model.floor_plan_ = plan
        model.plan_registration_ = {"angle": float(reg.angle), "scale": float(reg.scale)}
    if summary is not None:
        model.placement_ = summary
    if isinstance(model.init, str):
        model.placement_ += describe_terms(odo, model.closure_weight,
                                           model.preprocessing_.method, model._censored)
    return odo, (X, heading)


def walks_on_plan(odo: Odometry, X, plan):
    """Placed walks (means ``X`` (n, 2) in metres: each walk's PDR track rigidly fitted to them,
    :func:`wifislam.walks.graph.start_from_positions`) put onto a floor plan
    (:func:`wifislam.walks.graph.onto_plan`: registered to its walkable space), then the walk
    graph of the closures solved again there with every scan held to walkable space (as
    ``graphslam --floor-plan`` does). Returns ``(odometry scaled to the plan, means, heading
    offsets (W,), the registration)``."""
    anchor = reference_walk(np.asarray(odo.segment))
    table = start_from_positions(odo, X, anchor)
    odo, table, walkable, reg = onto_plan(odo, X, table, plan)
    pairs = odo.closures if odo.closures is not None else np.zeros((0, 2), np.int64)
    sol = solve_walk_graph(odo, pairs, anchor, table, walkable=walkable)
    return odo, sol.positions, np.asarray(sol.table[:, 0], float), reg


def describe_terms(odo: Odometry, closure_weight: float, method: str, censored: bool) -> str:
    """What the objective adds to the placement line: the closures, the reading of "not heard"
    (preprocessing ``method``; ``censored``: it is read as a censored reading)."""
    out = ""
    if odo.closures is not None:
        out += (f"; WiFi loop closures in the objective: "
                f"{ClosureConfig().describe(odo.closures, odo.segment)}, closure_weight "
                f"{closure_weight:g}")
    if method == "missing":
        out += "; an AP not heard is a missing value (preprocessing 'missing')"
    elif censored:
        out += ("; an AP not heard is a censored reading, below the walk's "
                "weakest reading or missed (preprocessing 'censored')")
    return out


def fixed_offsets(params0: dict, odo: Odometry | None, heard, censored: bool):
    """The parameters L-BFGS need not carry (:func:`.fit.lbfgs.minimize`'s ``fixed``): the
    offsets of APs a walk never heard (:func:`.odometry.unheard_ap_offsets`, ``heard`` (n, p)),
    while they are still 0; None without odometry or with ``censored`` readings."""
    if odo is None or censored or "odo_ap_offset" not in params0:
        return None
    out = {k: np.zeros(np.shape(v), dtype=bool) for k, v in params0.items()}
    out["odo_ap_offset"] = (odo_prior.unheard_ap_offsets(heard, odo.segment, odo.n_walks)
                            & (np.asarray(params0["odo_ap_offset"]) == 0.0))
    return out


def fitted_walks(P: dict, odo: Odometry | None) -> dict:
    """The fitted per-walk attributes (:data:`WALK_ARRAYS`, each ``name + "_"``) from the
    constrained parameters ``P``: heading offsets (rad), step factors, heading drifts (rad/s),
    signal offsets (W, p); all None without odometry."""
    if odo is None:
        return {name + "_": None for name in WALK_ARRAYS}
    walk = odo_prior.walk_parameters(P, centre_scale=True)
    return {"heading_offset_": np.asarray(walk["heading_offset"]),
            "step_scale_": np.asarray(walk["step_scale"]),
            "heading_drift_": np.asarray(walk["heading_drift"]),
            "signal_offset_": np.asarray(odo_prior.signal_offsets(P))}


def save_arrays(model) -> dict:
    """The arrays a saved odometry model adds: its per-walk attributes and its odometry
    (:meth:`wifislam.walks.odometry.Odometry.to_arrays`, with the anchors, whose map is in the
    building's frame); none without odometry."""
    o = getattr(model, "odometry_", None)
    if o is None:
        return {}
    return {**{name: getattr(model, name + "_") for name in WALK_ARRAYS}, **o.to_arrays()}


def load_attributes(arrays) -> dict:
    """The inverse of :func:`save_arrays`: ``odometry_``
    (:meth:`wifislam.walks.odometry.Odometry.from_arrays`) and the per-walk attributes (None
    where the saved model has no odometry)."""
    odo = Odometry.from_arrays(arrays)
    if odo is None:
        return {"odometry_": None, **{name + "_": None for name in WALK_ARRAYS}}
    walks = {name + "_": np.asarray(arrays[name], float) for name in WALK_ARRAYS}
    return {"odometry_": odo, **walks}
