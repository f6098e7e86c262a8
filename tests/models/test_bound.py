"""The collapsed Bayesian GPLVM bound (wifislam.models.gp.bound).

* Against GPy 1.15 at the reference fixture (q = 2 and q = 10, jitter 1e-8 absolute on Kuu).
* Against an independent numpy implementation of the Titsias-Lawrence form on small cases.
* The masked bound: all-ones mask = unmasked; a mask = the sum of per-AP unmasked bounds on the
  scans that heard each AP.
* Gradients against central differences.
* sparse_posterior/predict_f against exact GP regression in the limit Z = X, S -> 0.
"""


import numpy as np
import pytest

from wifislam._jax import jax
from wifislam.models.gp.bound import collapsed_bound as _collapsed_bound
from wifislam.models.gp.bound import predict_f as _predict_f
from wifislam.models.gp.bound import sparse_posterior as _sparse_posterior
from wifislam.models.gp.priors import kl_standard_normal
from gradcheck import bound_args, fd_check as _fd_check

# One compilation per shape instead of op-by-op dispatch (much faster for repeated calls); the
# tests below share shapes on purpose.
collapsed_bound = jax.jit(_collapsed_bound)
sparse_posterior = jax.jit(_sparse_posterior)
predict_f = jax.jit(_predict_f)


@pytest.fixture(scope="module")
def reference(bgplvm_reference):
    return bgplvm_reference


def _fixture_point(arrays, q):
    g = lambda k: arrays[f"q{q}_{k}"]  # noqa: E731
    return (arrays["Y"], g("X_mean"), g("X_var"), g("Z"), float(g("variance")),
            np.asarray(g("lengthscales"), float).reshape(-1), float(g("noise")))


def _rbf(X1, X2, v, ls):
    d = (X1[:, None, :] - X2[None, :, :]) / ls
    return v * np.exp(-0.5 * np.sum(d**2, -1))


def _numpy_psi(mu, S, Z, v, ls):
    l2 = ls**2
    n, m = mu.shape[0], Z.shape[0]
    p1 = v * np.prod((1 + S[:, None, :] / l2) ** -0.5
                     * np.exp(-0.5 * (mu[:, None, :] - Z[None]) ** 2 / (l2 + S[:, None, :])), -1)
    zb = 0.5 * (Z[:, None, :] + Z[None, :, :])
    dz = Z[:, None, :] - Z[None, :, :]
    p2 = np.zeros((n, m, m))
    for i in range(n):
        p2[i] = v**2 * np.prod((1 + 2 * S[i] / l2) ** -0.5 * np.exp(
            -dz**2 / (4 * l2) - (mu[i] - zb) ** 2 / (l2 + 2 * S[i])), -1)
    return n * v, p1, p2


def _numpy_bound(Y, mu, S, Z, v, ls, noise, jitter):
    """Titsias & Lawrence (2010) eq. 14 form, written with dense inverses (independent of the
    Cholesky form used by the package)."""
    n, p = Y.shape
    m = Z.shape[0]
    beta = 1.0 / noise
    Kuu = _rbf(Z, Z, v, ls) + jitter * np.eye(m)
    p0, p1, p2 = _numpy_psi(mu, S, Z, v, ls)
    P2 = p2.sum(0)
    Sig = beta * P2 + Kuu
    W = beta * np.eye(n) - beta**2 * p1 @ np.linalg.solve(Sig, p1.T)
    _, ld_K = np.linalg.slogdet(Kuu)
    _, ld_S = np.linalg.slogdet(Sig)
    F = 0.0
    for j in range(p):
        y = Y[:, j]
        F += (0.5 * n * np.log(beta) + 0.5 * ld_K - 0.5 * n * np.log(2 * np.pi) - 0.5 * ld_S
              - 0.5 * y @ W @ y - 0.5 * beta * p0 + 0.5 * beta * np.trace(np.linalg.solve(Kuu, P2)))
    return F


def _case(seed=0, n=12, m=5, q=2, p=4):
    rng = np.random.default_rng(seed)
    mu = rng.normal(size=(n, q))
    S = rng.uniform(0.05, 0.6, size=(n, q))
    Z = rng.normal(size=(m, q))
    Y = rng.normal(size=(n, p)) + np.sin(mu[:, :1])
    return Y, mu, S, Z, 1.3, rng.uniform(0.7, 1.6, size=q), 0.2


# ---------------------------------------------------------------------- reference values
@pytest.mark.parametrize("q", [2, 10])
def test_full_bound_matches_gpy_reference(reference, q):
    arrays, meta = reference
    Y, mu, S, Z, v, ls, noise = _fixture_point(arrays, q)
    assert Y.shape == (215, 30) and mu.shape == (215, q)
    bound = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-8)) - float(kl_standard_normal(mu, S))
    expected = meta[f"q{q}"]["gpy_1_15_elbo"]
    assert bound == pytest.approx(expected, rel=1e-9, abs=0)
    # the decomposition of the independent numpy reference: data term and KL separately. At
    # q = 2, Kuu + 1e-8 I has condition number ~1e8 and the numpy reference itself differs from
    # GPy by 1.1e-9 relative (this package: 3e-11 from GPy), so it is compared at 5e-9 there.
    ref = meta[f"q{q}"]["numpy_reference"]["jitter_1e-08"]
    assert float(kl_standard_normal(mu, S)) == pytest.approx(ref["kl"], rel=1e-12)
    assert float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-8)) == pytest.approx(
        ref["data_term"], rel=5e-9 if q == 2 else 1e-12)


@pytest.mark.parametrize("q", [2, 10])
def test_bound_jitter_sensitivity_matches_reference(reference, q):
    """At jitter 1e-6 the bound moves (by ~24 nats at q = 2) exactly as the numpy reference says."""
    arrays, meta = reference
    Y, mu, S, Z, v, ls, noise = _fixture_point(arrays, q)
    ref = meta[f"q{q}"]["numpy_reference"]["jitter_1e-06"]
    bound = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6)) - float(kl_standard_normal(mu, S))
    assert bound == pytest.approx(ref["bound"], rel=1e-9)
    if q == 2:  # the note's "jitter matters": ~24 nats between 1e-8 and 1e-6
        b8 = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-8)) - float(kl_standard_normal(mu, S))
        assert 20 < b8 - bound < 30


@pytest.mark.parametrize("q", [2, 10])
def test_fixture_masked_all_ones_equals_unmasked(reference, q):
    arrays, _ = reference
    Y, mu, S, Z, v, ls, noise = _fixture_point(arrays, q)
    a = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-8))
    b = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-8, mask=np.ones_like(Y)))
    assert b == pytest.approx(a, rel=1e-9)


# ---------------------------------------------------------------------- independent numpy
@pytest.mark.parametrize("seed,q", [(0, 2), (1, 3), (2, 1)])
def test_bound_matches_independent_numpy(seed, q):
    Y, mu, S, Z, v, ls, noise = _case(seed, q=q)
    got = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6))
    assert got == pytest.approx(_numpy_bound(Y, mu, S, Z, v, ls, noise, 1e-6), rel=1e-10)


def test_bound_is_below_exact_marginal_likelihood_when_S_vanishes():
    """With S -> 0 the bound is Titsias' sparse-GP bound: at most the exact log marginal likelihood
    (and equal when Z = X)."""
    Y, mu, S, Z, v, ls, noise = _case(3)
    S0 = np.full_like(S, 1e-12)

    def exact(X):
        K = _rbf(X, X, v, ls) + noise * np.eye(len(X))
        _, ld = np.linalg.slogdet(K)
        return sum(-0.5 * (y @ np.linalg.solve(K, y) + ld + len(X) * np.log(2 * np.pi)) for y in Y.T)

    sparse = float(collapsed_bound(Y, mu, S0, Z, v, ls, noise, 1e-10))
    assert sparse <= exact(mu) + 1e-8
    full = float(collapsed_bound(Y, mu, S0, mu, v, ls, noise, 1e-10))
    assert full == pytest.approx(exact(mu), rel=1e-7)
    assert sparse < full


# ---------------------------------------------------------------------- masks
def test_masked_bound_with_all_ones_mask_equals_unmasked():
    Y, mu, S, Z, v, ls, noise = _case(4, q=3)
    a = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6))
    b = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=np.ones_like(Y)))
    c = float(collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=np.ones(Y.shape, bool)))
    assert b == pytest.approx(a, rel=1e-9)
    assert c == pytest.approx(a, rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_masked_bound_equals_sum_of_per_ap_bounds(seed):
    Y, mu, S, Z, v, ls, noise = _case(10 + seed)
    rng = np.random.default_rng(seed)
    # each AP heard in 8 of the 12 scans, a different random subset per AP (equal counts keep the
    # per-AP calls at one shape, hence one compilation)
    mask = np.zeros(Y.shape, bool)
    for j in range(Y.shape[1]):
        mask[rng.permutation(Y.shape[0])[:8], j] = True
    Ygarbage = np.where(mask, Y, rng.normal(scale=100.0, size=Y.shape))  # missing values ignored
    masked = float(collapsed_bound(Ygarbage, mu, S, Z, v, ls, noise, 1e-6, mask=mask.astype(float)))
    per_ap = 0.0
    for j in range(Y.shape[1]):
        rows = mask[:, j]
        per_ap += float(collapsed_bound(Y[rows, j:j + 1], mu[rows], S[rows], Z, v, ls, noise, 1e-6))
    assert masked == pytest.approx(per_ap, rel=1e-9)


def test_masked_bound_ignores_nan_in_missing_entries():
    Y, mu, S, Z, v, ls, noise = _case(20)
    mask = np.ones(Y.shape)
    mask[3, 1] = mask[7, 2] = 0
    Yn = Y.copy()
    Yn[3, 1] = Yn[7, 2] = np.nan
    a = collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=mask)
    b = collapsed_bound(Yn, mu, S, Z, v, ls, noise, 1e-6, mask=mask)
    assert np.isfinite(float(b)) and float(b) == pytest.approx(float(a), rel=1e-12)
    g = jax.jit(jax.grad(lambda m_: _collapsed_bound(Yn, m_, S, Z, v, ls, noise, 1e-6, mask=mask)))(mu)
    assert np.isfinite(np.asarray(g)).all()


# ---------------------------------------------------------------------- gradients


@pytest.mark.parametrize("masked", [False, True])
def test_bound_gradients_match_finite_differences(masked):
    Y, mu, S, Z, v, ls, noise = _case(30)
    n, q = mu.shape
    m = Z.shape[0]
    mask = None
    if masked:
        mask = (np.random.default_rng(31).uniform(size=Y.shape) < 0.7).astype(float)
        mask[:2] = 1

    def f(x):
        return _collapsed_bound(Y, *bound_args(x, n, q, m), 1e-6, mask=mask)

    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [v], ls, [noise]])
    g = _fd_check(f, x0)
    # every parameter group has a non-trivial gradient
    for part in bound_args(g, n, q, m):
        assert np.abs(part).max() > 0


def test_kl_standard_normal_value_and_gradient():
    rng = np.random.default_rng(40)
    mu = rng.normal(size=(6, 3))
    S = rng.uniform(0.1, 2.0, size=(6, 3))
    expected = sum(0.5 * (mu[i, d] ** 2 + S[i, d] - np.log(S[i, d]) - 1)
                   for i in range(6) for d in range(3))
    assert float(kl_standard_normal(mu, S)) == pytest.approx(expected, rel=1e-13)
    assert float(kl_standard_normal(np.zeros((4, 2)), np.ones((4, 2)))) == 0.0
    x0 = np.concatenate([mu.ravel(), S.ravel()])
    _fd_check(lambda x: kl_standard_normal(x[:18].reshape(6, 3), x[18:].reshape(6, 3)), x0)


# ---------------------------------------------------------------------- prediction
def test_sparse_posterior_equals_exact_gp_when_Z_is_X():
    rng = np.random.default_rng(50)
    n, q, p = 8, 2, 3
    X = rng.uniform(-2, 2, size=(n, q))
    v, ls, noise = 1.2, np.array([1.1, 0.8]), 0.1
    Y = rng.normal(size=(n, p))
    S0 = np.full((n, q), 1e-14)
    post = sparse_posterior(Y, X, S0, X, v, ls, noise, 1e-12)
    Xs = rng.uniform(-2, 2, size=(5, q))
    mean, var = predict_f(post, Xs)
    K = _rbf(X, X, v, ls) + noise * np.eye(n)
    Ks = _rbf(Xs, X, v, ls)
    np.testing.assert_allclose(np.asarray(mean), Ks @ np.linalg.solve(K, Y), rtol=1e-6, atol=1e-8)
    exp_var = v - np.sum(Ks * np.linalg.solve(K, Ks.T).T, 1)
    np.testing.assert_allclose(np.asarray(var), np.repeat(exp_var[:, None], p, 1), rtol=1e-6,
                               atol=1e-8)


def test_sparse_posterior_all_ones_mask_equals_unmasked():
    Y, mu, S, Z, v, ls, noise = _case(60)
    a = sparse_posterior(Y, mu, S, Z, v, ls, noise, 1e-6)
    b = sparse_posterior(Y, mu, S, Z, v, ls, noise, 1e-6, mask=np.ones_like(Y))
    Xs = np.random.default_rng(61).normal(size=(4, 2))
    ma, va = predict_f(a, Xs)
    mb, vb = predict_f(b, Xs)
    np.testing.assert_allclose(np.asarray(mb), np.asarray(ma), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(vb), np.asarray(va), rtol=1e-9, atol=1e-12)


def test_masked_sparse_posterior_equals_per_ap_posteriors():
    Y, mu, S, Z, v, ls, noise = _case(70)
    rng = np.random.default_rng(71)
    mask = np.zeros(Y.shape, bool)
    for j in range(Y.shape[1]):
        mask[rng.permutation(Y.shape[0])[:8], j] = True
    post = sparse_posterior(np.where(mask, Y, 0.0), mu, S, Z, v, ls, noise, 1e-6,
                            mask=mask.astype(float))
    Xs = np.random.default_rng(72).normal(size=(4, 2))
    mean, var = predict_f(post, Xs)
    for j in range(Y.shape[1]):
        r = mask[:, j]
        pj = sparse_posterior(Y[r, j:j + 1], mu[r], S[r], Z, v, ls, noise, 1e-6)
        mj, vj = predict_f(pj, Xs)
        np.testing.assert_allclose(np.asarray(mean)[:, j], np.asarray(mj)[:, 0], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(np.asarray(var)[:, j], np.asarray(vj)[:, 0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("masked", [False, True])
def test_streamed_statistics_give_the_bound_and_the_posterior(masked):
    """The bound and the posterior from statistics summed over chunks of scans (the last one
    padded; NaN where not heard) equal the one-pass functions."""
    from wifislam.models.gp.bound import bound_from_stats, posterior_from_stats, streaming_stats

    rng = np.random.default_rng(5)
    n, p, m, q = 90, 5, 7, 2
    Y, mu = rng.standard_normal((n, p)), rng.standard_normal((n, q))
    S, Z = 0.1 + rng.random((n, q)), rng.standard_normal((m, q))
    kern = (1.2, np.array([0.8, 1.3]), 0.3, 1e-6)
    M = (rng.random((n, p)) < 0.6).astype(float) if masked else None
    Yn = np.where(M > 0, Y, np.nan) if masked else Y
    st = streaming_stats(Yn, mu, S, Z, kern[0], kern[1], mask=M, chunk=32)  # 32 + 32 + 26
    one = float(collapsed_bound(Y, mu, S, Z, *kern, M))
    assert float(bound_from_stats(st, Z, *kern)) == pytest.approx(one, rel=1e-11)
    a, b = sparse_posterior(Y, mu, S, Z, *kern, M), posterior_from_stats(st, Z, *kern)
    np.testing.assert_allclose(np.asarray(b.beta), np.asarray(a.beta), rtol=1e-7, atol=1e-9)
    Xs = rng.standard_normal((4, q))
    for u, v in zip(predict_f(a, Xs), predict_f(b, Xs)):
        np.testing.assert_allclose(np.asarray(v), np.asarray(u), rtol=1e-7, atol=1e-9)
