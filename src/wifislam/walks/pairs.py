"""Walk-pair relative poses by the WiFi-similarity vote, and a start from their spanning tree.

:func:`.vote.place_walks` places a floor's walks one at a time onto those placed before: a
walk placed wrongly early misplaces every walk placed onto it, and the map depends on which walk
it starts from. Here every **pair** of walks gets its own vote instead (:func:`pair_poses`): each
scan's ``neighbours`` most similar scans of the other walk (the candidates of
:func:`.vote.place_walks`, weighted by how much their similarity exceeds the ``quantile`` of
all the candidates') each propose the translation that puts the one scan onto the other, for
every relative rotation on a grid; the rotation and translation most weighted proposals agree on
within ``radius`` metres (a Gaussian kernel vote times a Gaussian prior on the rotation, then mean
shift) are the pair's relative pose, and the vote's value its **score**. Most pairs of walks on a
mall floor share no place, and their votes are noise; the strongest agree best with each other.
:func:`spanning_tree_start` therefore keeps the **maximum spanning tree** of the walks' graph
weighted by the scores (each walk joined by its strongest votes, Kruskal's tree as in
:func:`scipy.sparse.csgraph.minimum_spanning_tree` of the negated scores) and composes the
relative poses along it from the walk with the most scans.

Measured on the ILC floors (ATE after a similarity, no mirror, over the no-information level;
``benchmarks/placement.py``): the tree against the one-at-a-time vote, F1 0.345 / 0.42, F2 0.70 /
0.79, F4 0.607 / 0.610, F5 0.637 / 0.748, in a fifth of the vote's time on F1 (~12 s against
~60 s). A robust synchronisation of all the pairs' poses (rotations and translations, Cauchy
loss) from the tree was worse (F2 0.94, F1 0.89): nine in ten pairs' votes are false (their
poses put the walks tens of metres from their true relative place). Nor did a narrower rotation
window (the PDR headings are absolute to ~10 degrees, but the false votes are false translations,
look-alike places), device-robust similarities or other edge weights; ``top_matches`` (each
scan's best candidates over the floor only) is an option, not the default (``docs/decisions.md``,
"The start of phone fits").
"""

from __future__ import annotations

import math

import numpy as np

from .._parts import in_parts
from ..errors import WifiSlamError
from .odometry import HEADING_OFFSET_SD
from .similarity import weighted_candidates

__all__ = ["pair_poses", "spanning_tree_start"]

#: a pair whose vote is at most this has no pose (its matches' weights are rounding residue)
_MIN_SCORE = 1e-9
#: proposals x rotations above which one pair's vote runs rotation by rotation (memory)
_VECTOR_LIMIT = 2_000_000
#: the default ``top_matches`` of :func:`pair_poses`: None, every scan's candidates of every
#: other walk vote (each scan's K best over the floor only, with K = 20, was measured and not
#: kept: ``docs/decisions.md``, "The start of phone fits")
TOP_MATCHES: int | None = None


def _rot(phi: float) -> np.ndarray:
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _vote_pair(Pi, Pj, w, grid, prior, radius):
    """(score, rotation, translation) of ``x_a = R(phi) x_b + t`` from the matches ``Pi`` (k, 2)
    of walk a and ``Pj`` (k, 2) of walk b with weights ``w`` (k,)."""
    c, s = np.cos(grid)[:, None], np.sin(grid)[:, None]
    tx = Pi[None, :, 0] - (c * Pj[None, :, 0] - s * Pj[None, :, 1])  # (G, k) proposals
    ty = Pi[None, :, 1] - (s * Pj[None, :, 0] + c * Pj[None, :, 1])
    scale = -0.5 / radius**2
    if grid.size * w.size * w.size <= _VECTOR_LIMIT:
        d2 = (tx[:, :, None] - tx[:, None, :]) ** 2 + (ty[:, :, None] - ty[:, None, :]) ** 2
        score = np.exp(scale * d2) @ w * prior[:, None]  # (G, k)
    else:
        score = np.stack([np.exp(scale * (np.subtract.outer(tx[g], tx[g]) ** 2
                                          + np.subtract.outer(ty[g], ty[g]) ** 2)) @ w
                          for g in range(grid.size)]) * prior[:, None]
    g, b = np.unravel_index(int(np.argmax(score)), score.shape)
    t = np.array([tx[g, b], ty[g, b]])
    for _ in range(50):  # mean shift from the best proposal
        kw = w * np.exp(scale * ((tx[g] - t[0]) ** 2 + (ty[g] - t[1]) ** 2))
        t_new = np.array([kw @ tx[g], kw @ ty[g]]) / max(kw.sum(), 1e-300)
        done = np.abs(t_new - t).max() < 1e-6
        t = t_new
        if done:
            break
    return float(score[g, b]), float(grid[g]), t


def _keep_top(weight, k: int) -> np.ndarray:
    """``weight`` (n, K) with all but each row's ``k`` largest entries set to 0 (ties: the
    first, as a stable sort orders them)."""
    if k < 1:
        raise WifiSlamError(f"pair_poses: top_matches must be at least 1, got {k}")
    if k >= weight.shape[1]:
        return weight
    order = np.argsort(-weight, axis=1, kind="stable")
    keep = np.zeros(weight.shape, dtype=bool)
    np.put_along_axis(keep, order[:, :k], True, axis=1)
    return np.where(keep, weight, 0.0)


def pair_poses(rssi, tracks, segment, *, radius: float = 3.0, neighbours: int = 2,
               quantile: float = 0.5, max_rotation: float = math.radians(90.0),
               rotation_step: float = math.radians(5.0),
               rotation_sd: float = HEADING_OFFSET_SD, min_matches: int = 3,
               candidates=None, top_matches: int | None = TOP_MATCHES) -> dict:
    """The relative pose of every pair of walks that has at least ``min_matches`` weighted
    matches (module docstring).

    rssi : (n, p) dBm, NaN = not heard; tracks : (n, 2) each walk's PDR positions in one heading
    frame (:meth:`.odometry.Odometry.positions`); segment : (n,) walk ids 0 .. W - 1. The other
    parameters are :func:`.vote.place_walks`'; ``candidates``: their
    :func:`.similarity.weighted_candidates` of ``rssi``, when the caller has them already.
    ``top_matches``: keep only each scan's ``top_matches`` candidates of largest weight over all
    the other walks (None: all of them), so that a pair of walks votes only with matches that
    are among its scans' best on the whole floor.

    A pair whose vote is ~0 (:data:`_MIN_SCORE`: matches of rounding-residue weight) has no pose.
    Returns ``{"a", "b"}`` (m,) walk ids (a < b), ``"rotation"`` (m,) radians and
    ``"translation"`` (m, 2) metres of ``x_a = R(rotation) x_b + translation`` (b's track in a's
    track frame), ``"score"`` (m,) and ``"matches"`` (m,).
    """
    P = np.asarray(tracks, float)
    seg = np.asarray(segment).reshape(-1)
    if P.shape != (seg.size, 2):
        raise WifiSlamError(f"pair_poses: expected tracks ({seg.size}, 2), got {P.shape}")
    W = int(seg.max()) + 1 if seg.size else 0
    index, weight = (weighted_candidates(rssi, seg, neighbours, quantile)
                     if candidates is None else candidates)
    if top_matches is not None:
        weight = _keep_top(weight, int(top_matches))
    i = np.repeat(np.arange(seg.size), index.shape[1])
    keep = weight.ravel() > 0
    i, j, w = i[keep], index.ravel()[keep], weight.ravel()[keep]
    a, b = np.minimum(seg[i], seg[j]), np.maximum(seg[i], seg[j])
    i, j = np.where(seg[i] == a, i, j), np.where(seg[i] == a, j, i)  # i in walk a, j in walk b
    key = a * W + b
    order = np.argsort(key, kind="stable")
    key, i, j, w = key[order], i[order], j[order], w[order]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]]) if key.size else np.zeros(0, int)
    ends = np.r_[starts[1:], key.size]
    k_rot = int(np.floor(max_rotation / rotation_step + 1e-9)) if rotation_step > 0 else 0
    grid = rotation_step * np.arange(-k_rot, k_rot + 1)
    prior = np.exp(-0.5 * (grid / float(rotation_sd)) ** 2)
    out = {"a": [], "b": [], "rotation": [], "translation": [], "score": [], "matches": []}
    spans = [(s, e) for s, e in zip(starts, ends) if e - s >= min_matches]
    votes = [None] * len(spans)

    def vote(r):  # each pair's vote alone: two threads give the same votes
        for k in range(r.start, r.stop):
            s, e = spans[k]
            votes[k] = _vote_pair(P[i[s:e]], P[j[s:e]], w[s:e], grid, prior, float(radius))

    in_parts(vote, len(spans), split=len(spans) >= 64)
    for (s, e), (score, phi, t) in zip(spans, votes):
        if score <= _MIN_SCORE:
            continue
        for name, value in (("a", key[s] // W), ("b", key[s] % W), ("rotation", phi),
                            ("translation", t), ("score", score), ("matches", e - s)):
            out[name].append(value)
    return {"a": np.asarray(out["a"], np.int64), "b": np.asarray(out["b"], np.int64),
            "rotation": np.asarray(out["rotation"], float),
            "translation": np.asarray(out["translation"], float).reshape(-1, 2),
            "score": np.asarray(out["score"], float),
            "matches": np.asarray(out["matches"], np.int64)}


def spanning_tree_start(tracks, segment, poses: dict, anchor: int | None = None):
    """The walks placed along the maximum spanning tree of ``poses`` (:func:`pair_poses`):
    ``(X (n, 2), {walk: angle})``, the walk ``anchor`` (default: the one with the most scans)
    where its track is. A walk the tree does not reach is centred on the placed walks, turned
    by nothing (as :func:`.vote.place_walks` does with a walk that has no match)."""
    from scipy import sparse
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    P = np.asarray(tracks, float)
    seg = np.asarray(segment).reshape(-1)
    walks, counts = np.unique(seg, return_counts=True)
    W = int(seg.max()) + 1
    ref = int(walks[np.argmax(counts)]) if anchor is None else int(anchor)
    theta, shift = np.zeros(W), np.zeros((W, 2))
    reached = np.zeros(W, dtype=bool)
    reached[ref] = True
    a, b = poses["a"], poses["b"]
    if a.size:
        weights = sparse.coo_matrix((-poses["score"] - 1e-12, (a, b)), shape=(W, W)).tocsr()
        tree = minimum_spanning_tree(weights)
        tree = (tree + tree.T).tocsr()
        order, parent = breadth_first_order(tree, ref, directed=False)
        edge = {(int(u), int(v)): k for k, (u, v) in enumerate(zip(a, b))}
        for v in order[1:]:
            u = int(parent[v])
            if (u, v) in edge:  # x_u = R(phi) x_v + t
                k = edge[(u, v)]
                theta[v] = theta[u] + poses["rotation"][k]
                shift[v] = _rot(theta[u]) @ poses["translation"][k] + shift[u]
            else:  # x_v = R(phi) x_u + t  ->  x_u = R(-phi) (x_v - t)
                k = edge[(v, u)]
                theta[v] = theta[u] - poses["rotation"][k]
                shift[v] = shift[u] - _rot(theta[v]) @ poses["translation"][k]
            reached[v] = True
    X = P.copy()
    for w in walks:
        rows = seg == w
        X[rows] = P[rows] @ _rot(theta[w]).T + shift[w]
    placed = reached[seg]
    for w in walks:
        if not reached[w]:
            rows = seg == w
            X[rows] = P[rows] - P[rows].mean(0) + X[placed].mean(0)
    return X, {int(w): float(theta[w]) for w in walks}
