"""Priors on X (wifislam.models.gp.priors): the KL to N(0, I) and the OU dynamics prior.

Independent checks: the OU KL against a dense-covariance computation; the dynamics log density
against scipy; gradients against central differences. The diversity term: test_diversity.py.
"""

import numpy as np
import pytest
import scipy.stats
from gradcheck import fd_check as _fd_check

from wifislam._jax import jax
from wifislam.models.gp import priors
from wifislam.models.gp.priors import kl_standard_normal, ou_coefficients

# jitted once per shape (op-by-op dispatch of these is slow); the tests share shapes
kl_dynamics = jax.jit(priors.kl_dynamics)
dynamics_log_density = jax.jit(priors.dynamics_log_density)


# ---------------------------------------------------------------------- dynamics
def _dyn_case():
    rng = np.random.default_rng(9)
    n1, n2, q = 6, 5, 2
    t1 = np.cumsum(rng.uniform(0.2, 3.0, n1))
    t2 = 100.0 + np.cumsum(rng.uniform(0.2, 3.0, n2))  # irregular, a second walk
    times = np.r_[t1, t2]
    segment = np.r_[np.zeros(n1, int), np.ones(n2, int)]
    mu = rng.normal(size=(n1 + n2, q))
    S = rng.uniform(0.05, 0.8, size=(n1 + n2, q))
    tau = np.array([1.7, 4.0])
    return mu, S, times, segment, tau


def _dense_K(times, segment, tau_d):
    K = np.exp(-np.abs(times[:, None] - times[None, :]) / tau_d)
    return np.where(segment[:, None] == segment[None, :], K, 0.0)


def test_kl_dynamics_equals_dense_gaussian_kl():
    mu, S, times, segment, tau = _dyn_case()
    n, q = mu.shape
    expected = 0.0
    for d in range(q):
        K = _dense_K(times, segment, tau[d])
        Kinv = np.linalg.inv(K)
        _, ld = np.linalg.slogdet(K)
        expected += 0.5 * (np.trace(Kinv @ np.diag(S[:, d])) + mu[:, d] @ Kinv @ mu[:, d] - n
                           + ld - np.sum(np.log(S[:, d])))
    got = float(kl_dynamics(mu, S, times, segment, tau))
    assert got == pytest.approx(expected, rel=1e-10)


def test_kl_dynamics_reduces_to_standard_normal_for_tiny_timescale():
    mu, S, times, segment, _ = _dyn_case()
    got = float(kl_dynamics(mu, S, times, segment, np.array([1e-6, 1e-6])))
    assert got == pytest.approx(float(kl_standard_normal(mu, S)), rel=1e-12)


def test_dynamics_log_density_equals_scipy():
    mu, _, times, segment, tau = _dyn_case()
    expected = sum(scipy.stats.multivariate_normal(np.zeros(len(times)), _dense_K(times, segment, tau[d]))
                   .logpdf(mu[:, d]) for d in range(mu.shape[1]))
    assert float(dynamics_log_density(mu, times, segment, tau)) == pytest.approx(expected, rel=1e-10)


def test_ou_coefficients():
    _, _, times, segment, tau = _dyn_case()
    a = np.asarray(ou_coefficients(times, segment, tau))
    assert a.shape == (len(times), 2)
    np.testing.assert_array_equal(a[0], 0.0)
    np.testing.assert_array_equal(a[6], 0.0)  # first scan of the second walk
    np.testing.assert_allclose(a[3], np.exp(-(times[3] - times[2]) / tau), rtol=1e-14)
    assert ((a >= 0) & (a < 1)).all()


def test_kl_dynamics_gradient_matches_finite_differences():
    mu, S, times, segment, tau = _dyn_case()
    n, q = mu.shape
    x0 = np.concatenate([mu.ravel(), S.ravel(), tau])

    def f(x):
        return kl_dynamics(x[:n * q].reshape(n, q), x[n * q:2 * n * q].reshape(n, q), times, segment,
                           x[2 * n * q:])

    g = _fd_check(f, x0)
    assert np.abs(g[2 * n * q:]).min() > 0  # the time scales get a gradient


def test_dynamics_log_density_gradient_matches_finite_differences():
    mu, _, times, segment, tau = _dyn_case()
    n, q = mu.shape
    x0 = np.concatenate([mu.ravel(), tau])
    _fd_check(lambda x: dynamics_log_density(x[:n * q].reshape(n, q), times, segment, x[n * q:]), x0)


def test_module_exports():
    for name in priors.__all__:
        assert hasattr(priors, name)


# ---------------------------------------------------------------------- motion prior
def _rectangle_walk(w=4.0, h=6.0, step=0.5):
    """A closed rectangular lap at constant pace (one scan per ``step`` metres)."""
    corners = np.array([(0, 0), (w, 0), (w, h), (0, h), (0, 0)], float)
    pts = [corners[0]]
    for a, b in zip(corners[:-1], corners[1:]):
        k = int(round(np.linalg.norm(b - a) / step))
        pts += [a + (b - a) * t for t in np.arange(1, k + 1) / k]
    return np.array(pts)


def test_motion_penalty_straight_walk_at_steady_pace_is_zero():
    X = np.stack([np.linspace(0, 3, 20), np.linspace(1, -1, 20)], 1)
    times = np.arange(20.0) * 2.0
    assert float(priors.motion_penalty(X, times, np.zeros(20, int))) == pytest.approx(0, abs=1e-9)


def test_motion_penalty_of_a_rectangle_is_its_total_turning():
    # four right-angled turns at a steady pace: each changes the step by sqrt(2) steps
    X = _rectangle_walk()
    n = len(X)
    m = float(priors.motion_penalty(X, np.arange(n) * 1.5, np.zeros(n, int)))
    assert m == pytest.approx(3 * np.sqrt(2), rel=1e-9)  # the 4th corner is the walk's end


def test_motion_penalty_is_scale_and_rotation_invariant_and_respects_time():
    rng = np.random.default_rng(0)
    X = np.cumsum(rng.normal(size=(30, 2)), 0)
    t, seg = np.arange(30.0), np.zeros(30, int)
    m = float(priors.motion_penalty(X, t, seg))
    c, s = np.cos(0.7), np.sin(0.7)
    Xr = 5.0 * X @ np.array([[c, -s], [s, c]]) + 3.0
    assert float(priors.motion_penalty(Xr, t, seg)) == pytest.approx(m, rel=1e-9)
    # a walk that pauses (an interval twice as long, twice the distance) keeps a steady pace
    X2 = np.stack([[0, 1, 2, 4, 5, 6.0], np.zeros(6)], 1)
    t2 = np.array([0, 1, 2, 4, 5, 6.0])
    assert float(priors.motion_penalty(X2, t2, np.zeros(6, int))) == pytest.approx(0, abs=1e-9)
    # ... and the same walk read as regular scans has an uneven pace
    assert float(priors.motion_penalty(X2, np.arange(6.0), np.zeros(6, int))) > 0.1


def test_motion_penalty_does_not_count_the_jump_between_walks():
    a = np.stack([np.linspace(0, 3, 10), np.zeros(10)], 1)
    b = np.stack([np.zeros(10) + 10.0, np.linspace(5, 8, 10)], 1)  # elsewhere, another heading
    X = np.concatenate([a, b])
    seg = np.repeat([0, 1], 10)
    t = np.concatenate([np.arange(10.0), np.arange(10.0)])
    assert float(priors.motion_penalty(X, t, seg)) == pytest.approx(0, abs=1e-9)
    assert float(priors.motion_penalty(X, np.arange(20.0), np.zeros(20, int))) > 1


def test_motion_penalty_gradient_matches_finite_differences():
    rng = np.random.default_rng(1)
    n = 12
    mu = np.cumsum(rng.normal(size=(n, 2)), 0)
    times = np.cumsum(rng.uniform(0.5, 2.0, n))
    seg = np.repeat([0, 1], n // 2)
    g = _fd_check(lambda x: priors.motion_penalty(x.reshape(n, 2), times, seg), mu.ravel())
    assert np.abs(g).max() > 0
