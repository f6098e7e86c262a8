"""What a fit of many walks can say about itself without ground truth: which walks it joined into
one map, which only its radio model placed, and which it could not place.

A walk is **joined** when WiFi loop closures that the fitted map agrees with (the two scans at
most ``ACCEPT_SDS x CLOSURE_SD`` = 4 m apart in the map, :func:`~wifislam.walks.placement.
walk_groups`) chain it to the map's largest group of walks. On a floor of many short walks the
closures fall into many small groups (ILC site 1 F1: the largest group of *all* its closures holds
31 of 104 walks), so most walks are joined only to a few others: such a walk is **tied** (at least
one closure to another walk that the map agrees with) and its group is placed relative to the
rest by the radio model (the path-loss start, the DGLVM's signal maps). The pose graph
(``graphslam``) records its own groups and accepted closures (``walk_component_``,
``closure_accepted_``); for the odometry DGLVM they are found from the closures of its objective
and the fitted map. A WiFi-only latent map has no such notion (every scan is in one latent
space): :func:`walk_diagnosis` returns None for it.

A walk is **placed** when it is joined or shares the radio with the joined walks: it is in the
radio group that holds most of their scans (:func:`~wifislam.walks.radio_links.main_radio_group`;
walks are linked where they share at least ``SHARED_APS`` APs that each hears at ``STRONG_DBM``
or louder, and every walk counts as linked where that group holds less than half of the scans).
A placed walk that is neither joined nor tied is placed **by the radio model alone**: no closure
the map agrees with ties it to any other walk, so its place is the least sure of the placed ones
(measured on the ILC floors, ``docs/decisions.md``, "The fit's self-diagnosis"). A walk outside
that radio group hears the map's APs weakly or not at all: it is **not placed** (its row in
``latent.csv`` is the radio model's extrapolation, tens of metres off where measured), and it is
said so and drawn apart.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..walks.closures import ACCEPT_SDS, CLOSURE_SD, walk_components
from ..walks.radio_links import SHARED_APS, STRONG_DBM, main_radio_group, radio_groups

__all__ = ["WalkDiagnosis", "walk_diagnosis", "tied_walks", "radio_groups", "STRONG_DBM",
           "SHARED_APS"]


@dataclasses.dataclass(frozen=True)
class WalkDiagnosis:
    """Per walk (W,): its name, its number of scans, its group (0 = the main map), whether it
    is joined (in group 0), whether it is placed (joined, or linked by the radio to the
    joined walks: :func:`radio_groups`; all True when not given) and whether it is tied (a
    closure the map agrees with to another walk; the joined walks when not given)."""

    names: tuple
    scans: np.ndarray
    group: np.ndarray
    placed: np.ndarray | None = None
    tied: np.ndarray | None = None

    def __post_init__(self):
        if self.placed is None:
            object.__setattr__(self, "placed", np.ones(len(self.names), bool))
        if self.tied is None:
            object.__setattr__(self, "tied", np.asarray(self.group) == 0)

    @property
    def joined(self) -> np.ndarray:
        return self.group == 0

    @property
    def not_joined(self) -> list[str]:
        return [n for n, j in zip(self.names, self.joined) if not j]

    @property
    def not_placed(self) -> list[str]:
        return [n for n, p in zip(self.names, self.placed) if not p]

    @property
    def alone(self) -> np.ndarray:
        """(W,) bool: placed by the radio model alone (placed, neither joined nor tied)."""
        return np.asarray(self.placed) & ~self.joined & ~np.asarray(self.tied, bool)

    @property
    def placed_alone(self) -> list[str]:
        return [n for n, a in zip(self.names, self.alone) if a]


def walk_diagnosis(model, trace) -> WalkDiagnosis | None:
    """The groups of the walks of ``trace`` (the fitted trace) in ``model``'s map in metres, or
    None (one walk, or a map that is not in metres)."""
    seg = np.asarray(trace.segment).reshape(-1)
    W = int(seg.max()) + 1 if seg.size else 0
    if W < 2 or not getattr(model, "map_in_metres", False):
        return None
    pairs = accepted = None
    if getattr(model, "walk_component_", None) is not None:  # the pose graph's own groups
        group = np.asarray(model.walk_component_, np.int64)
        pairs = getattr(model, "closures_", None)
        accepted = getattr(model, "closure_accepted_", None)
    else:
        odo = getattr(model, "odometry_", None)
        pairs = None if odo is None else getattr(odo, "closures", None)
        if pairs is None or not len(pairs):  # no closure joins any walk to another
            order = np.argsort(-np.bincount(seg, minlength=W), kind="stable")
            group = np.empty(W, np.int64)
            group[order] = np.arange(W)  # each walk its own group, 0 the one with most scans
        else:
            X = np.asarray(model.latent_mean_[:, :2], float)
            pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
            accepted = (np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1)
                        <= ACCEPT_SDS * CLOSURE_SD)
            group = walk_components(pairs, accepted, seg)  # as walks.placement.walk_groups
    names = tuple(trace.segment_names[w] if w < len(trace.segment_names) else str(w)
                  for w in range(W))
    scans = np.bincount(seg, minlength=W)
    placed = (group == 0) | main_radio_group(trace.rssi, seg, among=group == 0)
    return WalkDiagnosis(names, scans, group, placed, tied_walks(pairs, accepted, seg, W))


def tied_walks(pairs, accepted, segment, W: int) -> np.ndarray:
    """(W,) bool: the walks with at least one accepted closure (``pairs`` (m, 2) scan rows,
    ``accepted`` (m,) bool; None: none) to a scan of another walk (``segment`` (n,))."""
    tied = np.zeros(W, bool)
    if pairs is None or accepted is None or not len(pairs):
        return tied
    seg = np.asarray(segment).reshape(-1)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    a, b = seg[pairs[:, 0]], seg[pairs[:, 1]]
    keep = np.asarray(accepted, bool).reshape(-1) & (a != b)
    tied[a[keep]] = tied[b[keep]] = True
    return tied
