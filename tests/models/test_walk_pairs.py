"""Walk-pair relative poses by the WiFi-similarity vote, and the spanning-tree start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wifislam.walks.pairs import pair_poses, spanning_tree_start


def _rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _floor(seed=0, n_aps=40):
    """An L-shaped corridor (1 m steps), APs around it, log-distance signals with 2 dB noise."""
    rng = np.random.default_rng(seed)
    leg1 = np.c_[np.arange(0, 40.0), np.zeros(40)]
    leg2 = np.c_[np.full(30, 40.0), np.arange(0, 30.0)]
    path = np.vstack([leg1, leg2])
    aps = rng.uniform([-10, -10], [50, 40], size=(n_aps, 2))

    def rssi(X):
        d = np.linalg.norm(X[:, None] - aps[None], axis=2)
        r = -40 - 25 * np.log10(np.maximum(d, 1.0)) + 2 * rng.standard_normal(d.shape)
        return np.where(r > -85, r, np.nan)

    return path, rssi


def _walk_in_own_frame(points, phi, shift):
    """The track a walk's PDR gives for ``points`` when its frame is turned by ``phi`` and shifted:
    map = R(phi) track + shift."""
    return (points - shift) @ _rot(phi)  # = R(phi)^T (points - shift), row-wise


def test_pair_pose_recovers_the_relative_pose():
    path, rssi = _floor()
    a_pts, b_pts = path[:55], path[10:]  # overlapping walks of the same corridor
    phi_b, shift_b = math.radians(10.0), np.array([7.0, -4.0])
    tracks = np.vstack([a_pts, _walk_in_own_frame(b_pts, phi_b, shift_b)])
    seg = np.r_[np.zeros(len(a_pts), int), np.ones(len(b_pts), int)]
    poses = pair_poses(rssi(np.vstack([a_pts, b_pts])), tracks, seg)
    assert poses["a"].tolist() == [0] and poses["b"].tolist() == [1]
    # x_a = R(rotation) x_b + translation, and walk a's track frame is the map's
    assert math.degrees(poses["rotation"][0]) == pytest.approx(10.0, abs=5.0)
    mapped = tracks[seg == 1] @ _rot(poses["rotation"][0]).T + poses["translation"][0]
    assert np.sqrt(np.mean(np.sum((mapped - b_pts) ** 2, 1))) < 2.0
    assert poses["score"][0] > 0 and poses["matches"][0] >= 3


def test_spanning_tree_start_places_every_walk():
    path, rssi = _floor(seed=1)
    parts = [path[:40], path[20:60], path[35:]]
    frames = [(0.0, np.zeros(2)), (math.radians(-15.0), np.array([3.0, 5.0])),
              (math.radians(30.0), np.array([-6.0, 2.0]))]
    tracks = np.vstack([_walk_in_own_frame(p, phi, t) for p, (phi, t) in zip(parts, frames)])
    seg = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)])
    truth = np.vstack(parts)
    poses = pair_poses(rssi(truth), tracks, seg)
    X, angles = spanning_tree_start(tracks, seg, poses, anchor=0)
    # walk 0's track frame is the map's: every walk lands on its true place
    assert np.sqrt(np.mean(np.sum((X - truth) ** 2, 1))) < 2.0
    assert set(angles) == {0, 1, 2}
    np.testing.assert_allclose(X[seg == 0], tracks[seg == 0])


def test_a_walk_without_matches_is_centred_on_the_placed_ones():
    path, rssi = _floor(seed=2)
    tracks = np.vstack([path[:30], path[:30] + 100.0])
    seg = np.r_[np.zeros(30, int), np.ones(30, int)]
    R = rssi(np.vstack([path[:30], path[:30]]))
    R[30:] = np.nan  # the second walk hears nothing: no match, no pose
    R[:30, 0] = np.nan
    R[30:, 0] = -70.0  # one AP that only it hears, so that its scans are not empty
    poses = pair_poses(R, tracks, seg)
    X, _ = spanning_tree_start(tracks, seg, poses)
    np.testing.assert_allclose(X[seg == 1].mean(0), X[seg == 0].mean(0), atol=1e-9)


def test_candidates_computed_once_give_the_same_poses_and_vote():
    from wifislam.walks.vote import place_walks_with_rotations
    from wifislam.walks.similarity import weighted_candidates

    path, rssi = _floor(seed=3)
    parts = [path[:40], path[25:]]
    tracks = np.vstack([parts[0], _walk_in_own_frame(parts[1], 0.2, np.array([2.0, 1.0]))])
    seg = np.r_[np.zeros(len(parts[0]), int), np.ones(len(parts[1]), int)]
    R = rssi(np.vstack(parts))
    shared = weighted_candidates(R, seg)
    alone, given = pair_poses(R, tracks, seg), pair_poses(R, tracks, seg, candidates=shared)
    for key in alone:
        np.testing.assert_array_equal(alone[key], given[key])
    np.testing.assert_array_equal(place_walks_with_rotations(R, tracks, seg)[0],
                                  place_walks_with_rotations(R, tracks, seg,
                                                             candidates=shared)[0])


def test_replace_walks_puts_a_misplaced_walk_back():
    from wifislam.walks.similarity import weighted_candidates
    from wifislam.walks.vote import replace_walks

    path, rssi = _floor(seed=5)
    parts = [path[:50], path[15:55], path[25:]]
    frames = [(0.0, np.zeros(2)), (math.radians(-15.0), np.array([3.0, 5.0])),
              (math.radians(30.0), np.array([-6.0, 2.0]))]
    tracks = np.vstack([_walk_in_own_frame(p, phi, t) for p, (phi, t) in zip(parts, frames)])
    seg = np.concatenate([np.full(len(p), k) for k, p in enumerate(parts)])
    truth = np.vstack(parts)
    start = truth.copy()
    far = seg == 2  # the last walk 9 m off and turned by 20 degrees about its first scan
    start[far] = (truth[far] - truth[far][0]) @ _rot(math.radians(20.0)).T + truth[far][0] + 9.0
    X, angles = replace_walks(start, tracks, seg, weighted_candidates(rssi(truth), seg))
    assert np.sqrt(np.mean(np.sum((X[far] - truth[far]) ** 2, 1))) < 2.0
    np.testing.assert_array_equal(X[seg == 0], start[seg == 0])  # the largest walk stays
    assert math.degrees(angles[2]) == pytest.approx(30.0, abs=10.0)
    for w, phi in angles.items():  # each walk is its track turned by its angle
        rows = seg == w
        moved = (tracks[rows] - tracks[rows][0]) @ _rot(phi).T + X[rows][0]
        np.testing.assert_allclose(moved, X[rows], atol=1e-9)
