"""Fitting: L-BFGS (scipy's L-BFGS-B) on a jitted value-and-gradient, with jitter recovery.

:func:`minimize` runs the optimiser on a pytree of unconstrained parameters and returns a
:class:`FitResult`. The objective is ``loss(params, jitter) -> scalar`` to *minimise*; ``jitter``
is a multiplier for every jitter of the model (Kuu, R). When an evaluation is not finite
(typically a failed Cholesky, which JAX reports as NaN), the run restarts from the last finite
point with the jitter multiplied by 10, at most ``max_jitter_raises`` times; after that a
:class:`~wifislam.errors.FitError` says so. A returned result therefore never holds NaN
parameters.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
import scipy.optimize
from threadpoolctl import threadpool_limits
from jax.flatten_util import ravel_pytree

from .._jax import jax, jnp
from ..errors import FitError
from ._malloc import keep_freed_memory
from .fit_records import FitProgress, FitResult, relative_change

__all__ = ["FitResult", "FitProgress", "minimize", "relative_change"]


class _NonFinite(Exception):
    pass


_COMPILED: dict = {}


def _flat_value_and_grad(loss, params0, static):
    """jit(value_and_grad) of ``loss`` as a function of the flat parameter vector.

    Cached per (loss, static settings, parameter structure and shapes), so that repeated fits of
    the same sizes reuse one compilation. ``loss(params, jitter, static, *args)``.
    """
    flat0, unravel = ravel_pytree(params0)
    leaves, treedef = jax.tree_util.tree_flatten(params0)
    key = (loss, static, treedef, tuple((np.shape(x), str(np.asarray(x).dtype)) for x in leaves))
    if key not in _COMPILED:
        f = lambda flat, j, *args: loss(unravel(flat), j, static, *args)  # noqa: E731
        _COMPILED[key] = jax.jit(jax.value_and_grad(f))
    return flat0, unravel, _COMPILED[key]


def minimize(
    loss: Callable,
    params0,
    *,
    args: tuple = (),
    static=None,
    max_iter: int = 1000,
    time_budget: float | None = None,
    tol: float = 1e-9,
    gtol: float = 1e-6,
    callback: Callable[[int, float], None] | None = None,
    max_jitter_raises: int = 4,
    should_stop: Callable[[], bool] | None = None,
    on_good_params: Callable[[dict], None] | None = None,
    scale: float = 1.0,
    fixed=None,
) -> FitResult:
    """Minimise ``loss(params, jitter_multiplier)``; report ``-loss`` (the bound) as objective.

    Parameters
    ----------
    loss : ``loss(params, jitter_multiplier, static, *args) -> scalar``, a module-level function
        (its compilation is cached across calls); ``static`` is hashable settings, ``args`` arrays
    params0 : initial parameters (pytree of arrays)
    max_iter : L-BFGS iterations in all
    time_budget : seconds; the fit stops after the iteration that exceeds it
    tol : relative reduction of the loss that counts as converged (scipy ``ftol``)
    gtol : projected gradient tolerance (scipy ``gtol``)
    callback : called as ``callback(iteration, objective)`` after each iteration
    should_stop : polled after each iteration; True ends the fit early (e.g. a checkpoint request)
    on_good_params : called as ``on_good_params(params, history)`` after each iteration, with the
        parameters and the objective history so far (for checkpoints)
    scale : the reported objective is ``-loss * scale`` (losses are often normalised by the
        data size so that ``gtol`` means the same at every size)
    fixed : optional pytree of booleans shaped as ``params0``: True where a parameter keeps its
        initial value. L-BFGS then sees only the others (its cost per iteration grows with the
        number it sees): for parameters whose gradient is zero at the start and stays zero (no
        data touches them, their prior is at its mode) the fit is the same, only cheaper.
    """
    keep_freed_memory()  # no mmap churn of XLA's temporaries (see ._malloc)
    flat_all, unravel, vg_flat = _flat_value_and_grad(loss, params0, static)
    flat_all = np.asarray(flat_all, dtype=np.float64)
    free = (np.ones(flat_all.size, dtype=bool) if fixed is None else
            ~np.asarray(ravel_pytree(jax.tree_util.tree_map(
                lambda a: jnp.asarray(a, dtype=jnp.float64), fixed))[0], dtype=bool))
    tree = jax.tree_util.tree_structure
    if fixed is not None and (tree(fixed) != tree(params0) or free.size != flat_all.size):
        raise ValueError("fixed must have the structure and shapes of params0")
    everything = bool(free.all())
    flat0 = flat_all[free]

    def full(x):
        """The whole flat parameter vector from the free part ``x``."""
        if everything:
            return x
        out = flat_all.copy()
        out[free] = x
        return out

    def vg(flat, j):
        v, g = vg_flat(full(flat), j, *args)
        return (v, g) if everything else (v, np.asarray(g)[free])
    start = time.perf_counter()
    history: list[float] = []
    best = {"x": np.asarray(flat0, dtype=np.float64)}
    jitter = 1.0
    n_iter = 0
    message = ""
    converged = False

    def fun(x, j):
        v, g = vg(x, j)  # numpy in: jit converts it on its fast path
        v, g = float(v), np.asarray(g, dtype=np.float64)
        if not (np.isfinite(v) and np.isfinite(g).all()):
            raise _NonFinite
        return v, g

    for attempt in range(max_jitter_raises + 1):
        x0 = best["x"]
        try:
            v0, _ = fun(x0, jitter)
        except _NonFinite:
            if attempt == max_jitter_raises:
                break
            jitter *= 10.0
            continue
        if not history:
            history.append(-v0 * scale)

        def cb(intermediate_result):  # scipy passes an OptimizeResult to this name
            nonlocal n_iter
            n_iter += 1
            x = np.array(intermediate_result.x, dtype=np.float64)
            best["x"] = x
            obj = -float(intermediate_result.fun) * scale
            history.append(obj)
            if on_good_params is not None:  # first: a callback may end the fit (Ctrl-C)
                on_good_params(unravel(jnp.asarray(full(x))), list(history))
            if callback is not None:
                callback(n_iter, obj)
            if (
                (time_budget is not None and time.perf_counter() - start > time_budget)
                or (should_stop is not None and should_stop())
            ):
                raise StopIteration

        remaining = max_iter - n_iter
        if remaining <= 0:
            message = "maximum number of iterations reached"
            break
        try:
            with threadpool_limits(1, "blas"):  # multi-threaded BLAS on tiny L-BFGS vectors is slow
                res = scipy.optimize.minimize(
                    fun, x0, args=(jitter,), jac=True, method="L-BFGS-B", callback=cb,
                    options={"maxiter": remaining, "ftol": tol, "gtol": gtol, "maxcor": 20},
                )
        except _NonFinite:
            if attempt == max_jitter_raises:
                # no raise left: keep the last finite iterate (finite at this jitter)
                message = f"non-finite evaluation at jitter x{jitter:g}; stopped at the last finite point"
                break
            jitter *= 10.0
            message = f"non-finite evaluation; jitter raised to x{jitter:g}"
            continue
        if res.success and np.isfinite(res.fun):
            best["x"] = np.asarray(res.x, dtype=np.float64)
        message = str(res.message)
        converged = bool(res.success) and n_iter < max_iter and "STOP" not in message.upper()
        if time_budget is not None and time.perf_counter() - start > time_budget:
            message = "time budget reached"
            converged = False
        break
    final = best["x"]
    if not np.isfinite(final).all():
        raise FitError("fit produced non-finite parameters")
    try:
        fun(final, jitter)
    except _NonFinite:
        raise FitError(
            "the objective is not finite even with the jitter raised "
            f"{max_jitter_raises} times (x{jitter:g}); try fewer inducing points, a different "
            "initialisation or seed, or check the data for constant or duplicate columns"
        ) from None
    return FitResult(
        params=jax.tree_util.tree_map(np.asarray, unravel(jnp.asarray(full(final)))),
        objective_history=history,
        n_iter=n_iter,
        wall_time=time.perf_counter() - start,
        converged=converged,
        message=message,
        jitter_multiplier=jitter,
    )
