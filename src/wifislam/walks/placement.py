"""Where phone walks start: the PDR tracks placed relative to each other before a fit.

Every model of many phone walks (the DGLVM's odometry prior, :mod:`wifislam.models.odometry`;
the pose graph, :mod:`wifislam.models.graphslam`) starts from each walk's dead-reckoned track
rotated and translated into one frame, in four steps
(:func:`place_walks_for_fit`):

1. **The WiFi-similarity vote.** Every pair of walks gets its relative pose by a kernel vote
   over its most similar scans, and the walks are placed along the maximum spanning tree of
   those votes' scores (:mod:`.pairs`): a global start, not one grown from one walk. Where that
   already joins every walk (walks that overlap along their length, as the repetitions of one
   route), the one-at-a-time vote is used instead (:func:`.vote.place_walks_with_rotations`:
   each walk placed onto all the walks placed before it at once), which is more accurate there.
2. **The path-loss model** (``placement="path_loss"``, the default;
   :func:`.path_loss.place_by_path_loss`): every walk is moved rigidly so that one log-distance
   path-loss model with unknown APs explains all the readings, the missed ones included. The
   radio model places walks that share no place, but it is coarse (a few metres): where the
   vote has already joined every walk into one map, it is kept as it is. Joined: the walks are
   one connected component of the WiFi closures (:func:`.closures.wifi_closures`) whose scans
   the vote put at most ``ACCEPT_SDS x CLOSURE_SD`` = 4 m apart (:func:`walk_groups`). Walks
   that share no strong AP with the floor's main radio group (:mod:`.radio_links`) are left
   out of the model (they cannot shape the group's APs), then each group of them is searched
   as one body on the fitted model (:func:`.path_loss.search_on_model`).
3. **Every walk re-placed** after the path-loss model (:func:`.vote.replace_walks`): each walk
   in turn voted onto all the other walks where the radio model put them, by its scans'
   strongest similarity matches (two sweeps). The radio model places walks to a few metres; the
   vote then snaps a walk onto the walks it shares places with, where it has such matches. Not
   done without the path-loss model (a vote that joined every walk is kept as it is).
4. **Both again, once**: the path-loss model solved a second time from the re-placed map, its
   APs and walk offsets starting where the first solve left them
   (:data:`.path_loss.AGAIN_EVALUATIONS` evaluations), then every walk re-placed on it. The
   vote's jumps and the solver's small steps alternate: each moves walks where the other
   cannot.

A caller may refine the map the steps end with (``refine``: after a vote that joined every
walk, or after step 4): the DGLVM's default placement ("pose_graph") solves the pose graph of
the WiFi closures from it (:func:`.graph.refine_placement`, each walk held to about
:data:`.graph.PLACED_SD` of where the start put it).

The measurements behind these choices: ``docs/decisions.md``, "The start of phone fits".
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError
from .closures import ACCEPT_SDS, CLOSURE_SD, walk_components, wifi_closures
from .pairs import pair_poses, spanning_tree_start
from .path_loss import AGAIN_EVALUATIONS, place_by_path_loss, search_on_model
from .radio_links import main_radio_group, radio_groups
from .similarity import levelled_dbm, weighted_candidates
from .vote import place_walks_with_rotations, replace_walks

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
                        closures=None, refine=None, steps=None):
    """The starting map of a phone fit, each walk's rotation and what was done:
    ``(X (n, 2), {walk: angle}, how)``, ``how`` a phrase for the user ("by WiFi similarity and a
    path-loss model", ...).

    ``rssi`` (n, p) dBm (NaN = not heard); ``tracks`` (n, 2) each walk's PDR positions in one
    heading frame; ``segment`` (n,) walk ids 0 .. W - 1; ``anchor``: the walk that stays where
    it is (default: the one with the most scans). ``placement``: "path_loss" (default) or
    "place_walks" (module docstring). ``closures``: the pairs of
    :func:`.closures.wifi_closures` (defaults) of ``rssi``, when the caller has them already.
    ``refine``: with ``placement`` "path_loss" (and at most :data:`PATH_LOSS_MAX_SCANS` scans),
    ``refine(X, angles) -> (X, angles, phrase)`` refines the map the steps end with (the DGLVM's
    "pose_graph" placement: the pose graph of the closures, :func:`.graph.refine_placement`).
    ``steps``: a :class:`~.steps.Steps` that records the start before the path-loss model
    (``"start"``) and the model's rounds, and resumes from them.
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
    candidates = weighted_candidates(rssi, seg)  # once, for both votes
    saved = steps.get("start") if steps is not None else None
    if saved is not None:  # an interrupted placement got as far as the path-loss model
        X, how = saved["X"], str(saved["how"])
    else:
        joined = _joined_by_vote(rssi, tracks, seg, anchor, closures, candidates)
        if joined[3]:
            return _refined(joined[:3], refine)
        X, _, how, _ = joined
        if steps is not None:
            steps.record("start", X=X, how=how)
    fit, X, apart = _path_loss_of_linked(rssi, X, seg, anchor, steps)
    X, angles = replace_walks(X, tracks, seg, candidates, anchor=anchor)
    again, X, _ = _path_loss_of_linked(rssi, X, seg, anchor, steps, radio=fit)
    X, angles = replace_walks(X, tracks, seg, candidates, anchor=anchor)
    left = (f"; {apart} walk{'s' if apart != 1 else ''} that share{'s' if apart == 1 else ''} "
            "no strong AP with the others left out of it, then searched on it" if apart else "")
    return _refined((X, angles, f"{how}, then a path-loss model ({fit.ap_columns.size} APs, "
                     f"{fit.n_evaluations} evaluations{left}), then every walk re-placed by "
                     f"WiFi similarity, then both again ({again.n_evaluations} evaluations from "
                     "the model's APs)"), refine)


def _refined(placed, refine):
    """``placed`` = ``(X, angles, how)`` refined by ``refine`` (when given)."""
    if refine is None:
        return placed
    X, angles, more = refine(*placed[:2])
    return X, angles, f"{placed[2]}, then {more}"


def _path_loss_of_linked(rssi, X, seg, anchor, steps, radio=None):
    """The path-loss model of the walks in the floor's main radio group
    (:func:`.radio_links.main_radio_group`): the other walks hear the group's APs weakly or not
    at all, so they cannot shape it; each group of them (:func:`.radio_links.radio_groups`) is
    then moved, as one body with its shape in ``X``, to where the fitted model explains its
    readings best (:func:`.path_loss.search_on_model`). ``anchor`` is held in the model (when
    in the main group). ``radio``: the first solve's fit, from whose APs the model is solved
    again (:data:`.path_loss.AGAIN_EVALUATIONS` evaluations; step ``"path_loss_again"``); the
    walks apart then stay where ``X`` has them (searched after the first solve, then
    re-placed). ``(fit, X (n, 2), number of walks left out)``."""
    settings = ({} if radio is None else
                dict(radio=radio, max_iter=AGAIN_EVALUATIONS, step="path_loss_again"))
    W = int(seg.max()) + 1
    group = radio_groups(rssi, seg)
    linked = main_radio_group(rssi, seg, group=group)[seg]
    levelled = levelled_dbm(rssi, seg)[0]
    if linked.all():
        fit = place_by_path_loss(levelled, X, seg, anchor=anchor, steps=steps, **settings)
        return fit, fit.positions, 0
    walks, sub = np.unique(seg[linked], return_inverse=True)
    held = None if anchor is None or anchor not in walks else int(np.searchsorted(walks, anchor))
    fit = place_by_path_loss(levelled[linked], X[linked], sub, anchor=held, steps=steps,
                             **settings)
    X = np.array(X, dtype=float, copy=True)
    X[linked] = fit.positions
    if fit.ap_columns.size and radio is None:  # each group apart, as one body, on the model
        for g in np.unique(group[seg[~linked]]):
            rows = np.flatnonzero(~linked & (group[seg] == g))
            X[rows] += search_on_model(fit, levelled[rows], X[rows])
    return fit, X, W - walks.size


def _joined_by_vote(rssi, tracks, seg, anchor, closures, candidates):
    """The walk-pairs' tree start, or the one-at-a-time vote where the tree joins every walk:
    ``(X, angles, how, final)``, ``final`` True where the vote joined every walk: the placement
    ends there."""
    if closures is None:  # once, for both joined-every-walk tests below
        closures, _ = wifi_closures(rssi, seg)
    poses = pair_poses(rssi, tracks, seg, candidates=candidates)
    X, angles = spanning_tree_start(tracks, seg, poses, anchor=anchor)
    how = "by WiFi similarity of walk pairs"
    if walk_groups(rssi, X, seg, pairs=closures).max() == 0:  # walks that overlap: the vote
        X, angles = place_walks_with_rotations(rssi, tracks, seg, anchor=anchor,
                                               candidates=candidates)
        how = "by WiFi similarity"
        if walk_groups(rssi, X, seg, pairs=closures).max() == 0:  # the vote joined every walk
            return X, angles, "by WiFi similarity (its closures joined every walk)", True
    return X, angles, how, False
