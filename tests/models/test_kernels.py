"""The RBF-ARD kernel and its psi statistics (wifislam.models.gp.kernels).

Independent checks: the kernel against the literal formula (eq. 3), psi0/psi1/psi2 against Monte
Carlo estimates under q(X) (tolerance from the Monte Carlo standard error), the chunked and
weighted psi2 against per-scan sums, and autodiff gradients against central differences.
"""

import numpy as np
import pytest

from wifislam._jax import jnp
from wifislam.models.gp import kernels
from wifislam.models.gp.kernels import _psi2_rows, psi0, psi1, psi2, psi_statistics, rbf_ard
from gradcheck import fd_check as _fd_check


def _case(seed=0, n=7, m=5, q=2):
    rng = np.random.default_rng(seed)
    mu = rng.normal(size=(n, q))
    S = rng.uniform(0.05, 0.8, size=(n, q))
    Z = rng.normal(size=(m, q))
    variance = 1.7
    lengthscales = rng.uniform(0.6, 1.8, size=q)
    return mu, S, Z, variance, lengthscales


def _literal_rbf(X1, X2, variance, lengthscales):
    out = np.empty((len(X1), len(X2)))
    for i, a in enumerate(X1):
        for j, b in enumerate(X2):
            out[i, j] = variance * np.exp(-0.5 * np.sum((a - b) ** 2 / lengthscales**2))
    return out




# ---------------------------------------------------------------------- the kernel itself
def test_rbf_ard_matches_literal_formula():
    mu, S, Z, v, ls = _case(q=3)
    K = np.asarray(rbf_ard(mu, Z, v, ls))
    np.testing.assert_allclose(K, _literal_rbf(mu, Z, v, ls), rtol=1e-13, atol=1e-15)
    Kxx = np.asarray(rbf_ard(mu, mu, v, ls))
    np.testing.assert_allclose(np.diag(Kxx), v, rtol=1e-14)
    np.testing.assert_allclose(Kxx, Kxx.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(Kxx).min() > -1e-12


def test_rbf_ard_float64():
    mu, S, Z, v, ls = _case()
    assert rbf_ard(mu, Z, v, ls).dtype == jnp.float64
    assert psi2(mu, S, Z, v, ls).dtype == jnp.float64


def test_psi_statistics_reduce_to_kernel_when_variance_vanishes():
    mu, S, Z, v, ls = _case(q=3)
    S0 = np.full_like(S, 1e-14)
    K = _literal_rbf(mu, Z, v, ls)
    np.testing.assert_allclose(np.asarray(psi1(mu, S0, Z, v, ls)), K, rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(np.asarray(psi2(mu, S0, Z, v, ls)), K.T @ K, rtol=1e-10, atol=1e-14)


# ---------------------------------------------------------------------- Monte Carlo
@pytest.mark.parametrize("q", [1, 3])
def test_psi_statistics_match_monte_carlo(q):
    n, m, n_mc = 3, 4, 200_000
    mu, S, Z, v, ls = _case(seed=10 + q, n=n, m=m, q=q)
    rng = np.random.default_rng(123 + q)
    p1_mc = np.empty((n, m))
    p1_se = np.empty((n, m))
    p2_terms = np.empty((n, m, m))
    p2_var = np.empty((n, m, m))
    for i in range(n):
        X = mu[i] + np.sqrt(S[i]) * rng.standard_normal((n_mc, q))
        K = np.asarray(rbf_ard(X, Z, v, ls))  # (n_mc, m)
        p1_mc[i] = K.mean(0)
        p1_se[i] = K.std(0) / np.sqrt(n_mc)
        prod = K[:, :, None] * K[:, None, :]
        p2_terms[i] = prod.mean(0)
        p2_var[i] = prod.var(0) / n_mc
    p0, p1, p2 = psi_statistics(mu, S, Z, v, ls)
    assert float(p0) == pytest.approx(n * v, rel=1e-15)  # k(x, x) = variance exactly
    z1 = np.abs(np.asarray(p1) - p1_mc) / p1_se
    assert z1.max() < 5.0, z1.max()
    p2_mc = p2_terms.sum(0)
    p2_se = np.sqrt(p2_var.sum(0))
    z2 = np.abs(np.asarray(p2) - p2_mc) / p2_se
    assert z2.max() < 5.0, z2.max()
    # per-scan rows too
    rows = np.asarray(_psi2_rows(mu, S, Z, v, ls)).reshape(n, m, m)
    z_rows = np.abs(rows - p2_terms) / np.sqrt(p2_var)
    assert z_rows.max() < 5.0


def test_psi0_weighted():
    mu, S, Z, v, ls = _case()
    W = np.random.default_rng(1).integers(0, 2, size=(mu.shape[0], 4)).astype(float)
    np.testing.assert_allclose(np.asarray(psi0(mu, S, v, W)), v * W.sum(0), rtol=1e-15)
    assert float(psi0(mu, S, v)) == pytest.approx(mu.shape[0] * v)


# ---------------------------------------------------------------------- psi2 variants
@pytest.mark.parametrize("chunk", [1, 3, 4, 50])
def test_chunked_psi2_equals_unchunked(chunk):
    mu, S, Z, v, ls = _case(seed=3, n=10, m=6, q=3)
    full = np.asarray(psi2(mu, S, Z, v, ls, chunk=10**6))
    ch = np.asarray(psi2(mu, S, Z, v, ls, chunk=chunk))
    np.testing.assert_allclose(ch, full, rtol=1e-12, atol=1e-14)
    W = np.random.default_rng(4).uniform(size=(10, 3))
    np.testing.assert_allclose(np.asarray(psi2(mu, S, Z, v, ls, W, chunk=chunk)),
                               np.asarray(psi2(mu, S, Z, v, ls, W, chunk=10**6)),
                               rtol=1e-12, atol=1e-14)


def test_default_chunking_for_large_n_matches_explicit(monkeypatch):
    # n * m (m + 1) / 2 > PSI2_CHUNK_ELEMENTS triggers chunking by default (lowered here)
    import wifislam.models.gp.kernels as kernels

    monkeypatch.setattr(kernels, "PSI2_CHUNK_ELEMENTS", 2**14)
    rng = np.random.default_rng(5)
    n, m, q = 1200, 32, 2
    mu = rng.normal(size=(n, q))
    S = rng.uniform(0.1, 0.5, size=(n, q))
    Z = rng.normal(size=(m, q))
    ls = np.array([0.9, 1.3])
    default = np.asarray(psi2(mu, S, Z, 1.1, ls))
    full = np.asarray(psi2(mu, S, Z, 1.1, ls, chunk=n))
    np.testing.assert_allclose(default, full, rtol=1e-11, atol=1e-12)


def test_weighted_psi2_equals_sum_of_per_scan_terms():
    mu, S, Z, v, ls = _case(seed=6, n=8, m=4, q=2)
    n, m = mu.shape[0], Z.shape[0]
    W = np.random.default_rng(7).integers(0, 2, size=(n, 3)).astype(float)
    W[:, 2] = np.random.default_rng(8).uniform(size=n)  # non-binary weights too
    per_scan = [np.asarray(psi2(mu[i:i + 1], S[i:i + 1], Z, v, ls)) for i in range(n)]
    expected = np.stack([sum(W[i, k] * per_scan[i] for i in range(n)) for k in range(3)])
    got = np.asarray(psi2(mu, S, Z, v, ls, W))
    assert got.shape == (3, m, m)
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-14)
    # unweighted = sum of all per-scan terms, symmetric PSD
    un = np.asarray(psi2(mu, S, Z, v, ls))
    np.testing.assert_allclose(un, sum(per_scan), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(un, un.T, rtol=0, atol=1e-14)
    assert np.linalg.eigvalsh(un).min() > -1e-12


def test_psi2_expanded_exponent_matches_literal_formula():
    """The two-matmul expansion of the exponent equals the literal Titsias-Lawrence formula."""
    mu, S, Z, v, ls = _case(seed=9, n=5, m=4, q=3)
    n, m, q = mu.shape[0], Z.shape[0], mu.shape[1]
    l2 = ls**2
    out = np.zeros((m, m))
    for i in range(n):
        for k in range(m):
            for j in range(m):
                zb = 0.5 * (Z[k] + Z[j])
                val = v**2
                for d in range(q):
                    val *= (1 + 2 * S[i, d] / l2[d]) ** -0.5 * np.exp(
                        -(Z[k, d] - Z[j, d]) ** 2 / (4 * l2[d])
                        - (mu[i, d] - zb[d]) ** 2 / (l2[d] + 2 * S[i, d]))
                out[k, j] += val
    np.testing.assert_allclose(np.asarray(psi2(mu, S, Z, v, ls)), out, rtol=1e-12, atol=1e-15)


# ---------------------------------------------------------------------- gradients
@pytest.mark.parametrize("chunk", [None, 3])
def test_psi_gradients_match_finite_differences(chunk):
    mu, S, Z, v, ls = _case(seed=11, n=7, m=4, q=2)
    n, m, q = mu.shape[0], Z.shape[0], mu.shape[1]
    rng = np.random.default_rng(12)
    A1 = rng.normal(size=(n, m))
    A2 = rng.normal(size=(m, m))
    sizes = [n * q, n * q, m * q, 1, q]

    def unpack(x):
        out, o = [], 0
        for s in sizes:
            out.append(x[o:o + s])
            o += s
        return (out[0].reshape(n, q), out[1].reshape(n, q), out[2].reshape(m, q), out[3][0], out[4])

    def f(x):
        mu_, S_, Z_, v_, l_ = unpack(x)
        return (jnp.sum(A1 * psi1(mu_, S_, Z_, v_, l_))
                + jnp.sum(A2 * psi2(mu_, S_, Z_, v_, l_, chunk=chunk)))

    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [v], ls])
    _fd_check(f, x0)


def test_module_exports():
    for name in kernels.__all__:
        assert hasattr(kernels, name)
