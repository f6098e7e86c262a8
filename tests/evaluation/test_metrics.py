"""Tests of wifislam.evaluation.metrics on hand-computed cases and random similarity transforms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wifislam.errors import WifiSlamError
from wifislam.evaluation import (
    SimilarityTransform,
    absolute_trajectory_error,
    align_trajectory,
    error_cdf,
    error_stats,
    nearest_neighbour_positions,
    nn_localization_errors,
    umeyama,
)


def random_rotation(rng: np.random.Generator, d: int) -> np.ndarray:
    """A random proper rotation (d, d) from the QR decomposition of a Gaussian matrix."""
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def mirror(d: int) -> np.ndarray:
    """diag(-1, 1, ..., 1): a reflection."""
    m = np.eye(d)
    m[0, 0] = -1.0
    return m


# ---------------------------------------------------------------------------------------------
# error_stats / error_cdf


def test_error_stats_hand_list():
    stats = error_stats([1.0, 2.0, 3.0, 4.0, 10.0])
    # p90 with linear interpolation: rank 0.9 * 4 = 3.6 -> 4 + 0.6 * (10 - 4) = 7.6
    assert stats == pytest.approx({"mean": 4.0, "median": 3.0, "p90": 7.6, "max": 10.0, "n": 5})
    assert isinstance(stats["n"], int)


def test_error_stats_single_and_even():
    assert error_stats([2.5]) == pytest.approx(
        {"mean": 2.5, "median": 2.5, "p90": 2.5, "max": 2.5, "n": 1}
    )
    assert error_stats([4.0, 1.0, 3.0, 2.0])["median"] == pytest.approx(2.5)


@pytest.mark.parametrize("bad", [[], [1.0, np.nan], [np.inf]])
def test_error_stats_rejects_bad_input(bad):
    with pytest.raises(WifiSlamError):
        error_stats(bad)


def test_error_cdf_monotone_ends_at_one():
    rng = np.random.default_rng(0)
    errors = rng.exponential(2.0, size=57)
    x, f = error_cdf(errors)
    assert x.shape == f.shape == (57,)
    assert np.all(np.diff(x) >= 0)
    assert np.all(np.diff(f) > 0)
    assert f[-1] == 1.0
    assert f[0] == pytest.approx(1 / 57)
    np.testing.assert_array_equal(x, np.sort(errors))


def test_error_cdf_hand_case():
    x, f = error_cdf([3.0, 1.0, 2.0, 2.0])
    np.testing.assert_array_equal(x, [1.0, 2.0, 2.0, 3.0])
    np.testing.assert_allclose(f, [0.25, 0.5, 0.75, 1.0])


# ---------------------------------------------------------------------------------------------
# nearest-neighbour protocol

TRAIN_LATENT = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [5.0, 5.0]])
TRAIN_POS = np.array([[10.0, 10.0], [20.0, 20.0], [30.0, 30.0], [40.0, 40.0]])


def test_nn_protocol_hand_example():
    test_latent = np.array([[0.9, 0.1], [4.0, 4.0], [0.1, 0.8], [-1.0, -1.0]])
    pos, idx = nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, test_latent)
    np.testing.assert_array_equal(idx, [1, 3, 2, 0])
    np.testing.assert_array_equal(pos, TRAIN_POS[[1, 3, 2, 0]])

    truth = np.array([[20.0, 23.0], [40.0, 40.0], [26.0, 27.0], [10.0, 10.0]])
    errors = nn_localization_errors(TRAIN_LATENT, TRAIN_POS, test_latent, truth)
    np.testing.assert_allclose(errors, [3.0, 0.0, 5.0, 0.0])


def test_nn_protocol_metric_weights():
    test_latent = np.array([[0.9, 0.45]])
    # Euclidean: (1, 0) is closest (0.01 + 0.2025).
    _, idx = nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, test_latent)
    assert idx.tolist() == [1]
    # Only the second dimension counts: (0, 0) and (1, 0) tie at 0.45^2; the lower index wins.
    _, idx = nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, test_latent, [0.0, 1.0])
    assert idx.tolist() == [0]
    # Weights equivalent to rescaling the latent coordinates.
    w = np.array([4.0, 0.25])
    _, idx_w = nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, test_latent, w)
    _, idx_s = nearest_neighbour_positions(
        TRAIN_LATENT * np.sqrt(w), TRAIN_POS, test_latent * np.sqrt(w)
    )
    np.testing.assert_array_equal(idx_w, idx_s)


def test_nn_protocol_matches_brute_force_across_chunks(monkeypatch):
    import wifislam.models.neighbours as neighbours  # the one search the protocol uses

    monkeypatch.setattr(neighbours, "_CHUNK_ELEMENTS", 50)  # forces many blocks
    rng = np.random.default_rng(3)
    train, test = rng.standard_normal((40, 3)), rng.standard_normal((33, 3))
    _, idx = nearest_neighbour_positions(train, rng.standard_normal((40, 2)), test)
    brute = np.argmin(((test[:, None, :] - train[None, :, :]) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(idx, brute)


def test_nn_protocol_rejects_bad_shapes():
    with pytest.raises(WifiSlamError):
        nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, np.zeros((2, 3)))
    with pytest.raises(WifiSlamError):
        nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS[:3], np.zeros((2, 2)))
    with pytest.raises(WifiSlamError):
        nearest_neighbour_positions(TRAIN_LATENT, TRAIN_POS, np.zeros((2, 2)), [1.0, -1.0])
    with pytest.raises(WifiSlamError):
        nn_localization_errors(TRAIN_LATENT, TRAIN_POS, np.zeros((2, 2)), np.zeros((3, 2)))


# ---------------------------------------------------------------------------------------------
# Umeyama


def test_umeyama_paper_example_needs_reflection_fix():
    # The worked example of Umeyama (1991): det(Sigma_xy) < 0, so the plain SVD solution would
    # be a reflection; with the fix, R = [[3, 2], [-2, 3]] / sqrt(13), c = sqrt(13) / 5 and
    # t = (-0.8, 0.4).
    x = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    y = np.array([[0.0, 0.0], [-1.0, 0.0], [0.0, 2.0]])
    T = umeyama(x, y)
    expected_rotation = np.array([[3.0, 2.0], [-2.0, 3.0]]) / np.sqrt(13)
    np.testing.assert_allclose(T.rotation, expected_rotation, atol=1e-12)
    assert T.scale == pytest.approx(np.sqrt(13) / 5, abs=1e-12)
    np.testing.assert_allclose(T.translation, [-0.8, 0.4], atol=1e-12)
    assert not T.reflected
    # y is exactly the mirror image of x: allowed a reflection, the fit is perfect.
    T_ref = umeyama(x, y, allow_reflection=True)
    assert T_ref.reflected
    np.testing.assert_allclose(T_ref.apply(x), y, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
@pytest.mark.parametrize("seed", range(5))
def test_umeyama_recovers_exact_similarity(d, seed):
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, d)
    s = float(rng.uniform(0.1, 10.0))
    t = rng.uniform(-50, 50, size=d)
    x = rng.standard_normal((20, d)) * 3.0
    y = s * x @ R.T + t
    T = umeyama(x, y)
    np.testing.assert_allclose(T.rotation, R, atol=1e-10)
    assert T.scale == pytest.approx(s, abs=1e-10)
    np.testing.assert_allclose(T.translation, t, atol=1e-10)
    np.testing.assert_allclose(T.apply(x), y, atol=1e-10)
    assert isinstance(T, SimilarityTransform) and not T.reflected


@pytest.mark.parametrize("d", [2, 3])
def test_umeyama_rigid_without_scale(d):
    rng = np.random.default_rng(11)
    R, t = random_rotation(rng, d), rng.standard_normal(d)
    x = rng.standard_normal((15, d))
    T = umeyama(x, x @ R.T + t, with_scale=False)
    assert T.scale == 1.0
    np.testing.assert_allclose(T.rotation, R, atol=1e-10)
    np.testing.assert_allclose(T.translation, t, atol=1e-10)


@pytest.mark.parametrize("d", [2, 3])
def test_umeyama_with_noise_is_close(d):
    rng = np.random.default_rng(7)
    R, s, t = random_rotation(rng, d), 2.5, np.array([3.0, -1.0, 4.0][:d])
    x = rng.uniform(-10, 10, size=(500, d))
    y = s * x @ R.T + t + rng.normal(scale=0.05, size=(500, d))
    T = umeyama(x, y)
    np.testing.assert_allclose(T.rotation, R, atol=2e-3)
    assert T.scale == pytest.approx(s, abs=2e-3)
    np.testing.assert_allclose(T.translation, t, atol=2e-2)


@pytest.mark.parametrize("d", [2, 3])
def test_reflected_input_recovered_only_with_allow_reflection(d):
    rng = np.random.default_rng(5)
    R = random_rotation(rng, d) @ mirror(d)  # improper, det = -1
    s, t = 1.7, rng.standard_normal(d)
    x = rng.standard_normal((30, d))
    y = s * x @ R.T + t

    proper = umeyama(x, y)  # default: no reflection
    assert np.linalg.det(proper.rotation) == pytest.approx(1.0)
    assert not proper.reflected
    assert np.abs(proper.apply(x) - y).max() > 0.1  # cannot fit a mirror image

    improper = umeyama(x, y, allow_reflection=True)
    assert improper.reflected
    np.testing.assert_allclose(improper.rotation, R, atol=1e-10)
    assert improper.scale == pytest.approx(s, abs=1e-10)
    np.testing.assert_allclose(improper.apply(x), y, atol=1e-10)


def test_allow_reflection_still_returns_proper_rotation_when_better():
    rng = np.random.default_rng(9)
    R = random_rotation(rng, 2)
    x = rng.standard_normal((25, 2))
    T = umeyama(x, 3.0 * x @ R.T + 1.0, allow_reflection=True)
    assert not T.reflected
    np.testing.assert_allclose(T.rotation, R, atol=1e-10)


def test_umeyama_rejects_bad_input():
    with pytest.raises(WifiSlamError):
        umeyama(np.zeros((4, 2)), np.zeros((4, 3)))
    with pytest.raises(WifiSlamError):
        umeyama(np.ones((4, 2)), np.random.default_rng(0).standard_normal((4, 2)))  # zero variance
    with pytest.raises(WifiSlamError):
        umeyama(np.array([[np.nan, 0.0]]), np.zeros((1, 2)))


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    d=st.sampled_from([2, 3]),
    log_scale=st.floats(-3.0, 3.0),
    reflect=st.booleans(),
)
def test_umeyama_property_random_transforms(seed, d, log_scale, reflect):
    rng = np.random.default_rng(seed)
    R = random_rotation(rng, d)
    if reflect:
        R = R @ mirror(d)
    s = float(np.exp(log_scale))
    t = rng.uniform(-100, 100, size=d)
    x = rng.standard_normal((12, d))
    y = s * x @ R.T + t
    T = umeyama(x, y, allow_reflection=reflect)
    np.testing.assert_allclose(T.rotation, R, atol=1e-8)
    assert T.scale == pytest.approx(s, rel=1e-8)
    magnitude = 1 + s * np.abs(x).max() + np.abs(t).max()
    np.testing.assert_allclose(T.apply(x), y, atol=1e-8 * magnitude)
    np.testing.assert_allclose(T.rotation @ T.rotation.T, np.eye(d), atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Trajectory alignment and ATE


def test_align_trajectory_keeps_better_of_map_and_mirror():
    rng = np.random.default_rng(2)
    latent = rng.standard_normal((40, 2))
    truth = rng.standard_normal((40, 2))  # unrelated: both fits imperfect
    aligned, T, reflected = align_trajectory(latent, truth)

    def residual(points):
        return np.sum((points - truth) ** 2)

    direct = umeyama(latent, truth)
    mirrored = latent @ mirror(2)
    via_mirror = umeyama(mirrored, truth)
    best = min(residual(direct.apply(latent)), residual(via_mirror.apply(mirrored)))
    assert residual(aligned) == pytest.approx(best, rel=1e-10)
    assert reflected == (residual(via_mirror.apply(mirrored)) < residual(direct.apply(latent)))
    assert reflected == T.reflected


@pytest.mark.parametrize("reflect", [False, True])
def test_ate_zero_for_transformed_copy(reflect):
    rng = np.random.default_rng(4)
    truth = np.cumsum(rng.standard_normal((60, 2)), axis=0)  # a random walk
    R = random_rotation(rng, 2) @ (mirror(2) if reflect else np.eye(2))
    latent = 0.03 * (truth - 5.0) @ R.T  # what a latent map might look like
    ate = absolute_trajectory_error(latent, truth)
    for key in ("rmse", "mean", "median", "p90", "max"):
        assert ate[key] == pytest.approx(0.0, abs=1e-9)
    assert ate["n"] == 60
    assert ate["reflected"] == reflect
    np.testing.assert_allclose(ate["aligned"], truth, atol=1e-9)
    assert isinstance(ate["transform"], SimilarityTransform)


def test_ate_hand_case():
    # Latent equals truth except one point displaced; rigid alignment would move things, so check
    # against the definition instead: rmse = sqrt(mean(err^2)) of the aligned distances.
    truth = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0]])
    latent = truth + np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.4]])
    ate = absolute_trajectory_error(latent, truth)
    errors = np.linalg.norm(ate["aligned"] - truth, axis=1)
    np.testing.assert_allclose(ate["errors"], errors)
    assert ate["rmse"] == pytest.approx(np.sqrt(np.mean(errors**2)))
    assert ate["mean"] == pytest.approx(errors.mean())
    assert 0 < ate["rmse"] < 0.4 / 2  # alignment spreads the single displacement
    proper_only = absolute_trajectory_error(latent, truth, allow_reflection=False)
    assert proper_only["rmse"] == pytest.approx(ate["rmse"])
