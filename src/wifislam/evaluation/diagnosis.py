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

A walk that is not joined is still **placed** when it shares the radio with the map: the walks
are linked where two of them share at least ``SHARED_APS`` APs that each hears at ``STRONG_DBM``
or louder (:func:`radio_groups`), and a walk is placed when it is joined or in the linked group of
the joined walks; there its radio model (the path-loss start, the DGLVM's signal maps) has
readings of the map's own APs to place it by. A walk outside that group hears the map's APs
weakly or not at all: it is **not placed** (its row in ``latent.csv`` is the radio model's
extrapolation, tens of metres off where measured), and it is said so and drawn apart. The
thresholds were chosen on the ILC floors (site 1 F1, F2, site 2 F4, F5): at -75 dBm and 3 APs
F1 and F4 are one group, F2's first session (four walks recorded hours before the rest, in a
corner whose loud APs no other walk hears loudly, mapped ~100 m off by the default fit) and one
4-scan walk fall outside, as do five short F5 walks (``docs/decisions.md``, "Where the dense
floors lose").
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["WalkDiagnosis", "walk_diagnosis", "radio_groups", "STRONG_DBM", "SHARED_APS"]

#: a radio link between two walks: at least SHARED_APS APs that each of them hears at
#: STRONG_DBM (dBm) or louder in some scan
STRONG_DBM, SHARED_APS = -75.0, 3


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


def radio_groups(rssi, segment, strong_dbm: float = STRONG_DBM,
                 shared: int = SHARED_APS) -> np.ndarray:
    """(W,) the group of every walk in the graph that links two walks sharing at least
    ``shared`` APs that each of them hears at ``strong_dbm`` or louder (``rssi`` (n, p) dBm, NaN
    = not heard; ``segment`` (n,) walk ids 0 .. W - 1). 0 = the group with the most scans, then
    by decreasing scans."""
    from scipy.sparse.csgraph import connected_components

    seg = np.asarray(segment).reshape(-1)
    W = int(seg.max()) + 1
    loud = np.nan_to_num(np.asarray(rssi, float), nan=-np.inf) >= strong_dbm
    heard = np.zeros((W, loud.shape[1]), bool)
    np.logical_or.at(heard, seg, loud)  # (W, p): the walk hears the AP loud somewhere
    shares = heard.astype(np.float64) @ heard.T.astype(np.float64)  # (W, W) APs both hear loud
    links = shares >= shared
    _, label = connected_components(links, directed=False)
    scans = np.bincount(label[seg], minlength=label.max() + 1)
    order = sorted(range(scans.size), key=lambda g: (-scans[g], g))
    rank = np.empty(scans.size, np.int64)
    rank[order] = np.arange(scans.size)
    return rank[label]


def _placed(group: np.ndarray, radio: np.ndarray, scans: np.ndarray) -> np.ndarray:
    """(W,) joined (group 0) or in the radio group holding most of the joined walks' scans."""
    joined = group == 0
    if not joined.any():
        return radio == 0
    main = int(np.argmax(np.bincount(radio[joined], weights=scans[joined])))
    return joined | (radio == main)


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
    placed = _placed(group, radio_groups(trace.rssi, seg), scans)
    return WalkDiagnosis(names, scans, group, placed)
