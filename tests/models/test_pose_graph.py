"""Flexible walks (wifislam.walks.pose_graph.relax_walks), the pose graph's second stage."""

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.walks.pose_graph import GAUGE_SD, FactorGraph, relax_walks, relaxation_factors


def bent_walks():
    """Two walks along one straight corridor (0.8 m per scan) in opposite directions. Walk 0's
    dead reckoning has a heading error of 20 degrees over its middle third (its track bends
    there) and is uncertain (variance 0.05 m^2 per scan); walk 1's is right and precise (0.001).
    Closures join the scans at the same place."""
    n = 40
    xs = np.arange(n) * 0.8
    truth = np.r_[np.c_[xs, np.zeros(n)], np.c_[xs[::-1], np.full(n, 0.3)]]
    segment = np.repeat([0, 1], n)
    steps = np.diff(truth, axis=0, prepend=truth[:1])
    steps[n] = 0.0  # walk 1's first scan
    bias = np.zeros(2 * n)
    bias[n // 3: 2 * n // 3] = np.radians(20)
    c, s = np.cos(bias), np.sin(bias)
    measured = np.c_[c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]]
    X0 = np.empty_like(truth)
    for w in (0, 1):
        rows = np.flatnonzero(segment == w)
        X0[rows] = truth[rows[0]] + np.cumsum(measured[rows], axis=0) - measured[rows[0]]
    variances = np.where(segment == 0, 0.05, 0.001)
    pairs = np.array([[i, 2 * n - 1 - i] for i in range(0, n, 3)])
    return X0, truth, segment, variances, pairs


def test_jacobian_matches_finite_differences():
    from scipy.optimize._numdiff import approx_derivative

    X0, truth, segment, variances, pairs = bent_walks()
    z = (X0 + np.random.default_rng(0).normal(scale=0.7, size=X0.shape)).ravel()
    for anchors in ((), (5, 60)):
        anchor_xy = truth[list(anchors)] if anchors else np.zeros((0, 2))
        for loss in ("cauchy", "soft_l1", "linear"):
            factors = relaxation_factors(X0, segment, variances, pairs, noise=0.5,
                                         closure_sd=2.0, loss=loss, reference=0,
                                         anchor_index=anchors, anchor_xy=anchor_xy)
            p = FactorGraph(factors, len(X0))
            J = p.jacobian(z).toarray()
            Jn = approx_derivative(p.residuals, z, method="3-point")
            assert J.shape == Jn.shape == (2 * (len(X0) - 2) + 4 + 2 * len(anchors)
                                           + 2 * len(pairs), X0.size)
            assert np.abs(J - Jn).max() <= 1e-6 * np.abs(J).max(), loss
            # the gauge: the reference walk's first scan without anchors, nothing with them
            assert (np.asarray(factors[1].sd) == GAUGE_SD).sum() == (0 if anchors else 1)


def test_closures_straighten_a_bent_walk():
    X0, truth, segment, variances, pairs = bent_walks()
    X, res = relax_walks(X0, segment, variances, pairs, closure_sd=1.0, reference=1)
    assert res.success and np.isfinite(X).all()
    err0 = np.linalg.norm(X0 - truth, axis=1)
    err = np.linalg.norm(X - truth, axis=1)
    # walk 0's far end was metres off (its 20-degree bend); pulled onto walk 1 it is well within
    assert err0[39] > 3.0 and err[39] < 0.25 * err0[39], (err0[39], err[39])
    assert err.mean() < 0.5 * err0.mean(), (err.mean(), err0.mean())
    # the precise reference walk (1) stays where it was: its first scan carries the gauge
    assert np.abs(X[40:] - X0[40:]).max() < 0.1
    assert np.linalg.norm(X[40] - X0[40]) < 0.05


def test_without_closures_the_walks_stay_as_they_are():
    X0, _, segment, variances, _ = bent_walks()
    X, _ = relax_walks(X0, segment, variances, np.zeros((0, 2), np.int64))
    assert np.abs(X - X0).max() < 1e-6


def bend(X, X0):
    """RMS distance of walk X after the best rigid fit of X0 onto it: how much X is bent."""
    from wifislam.evaluation.metrics import absolute_trajectory_error

    return absolute_trajectory_error(X0, X, allow_reflection=False, with_scale=False)["rmse"]


def test_more_noise_bends_walks_more():
    X0, truth, segment, variances, pairs = bent_walks()
    walk0 = segment == 0
    bends = [bend(relax_walks(X0, segment, variances, pairs, noise=nz, reference=1)[0][walk0],
                  X0[walk0]) for nz in (0.01, 1.0, 100.0)]
    assert bends[0] < 0.05 < bends[1] < bends[2], bends


def test_bad_input():
    X0, _, segment, variances, pairs = bent_walks()
    with pytest.raises(WifiSlamError, match="noise must be positive"):
        relax_walks(X0, segment, variances, pairs, noise=0.0)
    bad = X0.copy()
    bad[3, 1] = np.nan
    with pytest.raises(WifiSlamError, match="finite"):
        relax_walks(bad, segment, variances, pairs)
    with pytest.raises(WifiSlamError, match=r"variances must have shape \(80,\)"):
        relax_walks(X0, segment, variances[:-1], pairs)
    with pytest.raises(WifiSlamError, match="closure indices"):
        relax_walks(X0, segment, variances, pairs + 100)
