"""Tests of wifislam.evaluation.corners on a rectangular corridor loop and its distortions."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.evaluation.corners import corner_angles, detect_corners

W, H, STEP, RADIUS = 37.0, 20.0, 0.35, 6.0
VERTICES = np.array([[W, 0.0], [W, H], [0.0, H], [0.0, 0.0]])


def rectangle(step: float = STEP) -> np.ndarray:
    """One lap of the W x H rectangle, every ``step`` metres, from the middle of the bottom side."""
    perimeter = 2 * (W + H)
    t = (np.arange(0.0, perimeter, step) + W / 2) % perimeter
    # Walk counter-clockwise: bottom (0,0)->(W,0), right, top, left.
    bounds = np.cumsum([0.0, W, H, W, H])
    pts = np.empty((t.size, 2))
    for i, u in enumerate(t):
        side = int(np.searchsorted(bounds, u, side="right") - 1)
        d = u - bounds[side]
        pts[i] = [(d, 0.0), (W, d), (W - d, H), (0.0, H - d)][side]
    return pts


def rounded(points: np.ndarray, radius: float = RADIUS) -> np.ndarray:
    """Closest points of the rectangle with corners replaced by quarter circles of ``radius``."""
    out = points.copy()
    for v in VERTICES:
        centre = v + radius * np.sign(np.array([W / 2, H / 2]) - v)
        in_box = np.all(np.abs(points - v) <= radius + 1e-12, axis=1)
        rel = points[in_box] - centre
        out[in_box] = centre + radius * rel / np.linalg.norm(rel, axis=1, keepdims=True)
    return out


def test_rectangle_corners_are_found_at_the_vertices():
    truth = rectangle()
    corners = detect_corners(truth)
    assert corners.size == 4
    dist = np.linalg.norm(truth[corners][:, None, :] - VERTICES[None, :, :], axis=2)
    assert np.all(dist.min(axis=1) <= 0.5)
    assert sorted(dist.argmin(axis=1)) == [0, 1, 2, 3]


def test_rectangle_against_itself_has_right_angles_and_no_error():
    truth = rectangle()
    res = corner_angles(truth, truth)
    assert res["n_corners"] == 4
    np.testing.assert_allclose(res["true_deg"], 90.0, atol=3.0)
    np.testing.assert_allclose(res["abs_error_deg"], 0.0, atol=1e-9)
    assert res["mean_abs_error_deg"] == pytest.approx(0.0, abs=1e-9)
    assert res["n_within_20deg"] == 4


def test_stops_at_a_corner_do_not_change_the_detection():
    truth = rectangle()
    c = detect_corners(truth)
    with_stop = np.insert(truth, c[1], np.repeat(truth[c[1]][None], 10, axis=0), axis=0)
    corners = detect_corners(with_stop)
    assert corners.size == 4
    np.testing.assert_allclose(with_stop[corners], truth[c])


@pytest.mark.parametrize("reflect", [False, True])
def test_angles_are_invariant_to_a_similarity_transform(reflect):
    truth = rectangle()
    a = 0.7
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    if reflect:
        rot = rot @ np.diag([-1.0, 1.0])
    aligned = 2.5 * truth @ rot.T + np.array([-13.0, 42.0])
    res = corner_angles(aligned, truth)
    assert res["n_corners"] == 4
    np.testing.assert_allclose(res["estimated_deg"], res["true_deg"], atol=1e-8)


def test_rounded_corners_are_seen():
    truth = rectangle()
    aligned = rounded(truth)
    assert np.max(np.linalg.norm(aligned - truth, axis=1)) < 2.5  # only the corners moved
    res = corner_angles(aligned, truth)
    assert res["n_corners"] == 4
    assert np.all(res["estimated_deg"] < 80.0)
    assert np.all(res["abs_error_deg"] > 10.0)
    assert res["n_within_20deg"] < 4


def test_noisy_map_keeps_its_corners():
    truth = rectangle()
    aligned = truth + np.random.default_rng(0).normal(scale=0.3, size=truth.shape)
    res = corner_angles(aligned, truth)
    assert res["n_corners"] == 4
    assert res["mean_abs_error_deg"] < 15.0


def test_straight_line_has_no_corners():
    truth = np.column_stack([np.arange(0.0, 50.0, STEP), np.zeros(int(np.ceil(50 / STEP)))])
    assert detect_corners(truth).size == 0
    res = corner_angles(truth, truth)
    assert res["n_corners"] == 0 and res["corners"].size == 0
    assert np.isnan(res["mean_abs_error_deg"])
    assert res["n_within_20deg"] == 0


def test_corner_with_too_short_runs_is_skipped():
    truth = rectangle()
    res = corner_angles(truth, truth, corners=[1, int(detect_corners(truth)[0])])
    assert res["n_corners"] == 1


def side_step(step: float = STEP, jog: float = 2.0) -> np.ndarray:
    """A straight 40 m corridor with a side step of ``jog`` metres (at right angles) in the middle."""
    u = np.arange(0.0, 40.0 + jog, step)  # arc length
    x = np.where(u < 20.0, u, np.where(u < 20.0 + jog, 20.0, u - jog))
    y = np.clip(u - 20.0, 0.0, jog)
    return np.column_stack([x, y])


def test_a_side_step_is_detected_but_is_not_a_corner():
    truth = side_step()
    kinks = detect_corners(truth)  # the jog turns by over 50 degrees within 3 m ...
    assert kinks.size >= 1
    res = corner_angles(truth, truth)  # ... but the corridor runs either side are parallel
    assert res["n_corners"] == 0
    kept = corner_angles(truth, truth, corners=kinks)  # given corners are all kept
    assert kept["n_corners"] == kinks.size and np.all(kept["true_deg"] < 50.0)
    assert corner_angles(truth, truth, min_true_deg=0.0)["n_corners"] == kinks.size


def test_min_angle_is_passed_on_to_detection():
    truth = rectangle()
    assert corner_angles(truth, truth, min_angle_deg=120.0)["n_corners"] == 0


@pytest.mark.parametrize(
    "aligned, truth, kw, word",
    [
        (np.zeros((10, 3)), np.zeros((10, 3)), {}, "aligned"),
        (np.zeros(10), np.zeros(10), {}, "aligned"),
        (np.zeros((10, 2)), np.full((10, 2), np.nan), {}, "truth"),
        (np.zeros((10, 2)), np.zeros((11, 2)), {}, "differ"),
        (np.zeros((2, 2)), np.zeros((2, 2)), {}, "at least 3"),
        (np.ones((10, 2)), np.ones((10, 2)), {"window_m": 0.0}, "window_m"),
        (np.ones((10, 2)), np.ones((10, 2)), {"window_m": -1.0}, "window_m"),
        (np.ones((10, 2)), np.ones((10, 2)), {"gap_m": -0.1}, "gap_m"),
        (np.ones((10, 2)), np.ones((10, 2)), {"corners": [10]}, "corners"),
        (np.ones((10, 2)), np.ones((10, 2)), {"min_true_deg": 200.0}, "min_true_deg"),
    ],
)
def test_bad_input_raises(aligned, truth, kw, word):
    with pytest.raises(WifiSlamError, match=word):
        corner_angles(aligned, truth, **kw)


def test_detect_corners_bad_input_raises():
    with pytest.raises(WifiSlamError, match="window_m"):
        detect_corners(rectangle(), window_m=0.0)
    with pytest.raises(WifiSlamError, match="truth"):
        detect_corners([[0.0, np.inf], [1.0, 0.0], [2.0, 0.0]])
    with pytest.raises(WifiSlamError, match="min_angle_deg"):
        detect_corners(rectangle(), min_angle_deg=200.0)
