"""The similarity vote: each walk's PDR track rotated and translated onto the walks placed before.

:func:`place_walks_with_rotations` places a floor's walks one at a time by a kernel vote over
their most similar scans (:func:`.similarity.weighted_candidates`); :func:`align_to_anchors`
moves a placed map onto known positions; :func:`replace_walks` refines a placed map by voting
every walk in turn onto all the others where they are.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import WifiSlamError
from .odometry import Odometry
from .similarity import weighted_candidates

__all__ = ["place_walks", "place_walks_with_rotations", "replace_walks", "align_to_anchors"]


def _rotation(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _vote(cand, weight, radius):
    """(score, translation) of the kernel vote over translation proposals (k, 2), then mean
    shift from the best proposal."""
    x, y = cand[:, 0], cand[:, 1]  # squared distances coordinate by coordinate: no (k, k, 2)
    d2 = np.subtract.outer(x, x) ** 2
    d2 += np.subtract.outer(y, y) ** 2
    d2 *= -0.5 / radius**2
    score = np.exp(d2, out=d2) @ weight
    b = int(np.argmax(score))
    t = cand[b]
    for _ in range(50):
        kw = weight * np.exp(-0.5 * ((cand - t) ** 2).sum(1) / radius**2)
        t_new = (kw[:, None] * cand).sum(0) / max(kw.sum(), 1e-300)
        done = np.abs(t_new - t).max() < 1e-6
        t = t_new
        if done:
            break
    return float(score[b]), t


def place_walks(rssi, tracks, segment, radius: float = 3.0, neighbours: int = 2,
                quantile: float = 0.5, anchor=None, max_rotation: float = math.radians(90.0),
                rotation_step: float = math.radians(5.0), rotation_sd: float = 1.0,
                level: bool = True):
    """Initial latent means (n, 2) in metres: each walk's own track, rotated and translated into
    one frame.

    rssi : (n, p) dBm, NaN = not heard; tracks : (n, 2) each walk's dead-reckoned position at its
    scans, in one common heading frame (e.g. :meth:`Odometry.positions`); segment : (n,) walks.

    Each scan's ``neighbours`` most similar scans of other walks (:func:`signal_similarity`) are
    candidate matches, weighted by how much their similarity exceeds the ``quantile`` of all the
    candidates' similarities. The walk with the most scans (or ``anchor``) stays where it is.
    Then, repeatedly, the unplaced walk with the largest total weight of matches to the placed
    walks is placed: for every rotation about its first scan within ``max_rotation`` (steps of
    ``rotation_step``), each match proposes the translation that puts the scan onto its partner;
    the rotation and translation that most weighted proposals agree on within ``radius`` metres
    (a kernel vote, times a Gaussian in the angle of sd ``rotation_sd``, default
    :data:`HEADING_OFFSET_SD`; then mean shift) are taken. A walk with no match is centred on the
    placed walks. The rotation is the walk's initial heading offset
    (:func:`place_walks_with_rotations` returns them).

    Cost O(n^2 p) for the similarities; memory O(n k) beyond one walk's similarities.
    """
    return place_walks_with_rotations(rssi, tracks, segment, radius, neighbours, quantile,
                                      anchor, max_rotation, rotation_step, rotation_sd, level)[0]


def place_walks_with_rotations(rssi, tracks, segment, radius=3.0, neighbours=2, quantile=0.5,
                               anchor=None, max_rotation=math.radians(90.0),
                               rotation_step=math.radians(5.0), rotation_sd=1.0, level=True,
                               candidates=None):
    """:func:`place_walks` and the rotation of each walk: ``(X (n, 2), {walk: angle})``.
    ``candidates``: :func:`weighted_candidates` of ``rssi`` (same ``neighbours``, ``quantile``,
    ``level``), when the caller has them already."""
    rssi = np.asarray(rssi, float)
    P = np.asarray(tracks, float)
    seg = np.asarray(segment).reshape(-1)
    walks, counts = np.unique(seg, return_counts=True)
    X = P.copy()
    angles = {int(w): 0.0 for w in walks}
    if walks.size <= 1:
        return X, angles
    sd = float(rotation_sd)
    k_rot = int(np.floor(max_rotation / rotation_step + 1e-9)) if rotation_step > 0 else 0
    grid = rotation_step * np.arange(-k_rot, k_rot + 1)
    index, weight = (weighted_candidates(rssi, seg, neighbours, quantile, level)
                     if candidates is None else candidates)
    placed = np.zeros(seg.shape[0], dtype=bool)
    first = walks[np.argmax(counts)] if anchor is None else anchor
    placed[seg == first] = True
    left = [w for w in walks if w != first]

    def matches(w):
        rows = np.flatnonzero(seg == w)
        r, c = np.nonzero(placed[index[rows]] & (weight[rows] > 0))
        return rows[r], index[rows[r], c], weight[rows[r], c]

    while left:
        totals = [matches(w)[2].sum() for w in left]
        if max(totals) <= 0:  # no walk left shares a match with the placed ones: centre them
            for w in left:
                rows = seg == w
                X[rows] = P[rows] - P[rows].mean(0) + X[placed].mean(0)
            break
        w = left.pop(int(np.argmax(totals)))
        i, j, wt = matches(w)
        rows = seg == w
        origin = P[np.flatnonzero(rows)[0]]
        best = None
        for phi in grid:
            R = _rotation(phi)
            cand = X[j] - (P[i] - origin) @ R.T
            score, t = _vote(cand, wt, radius)
            score *= math.exp(-0.5 * (phi / sd) ** 2)
            if best is None or score > best[0]:
                best = (score, phi, t)
        _, phi, t = best
        X[rows] = (P[rows] - origin) @ _rotation(phi).T + t
        angles[int(w)] = float(phi)
        placed[rows] = True
    return X, angles


def align_to_anchors(X, angles, odo: Odometry):
    """A starting map moved into the anchors' frame: ``(X (n, 2), angles (W,))``.

    One anchor: the map is translated onto it. Two or more: rotated and translated (no scale,
    no mirror: the map is in metres) by the least-squares fit of the anchored scans onto the
    anchors (Umeyama 1991), and every walk's heading offset turned by the same angle.
    """
    X = np.asarray(X, float)
    angles = np.asarray(angles, float)
    if not odo.n_anchors:
        return X, angles
    A, B = X[odo.anchor_index], odo.anchor_xy
    if odo.n_anchors == 1:
        return X + (B[0] - A[0]), angles
    a0, b0 = A.mean(0), B.mean(0)
    U, _, Vt = np.linalg.svd((B - b0).T @ (A - a0))
    D = np.diag([1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt  # B ~ R A
    phi = math.atan2(R[1, 0], R[0, 0])
    return (X - a0) @ R.T + b0, angles + phi


def _grid_vote(cand, w, radius, cell):
    """(score, t) of the weighted Gaussian kernel density (sd ``radius``) of the translation
    proposals ``cand`` (k, 2) with weights ``w`` (k,): its peak on a grid of ``cell`` metres (a
    blurred histogram, O(k + area)), refined by mean shift; ``score`` the density at ``t``."""
    from scipy.ndimage import gaussian_filter

    lo = cand.min(0) - 3.0 * radius
    ij = np.floor((cand - lo) / cell).astype(np.int64)
    shape = ij.max(0) + 1 + int(math.ceil(3.0 * radius / cell))
    H = np.bincount(ij[:, 0] * shape[1] + ij[:, 1], w, int(shape[0] * shape[1]))
    G = gaussian_filter(H.reshape(shape), radius / cell, mode="constant", truncate=3.0)
    t = lo + (np.array(np.unravel_index(int(np.argmax(G)), G.shape)) + 0.5) * cell
    scale = -0.5 / radius**2
    for _ in range(30):
        kw = w * np.exp(scale * ((cand - t) ** 2).sum(1))
        t_new = kw @ cand / max(kw.sum(), 1e-300)
        done = np.abs(t_new - t).max() < 1e-4
        t = t_new
        if done:
            break
    return float(w @ np.exp(scale * ((cand - t) ** 2).sum(1))), t


def replace_walks(X, tracks, segment, candidates, *, matches: int = 2, sweeps: int = 2,
                  radius: float = 3.0, cell: float = 1.0, rotation_sd: float = 1.0,
                  max_rotation: float = math.radians(90.0),
                  rotation_step: float = math.radians(5.0), anchor: int | None = None):
    """A map of rigidly placed walks refined by re-placing every walk in turn onto all the others
    where they are now: ``(X (n, 2), {walk: angle})``.

    X : (n, 2) metres, every walk's track ``tracks`` (n, 2) rotated and translated (a start);
    segment : (n,) walk ids; candidates : :func:`.similarity.weighted_candidates` of the readings.
    Each scan's ``matches`` candidates of largest weight (over all the other walks) propose, for
    every rotation of the walk's track on the grid of :func:`place_walks` (prior sd
    ``rotation_sd`` about 0, as there), the translation that puts the scan onto its partner; the
    pose with the largest kernel vote (sd ``radius`` m, on a grid of ``cell`` m, then mean shift)
    replaces the walk's pose when its vote exceeds that of the pose it has. Walks in id order,
    ``sweeps`` times over the floor (Gauss-Seidel: each walk against the others' latest poses);
    the walk ``anchor`` (default: the one with the most scans) stays. ``angle``: each walk's
    rotation of its track into the map, radians.
    """
    P = np.asarray(tracks, float)
    X = np.array(X, dtype=float)
    seg = np.asarray(segment).reshape(-1)
    if P.shape != (seg.size, 2) or X.shape != P.shape:
        raise WifiSlamError(f"replace_walks: expected X and tracks ({seg.size}, 2), got "
                            f"{X.shape} and {P.shape}")
    walks, counts = np.unique(seg, return_counts=True)
    ref = int(walks[np.argmax(counts)]) if anchor is None else int(anchor)
    index, weight = candidates
    top = np.argsort(-weight, axis=1, kind="stable")[:, :max(int(matches), 1)]
    mw = np.take_along_axis(weight, top, 1).ravel()
    mi = np.repeat(np.arange(seg.size), top.shape[1])
    mj = np.take_along_axis(index, top, 1).ravel()
    keep = mw > 0
    mi, mj, mw = mi[keep], mj[keep], mw[keep]
    mi, mj, mw = np.r_[mi, mj], np.r_[mj, mi], np.r_[mw, mw]  # a match moves both its walks
    k_rot = int(np.floor(max_rotation / rotation_step + 1e-9)) if rotation_step > 0 else 0
    grid = rotation_step * np.arange(-k_rot, k_rot + 1)
    prior = np.exp(-0.5 * (grid / float(rotation_sd)) ** 2)
    scale = -0.5 / float(radius) ** 2
    rows_of = {int(w): np.flatnonzero(seg == w) for w in walks}
    angles = {}
    for w, rows in rows_of.items():  # the rotation each walk has now (X is rigid per walk)
        A, B = P[rows] - P[rows].mean(0), X[rows] - X[rows].mean(0)
        angles[w] = math.atan2(float((A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]).sum()),
                               float((A * B).sum()))
    of_walk = {w: np.flatnonzero(seg[mi] == w) for w in rows_of}
    for _ in range(int(sweeps)):
        moved = 0
        for w, rows in rows_of.items():
            sel = of_walk[w]
            if w == ref or sel.size < 3:
                continue
            origin = P[rows[0]]
            Q, target, wt = P[mi[sel]] - origin, X[mj[sel]], mw[sel]
            phi = angles[w]
            t = X[rows[0]]
            prop = target - Q @ _rotation(phi).T
            best = (float(wt @ np.exp(scale * ((prop - t) ** 2).sum(1)))
                    * math.exp(-0.5 * (phi / float(rotation_sd)) ** 2), phi, t)
            for g, p in zip(grid, prior):
                score, t_g = _grid_vote(target - Q @ _rotation(g).T, wt, float(radius), float(cell))
                if score * p > best[0]:
                    best = (score * p, float(g), t_g)
            _, phi_new, t_new = best
            if phi_new != phi or np.abs(t_new - t).max() > 0:
                X[rows] = (P[rows] - origin) @ _rotation(phi_new).T + t_new
                angles[w] = phi_new
                moved += 1
        if not moved:
            break
    return X, {int(w): float(angles[int(w)]) for w in walks}
