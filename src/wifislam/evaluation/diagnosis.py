"""What a fit of many walks can say about itself without ground truth: which walks it joined into
one map.

A walk is **joined** when WiFi loop closures that the fitted map agrees with (the two scans at
most ``ACCEPT_SDS x CLOSURE_SD`` = 4 m apart in the map, :func:`~wifislam.walks.placement.
walk_groups`) chain it to the map's largest group of walks. A walk that is not joined was placed
by its radio model or the similarity vote alone: its place on the map is a guess, and it is said
so (``fit.json``, ``walks.csv``, the figure), not drawn as if placed. The pose graph
(``graphslam``) records its own groups (``joined_``); for the odometry DGLVM they are found
from the closures of its objective and the fitted map. A WiFi-only latent map has no such
notion (every scan is in one latent space): :func:`walk_diagnosis` returns None for it.

A walk is **placed** when it is joined or shares the radio with the joined walks: it is in the
radio group that holds most of their scans (:func:`~wifislam.walks.radio_links.main_radio_group`;
walks are linked where they share at least ``SHARED_APS`` APs that each hears at ``STRONG_DBM``
or louder, and every walk counts as linked where that group holds less than half of the scans).
Its radio model (the path-loss start, the DGLVM's signal maps) then has readings of the map's own
APs to place it by. A walk outside that group hears the map's APs weakly or not at all: it is
**not placed** (its row in ``latent.csv`` is the radio model's extrapolation, tens of metres off
where measured), and it is said so and drawn apart.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..walks.radio_links import SHARED_APS, STRONG_DBM, main_radio_group, radio_groups

__all__ = ["WalkDiagnosis", "walk_diagnosis", "radio_groups", "STRONG_DBM", "SHARED_APS"]


@dataclasses.dataclass(frozen=True)
class WalkDiagnosis:
    """Per walk (W,): its name, its number of scans, its group (0 = the main map), whether it
    is joined (in group 0) and whether it is placed (joined, or linked by the radio to the
    joined walks: :func:`radio_groups`; all True when not given)."""

    names: tuple
    scans: np.ndarray
    group: np.ndarray
    placed: np.ndarray | None = None

    def __post_init__(self):
        if self.placed is None:
            object.__setattr__(self, "placed", np.ones(len(self.names), bool))

    @property
    def joined(self) -> np.ndarray:
        return self.group == 0

    @property
    def not_joined(self) -> list[str]:
        return [n for n, j in zip(self.names, self.joined) if not j]

    @property
    def not_placed(self) -> list[str]:
        return [n for n, p in zip(self.names, self.placed) if not p]


def walk_diagnosis(model, trace) -> WalkDiagnosis | None:
    """The groups of the walks of ``trace`` (the fitted trace) in ``model``'s map in metres, or
    None (one walk, or a map that is not in metres)."""
    seg = np.asarray(trace.segment).reshape(-1)
    W = int(seg.max()) + 1 if seg.size else 0
    if W < 2 or not getattr(model, "map_in_metres", False):
        return None
    if getattr(model, "walk_component_", None) is not None:  # the pose graph's own groups
        group = np.asarray(model.walk_component_, np.int64)
    else:
        odo = getattr(model, "odometry_", None)
        pairs = None if odo is None else getattr(odo, "closures", None)
        if pairs is None or not len(pairs):  # no closure joins any walk to another
            order = np.argsort(-np.bincount(seg, minlength=W), kind="stable")
            group = np.empty(W, np.int64)
            group[order] = np.arange(W)  # each walk its own group, 0 the one with most scans
        else:
            from ..walks.placement import walk_groups

            rssi = trace.select_aps(model.ap_ids_).rssi
            group = walk_groups(rssi, np.asarray(model.latent_mean_[:, :2], float), seg,
                                pairs=pairs)
    names = tuple(trace.segment_names[w] if w < len(trace.segment_names) else str(w)
                  for w in range(W))
    scans = np.bincount(seg, minlength=W)
    placed = (group == 0) | main_radio_group(trace.rssi, seg, among=group == 0)
    return WalkDiagnosis(names, scans, group, placed)
