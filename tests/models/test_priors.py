"""Priors on X (wifislam.models.priors): the KL to N(0, I) and the OU dynamics prior.

Independent checks: the OU KL against a dense-covariance computation; the dynamics log density
against scipy; gradients against central differences. The diversity term: test_diversity.py.
"""

import numpy as np
import pytest
import scipy.stats
from gradcheck import fd_check as _fd_check

from wifislam._jax import jax
from wifislam.models import priors
from wifislam.models.priors import kl_standard_normal, ou_coefficients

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
