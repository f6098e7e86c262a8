"""Which walks of a floor share the radio: the walks linked where two of them share at least
``SHARED_APS`` APs that each hears at ``STRONG_DBM`` dBm or louder in some scan.

A walk outside the group of the map's walks hears their APs weakly or not at all: no strong
reading ties it to them, so it cannot shape their map (the start leaves it out of the path-loss
model, :func:`.placement.place_walks_for_fit`) and the fit cannot place it (it says so,
:mod:`wifislam.evaluation.diagnosis`). The thresholds were chosen on the ILC floors (site 1 F1,
F2, site 2 F4, F5): at -75 dBm and 3 APs F1 and F4 are one group, F2's first session (four walks
recorded hours before the rest, in a corner whose loud APs no other walk hears loudly, mapped
~100 m off by the default fit) and one 4-scan walk fall outside, as do four short F5 walks
(``docs/decisions.md``, "Where the dense floors lose").
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import connected_components

__all__ = ["radio_groups", "STRONG_DBM", "SHARED_APS"]

#: a radio link between two walks: at least SHARED_APS APs that each of them hears at
#: STRONG_DBM (dBm) or louder in some scan
STRONG_DBM, SHARED_APS = -75.0, 3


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
