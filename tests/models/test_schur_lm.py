"""Levenberg-Marquardt by the Schur complement (wifislam.walks.schur_lm)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares

from wifislam.walks.path_loss import _Problem
from wifislam.walks.schur_lm import _Blocks, soft_l1_cost, solve


def _problem(seed=0, n=40, p=7, walks=4):
    """Readings of a log-distance model (n_j ~ 2-3, 4 dB noise) at scans along random walks,
    the quiet ones not heard; the start: walks and APs a few metres off."""
    rng = np.random.default_rng(seed)
    seg = np.repeat(np.arange(walks), n // walks)
    X = np.cumsum(rng.normal(size=(n, 2)), 0) + 10.0 * seg[:, None]
    aps = rng.uniform(-5, 45, size=(p, 2))
    d2 = ((X[:, None] - aps[None]) ** 2).sum(-1) + 4.0
    R = -30.0 - 10.0 * rng.uniform(2, 3, p) * np.log10(d2) / 2 + rng.normal(0, 4, (n, p))
    R[R < -80.0] = np.nan
    X0 = X + rng.normal(0, 2, size=(walks, 2))[seg]
    prob = _Problem(R, X0, seg, 0, 3.0, 2.0, 1.0, 5.0, 0.3, 50.0, np.nonzero(np.isnan(R)))
    z = np.concatenate([rng.normal(size=walks) * 0.1, prob.c0.ravel(),
                        (aps + rng.normal(0, 3, (p, 2))).ravel(), rng.uniform(-35, -25, p),
                        np.full(p, 3.0), np.zeros(walks)])
    return prob, z


def test_cost_is_scipys_soft_l1():
    prob, z = _problem()
    r = prob.residuals(z)
    res = least_squares(prob.residuals, z, loss="soft_l1", f_scale=6.0, max_nfev=1)
    assert np.isclose(soft_l1_cost(prob.residuals(res.x), 6.0), res.cost, rtol=1e-12)
    assert soft_l1_cost(r, 6.0) >= 0.0


def test_a_step_solves_the_damped_normal_equations():
    """The Schur-complement step equals the dense solve of (H + mu diag H) d = -g, with H and g
    the reweighted Gauss-Newton ones of the sparse Jacobian."""
    prob, z = _problem(seed=1)
    r = prob.residuals(z)
    J = prob.jacobian(z).toarray()
    w = 1.0 / np.sqrt(1.0 + (r / 6.0) ** 2)
    H = J.T @ (w[:, None] * J)
    g = J.T @ (w * r)
    blocks = _Blocks(prob.structure(), z.size)
    blocks.build(r, *prob.block_jacobian(z), w)
    np.testing.assert_allclose(blocks.g, g, rtol=1e-10, atol=1e-10 * np.abs(g).max())
    for mu in (1e-3, 1.0):
        D = np.maximum(np.diag(H), 1e-12 * max(np.diag(H).max(), 1.0))
        dense = np.linalg.solve(H + mu * np.diag(D), -g)
        np.testing.assert_allclose(blocks.step(mu), dense, rtol=1e-7,
                                   atol=1e-9 * np.abs(dense).max())


def test_solve_reaches_scipys_minimum():
    prob, z = _problem(seed=2)
    ours = solve(prob.residuals, prob.block_jacobian, z, prob.structure(), f_scale=6.0,
                 max_nfev=200)
    ref = least_squares(prob.residuals, z, jac=lambda x: prob.jacobian(x).toarray(),
                        loss="soft_l1", f_scale=6.0, method="trf", max_nfev=2000,
                        ftol=1e-12, xtol=1e-12, gtol=1e-12)
    assert ours.converged and ours.nfev <= 200
    assert np.isfinite(ours.x).all()
    # the same local minimum: the same cost, to the solvers' tolerances
    assert abs(ours.cost - ref.cost) <= 1e-5 * ref.cost
    assert ours.cost <= soft_l1_cost(prob.residuals(z), 6.0)
    # deterministic
    again = solve(prob.residuals, prob.block_jacobian, z, prob.structure(), f_scale=6.0,
                  max_nfev=200)
    np.testing.assert_array_equal(again.x, ours.x)


def test_an_evaluation_budget_is_kept():
    prob, z = _problem(seed=3)
    res = solve(prob.residuals, prob.block_jacobian, z, prob.structure(), f_scale=6.0,
                max_nfev=3)
    assert res.nfev <= 3
    assert res.cost <= soft_l1_cost(prob.residuals(z), 6.0)
