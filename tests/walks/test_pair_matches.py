"""pair_poses' ``top_matches``: each scan votes only with its best candidates over the floor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.walks.pairs import _keep_top, pair_poses
from wifislam.walks.similarity import weighted_candidates


def _rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def _floor(seed=0, n_aps=40):
    """A straight corridor and a parallel one 30 m away (1 m steps), log-distance signals."""
    rng = np.random.default_rng(seed)
    aps = rng.uniform([-10, -10], [50, 40], size=(n_aps, 2))

    def rssi(X):
        d = np.linalg.norm(X[:, None] - aps[None], axis=2)
        r = -40 - 25 * np.log10(np.maximum(d, 1.0)) + 2 * rng.standard_normal(d.shape)
        return np.where(r > -85, r, np.nan)

    return rssi


def test_keep_top_zeroes_all_but_each_rows_largest():
    w = np.array([[0.1, 0.5, 0.0, 0.3], [0.2, 0.2, 0.2, 0.0]])
    np.testing.assert_array_equal(_keep_top(w, 2), [[0.0, 0.5, 0.0, 0.3], [0.2, 0.2, 0.0, 0.0]])
    assert _keep_top(w, 4) is w and _keep_top(w, 9) is w
    with pytest.raises(WifiSlamError):
        _keep_top(w, 0)


def test_top_matches_as_wide_as_the_candidates_changes_nothing():
    rssi = _floor()
    pts = [np.c_[np.arange(0, 30.0), np.zeros(30)], np.c_[np.arange(10, 40.0), np.zeros(30)],
           np.c_[np.arange(0, 30.0), np.full(30, 30.0)]]
    seg = np.concatenate([np.full(30, k) for k in range(3)])
    R = rssi(np.vstack(pts))
    tracks = np.vstack([pts[0], pts[1] - [10.0, 0.0], pts[2] - [0.0, 30.0]])
    cand = weighted_candidates(R, seg)
    every, wide = (pair_poses(R, tracks, seg, candidates=cand),
                   pair_poses(R, tracks, seg, candidates=cand, top_matches=cand[0].shape[1]))
    for key in every:
        np.testing.assert_array_equal(every[key], wide[key])


def test_top_matches_keeps_the_overlapping_pair_and_its_pose():
    rssi = _floor(seed=4)
    a_pts = np.c_[np.arange(0, 40.0), np.zeros(40)]
    b_pts = np.c_[np.arange(15, 50.0), np.zeros(35)]  # overlaps a on x in [15, 40)
    c_pts = np.c_[np.arange(0, 40.0), np.full(40, 30.0)]  # shares no place with a or b
    phi_b, shift_b = math.radians(8.0), np.array([5.0, -3.0])
    tracks = np.vstack([a_pts, (b_pts - shift_b) @ _rot(phi_b), c_pts - [0.0, 30.0]])
    seg = np.r_[np.zeros(40, int), np.ones(35, int), np.full(40, 2)]
    R = rssi(np.vstack([a_pts, b_pts, c_pts]))
    every = pair_poses(R, tracks, seg)
    best = pair_poses(R, tracks, seg, top_matches=2)
    assert best["matches"].sum() < every["matches"].sum()
    k = int(np.flatnonzero((best["a"] == 0) & (best["b"] == 1))[0])
    mapped = tracks[seg == 1] @ _rot(best["rotation"][k]).T + best["translation"][k]
    assert np.sqrt(np.mean(np.sum((mapped - b_pts) ** 2, 1))) < 2.0
    # the pair that overlaps keeps more of its matches than the pairs that do not
    m = dict(zip(zip(best["a"].tolist(), best["b"].tolist()), best["matches"].tolist()))
    assert m[(0, 1)] > max(m.get((0, 2), 0), m.get((1, 2), 0))
