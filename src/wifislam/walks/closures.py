"""WiFi loop closures between phone walks: mutual nearest neighbours in signal space.

The closures of the pose-graph baseline (:mod:`wifislam.models.graphslam`, Huang et al. ICRA 2011) and of the
starting placement of phone walks (:mod:`.placement`): two scans are a closure when each is
among the other's most similar scans (:func:`wifi_closures`), after every walk's readings are
levelled to a common median (:func:`levelled_dbm`: phone models differ by a constant). The walks
joined by accepted closures form connected components (:func:`walk_components`). Where the walks
repeat one route (:func:`repeats_one_route`), a scan's true partners are one per other walk, and
the closures take more neighbours (:attr:`ClosureConfig.route_neighbors`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import WifiSlamError
from .factors import LOSSES
from .similarity import levelled_dbm, signal_similarity, signal_weights, weighted_jaccard

__all__ = ["ClosureConfig", "levelled_dbm", "wifi_closures", "walk_components",
           "repeats_one_route", "ACCEPT_SDS", "CLOSURE_SD", "SCOPES"]

#: a closure's scans are trusted to this distance, m (the pose graph's default ``closure_sd``)
CLOSURE_SD = 2.0
#: a closure is accepted when its scans are (or end up) at most this many closure_sd apart
ACCEPT_SDS = 2.0
#: :func:`wifi_closures`' scopes
SCOPES = ("global", "walk_pairs")


@dataclasses.dataclass(frozen=True)
class ClosureConfig:
    """How the pose graph finds its WiFi loop closures and how far it trusts them.

    neighbors : a closure joins mutual ``neighbors``-nearest neighbours in signal space
    min_common_aps : APs both scans of a closure must have heard
    quantile : keep the candidates with a similarity at least this quantile of all candidates'
        (0 keeps every mutual neighbour pair)
    within_walk_gap_s : also close loops within a walk between scans at least this many seconds
        apart (None: only between walks)
    scope : "global" or "walk_pairs" (:data:`SCOPES`; :func:`wifi_closures`)
    sd : metres; a closure's distance is divided by it (the robust loss acts at ~1), and a
        closure is accepted when its scans end up at most :data:`ACCEPT_SDS` of it apart
    loss : the closures' robust loss (:data:`wifislam.walks.factors.LOSSES`; "cauchy" default)
    route_neighbors : where the closures of ``neighbors`` show walks that repeat one route (three
        or more walks, every pair of them closed: :func:`repeats_one_route`; global scope only),
        they are found again with this many neighbours (more than ``neighbors``; None: never).
        Chosen on the IPIN 2023 development routes (4 walks each, ``docs/decisions.md``).
    """

    neighbors: int = 2
    min_common_aps: int = 3
    quantile: float = 0.0
    within_walk_gap_s: float | None = None
    scope: str = "global"
    sd: float = CLOSURE_SD
    loss: str = "cauchy"
    route_neighbors: int | None = 3

    def validate(self, name: str = "closures") -> None:
        """Raise :class:`~wifislam.errors.WifiSlamError` for a bad field (named ``name.field``)."""
        for field, ok, need in (
                ("neighbors", int(self.neighbors) >= 1, ">= 1"),
                ("min_common_aps", int(self.min_common_aps) >= 0, ">= 0"),
                ("quantile", 0.0 <= float(self.quantile) < 1.0, "in [0, 1)"),
                ("sd", float(self.sd) > 0, "positive"),
                ("within_walk_gap_s", self.within_walk_gap_s is None
                 or float(self.within_walk_gap_s) > 0, "positive or None"),
                ("route_neighbors", self.route_neighbors is None
                 or int(self.route_neighbors) >= 1, ">= 1 or None")):
            if not ok:
                raise WifiSlamError(f"{name}.{field} must be {need}, got {getattr(self, field)}")
        for field, options in (("loss", LOSSES), ("scope", SCOPES)):
            if getattr(self, field) not in options:
                raise WifiSlamError(f"unknown {name}.{field} '{getattr(self, field)}'; choose one "
                                    f"of {', '.join(options)}")

    def find(self, rssi, segment, times=None):
        """:func:`wifi_closures` with these settings: (pairs (m, 2), similarity (m,)); with
        ``route_neighbors`` neighbours where those of ``neighbors`` show walks that repeat one
        route."""
        settings = {"min_common_aps": int(self.min_common_aps), "quantile": float(self.quantile),
                    "within_walk_gap_s": self.within_walk_gap_s, "scope": self.scope}
        pairs, sim = wifi_closures(rssi, segment, times, neighbors=int(self.neighbors),
                                   **settings)
        if self.neighbors_of(pairs, segment) > int(self.neighbors):
            pairs, sim = wifi_closures(rssi, segment, times,
                                       neighbors=int(self.route_neighbors), **settings)
        return pairs, sim

    def neighbors_of(self, pairs, segment) -> int:
        """The neighbours of closures ``pairs`` (m, 2) of the walks ``segment`` (n,) found by
        :meth:`find` (or of ``neighbors``): ``route_neighbors`` where they join walks that repeat
        one route (more neighbours only add closures, so the test holds for either), else
        ``neighbors``."""
        route = (self.route_neighbors is not None
                 and int(self.route_neighbors) > int(self.neighbors)
                 and self.scope == "global" and repeats_one_route(pairs, segment))
        return int(self.route_neighbors) if route else int(self.neighbors)

    def describe(self, pairs, segment) -> str:
        """"124 closures" or, on a repeated route, "202 closures (3 neighbours: the walks repeat
        one route)": the closures :meth:`find` gave, for the user."""
        k = self.neighbors_of(pairs, segment)
        route = f" ({k} neighbours: the walks repeat one route)" if k > int(self.neighbors) else ""
        return f"{len(pairs):,} closures{route}"


def repeats_one_route(pairs, segment) -> bool:
    """True when the closures ``pairs`` (m, 2) of the scans of walks ``segment`` (n,) join
    every pair of three or more walks: walks that repeat one route (on a floor of many short
    walks most pairs share no place, and so no closure)."""
    seg = np.asarray(segment).reshape(-1)
    walks = np.unique(seg)
    if walks.size < 3:
        return False
    P = np.asarray(pairs, np.int64).reshape(-1, 2)
    a, b = np.searchsorted(walks, seg[P[:, 0]]), np.searchsorted(walks, seg[P[:, 1]])
    closed = np.zeros((walks.size, walks.size), dtype=bool)
    closed[a, b] = closed[b, a] = True
    np.fill_diagonal(closed, True)
    return bool(closed.all())


def _mutual_top(S, k):
    """(rows, cols) of the entries of ``S`` that are among the ``k`` largest of their row and of
    their column (entries <= -1 never count)."""
    na, nb = S.shape
    if na == 0 or nb == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    ka, kb = min(k, nb), min(k, na)
    top_r = np.argsort(-S, axis=1, kind="stable")[:, :ka]
    in_row = np.zeros(S.shape, dtype=bool)
    np.put_along_axis(in_row, top_r, True, axis=1)
    top_c = np.argsort(-S, axis=0, kind="stable")[:kb, :]
    in_col = np.zeros(S.shape, dtype=bool)
    np.put_along_axis(in_col, top_c, True, axis=0)
    r, c = np.nonzero(in_row & in_col & (S > -1))
    return r, c


def wifi_closures(rssi, segment, times=None, *, neighbors: int = 2, min_common_aps: int = 3,
                  quantile: float = 0.0, within_walk_gap_s: float | None = None,
                  scope: str = "global"):
    """WiFi loop closures: pairs of scans that are mutual nearest neighbours in signal space.

    rssi : (n, p) dBm, NaN = not heard; segment : (n,) walk of each scan; times : (n,) seconds
    (needed only for ``within_walk_gap_s``).

    Similarity: the weighted Jaccard similarity (:func:`.similarity.signal_similarity`) of the
    walk-levelled readings (:func:`levelled_dbm`), for pairs with at least ``min_common_aps`` APs
    heard in both scans. The pairs a scan may close with are the scans of the other walks (and,
    with ``within_walk_gap_s``, the scans of its own walk at least that many seconds away).

    * ``scope="global"`` (default): ``i`` and ``j`` are a candidate when each is among the
      ``neighbors`` most similar of all the other's possible partners. A walk that shares no place
      with another then gives it no closure.
    * ``scope="walk_pairs"``: the same for every pair of walks separately (``j`` among the
      ``neighbors`` most similar scans of its walk to ``i``, and the other way round): every pair
      of walks gets candidates, whether the walks overlap or not.

    The candidates with a similarity at least the ``quantile`` of all candidates' are returned:
    (pairs (m, 2) int, similarity (m,)), pairs with ``i < j``, sorted.
    """
    if scope not in SCOPES:
        raise WifiSlamError(f"closure scope must be 'global' or 'walk_pairs', got '{scope}'")
    if within_walk_gap_s is not None and times is None:
        raise WifiSlamError("within-walk closures need the scan times")
    seg = np.asarray(segment).reshape(-1)
    L, _ = levelled_dbm(rssi, seg)
    t = None if within_walk_gap_s is None else np.asarray(times, float).reshape(-1)
    if scope == "global":
        return _global_closures(L, seg, t, within_walk_gap_s, neighbors, min_common_aps,
                                quantile)
    H = np.isfinite(L)
    S = signal_similarity(L, L)
    common = H.astype(np.float64) @ H.T.astype(np.float64)
    S = np.where(common >= min_common_aps, S, -1.0)
    allowed = seg[:, None] != seg[None, :]
    if t is not None:
        allowed |= np.abs(t[:, None] - t[None, :]) >= float(within_walk_gap_s)
    walks = np.unique(seg)
    idx = {int(w): np.flatnonzero(seg == w) for w in walks}
    pairs = []
    for a, u in enumerate(walks):
        ru = idx[int(u)]
        for v in walks[a + 1:]:
            rv = idx[int(v)]
            r, c = _mutual_top(S[np.ix_(ru, rv)], neighbors)
            pairs.append(np.c_[ru[r], rv[c]])
        if within_walk_gap_s is not None:
            block = np.where(allowed[np.ix_(ru, ru)], S[np.ix_(ru, ru)], -1.0)
            r, c = _mutual_top(block, neighbors)
            pairs.append(np.c_[ru[r], ru[c]])
    return _strongest(np.vstack(pairs) if pairs else np.zeros((0, 2), np.int64), S, quantile)


#: entries of the similarity matrix computed at once by the global scope (a block of rows):
#: each of the block's few (rows, n) temporaries is 2 MB, whatever the number of scans n
_BLOCK_ENTRIES = 1 << 18


def _candidate_block(W, H, seg, t, gap, min_common_aps, rows):
    """The rows ``rows`` of the matrix the global scope ranks: the similarity where a pair may
    close (other walk, or its own ``gap`` s away) with ``min_common_aps`` APs in common, else
    -1. ``W``: the scans' :func:`.similarity.signal_weights`; ``H``: heard, as float32 (exact
    counts)."""
    S = weighted_jaccard(W[rows], W)
    may_close = seg[rows][:, None] != seg[None, :]
    if t is not None:
        may_close |= np.abs(t[rows][:, None] - t[None, :]) >= gap
    may_close &= (H[rows] @ H.T) >= min_common_aps
    S[~may_close] = -1.0
    return S


def _global_closures(L, seg, t, gap, k, min_common_aps, quantile):
    """The global scope of :func:`wifi_closures`, row block by row block. The ranked matrix is
    symmetric, so an entry in the ``k`` largest of its column is one in the ``k`` largest of
    its row read the other way: the mutual pairs are those each row's top ``k`` hold both ways
    (the same pairs as :func:`_mutual_top` of the whole matrix, ties broken the same way)."""
    n = L.shape[0]
    W = signal_weights(L)
    H = np.isfinite(L).astype(np.float32)
    gap = None if t is None else float(gap)
    kk = min(int(k), n)
    top = np.zeros((n, kk), np.int64)
    val = np.zeros((n, kk))
    step = max(1, _BLOCK_ENTRIES // max(n, 1))
    for start in range(0, n, step):
        rows = np.arange(start, min(n, start + step))
        M = _candidate_block(W, H, seg, t, gap, min_common_aps, rows)
        order = np.argsort(-M, axis=1, kind="stable")[:, :kk]
        top[rows], val[rows] = order, np.take_along_axis(M, order, axis=1)
    i = np.repeat(np.arange(n), kk)
    j, v = top.ravel(), val.ravel()
    keep = v > -1
    i, j, v = i[keep], j[keep], v[keep]
    mutual = (top[j] == i[:, None]).any(axis=1)  # i is among j's top k as well
    pairs = np.c_[i[mutual], j[mutual]]
    return _strongest(pairs, None, quantile, values=v[mutual])


def _strongest(pairs, S, quantile, values=None):
    """The distinct pairs (i < j) with a similarity at least the ``quantile`` of theirs (from
    the matrix ``S``, or ``values``, one per row of ``pairs``)."""
    P = np.sort(np.asarray(pairs, np.int64).reshape(-1, 2), axis=1)
    distinct = P[:, 0] != P[:, 1]
    P = P[distinct]
    if P.shape[0] == 0:
        return P, np.zeros(0)
    if values is None:
        P = np.unique(P, axis=0)
        sim = S[P[:, 0], P[:, 1]]
    else:
        P, first = np.unique(P, axis=0, return_index=True)
        sim = np.asarray(values, float)[distinct][first]
    keep = sim >= np.quantile(sim, quantile)
    return P[keep], sim[keep]


def walk_components(pairs, accepted, segment) -> np.ndarray:
    """(W,) component label of every walk in the graph of accepted closures between walks
    (0 = the largest component by scans, then by decreasing size)."""
    seg = np.asarray(segment).reshape(-1)
    W = int(seg.max()) + 1
    parent = list(range(W))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for i, j in np.asarray(pairs)[np.asarray(accepted, bool)]:
        a, b = find(int(seg[i])), find(int(seg[j]))
        if a != b:
            parent[max(a, b)] = min(a, b)
    roots = np.array([find(w) for w in range(W)])
    sizes = np.bincount(roots[seg], minlength=W)
    order = sorted(set(roots.tolist()), key=lambda r: (-sizes[r], r))
    label = {r: k for k, r in enumerate(order)}
    return np.array([label[r] for r in roots], dtype=np.int64)
