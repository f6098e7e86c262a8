"""How alike two WiFi scans are: the weighted Jaccard similarity, levelled per walk.

Shared by every step that matches scans of different walks: the similarity votes
(:mod:`.vote`, :mod:`.pairs`), the loop closures (:mod:`.closures`) and the placement of new
scans on a map. Scans are (n, p) dBm with NaN where an AP was not heard.
"""

from __future__ import annotations

import numpy as np

from .._parts import in_parts

__all__ = ["signal_similarity", "signal_weights", "weighted_jaccard", "weighted_candidates",
           "levelled_dbm"]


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

    A, B = np.asarray(A, float), np.asarray(B, float)
    l1 = np.empty((A.shape[0], B.shape[0]))

    def rows(r):
        l1[r] = cdist(A[r], B, "cityblock")

    in_parts(rows, A.shape[0], split=A.shape[0] * B.shape[0] * A.shape[1] >= 1e7)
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
    :func:`.pairs.pair_poses`): compute it once and pass it to each as ``candidates``."""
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


def neighbour_placement(S, positions, k: int) -> tuple[np.ndarray, np.ndarray]:
    """New scans placed by their ``k`` most similar training scans: ``S`` (r, n) similarities
    of the new scans to the training scans, ``positions`` (n, 2) the training scans' map.
    Returns the similarity-weighted mean (r, 2) of those scans' positions and their weighted
    spread per coordinate (r, 2) (equal weights where all ``k`` similarities are 0)."""
    S = np.asarray(S, float)
    kk = min(int(k), S.shape[1])
    top = np.argsort(-S, axis=1, kind="stable")[:, :kk]
    w = np.take_along_axis(S, top, axis=1)
    w = np.where(w.sum(1, keepdims=True) > 0, w, 1.0)
    w = w / w.sum(1, keepdims=True)
    pts = np.asarray(positions, float)[top]  # (r, kk, 2)
    mean = np.einsum("ik,ikd->id", w, pts)
    return mean, np.einsum("ik,ikd->id", w, (pts - mean[:, None, :]) ** 2)
