"""The L-BFGS driver with jitter recovery (wifislam.models.fit.lbfgs.minimize)."""

import time

import numpy as np
import pytest

from wifislam._jax import jnp
from wifislam.errors import FitError
from wifislam.models.fit.lbfgs import FitResult, minimize


# Losses must be module-level (their compilation is cached per function).
def _quadratic_nan_without_jitter(params, jm, static, target):
    """sum (x - target)^2, but NaN wherever x[0] > 0.5 unless the jitter multiplier is >= 10."""
    x = params["x"]
    val = jnp.sum((x - target) ** 2)
    return jnp.where((x[0] > 0.5) & (jm < 10.0), jnp.nan, val)


def _always_nan(params, jm, static):
    return jnp.sum(params["x"]) * jnp.nan


def _rosenbrock(params, jm, static):
    x = params["x"]
    return jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)


def _pytree_loss(params, jm, static, a, b):
    return jnp.sum((params["u"] - a) ** 2) + jnp.sum((params["w"]["v"] - b) ** 2) * static


def _monotone(h, rtol=1e-8):
    h = np.asarray(h, float)
    return bool(np.all(np.diff(h) >= -rtol * np.maximum(np.abs(h[:-1]), 1.0)))


def test_nan_region_raises_jitter_and_returns_finite_params():
    target = jnp.array([1.0, -2.0, 3.0])
    res = minimize(_quadratic_nan_without_jitter, {"x": jnp.zeros(3)}, args=(target,), max_iter=200)
    assert isinstance(res, FitResult)
    assert res.jitter_multiplier >= 10.0
    assert np.isfinite(res.params["x"]).all()
    np.testing.assert_allclose(res.params["x"], [1.0, -2.0, 3.0], atol=1e-5)
    assert np.isfinite(res.objective_history).all()
    assert _monotone(res.objective_history)


def test_nan_recovery_restarts_from_last_finite_point():
    """Starting inside the NaN region: the first evaluation already fails, the jitter goes up
    once, and the fit then converges from the starting point."""
    target = jnp.array([2.0, 0.0, 0.0])
    res = minimize(_quadratic_nan_without_jitter, {"x": jnp.array([0.6, 0.0, 0.0])},
                   args=(target,), max_iter=100)
    assert res.jitter_multiplier == 10.0
    np.testing.assert_allclose(res.params["x"], [2.0, 0.0, 0.0], atol=1e-5)


def test_always_nan_raises_fit_error():
    with pytest.raises(FitError):
        minimize(_always_nan, {"x": jnp.ones(2)}, max_iter=10, max_jitter_raises=2)


def test_max_iter_is_honoured():
    res = minimize(_rosenbrock, {"x": jnp.full(10, -1.2)}, max_iter=7)
    assert res.n_iter <= 7
    assert len(res.objective_history) <= 8  # the start plus one value per iteration
    assert not res.converged
    assert np.isfinite(res.params["x"]).all()


def test_time_budget_is_honoured():
    def slow(it, obj):
        time.sleep(0.05)

    t0 = time.perf_counter()
    res = minimize(_rosenbrock, {"x": jnp.full(30, -1.2)}, max_iter=100000, tol=1e-300, gtol=1e-300,
                   time_budget=0.3, callback=slow)
    elapsed = time.perf_counter() - t0
    assert not res.converged
    assert res.wall_time < 0.3 + 1.0  # stops after the iteration that exceeds the budget
    assert elapsed < 10.0
    assert 1 <= res.n_iter < 100
    assert "time" in res.message


def test_should_stop_and_callbacks():
    seen, good = [], []
    res = minimize(_rosenbrock, {"x": jnp.full(5, -1.2)}, max_iter=1000,
                   callback=lambda it, obj: seen.append((it, obj)),
                   on_good_params=lambda p, h: good.append((np.asarray(p["x"]), list(h))),
                   should_stop=lambda: len(seen) >= 4)
    assert res.n_iter == 4 and len(seen) == 4 and len(good) == 4
    assert [it for it, _ in seen] == [1, 2, 3, 4]
    assert [obj for _, obj in seen] == res.objective_history[1:]
    np.testing.assert_array_equal(good[-1][0], res.params["x"])
    assert [len(h) for _, h in good] == [2, 3, 4, 5]  # the history so far: start + iterations
    assert good[-1][1] == res.objective_history
    assert not res.converged


def test_objective_history_non_decreasing_and_reports_negative_loss():
    res = minimize(_rosenbrock, {"x": jnp.full(6, -1.2)}, max_iter=500, scale=3.0)
    h = res.objective_history
    assert len(h) == res.n_iter + 1
    assert _monotone(h)
    final = float(_rosenbrock({"x": jnp.asarray(res.params["x"])}, 1.0, None))
    assert h[-1] == pytest.approx(-3.0 * final, rel=1e-10, abs=1e-12)
    x0 = float(_rosenbrock({"x": jnp.full(6, -1.2)}, 1.0, None))
    assert h[0] == pytest.approx(-3.0 * x0, rel=1e-12)
    assert res.converged
    np.testing.assert_allclose(res.params["x"], 1.0, atol=1e-3)


def test_pytree_params_args_and_static():
    a, b = jnp.array([1.0, 2.0]), jnp.array([[3.0], [4.0]])
    p0 = {"u": jnp.zeros(2), "w": {"v": jnp.zeros((2, 1))}}
    res = minimize(_pytree_loss, p0, args=(a, b), static=2.0, max_iter=100)
    np.testing.assert_allclose(res.params["u"], [1.0, 2.0], atol=1e-6)
    np.testing.assert_allclose(res.params["w"]["v"], [[3.0], [4.0]], atol=1e-6)
    assert res.params["w"]["v"].shape == (2, 1)
    assert isinstance(res.params["u"], np.ndarray)
    assert res.jitter_multiplier == 1.0


def test_max_jitter_raises_is_a_hard_limit():
    target = jnp.array([1.0, -2.0, 3.0])
    try:
        res = minimize(_quadratic_nan_without_jitter, {"x": jnp.zeros(3)}, args=(target,),
                       max_iter=200, max_jitter_raises=0)
    except FitError:
        return
    assert res.jitter_multiplier == 1.0
    assert not res.converged and "non-finite" in res.message


def _rosenbrock_and_idle(params, jm, static):
    """Rosenbrock in ``x``; ``idle`` enters as a quadratic around 0 (zero gradient at 0)."""
    return _rosenbrock({"x": params["x"]}, jm, static) + jnp.sum(params["idle"] ** 2)


def test_fixed_parameters_keep_their_value_and_change_nothing_when_idle():
    p0 = {"x": jnp.array([-1.2, 1.0, 0.5]), "idle": jnp.zeros((2, 3))}
    full = minimize(_rosenbrock_and_idle, p0, max_iter=200)
    fixed = {"x": np.zeros(3, bool), "idle": np.ones((2, 3), bool)}
    part = minimize(_rosenbrock_and_idle, p0, max_iter=200, fixed=fixed)
    # zero gradient at the start and after: the same fit, iteration for iteration
    assert part.n_iter == full.n_iter
    np.testing.assert_allclose(part.params["x"], full.params["x"], rtol=1e-12)
    np.testing.assert_allclose(part.objective_history, full.objective_history, rtol=1e-12)
    assert part.params["idle"].shape == (2, 3) and not part.params["idle"].any()
    # a fixed parameter away from its optimum stays where it was
    p1 = {"x": p0["x"], "idle": jnp.ones((2, 3))}
    some = {"x": np.zeros(3, bool), "idle": np.array([[True, False, True], [True, True, True]])}
    res = minimize(_rosenbrock_and_idle, p1, max_iter=200, fixed=some)
    want = np.ones((2, 3))
    want[0, 1] = 0.0
    np.testing.assert_allclose(res.params["idle"], want, atol=1e-6)
    np.testing.assert_allclose(res.params["x"], 1.0, atol=1e-4)


def test_a_fixed_tree_unlike_the_parameters_is_refused():
    p0 = {"x": jnp.array([-1.2, 1.0, 0.5]), "idle": jnp.zeros((2, 3))}
    for bad in ({"x": np.zeros(3, bool)}, {"x": np.zeros(2, bool), "idle": np.ones((2, 3), bool)}):
        with pytest.raises(ValueError, match="structure and shapes"):
            minimize(_rosenbrock_and_idle, p0, max_iter=5, fixed=bad)
