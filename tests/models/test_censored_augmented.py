"""The censored readings by data augmentation (not_heard.augmented_bound, gp.CensoredAugmented)."""

import numpy as np
import pytest
from scipy import integrate, stats

from wifislam._jax import jax, jnp
from wifislam.models import gp
from wifislam.models.gp import not_heard
from wifislam.models.gp.bound import collapsed_bound, sparse_posterior
from wifislam.models.gp.kernels import psi1

from gradcheck import bound_args, fd_check

JIT = 1e-6


def _case(n=7, p=4, m=3, q=2, seed=0):
    rng = np.random.default_rng(seed)
    mu = rng.standard_normal((n, q))
    S = 0.05 + 0.1 * rng.random((n, q))
    Z = rng.standard_normal((m, q))
    Y = rng.standard_normal((n, p))
    heard = (rng.random((n, p)) < 0.5).astype(float)
    heard[0] = 1.0  # every AP heard somewhere
    t = np.full((n, p), -0.8) + 0.1 * rng.standard_normal((n, 1))
    return Y, heard, t, mu, S, Z


def test_two_piece_moments_match_quadrature():
    a, t, sigma, eps = 0.3, 0.1, 0.7, 0.05
    logZ, mean, var, r = (float(x) for x in not_heard._two_piece(
        jnp.asarray(a), jnp.asarray(t), jnp.asarray(sigma), jnp.asarray(eps)))
    h = lambda y, k: y**k * stats.norm.pdf(y, a, sigma) * (eps + (1 - eps) * (y < t))  # noqa
    mom = [integrate.quad(h, -20, t, args=(k,))[0] + integrate.quad(h, t, 20, args=(k,))[0]
           for k in range(3)]
    assert logZ == pytest.approx(np.log(mom[0]), abs=1e-12)
    assert mean == pytest.approx(mom[1] / mom[0], abs=1e-12)
    assert var == pytest.approx(mom[2] / mom[0] - (mom[1] / mom[0]) ** 2, abs=1e-12)


def test_equals_the_expectation_it_is_written_for():
    """E_q[F(completed Y)] + E_q log p(not heard | y*) + H[q] + N_heard log(1 - eps), with q's
    centre E f under the fill's q(U) (sparse_posterior), E_q F by the Hessian of
    collapsed_bound (F is quadratic in Y) and the rest by quadrature, cell by cell."""
    Y, heard, t, mu, S, Z = _case()
    variance, ls, noise, eps = 1.3, np.array([1.1, 0.8]), 0.2, 0.07
    sigma = np.sqrt(noise)
    got = float(not_heard.augmented_bound(jnp.asarray(Y), jnp.asarray(heard), jnp.asarray(t),
                                          mu, S, Z, variance, ls, noise, JIT * variance, eps,
                                          sweeps=1))
    Y0 = np.where(heard > 0, Y, t)
    post = sparse_posterior(jnp.asarray(Y0), mu, S, Z, variance, ls, noise, JIT * variance)
    a = np.asarray(psi1(mu, S, Z, variance, ls) @ post.beta)
    cells = []
    for i, j in zip(*np.nonzero(heard == 0)):
        h = lambda y, k: (y**k * stats.norm.pdf(y, a[i, j], sigma)  # noqa: E731
                          * (eps + (1 - eps) * (y < t[i, j])))
        lo, hi = a[i, j] - 14 * sigma, a[i, j] + 14 * sigma
        quad = lambda f: (integrate.quad(f, lo, t[i, j], epsabs=1e-13)[0]  # noqa: E731
                          + integrate.quad(f, t[i, j], hi, epsabs=1e-13)[0])
        Zc = quad(lambda y: h(y, 0))
        m1, m2 = quad(lambda y: h(y, 1)) / Zc, quad(lambda y: h(y, 2)) / Zc
        # E_q log h + H[q] = log Z + log(2 pi sigma2)/2 + E_q (y - a)^2 / (2 sigma2)
        cells.append((i, j, m1, m2 - m1**2,
                      np.log(Zc) + 0.5 * np.log(2 * np.pi * noise)
                      + (m2 - 2 * a[i, j] * m1 + a[i, j] ** 2) / (2 * noise)))
    Ybar = np.where(heard > 0, Y, 0.0)
    V = np.zeros_like(Y)
    for i, j, m1, v, _ in cells:
        Ybar[i, j], V[i, j] = m1, v
    F = lambda y: collapsed_bound(y.reshape(Y.shape), mu, S, Z, variance, ls, noise,  # noqa
                                  JIT * variance)
    hess_diag = np.diag(np.asarray(jax.hessian(F)(jnp.asarray(Ybar.ravel()))))
    want = (float(F(jnp.asarray(Ybar.ravel()))) + 0.5 * np.sum(V.ravel() * hess_diag)
            + sum(c[4] for c in cells) + heard.sum() * np.log1p(-eps))
    assert got == pytest.approx(want, rel=1e-9, abs=1e-8)


def test_with_nothing_censored_it_is_the_dense_bound():
    Y, heard, t, mu, S, Z = _case()
    eps = 0.05
    got = not_heard.augmented_bound(jnp.asarray(Y), jnp.ones_like(Y), jnp.asarray(t), mu, S, Z,
                                    1.0, np.ones(2), 0.1, JIT, eps)
    want = collapsed_bound(jnp.asarray(Y), mu, S, Z, 1.0, np.ones(2), 0.1, JIT)
    assert float(got) == pytest.approx(float(want) + Y.size * np.log1p(-eps), rel=1e-12)


def test_sweeps_never_lower_the_bound():
    """Each sweep is a coordinate-ascent step of the uncollapsed ELBO (q(y*), then q(U))."""
    Y, heard, t, mu, S, Z = _case(n=12, p=5, m=4, seed=3)
    vals = [float(not_heard.augmented_bound(jnp.asarray(Y), jnp.asarray(heard), jnp.asarray(t),
                                            mu, S, Z, 1.0, np.ones(2), 0.1, JIT, 0.05, sweeps=k))
            for k in (1, 2, 3, 6)]
    assert all(b >= a - 1e-9 for a, b in zip(vals, vals[1:])), vals
    assert vals[-1] > vals[0]


def one_ap_exact():
    """One AP, latent points known (S -> 0) and inducing inputs at them (the collapsed bound is
    then the exact GP likelihood): scans 0-1 heard, scan 2 not. The exact marginal is
    N(y_h | 0, K_hh + s2 I) (eps + (1 - eps) Phi((t - m) / sqrt(v + s2))) (1 - eps)^2, (m, v)
    the GP posterior at scan 2. Returns ``(X, S, variance, ls, noise, eps, t, Y (3, 1), heard
    (3, 1), exact)``."""
    X = np.array([[0.0, 0.0], [0.7, 0.2], [0.4, 0.9]])
    S = np.full_like(X, 1e-12)
    variance, ls, noise, eps, t = 1.0, np.ones(2), 0.1, 0.05, -0.3
    y = np.array([0.8, 0.5])
    K = variance * np.exp(-0.5 * ((X[:, None] - X[None]) ** 2).sum(-1))
    Khh = K[:2, :2] + noise * np.eye(2)
    exact_h = stats.multivariate_normal(np.zeros(2), Khh).logpdf(y)
    m_ = K[2, :2] @ np.linalg.solve(Khh, y)
    v_ = K[2, 2] - K[2, :2] @ np.linalg.solve(Khh, K[:2, 2])
    exact = exact_h + np.log(eps + (1 - eps) * stats.norm.cdf((t - m_) / np.sqrt(v_ + noise)))
    exact += 2 * np.log1p(-eps)
    Y = np.array([[y[0]], [y[1]], [0.0]])
    heard = np.array([[1.0], [1.0], [0.0]])
    return X, S, variance, ls, noise, eps, t, Y, heard, exact


def test_is_a_lower_bound_on_the_exact_censored_likelihood():
    """Both today's Censored bound and the augmented one are below the exact marginal
    (:func:`one_ap_exact`)."""
    X, S, variance, ls, noise, eps, t, Y, heard, exact = one_ap_exact()
    thr = np.full((3, 1), t)
    aug = float(not_heard.augmented_bound(jnp.asarray(Y), jnp.asarray(heard), jnp.asarray(thr),
                                          X, S, X, variance, ls, noise, 1e-9, eps, sweeps=4))
    P = {"mu": jnp.asarray(X), "S": jnp.asarray(S), "Z": jnp.asarray(X), "variance": variance,
         "lengthscales": jnp.asarray(ls), "noise": noise,
         not_heard.PARAM: jnp.asarray(np.log(eps / (1 - eps)))}
    data = {"Y": jnp.asarray(Y), "mask": jnp.asarray(heard), "censor_s": jnp.full(3, t)}
    cens = float(gp.Censored(1e-9).terms(P, data)["data"])
    assert aug <= exact + 1e-6 and cens <= exact + 1e-6
    assert aug > exact - 1.0  # and not far below it here


def test_gradient_matches_finite_differences():
    n, p, m, q = 6, 3, 3, 2
    Y, heard, t, mu, S, Z = _case(n, p, m, q, seed=1)
    Yj, Hj, tj = jnp.asarray(Y), jnp.asarray(heard), jnp.asarray(t)

    def f(x):
        mu_, S_, Z_, var, ls, noise = bound_args(x[:-1], n, q, m)
        return not_heard.augmented_bound(Yj, Hj, tj, mu_, S_, Z_, var, ls, noise, JIT * var,
                                         jax.nn.sigmoid(x[-1]), sweeps=2)

    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [1.2], [0.9, 1.1], [0.15], [-2.0]])
    fd_check(f, x0, rtol=1e-5)


def test_term_reads_the_fit_data_like_censored():
    Y, heard, t, mu, S, Z = _case()
    P = {"mu": jnp.asarray(mu), "S": jnp.asarray(S), "Z": jnp.asarray(Z), "variance": 1.1,
         "lengthscales": jnp.ones(2), "noise": 0.2, not_heard.PARAM: jnp.asarray(-2.5)}
    s = t[:, 0]
    data = {"Y": jnp.asarray(np.where(heard > 0, Y, 0.0)), "mask": jnp.asarray(heard),
            "censor_s": jnp.asarray(s)}
    got = gp.CensoredAugmented(JIT, sweeps=2).terms(P, data)["data"]
    want = not_heard.augmented_bound(jnp.asarray(Y), jnp.asarray(heard),
                                     jnp.asarray(np.broadcast_to(s[:, None], Y.shape)), mu, S, Z,
                                     1.1, np.ones(2), 0.2, JIT * 1.1,
                                     not_heard.miss_rate(-2.5), sweeps=2)
    assert float(got) == pytest.approx(float(want), rel=1e-13)
