"""Where phone walks start: the PDR tracks placed relative to each other before a fit.

Every model of many phone walks (the DGLVM's odometry prior, :mod:`.odometry`; the pose graph,
:mod:`.graphslam`) starts from each walk's dead-reckoned track rotated and translated into one
frame. Two steps (:func:`place_walks_for_fit`):

1. **The WiFi-similarity vote.** Every pair of walks gets its relative pose by a kernel vote
   over its most similar scans, and the walks are placed along the maximum spanning tree of
   those votes' scores (:mod:`.walk_pairs`): a global start, not one grown from one walk. Where
   that already joins every walk (walks that overlap along their length, as the four
   repetitions of an IPIN 2023 route), the one-at-a-time vote is used instead
   (:func:`.odometry.place_walks_with_rotations`: each walk placed onto all the walks placed
   before at once, accurate to a metre or two there: IPIN median 1.81 m against the tree's
   2.33 m). Where walks share few places (an ILC mall floor: a walk's most similar scan of
   another walk is a median 6-8 m away) both put many walks in the wrong place; the tree fewer
   (ILC F1 0.325 against 0.42 of the no-information level, F2 0.60 against 0.79, F4 0.605
   against 0.61, F5 0.62 against 0.75) and in a third of the time (F1 ~20 s against ~60 s).
2. **The path-loss model** (``placement="path_loss"``, the default;
   :func:`.path_loss.place_by_path_loss`): every walk is moved rigidly so that one log-distance
   path-loss model with unknown APs explains all the readings, the missed ones included. The
   radio model places walks that share no place, but it is coarse (a few metres): where the
   vote has already joined every walk into one map, it is kept as it is. Joined: the walks are
   one connected component of the WiFi closures (:func:`.closures.wifi_closures`) whose scans
   the vote put at most ``ACCEPT_SDS x CLOSURE_SD`` = 4 m apart (:func:`walk_groups`). Each
   route of IPIN 2023 is one component (nothing moves); ILC F4 has 13 of its 26 walks, F5 24
   of 42. A caller may refine a vote that joined every walk (``refine_joined``): the DGLVM's
   default placement ("pose_graph") solves the pose graph of the WiFi closures from it there.

Measured (ATE after a similarity transform over the no-information level, no labels used, the
settings of :mod:`.path_loss` as they are; ``benchmarks/placement.py``): the path-loss model from
the one-at-a-time vote, ILC F4 0.61 -> 0.39, F5 0.75 -> 0.48, site 1 F1 0.42 -> 0.24, F2 0.79 ->
0.69; from the spanning tree of the walk pairs' votes (the start now where the tree does not join
every walk), F4 0.605 -> 0.371, F5 0.62 -> 0.52, F1 0.325 -> 0.178, F2 0.60 -> 0.49 (one floor
worse, three better; the dense floors most). Tried while building it
(one exponent for all APs then): moving the components as rigid bodies instead of every walk,
F4 0.37, F5 0.54 (false closures tie wrong walks together); the main component as one body and
every other walk alone, 0.38 / 0.50; every walk alone 0.37 / 0.48. On
IPIN, where every route is one component, moving every walk anyway made the starting maps
worse (median 1.81 -> 2.56 m) and the DGLVM's maps from them too (2.42 -> 3.30 m); the pose
graph's own closures brought its maps back to where they were (1.55 m).
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError
from .closures import ACCEPT_SDS, CLOSURE_SD, walk_components, wifi_closures
from .odometry import levelled_dbm, place_walks_with_rotations, weighted_candidates
from .path_loss import place_by_path_loss
from .walk_pairs import pair_poses, spanning_tree_start

__all__ = ["PLACEMENTS", "place_walks_for_fit", "walk_groups"]

#: the ways of placing phone walks before a fit: the similarity vote, then the radio model; or
#: the vote alone
PLACEMENTS = ("path_loss", "place_walks")
#: above this many scans the path-loss stage is skipped (its cost grows with scans x APs, and
#: the similarity closures are O(n^2): ~1 min at 600 scans x 2,000 APs on 2 cores)
PATH_LOSS_MAX_SCANS = 20_000


def walk_groups(rssi, X, segment, accept_m: float = ACCEPT_SDS * CLOSURE_SD,
                pairs=None) -> np.ndarray:
    """(W,) the group of every walk: the connected components of the walks joined by WiFi
    closures (:func:`.closures.wifi_closures`, defaults) whose scans are at most ``accept_m``
    apart in the map ``X`` (n, 2). 0 = the largest group (by scans); all 0: ``X`` joins every
    walk. ``pairs``: those closures, when already computed."""
    seg = np.asarray(segment).reshape(-1)
    if pairs is None:
        pairs, _ = wifi_closures(rssi, seg)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    close = np.linalg.norm(X[pairs[:, 0]] - X[pairs[:, 1]], axis=1) <= accept_m
    return walk_components(pairs, close, seg)


def place_walks_for_fit(rssi, tracks, segment, placement: str = "path_loss", anchor=None,
                        closures=None, refine_joined=None):
    """The starting map of a phone fit, each walk's rotation and what was done:
    ``(X (n, 2), {walk: angle}, how)``, ``how`` a phrase for the user ("by WiFi similarity and a
    path-loss model", ...).

    ``rssi`` (n, p) dBm (NaN = not heard); ``tracks`` (n, 2) each walk's PDR positions in one
    heading frame; ``segment`` (n,) walk ids 0 .. W - 1; ``anchor``: the walk that stays where
    it is (default: the one with the most scans). ``placement``: "path_loss" (default) or
    "place_walks" (module docstring). ``closures``: the pairs of
    :func:`.closures.wifi_closures` (defaults) of ``rssi``, when the caller has them already.
    ``refine_joined``: where the vote joined every walk (and ``placement`` is "path_loss"),
    ``refine_joined(X, angles) -> (X, angles, phrase)`` refines its map (the DGLVM's
    "pose_graph" placement: the pose graph of the closures, :func:`.graphslam.solve_walk_graph`).
    """
    if placement not in PLACEMENTS:
        raise WifiSlamError(f"unknown placement {placement!r}; choose one of "
                            f"{', '.join(PLACEMENTS)}")
    seg = np.asarray(segment).reshape(-1)
    if (placement == "place_walks" or np.unique(seg).size < 2
            or seg.size > PATH_LOSS_MAX_SCANS):
        X, angles = place_walks_with_rotations(rssi, tracks, segment, anchor=anchor)
        if placement == "place_walks" or len(angles) < 2:
            return X, angles, "by WiFi similarity"
        return X, angles, (f"by WiFi similarity (the path-loss model is skipped above "
                           f"{PATH_LOSS_MAX_SCANS:,} scans)")
    if closures is None:  # once, for both joined-every-walk tests below
        closures, _ = wifi_closures(rssi, seg)
    candidates = weighted_candidates(rssi, seg)  # once, for both votes
    poses = pair_poses(rssi, tracks, seg, candidates=candidates)
    X, angles = spanning_tree_start(tracks, seg, poses, anchor=anchor)
    how = "by WiFi similarity of walk pairs"
    if walk_groups(rssi, X, seg, pairs=closures).max() == 0:  # walks that overlap: the vote
        X, angles = place_walks_with_rotations(rssi, tracks, segment, anchor=anchor,
                                               candidates=candidates)
        how = "by WiFi similarity"
        if walk_groups(rssi, X, seg, pairs=closures).max() == 0:  # the vote joined every walk
            how = "by WiFi similarity (its closures joined every walk)"
            if refine_joined is None:
                return X, angles, how
            X, angles, more = refine_joined(X, angles)
            return X, angles, f"{how}, then {more}"
    fit = place_by_path_loss(levelled_dbm(rssi, seg)[0], X, seg, anchor=anchor)
    return (fit.positions, {w: a + float(fit.rotation[w]) for w, a in angles.items()},
            f"{how}, then a path-loss model ({fit.ap_columns.size} APs, "
            f"{fit.n_evaluations} evaluations)")
