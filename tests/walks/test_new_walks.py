"""Placing new scans and walks on a map (walks.similarity.neighbour_placement,
walks.tracks.place_walk_tracks) and saving odometry (Odometry.to_arrays / from_arrays)."""

import numpy as np
import pytest

from wifislam.walks.odometry import Odometry
from wifislam.walks.similarity import neighbour_placement
from wifislam.walks.tracks import MIN_TRACK_SCANS, place_walk_tracks


def test_neighbour_placement_is_the_weighted_mean_of_the_most_similar():
    positions = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    S = np.array([[0.6, 0.2, 0.0], [0.0, 0.0, 0.0]])
    mean, spread = neighbour_placement(S, positions, 2)
    assert mean[0] == pytest.approx([2.5, 0.0])  # 0.75 * (0, 0) + 0.25 * (10, 0)
    assert spread[0] == pytest.approx([0.75 * 2.5**2 + 0.25 * 7.5**2, 0.0])
    # no similarity at all: the k first scans (stable order), equally weighted
    assert mean[1] == pytest.approx([5.0, 0.0])


def test_place_walk_tracks_moves_walks_with_a_track_and_enough_placements():
    k = MIN_TRACK_SCANS + 3
    track = np.c_[np.arange(k, dtype=float), np.zeros(k)]
    truth = track @ np.array([[0.0, 1.0], [-1.0, 0.0]]) + [5.0, -2.0]  # rotated 90 deg, moved
    rng = np.random.default_rng(0)
    wifi = truth + rng.normal(scale=0.3, size=truth.shape)
    P = np.r_[track, track[:3]]  # walk 1 has too few scans to fit a track to
    mean = np.r_[wifi, wifi[:3] + 7.0]
    var = np.ones_like(mean)
    seg = np.r_[np.zeros(k, int), np.ones(3, int)]
    placed = np.ones(k + 3, bool)
    new_mean, new_var = place_walk_tracks(P, mean, var, placed, seg, sd=1.0, loss="cauchy",
                                          scale=1.0, theta0=None)
    assert np.abs(new_mean[:k] - truth).max() < 0.6
    assert np.array_equal(new_mean[k:], mean[k:]) and np.array_equal(new_var[k:], var[k:])
    assert np.array_equal(mean[:k], wifi)  # the inputs are not changed


def test_odometry_arrays_round_trip():
    odo = Odometry(np.array([[0.0, 0.0], [1.0, 0.5], [0.0, 0.0]]), np.array([1.0, 0.1, 1.0]),
                   np.array([0.0, 1.0, 5.0]), np.array([0, 0, 1]))
    back = Odometry.from_arrays(odo.to_arrays())
    assert back.n_anchors == 0
    assert np.array_equal(back.displacements, odo.displacements)
    anchored = odo.with_anchors([1], [[3.0, 4.0]])
    back = Odometry.from_arrays(anchored.to_arrays())
    assert np.array_equal(back.anchor_index, [1]) and np.array_equal(back.anchor_xy, [[3.0, 4.0]])
    # files that saved empty anchor arrays, and files without odometry
    arrays = {**odo.to_arrays(), "odometry/anchor_index": np.zeros(0, np.int64),
              "odometry/anchor_xy": np.zeros((0, 2))}
    assert Odometry.from_arrays(arrays).n_anchors == 0
    assert Odometry.from_arrays({}) is None
