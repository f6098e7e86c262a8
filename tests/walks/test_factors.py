"""The walk graph's factors (wifislam.walks.factors): residuals, noise models, sparse Jacobians."""

import numpy as np
import pytest
from scipy.optimize._numdiff import approx_derivative

from wifislam.walks.factors import LOSSES, Between, ParameterPrior, Prior, stack


def _numeric(factor, x, shape):
    return approx_derivative(lambda v: factor.linearize(v.reshape(shape)).r, x.ravel(),
                             method="3-point")


def _dense(lin, n_unknowns):
    return stack([lin], n_unknowns)[1].toarray()


@pytest.mark.parametrize("loss", LOSSES)
def test_between_jacobian_matches_finite_differences(loss):
    rng = np.random.default_rng(1)
    X = rng.normal(scale=3.0, size=(9, 2))
    i, j = np.array([0, 2, 5, 8]), np.array([1, 7, 3, 4])
    measured = rng.normal(size=(4, 2))
    for f in (Between(i, j, 1.5, loss=loss), Between(i, j, np.r_[0.5, 1, 2, 4], measured, loss)):
        J = _dense(f.linearize(X), X.size)
        assert np.abs(J - _numeric(f, X, X.shape)).max() <= 1e-6 * np.abs(J).max()


@pytest.mark.parametrize("loss", LOSSES)
def test_between_squared_length_is_the_robust_loss(loss):
    from wifislam.walks.factors import robust_loss

    X = np.array([[0.0, 0.0], [3.0, 4.0], [0.1, 0.0]])
    f = Between(np.array([0, 0]), np.array([1, 2]), 2.0, loss=loss)
    r = f.linearize(X).r.reshape(-1, 2)
    q = np.array([25.0, 0.01]) / 4.0
    assert np.sum(r**2, axis=1) == pytest.approx(robust_loss(q, loss)[0], rel=1e-12)


def test_a_linear_between_is_the_gaussian_edge():
    X = np.array([[0.0, 0.0], [1.0, 2.0], [4.0, 6.0]])
    f = Between(np.array([1, 2]), np.array([0, 1]), np.r_[0.5, 2.0], np.array([[1.0, 1.0], [0, 0]]))
    lin = f.linearize(X)
    assert lin.r == pytest.approx([0.0, 2.0, 1.5, 2.0])
    assert lin.values.size == 8  # the diagonal only: no stored zeros


def test_prior_and_parameter_prior():
    X = np.array([[1.0, 2.0], [3.0, 5.0]])
    p = Prior(np.array([1]), np.array([[2.0, 1.0]]), 0.5)
    assert p.linearize(X).r == pytest.approx([2.0, 8.0])
    J = _dense(p.linearize(X), 4)
    assert np.array_equal(J, [[0, 0, 2, 0], [0, 0, 0, 2]])
    z = np.array([0.3, -0.2, 1.0, 0.7])
    q = ParameterPrior(np.array([1, 3]), np.r_[0.0, 0.5], 0.1, relative_to=2)
    assert q.linearize(z).r == pytest.approx([-12.0, -8.0])
    J = _dense(q.linearize(z), 4)
    assert np.abs(J - _numeric(q, z, z.shape)).max() < 1e-8
    empty = Prior(np.zeros(0, np.int64), np.zeros((0, 2)), 1.0).linearize(X)
    assert empty.r.size == 0 and _dense(empty, 4).shape == (0, 4)


def test_stack_offsets_rows_and_sums_repeats():
    X = np.array([[0.0, 0.0], [1.0, 0.0]])
    a = Prior(np.array([0, 0]), np.zeros((2, 2)), 1.0).linearize(X)
    b = Between(np.array([1]), np.array([0]), 1.0).linearize(X)
    r, J = stack([a, b], 4)
    assert r.size == 6 and J.shape == (6, 4)
    assert np.array_equal(J.toarray()[4:], [[-1, 0, 1, 0], [0, -1, 0, 1]])


def test_walk_graph_sparse_jacobian_equals_the_dense(monkeypatch):
    """Above DENSE_MAX_UNKNOWNS the first stage's Jacobian is sparse (LSMR): the same matrix,
    and the solve still joins the walks."""
    from wifislam.data.simulator import simulate
    from wifislam.walks import graph as walk_graph
    from wifislam.walks.closures import wifi_closures
    from wifislam.walks.odometry import Odometry

    tr = simulate(seed=2, laps=0.3, n_traces=3, concatenate=True, imu=True, speed=1.0)
    odo = Odometry.from_trace(tr)
    pairs, _ = wifi_closures(tr.rssi, tr.segment)
    start = np.random.default_rng(0).normal(size=(3, 5)) * [0.3, 5, 5, 0.1, 0.002]
    g = walk_graph.WalkGraph(odo, pairs, 0, start, 2.0, True, True, "cauchy")
    z = g.pack(start) + np.random.default_rng(0).normal(scale=0.1, size=g.pack(start).size)
    dense = g.jacobian(z)
    monkeypatch.setattr(walk_graph, "DENSE_MAX_UNKNOWNS", 0)
    sparse_J = g.jacobian(z)
    assert not isinstance(sparse_J, np.ndarray)
    assert np.abs(sparse_J.toarray() - dense).max() <= 1e-12 * np.abs(dense).max()
    sol = walk_graph.solve_walk_graph(odo, pairs, 0, start, odometry_noise=None)
    assert np.isfinite(sol.positions).all() and sol.history[-1] >= sol.history[0]


def test_walkable_jacobian_matches_finite_differences():
    from wifislam.walks.factors import Walkable
    from wifislam.walks.floor_plan import FloorPlan

    sq = lambda a, b: np.array([[a, a], [b, a], [b, b], [a, b], [a, a]], float)  # noqa: E731
    plan = FloorPlan(floor=((sq(0, 20),),), obstacles=((sq(5, 15),),), width=20.0, height=20.0)
    X = np.array([[2.0, 2.0], [8.3, 9.1], [12.2, 6.4], [25.0, 3.0], [10.0, 13.7]])
    f = Walkable(np.array([1, 2, 3, 4]), plan, cap=3.0, weight=2.0)
    lin = f.linearize(X)
    assert lin.r.shape == (4,) and np.all(lin.r > 0) and np.all(lin.r < np.sqrt(2.0))
    J = _dense(lin, X.size)
    assert np.abs(J - _numeric(f, X, X.shape)).max() <= 1e-5 * np.abs(J).max()
    assert Walkable(np.array([0]), plan).linearize(X).r == pytest.approx([0.0])


def test_walk_graph_holds_each_walk_near_its_start_unless_anchors_place_it():
    """Each walk's first scan has the prior N(start, PLACED_SD^2) (the placement is a
    measurement); with anchors the broad START_SD (they place the walks). A walk moved by
    PLACED_SD from its start has the residual 1 without anchors, PLACED_SD / START_SD with."""
    from wifislam.data.simulator import simulate
    from wifislam.walks import graph as walk_graph
    from wifislam.walks.odometry import START_SD, Odometry

    tr = simulate(seed=2, laps=0.3, n_traces=3, concatenate=True, imu=True, speed=1.0)
    odo = Odometry.from_trace(tr)
    start = walk_graph.start_from_positions(odo, np.asarray(tr.positions), 0)
    none = np.zeros((0, 2), np.int64)
    for graph_odo, sd in ((odo, walk_graph.PLACED_SD),
                          (odo.with_anchors(np.array([0]), np.asarray(tr.positions)[:1]),
                           START_SD)):
        g = walk_graph.WalkGraph(graph_odo, none, 0, start, 2.0, True, True)
        moved = start.copy()
        moved[1, 1] += walk_graph.PLACED_SD
        tx = g.parameter_factors()[1]  # the translations' x, about the start
        assert tx.sd == sd
        r = tx.linearize(g.pack(moved)).r
        np.testing.assert_allclose(r, np.eye(3)[1] * walk_graph.PLACED_SD / sd, atol=1e-12)
    assert walk_graph.PLACED_SD < START_SD
