"""The censored readings' augmented bound with q(U) held at the previous readings' optimum
(not_heard.augmented_bound(refit=False), gp.CensoredAugmented(refit=False)): the form for floors
with thousands of APs."""

import numpy as np
import pytest
from scipy import integrate, stats

from wifislam._jax import jax, jnp
from wifislam.models import gp
from wifislam.models.gp import not_heard
from wifislam.models.gp.bound import collapsed_bound, sparse_posterior
from wifislam.models.gp.kernels import psi1, psi2, rbf_ard

from gradcheck import bound_args, fd_check
from test_censored_augmented import _case, one_ap_exact  # the same small problems

JIT = 1e-6


def _bound(Y, heard, t, mu, S, Z, variance, ls, noise, eps, sweeps=1, refit=False):
    return float(not_heard.augmented_bound(jnp.asarray(Y), jnp.asarray(heard), jnp.asarray(t),
                                           mu, S, Z, variance, ls, noise, JIT * variance, eps,
                                           sweeps=sweeps, refit=refit))


def _elbo_written_out(Y, heard, t, mu, S, Z, variance, ls, noise, eps, Y0, centre=None):
    """The uncollapsed ELBO term by term: q(U) the collapsed optimum of ``Y0``
    (sparse_posterior), each not-heard reading's q(y*) ∝ N(y | b_ij, sigma2) (eps + (1 - eps)
    1[y < t_ij]) with ``b = centre`` where given (not NaN), else E f under q(U); its moments and
    E_q log p(not heard | y*) + H[q] by quadrature; E_q(x) q(U) log N(y | f, sigma2) from psi0,
    psi1, psi2; and KL(q(U) || p(U))."""
    n, p = Y.shape
    m = Z.shape[0]
    sigma = np.sqrt(noise)
    post = sparse_posterior(jnp.asarray(Y0), mu, S, Z, variance, ls, noise, JIT * variance)
    beta, Sinv = np.asarray(post.beta), np.asarray(post.Sigma_inv)
    Kuu = (np.asarray(rbf_ard(jnp.asarray(Z), jnp.asarray(Z), variance, ls))
           + JIT * variance * np.eye(m))
    Kinv = np.linalg.inv(Kuu)
    P1 = np.asarray(psi1(mu, S, Z, variance, ls))
    P2 = np.stack([np.asarray(psi2(mu[i:i + 1], S[i:i + 1], Z, variance, ls)) for i in range(n)])
    a = P1 @ beta  # E f (n, p)
    b = a if centre is None else np.where(np.isnan(centre), a, centre)
    Ef2 = (variance - np.einsum("ab,iba->i", Kinv, P2)[:, None]
           + np.einsum("ab,iba->i", Sinv, P2)[:, None]
           + np.einsum("aj,iab,bj->ij", beta, P2, beta))
    Ey, Ey2 = Y.copy(), Y**2
    extra = 0.0
    for i, j in zip(*np.nonzero(heard == 0)):
        h = lambda y: eps + (1 - eps) * (y < t[i, j])  # noqa: E731
        dens = lambda y: stats.norm.pdf(y, b[i, j], sigma) * h(y)  # noqa: E731
        lo, hi = b[i, j] - 14 * sigma, b[i, j] + 14 * sigma
        quad = lambda f: (integrate.quad(f, lo, t[i, j], epsabs=1e-14)[0]  # noqa: E731
                          + integrate.quad(f, t[i, j], hi, epsabs=1e-14)[0])
        Zc = quad(dens)
        Ey[i, j] = quad(lambda y: y * dens(y)) / Zc
        Ey2[i, j] = quad(lambda y: y**2 * dens(y)) / Zc
        extra += quad(lambda y: dens(y) / Zc * np.log(h(y) / (dens(y) / Zc)))
    ell = np.sum(-0.5 * np.log(2 * np.pi * noise) - (Ey2 - 2 * Ey * a + Ef2) / (2 * noise))
    # KL(N(M_j, C) || N(0, Kuu)) with M = Kuu beta, C = Kuu Sigma^-1 Kuu
    C = Kuu @ Sinv @ Kuu
    M = Kuu @ beta
    kl = 0.5 * (p * (np.trace(Kinv @ C) - m + np.linalg.slogdet(Kuu)[1]
                     - np.linalg.slogdet(C)[1]) + np.sum(M * (Kinv @ M)))
    return ell - kl + extra + heard.sum() * np.log1p(-eps)


def test_is_the_uncollapsed_elbo_at_the_fill_posterior():
    """q(U) the collapsed optimum of the threshold fill, q(y*) centred at E f under it."""
    Y, heard, t, mu, S, Z = _case()
    variance, ls, noise, eps = 1.3, np.array([1.1, 0.8]), 0.2, 0.07
    got = _bound(Y, heard, t, mu, S, Z, variance, ls, noise, eps)
    want = _elbo_written_out(Y, heard, t, mu, S, Z, variance, ls, noise, eps,
                             np.where(heard > 0, Y, t))
    assert got == pytest.approx(want, rel=1e-9, abs=1e-7)


def _local(Y, heard, t, mu, S, Z, variance, ls, noise, eps, block, depth=1.0):
    cells = not_heard.local_cells(heard, block)
    return float(not_heard.local_bound(jnp.asarray(Y), jnp.asarray(t), mu, S, Z, variance, ls,
                                       noise, JIT * variance, eps, cells, depth))


def test_local_is_the_uncollapsed_elbo_with_far_cells_held():
    """Blocks of 3 scans: a not-heard cell whose AP no scan of its block heard is far, its q(y*)
    centred depth sigma below the threshold, and Y0 there its q's mean."""
    Y, heard, t, mu, S, Z = _case(n=9, p=5, seed=2)
    heard[3:6, 1] = 0.0  # AP 1 unheard by the block of scans 3-5
    heard[6:, 2] = 0.0
    variance, ls, noise, eps, depth = 1.3, np.array([1.1, 0.8]), 0.2, 0.07, 1.5
    sigma = np.sqrt(noise)
    cells = not_heard.local_cells(heard, 3)
    far = (np.asarray(cells["kind"]) == 2).astype(float)
    assert far.sum() >= 6 and (far * heard).sum() == 0
    z = depth
    Zc = eps + (1 - eps) * stats.norm.cdf(z)
    r = (1 - eps) * stats.norm.pdf(z) / Zc
    Y0 = np.where(heard > 0, Y, np.where(far > 0, t - sigma * (depth + r), t))
    centre = np.where(far > 0, t - depth * sigma, np.nan)
    want = _elbo_written_out(Y, heard, t, mu, S, Z, variance, ls, noise, eps, Y0, centre)
    got = _local(Y, heard, t, mu, S, Z, variance, ls, noise, eps, 3, depth)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-7)


def test_local_with_every_cell_near_is_the_held_bound():
    Y, heard, t, mu, S, Z = _case(n=9, p=5, seed=4)
    args = (Y, heard, t, mu, S, Z, 1.1, np.array([0.9, 1.2]), 0.12, 0.06)
    assert _local(*args, block=9) == pytest.approx(_bound(*args), rel=1e-12)
    # per-scan thresholds (n,) read as every AP's
    ts = np.repeat(t[:, :1], Y.shape[1], 1)
    a1 = _local(Y, heard, t[:, 0], *args[3:], block=2)
    a2 = _local(Y, heard, ts, *args[3:], block=2)
    assert a1 == pytest.approx(a2, rel=1e-12)


def test_is_below_the_refitted_bound_and_tightens_with_sweeps():
    """q(U) held is a special case of the q(U) the collapsed bound maximises over; the sweep
    before it moves q(U) towards the censored readings."""
    Y, heard, t, mu, S, Z = _case(n=12, p=5, m=4, seed=3)
    args = (Y, heard, t, mu, S, Z, 1.0, np.ones(2), 0.1, 0.05)
    for k in (1, 2, 3):
        assert _bound(*args, sweeps=k, refit=False) <= _bound(*args, sweeps=k, refit=True) + 1e-9
    held = [_bound(*args, sweeps=k, refit=False) for k in (1, 2, 4)]
    assert all(b >= a - 1e-9 for a, b in zip(held, held[1:])), held
    # the held bound at sweeps k + 1 starts from the refitted one at k
    assert _bound(*args, sweeps=2, refit=False) >= _bound(*args, sweeps=1, refit=True) - 1e-9


def test_nothing_censored_equals_censored_and_the_dense_bound():
    """Where every scan heard every AP the three censored terms are the dense bound plus
    N log(1 - eps): gp.Censored, gp.CensoredAugmented and the held form agree."""
    Y, heard, t, mu, S, Z = _case()
    eps = 0.05
    ones = np.ones_like(Y)
    want = float(collapsed_bound(jnp.asarray(Y), mu, S, Z, 1.0, np.ones(2), 0.1, JIT)) \
        + Y.size * np.log1p(-eps)
    P = {"mu": jnp.asarray(mu), "S": jnp.asarray(S), "Z": jnp.asarray(Z), "variance": 1.0,
         "lengthscales": jnp.ones(2), "noise": 0.1,
         not_heard.PARAM: jnp.asarray(np.log(eps / (1 - eps)))}
    data = {"Y": jnp.asarray(Y), "mask": jnp.asarray(ones), "censor_s": jnp.asarray(t[:, 0])}
    cens = float(gp.Censored(JIT).terms(P, data)["data"])
    held = float(gp.CensoredAugmented(JIT, refit=False).terms(P, data)["data"])
    assert cens == pytest.approx(want, rel=1e-10)
    assert held == pytest.approx(want, rel=1e-12)


def test_the_term_is_the_function():
    Y, heard, t, mu, S, Z = _case(seed=5)
    eps = 0.1
    P = {"mu": jnp.asarray(mu), "S": jnp.asarray(S), "Z": jnp.asarray(Z), "variance": 1.2,
         "lengthscales": jnp.asarray([0.9, 1.1]), "noise": 0.15,
         not_heard.PARAM: jnp.asarray(np.log(eps / (1 - eps)))}
    # censor_s is per scan: the threshold of every AP of a scan alike
    data = {"Y": jnp.asarray(np.where(heard > 0, Y, 0.0)), "mask": jnp.asarray(heard),
            "censor_s": jnp.asarray(t[:, 0])}
    ts = np.repeat(t[:, :1], Y.shape[1], 1)
    for k in (1, 2):
        term = float(gp.CensoredAugmented(JIT, sweeps=k, refit=False).terms(P, data)["data"])
        assert term == pytest.approx(_bound(Y, heard, ts, mu, S, Z, 1.2, np.array([0.9, 1.1]),
                                            0.15, eps, sweeps=k), rel=1e-12)
    data["censor_cells"] = not_heard.local_cells(heard, 3)
    term = float(gp.CensoredAugmented(JIT, local_depth=0.5).terms(P, data)["data"])
    assert term == pytest.approx(_local(Y, heard, ts, mu, S, Z, 1.2, np.array([0.9, 1.1]), 0.15,
                                        eps, 3, 0.5), rel=1e-12)


def test_is_a_lower_bound_on_the_exact_censored_likelihood():
    """The held form is below the exact one-AP censored likelihood
    (:func:`test_censored_augmented.one_ap_exact`)."""
    X, S, variance, ls, noise, eps, t, Y, heard, exact = one_ap_exact()
    for k in (1, 4):
        held = float(not_heard.augmented_bound(
            jnp.asarray(Y), jnp.asarray(heard), jnp.full((3, 1), t), X, S, X, variance, ls,
            noise, 1e-9, eps, sweeps=k, refit=False))
        assert exact - 2.0 < held <= exact + 1e-6


@pytest.mark.parametrize("sweeps", [1, 2])
def test_gradient_matches_finite_differences(sweeps):
    n, p, m, q = 6, 3, 3, 2
    Y, heard, t, mu, S, Z = _case(n, p, m, q, seed=1)
    Yj, Hj = jnp.asarray(Y), jnp.asarray(heard)

    def f(x):
        mu_, S_, Z_, var, ls, noise = bound_args(x[:-1 - n], n, q, m)
        thr = jnp.broadcast_to(x[-1 - n:-1][:, None], (n, p))  # the sensitivities too
        return not_heard.augmented_bound(Yj, Hj, thr, mu_, S_, Z_, var, ls, noise, JIT * var,
                                         jax.nn.sigmoid(x[-1]), sweeps=sweeps, refit=False)

    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [1.2], [0.9, 1.1], [0.15], t[:, 0],
                         [-2.0]])
    fd_check(f, x0, rtol=1e-5)


@pytest.mark.parametrize("per_scan", [True, False])
def test_local_gradient_matches_finite_differences(per_scan):
    n, p, m, q = 8, 4, 3, 2
    Y, heard, t, mu, S, Z = _case(n, p, m, q, seed=6)
    heard[4:, 1] = 0.0
    cells = not_heard.local_cells(heard, 4)
    assert float(cells["n_far"]) > 0
    Yj = jnp.asarray(Y)
    k = n if per_scan else n * p

    def f(x):
        mu_, S_, Z_, var, ls, noise = bound_args(x[:-1 - k], n, q, m)
        thr = x[-1 - k:-1] if per_scan else x[-1 - k:-1].reshape(n, p)
        return not_heard.local_bound(Yj, thr, mu_, S_, Z_, var, ls, noise, JIT * var,
                                     jax.nn.sigmoid(x[-1]), cells, 1.0)

    thr0 = t[:, 0] if per_scan else (t + 0.05 * np.arange(p)).ravel()
    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [1.2], [0.9, 1.1], [0.15], thr0,
                         [-2.0]])
    fd_check(f, x0, rtol=1e-5)
