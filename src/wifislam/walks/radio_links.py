"""Which walks of a floor share the radio: the walks linked where two of them share at least
``SHARED_APS`` APs that each hears at ``STRONG_DBM`` dBm or louder in some scan.

A walk outside the group of the map's walks (:func:`main_radio_group`) hears their APs weakly
or not at all: no strong reading ties it to them, so it cannot shape their map (the start leaves
it out of the path-loss model and searches it on the fitted one afterwards,
:func:`.placement.place_walks_for_fit`), and the fit does not count it as placed (it says so,
:mod:`wifislam.evaluation.diagnosis`). Where the main group holds less than half of the floor's
scans the groups say nothing (every walk counts as linked).

The thresholds were chosen on the ILC floors (site 1 F1, F2, site 2 F4, F5): at -75 dBm and 3
APs F1 and F4 are one group, F2's first session (four walks recorded hours before the rest, in
a corner whose loud APs no other walk hears loudly, mapped ~100 m off by the default fit) and
one 4-scan walk fall outside, as do four short F5 walks (``docs/decisions.md``, "Where the
dense floors lose").
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components

__all__ = ["radio_groups", "main_radio_group", "STRONG_DBM", "SHARED_APS", "MIN_SHARE"]

#: a radio link between two walks: at least SHARED_APS APs that each of them hears at
#: STRONG_DBM (dBm) or louder in some scan
STRONG_DBM, SHARED_APS = -75.0, 3
#: the main group must hold at least this share of the floor's scans for the walks outside it
#: to count as apart; below it (a phone that reads every AP weakly, a floor of walks that share
#: little) the groups say nothing and every walk counts as linked
MIN_SHARE = 0.5


def radio_groups(rssi, segment, strong_dbm: float = STRONG_DBM,
                 shared: int = SHARED_APS) -> np.ndarray:
    """(W,) the group of every walk in the graph that links two walks sharing at least
    ``shared`` APs that each of them hears at ``strong_dbm`` or louder (``rssi`` (n, p) dBm, NaN
    = not heard; ``segment`` (n,) walk ids 0 .. W - 1). 0 = the group with the most scans, then
    by decreasing scans."""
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


def main_radio_group(rssi, segment, among=None, group=None) -> np.ndarray:
    """(W,) bool: the walks of the radio group (:func:`radio_groups`, or ``group`` when the
    caller has it) that holds the most scans of the walks ``among`` ((W,) bool, default every
    walk), or every walk where that group holds less than ``MIN_SHARE`` of all the scans."""
    seg = np.asarray(segment).reshape(-1)
    group = radio_groups(rssi, seg) if group is None else np.asarray(group)
    scans = np.bincount(seg, minlength=group.size)
    among = np.ones(group.size, bool) if among is None else np.asarray(among, bool)
    if not among.any():
        among = np.ones(group.size, bool)
    main = int(np.argmax(np.bincount(group[among], weights=scans[among])))
    linked = group == main
    if scans[linked].sum() < MIN_SHARE * scans.sum():
        return np.ones(group.size, bool)
    return linked
