"""The diversity prior (wifislam.models.gp.diversity): R (eq. 13) and log det R.

Independent checks: R against direct numerical integration of the probability product kernel
(eq. 8, rho = 1, normalised as eq. 12); log det R against the reference fixture and eigenvalues;
the minibatch estimate against direct block log dets (and Fischer's inequality); the written-out
gradient against autodiff through ``log_R`` and against central differences.
"""

import numpy as np
import pytest
import scipy.integrate
from gradcheck import fd_check as _fd_check

from wifislam._jax import jax, jnp
from wifislam.models.gp import diversity
from wifislam.models.gp.diversity import DIVERSITY_JITTER, block_partition

# jitted once per shape (op-by-op dispatch of these is slow); the tests share shapes
log_R = jax.jit(diversity.log_R)
log_det_R = jax.jit(diversity.log_det_R)
log_det_R_blocks = jax.jit(diversity.log_det_R_blocks)


def _random_q(seed, n, q, low=0.1, high=0.6):
    """Means N(0, 1) and variances U(low, high) of a random diagonal q(X), (n, q) each."""
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, q)), rng.uniform(low, high, size=(n, q))

@pytest.fixture(scope="module")
def reference(bgplvm_reference):
    return bgplvm_reference




def _gauss(x, m, s):
    return np.exp(-0.5 * (x - m) ** 2 / s) / np.sqrt(2 * np.pi * s)


# ---------------------------------------------------------------------- R against eq. 8
def test_R_matches_numerical_integration_1d():
    mu = np.array([[0.3], [-0.8]])
    S = np.array([[0.4], [1.7]])

    def K(i, j):
        val, _ = scipy.integrate.quad(lambda x: _gauss(x, mu[i, 0], S[i, 0]) * _gauss(x, mu[j, 0], S[j, 0]),
                                      -30, 30, epsabs=1e-14, epsrel=1e-12, limit=200)
        return val

    expected = K(0, 1) / np.sqrt(K(0, 0) * K(1, 1))
    R = np.exp(np.asarray(log_R(mu, S)))
    assert R[0, 1] == pytest.approx(expected, rel=1e-9)
    assert R[1, 0] == pytest.approx(expected, rel=1e-9)


def test_R_matches_numerical_integration_2d():
    mu = np.array([[0.2, -0.5], [1.0, 0.4]])
    S = np.array([[0.3, 0.9], [0.7, 0.25]])

    def dens(i, x, y):
        return _gauss(x, mu[i, 0], S[i, 0]) * _gauss(y, mu[i, 1], S[i, 1])

    def K(i, j):
        val, _ = scipy.integrate.dblquad(lambda y, x: dens(i, x, y) * dens(j, x, y), -8, 8, -8, 8,
                                         epsabs=1e-12, epsrel=1e-10)
        return val

    expected = K(0, 1) / np.sqrt(K(0, 0) * K(1, 1))
    R = np.exp(np.asarray(log_R(mu, S)))
    assert R[0, 1] == pytest.approx(expected, rel=1e-8)
    # and a fine grid (independent quadrature) agrees
    g = np.linspace(-10, 10, 801)
    X, Yg = np.meshgrid(g, g, indexing="ij")
    d0, d1 = dens(0, X, Yg), dens(1, X, Yg)
    grid = lambda a: np.trapezoid(np.trapezoid(a, g, axis=1), g)
    assert R[0, 1] == pytest.approx(grid(d0 * d1) / np.sqrt(grid(d0**2) * grid(d1**2)), rel=1e-6)


def test_R_closed_form_eq13():
    rng = np.random.default_rng(0)
    mu = rng.normal(size=(6, 3))
    S = rng.uniform(0.1, 2.0, size=(6, 3))
    R = np.exp(np.asarray(log_R(mu, S)))
    for i in range(6):
        for j in range(6):
            s = S[i] + S[j]
            e = np.prod(2 * np.sqrt(S[i] * S[j]) / s) ** 0.5 * np.exp(-0.5 * np.sum((mu[i] - mu[j]) ** 2 / s))
            assert R[i, j] == pytest.approx(e, rel=1e-12)


def test_R_unit_diagonal_symmetric_positive_definite():
    rng = np.random.default_rng(1)
    mu = rng.normal(size=(20, 2))
    S = rng.uniform(0.05, 1.0, size=(20, 2))
    R = np.exp(np.asarray(log_R(mu, S)))
    np.testing.assert_array_equal(np.diag(R), 1.0)
    np.testing.assert_allclose(R, R.T, rtol=0, atol=1e-15)
    assert (R > 0).all() and (R <= 1 + 1e-15).all()
    assert np.linalg.eigvalsh(R).min() > 0
    sign, ld = np.linalg.slogdet(R)
    assert sign > 0
    assert float(log_det_R(mu, S, jitter=0.0)) == pytest.approx(ld, rel=1e-10)
    assert float(log_det_R(mu, S, jitter=1e-3)) == pytest.approx(
        np.linalg.slogdet(R + 1e-3 * np.eye(20))[1], rel=1e-10)
    assert float(log_det_R(mu, S, jitter=0.0)) <= 0.0  # Hadamard: det R <= prod diag = 1


# ---------------------------------------------------------------------- reference
@pytest.mark.parametrize("q", [2, 10])
def test_log_det_R_matches_reference(reference, q):
    """No jitter. At q = 2 R has condition number ~2e11 at this point (the reference states
    -1552.71464404; measured agreement ~8e-10 relative, while numpy's slogdet of the same R
    differs from the reference by ~4e-9), so 1e-8 relative is the honest tolerance there; q = 10
    is well conditioned (~6) and agrees to ~1e-15."""
    arrays, meta = reference
    mu, S = arrays[f"q{q}_X_mean"], arrays[f"q{q}_X_var"]
    got = float(log_det_R(mu, S, jitter=0.0))
    assert got == pytest.approx(meta[f"q{q}"]["log_det_R"], rel=1e-8 if q == 2 else 1e-12)


# ---------------------------------------------------------------------- near-singular regime
@pytest.fixture(scope="module")
def dense_q2():
    """215 dense overlapping q = 2 points, PCA-like (unit-variance, a closed curve), S = 0.5."""
    rng = np.random.default_rng(2)
    t = np.linspace(0, 2 * np.pi, 215, endpoint=False)
    X = np.c_[np.cos(t), np.sin(2 * t)] + 0.05 * rng.normal(size=(215, 2))
    X = (X - X.mean(0)) / X.std(0)
    return X, np.full((215, 2), 0.5)


def test_log_det_R_near_singular_is_finite_with_default_jitter(dense_q2):
    mu, S = dense_q2
    R = np.exp(np.asarray(log_R(mu, S)))
    assert np.linalg.eigvalsh(R).min() < 1e-10  # the regime really is (numerically) singular
    ld = float(log_det_R(mu, S))
    assert np.isfinite(ld)
    # bounded below by n log(jitter) and above by 0 (plus the jitter on the diagonal)
    assert 215 * np.log(DIVERSITY_JITTER) <= ld <= 215 * np.log1p(DIVERSITY_JITTER)
    # agrees with an eigenvalue computation of the same jittered matrix
    ev = np.linalg.eigvalsh(R + DIVERSITY_JITTER * np.eye(215))
    assert ld == pytest.approx(np.sum(np.log(ev)), rel=1e-6)
    gm, gs = jax.jit(jax.grad(diversity.log_det_R, argnums=(0, 1)))(mu, S)
    assert np.isfinite(np.asarray(gm)).all() and np.isfinite(np.asarray(gs)).all()
    assert np.abs(np.asarray(gm)).max() > 0


# ---------------------------------------------------------------------- blocks
def test_block_partition_is_a_partition():
    for n, b in [(10, 3), (215, 64), (7, 7), (5, 100)]:
        B = block_partition(n, b, seed=3)
        assert B.shape[1] <= b
        vals = B[B >= 0]
        assert sorted(vals.tolist()) == list(range(n))
        assert (B.shape[0] * B.shape[1] - n) < B.shape[0]  # padding < one per block
    np.testing.assert_array_equal(block_partition(50, 8, seed=1), block_partition(50, 8, seed=1))


def test_log_det_R_blocks_accepts_numpy_arrays():
    rng = np.random.default_rng(4)
    mu = rng.normal(size=(10, 2))
    S = rng.uniform(0.05, 0.5, size=(10, 2))
    assert np.isfinite(float(diversity.log_det_R_blocks(mu, S, block_partition(10, 4))))


def test_log_det_R_blocks_one_block_equals_exact():
    rng = np.random.default_rng(4)
    mu = jnp.asarray(rng.normal(size=(31, 2)))
    S = jnp.asarray(rng.uniform(0.05, 0.5, size=(31, 2)))
    one = block_partition(31, 31)
    assert one.shape == (1, 31)
    for j in (DIVERSITY_JITTER, 1e-3):
        assert float(log_det_R_blocks(mu, S, one, j)) == pytest.approx(float(log_det_R(mu, S, j)),
                                                                      rel=1e-12)


def test_log_det_R_blocks_several_blocks_fischer_and_direct():
    rng = np.random.default_rng(5)
    n = 31
    mu = jnp.asarray(rng.normal(size=(n, 2)))
    S = jnp.asarray(rng.uniform(0.05, 0.5, size=(n, 2)))
    R = np.exp(np.asarray(log_R(mu, S)))
    exact = float(log_det_R(mu, S))
    for b in (4, 8, 16):
        B = block_partition(n, b, seed=b)
        assert (B < 0).any() or n % B.shape[1] == 0
        est = float(log_det_R_blocks(mu, S, B))
        assert est >= exact - 1e-10  # Fischer's inequality
        direct = sum(np.linalg.slogdet(R[np.ix_(r[r >= 0], r[r >= 0])]
                                       + DIVERSITY_JITTER * np.eye(int((r >= 0).sum())))[1] for r in B)
        assert est == pytest.approx(direct, rel=1e-10, abs=1e-10)


# ---------------------------------------------------------------------- gradients
def test_log_det_R_gradient_matches_finite_differences():
    n, q = 12, 2
    mu, S = _random_q(6, n, q)
    x0 = np.concatenate([mu.ravel(), S.ravel()])
    for j in (0.0, DIVERSITY_JITTER):
        _fd_check(lambda x, j=j: diversity.log_det_R(x[:n * q].reshape(n, q), x[n * q:].reshape(n, q), j), x0)


def test_log_det_R_blocks_gradient_matches_finite_differences():
    n, q = 12, 3
    mu, S = _random_q(7, n, q)
    B = block_partition(n, 5, seed=0)
    x0 = np.concatenate([mu.ravel(), S.ravel()])
    _fd_check(lambda x: diversity.log_det_R_blocks(x[:n * q].reshape(n, q), x[n * q:].reshape(n, q), B), x0)


def _plain_log_det(mu, S, jitter=DIVERSITY_JITTER):
    """The same term through autodiff only: log R (readable form), exp, slogdet."""
    R = jnp.exp(diversity.log_R(mu, S)) + jitter * jnp.eye(mu.shape[0])
    return jnp.linalg.slogdet(R)[1]


def _assert_same_value_and_gradient(f1, f2, mu, S):
    v1, g1 = jax.jit(jax.value_and_grad(f1, argnums=(0, 1)))(mu, S)
    v2, g2 = jax.jit(jax.value_and_grad(f2, argnums=(0, 1)))(mu, S)
    assert float(v1) == pytest.approx(float(v2), rel=1e-11)
    for a, b in zip(g1, g2):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("q", [2, 10, 20])  # 20: the sum-of-logs path instead of the product
def test_log_det_R_written_gradient_equals_autodiff(q):
    mu, S = _random_q(8, 15, q)
    _assert_same_value_and_gradient(diversity.log_det_R, _plain_log_det, mu, S)


def test_log_det_R_blocks_written_gradient_equals_autodiff_with_padding():
    n, q = 23, 10
    mu, S = _random_q(9, n, q)
    B = block_partition(n, 8, seed=2)
    assert (B < 0).any()  # 23 scans in 3 blocks of 8: one padding entry

    def plain(mu, S):
        return sum(_plain_log_det(mu[r[r >= 0]], S[r[r >= 0]]) for r in B)

    _assert_same_value_and_gradient(lambda m, s: diversity.log_det_R_blocks(m, s, B), plain, mu, S)
