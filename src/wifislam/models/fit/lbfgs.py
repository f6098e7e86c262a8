"""Fitting: L-BFGS (scipy's L-BFGS-B) on a jitted value-and-gradient, with jitter recovery.

:func:`minimize` runs the optimiser on a pytree of unconstrained parameters and returns a
:class:`FitResult`. The objective is ``loss(params, jitter) -> scalar`` to *minimise*; ``jitter``
is a multiplier for every jitter of the model (Kuu, R). When an evaluation is not finite
(typically a failed Cholesky, which JAX reports as NaN), the run restarts from the last finite
point with the jitter multiplied by 10, at most ``max_jitter_raises`` times; after that a
:class:`~wifislam.errors.FitError` says so. A returned result therefore never holds NaN
parameters.

:func:`fit_in_stages` is the schedule of the GP models' fits on a :class:`..gp.Objective`: a first
stage with the noise variance held at its initial value, then the rest with it free.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
import scipy.optimize
from threadpoolctl import threadpool_limits
from jax.flatten_util import ravel_pytree

from ..._jax import jax, jnp
from ...errors import FitError
from ..gp.objective import Objective, negative_objective
from ._malloc import keep_freed_memory
from .records import FitProgress, FitResult, relative_change

__all__ = ["FitResult", "FitProgress", "minimize", "fit_in_stages", "relative_change"]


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
    space = _FreeParameters(np.asarray(flat_all, dtype=np.float64), params0, fixed)

    def value_and_grad(x, jitter):
        """Loss and gradient at the free parameters ``x``; :class:`_NonFinite` if not finite."""
        v, g = vg_flat(space.full(x), jitter, *args)  # numpy in: jit converts it on its fast path
        v, g = float(v), np.asarray(space.free_part(g), dtype=np.float64)
        if not (np.isfinite(v) and np.isfinite(g).all()):
            raise _NonFinite
        return v, g

    run = _Run(value_and_grad, space, unravel, max_iter=max_iter, time_budget=time_budget,
               tol=tol, gtol=gtol, scale=scale, callback=callback, should_stop=should_stop,
               on_good_params=on_good_params)
    run.run(max_jitter_raises)
    return run.result(max_jitter_raises)


class _FreeParameters:
    """The part of the flat parameter vector that L-BFGS sees: all of it, or the entries that
    :func:`minimize`'s ``fixed`` does not hold at their initial values."""

    def __init__(self, flat_all: np.ndarray, params0, fixed):
        self.flat_all = flat_all
        self.free = (np.ones(flat_all.size, dtype=bool) if fixed is None else
                     ~np.asarray(ravel_pytree(jax.tree_util.tree_map(
                         lambda a: jnp.asarray(a, dtype=jnp.float64), fixed))[0], dtype=bool))
        tree = jax.tree_util.tree_structure
        if fixed is not None and (tree(fixed) != tree(params0) or self.free.size != flat_all.size):
            raise ValueError("fixed must have the structure and shapes of params0")
        self.everything = bool(self.free.all())
        self.x0 = np.asarray(flat_all[self.free], dtype=np.float64)

    def full(self, x: np.ndarray) -> np.ndarray:
        """The whole flat parameter vector from the free part ``x``."""
        if self.everything:
            return x
        out = self.flat_all.copy()
        out[self.free] = x
        return out

    def free_part(self, g):
        """The free entries of a whole flat vector (a gradient)."""
        return g if self.everything else np.asarray(g)[self.free]


class _Run:
    """One :func:`minimize` call: scipy's L-BFGS-B from the last finite iterate, again with the
    jitter raised tenfold after a non-finite evaluation; the iterate, history and iteration count
    carry over between the attempts."""

    def __init__(self, fun, space: _FreeParameters, unravel, *, max_iter, time_budget, tol, gtol,
                 scale, callback, should_stop, on_good_params):
        self.fun, self.space, self.unravel = fun, space, unravel
        self.max_iter, self.time_budget, self.tol, self.gtol = max_iter, time_budget, tol, gtol
        self.scale, self.callback, self.should_stop = scale, callback, should_stop
        self.on_good_params = on_good_params
        self.start = time.perf_counter()
        self.history: list[float] = []
        self.x = space.x0  # the last finite iterate
        self.jitter = 1.0
        self.n_iter = 0
        self.message = ""
        self.converged = False

    def _over_budget(self) -> bool:
        return self.time_budget is not None and time.perf_counter() - self.start > self.time_budget

    def _on_iteration(self, intermediate_result):  # scipy passes an OptimizeResult to this name
        """scipy's callback: record the iterate; StopIteration ends the run (budget, stop)."""
        self.n_iter += 1
        x = np.array(intermediate_result.x, dtype=np.float64)
        self.x = x
        obj = -float(intermediate_result.fun) * self.scale
        self.history.append(obj)
        if self.on_good_params is not None:  # first: a callback may end the fit (Ctrl-C)
            self.on_good_params(self.unravel(jnp.asarray(self.space.full(x))), list(self.history))
        if self.callback is not None:
            self.callback(self.n_iter, obj)
        if self._over_budget() or (self.should_stop is not None and self.should_stop()):
            raise StopIteration

    def _lbfgs(self, x0, iterations: int):
        with threadpool_limits(1, "blas"):  # multi-threaded BLAS on tiny L-BFGS vectors is slow
            return scipy.optimize.minimize(
                self.fun, x0, args=(self.jitter,), jac=True, method="L-BFGS-B",
                callback=self._on_iteration,
                options={"maxiter": iterations, "ftol": self.tol, "gtol": self.gtol, "maxcor": 20},
            )

    def run(self, max_jitter_raises: int) -> None:
        """Up to ``max_jitter_raises + 1`` attempts, each at ten times the last one's jitter."""
        for attempt in range(max_jitter_raises + 1):
            x0 = self.x
            try:
                v0, _ = self.fun(x0, self.jitter)
            except _NonFinite:
                if attempt == max_jitter_raises:
                    break
                self.jitter *= 10.0
                continue
            if not self.history:
                self.history.append(-v0 * self.scale)
            remaining = self.max_iter - self.n_iter
            if remaining <= 0:
                self.message = "maximum number of iterations reached"
                break
            try:
                res = self._lbfgs(x0, remaining)
            except _NonFinite:
                if attempt == max_jitter_raises:
                    # no raise left: keep the last finite iterate (finite at this jitter)
                    self.message = (f"non-finite evaluation at jitter x{self.jitter:g}; stopped "
                                    "at the last finite point")
                    break
                self.jitter *= 10.0
                self.message = f"non-finite evaluation; jitter raised to x{self.jitter:g}"
                continue
            if res.success and np.isfinite(res.fun):
                self.x = np.asarray(res.x, dtype=np.float64)
            self.message = str(res.message)
            self.converged = (bool(res.success) and self.n_iter < self.max_iter
                              and "STOP" not in self.message.upper())
            if self._over_budget():
                self.message = "time budget reached"
                self.converged = False
            break

    def result(self, max_jitter_raises: int) -> FitResult:
        """The :class:`FitResult` at the last finite iterate; :class:`FitError` if there is none."""
        final = self.x
        if not np.isfinite(final).all():
            raise FitError("fit produced non-finite parameters")
        try:
            self.fun(final, self.jitter)
        except _NonFinite:
            raise FitError(
                "the objective is not finite even with the jitter raised "
                f"{max_jitter_raises} times (x{self.jitter:g}); try fewer inducing points, a "
                "different initialisation or seed, or check the data for constant or duplicate "
                "columns"
            ) from None
        return FitResult(
            params=jax.tree_util.tree_map(np.asarray,
                                          self.unravel(jnp.asarray(self.space.full(final)))),
            objective_history=self.history,
            n_iter=self.n_iter,
            wall_time=time.perf_counter() - self.start,
            converged=self.converged,
            message=self.message,
            jitter_multiplier=self.jitter,
        )


def _stage_checkpoint(checkpoint, history: list, time_before: float, t0: float):
    """The ``on_good_params`` of one stage of :func:`fit_in_stages`: a :class:`FitProgress` with the
    stage's history joined to the earlier stages' (``history``, as it stands when the stage
    starts), or None without a ``checkpoint``."""
    if checkpoint is None:
        return None
    prefix = list(history)

    def on_good(params, stage_history):
        full = prefix + stage_history[1:] if prefix else list(stage_history)
        checkpoint(FitProgress({k: np.asarray(v) for k, v in params.items()}, full,
                               time_before + time.perf_counter() - t0))
    return on_good


def fit_in_stages(
    objective: Objective,
    data: dict,
    params0: dict,
    *,
    scale: float,
    max_iter: int,
    warm_iters: int,
    K_bc=None,
    time_budget: float | None = None,
    tol: float = 1e-9,
    fixed: Callable[[dict], dict | None] | None = None,
    callback: Callable[[int, float], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    checkpoint: Callable[[FitProgress], None] | None = None,
    resume: FitProgress | None = None,
) -> FitResult:
    """Maximise ``objective`` by :func:`minimize` in two stages: ``warm_iters`` iterations with
    the noise variance held at its initial value (as the vargplvm demos do: the latent points
    organise before the noise can explain the data away), then the rest with it free, up to
    ``max_iter`` iterations in all.

    objective, data : the :class:`..gp.Objective` and the arrays its terms read; the loss is
        :func:`..gp.objective.negative_objective` at ``scale`` (n p) and back-constraint kernel
        ``K_bc`` (n, n) or None
    params0 : the unconstrained starting parameters (ignored with ``resume``: its parameters,
        without the stochastic solver's ``svi/...`` entries, are the start)
    warm_iters : iterations of the first stage (0: one stage, the noise free)
    time_budget : seconds for both stages; the second does not start when it is spent
    fixed : None, or ``fixed(params) -> pytree or None``: :func:`minimize`'s ``fixed`` for a
        stage that starts at ``params``
    callback : ``callback(iteration, objective)`` after every iteration; the iterations are
        counted from 1 in each stage
    checkpoint : gets a :class:`FitProgress` after every iteration (one continuous history)
    resume : a :class:`FitProgress` of an interrupted fit: it finishes the stage it was in and
        goes on to ``max_iter`` iterations in all

    Returns a :class:`FitResult` with the history of both stages (and of ``resume``), the
    larger jitter multiplier of the two and ``noise_release`` (the iteration at which the noise
    was freed, None with one stage).
    """
    t0 = time.perf_counter()
    done_before = resume.n_iter if resume is not None else 0
    time_before = float(resume.wall_time) if resume is not None else 0.0
    history = list(resume.objective_history) if resume is not None else []
    if resume is not None:  # (an SVI checkpoint also holds its optimiser's state)
        params0 = {k: v for k, v in resume.params.items() if not k.startswith("svi/")}
    params0 = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params0.items()}

    def stage(params0, fix_noise, iters, time_left):
        args = (objective, data, jnp.asarray(scale), jnp.asarray(bool(fix_noise)), K_bc)
        res = minimize(negative_objective, params0, args=args, max_iter=iters,
                       time_budget=time_left, tol=tol, callback=callback,
                       should_stop=should_stop, scale=scale,
                       fixed=None if fixed is None else fixed(params0),
                       on_good_params=_stage_checkpoint(checkpoint, history, time_before, t0))
        history[:] = history + res.objective_history[1:] if history else res.objective_history
        return res

    warm_left = max(int(warm_iters) - done_before, 0)
    total_left = int(max_iter) - done_before
    last, stopped_early = None, False
    if warm_left > 0 and total_left > 0:
        last = stage(params0, True, min(warm_left, total_left), time_budget)
        params0 = {k: jnp.asarray(v) for k, v in last.params.items()}
        # the stage stopped before its own limit: budget, should_stop or convergence
        stopped_early = last.n_iter < min(warm_left, total_left) and not last.converged
    left = None if time_budget is None else max(time_budget - (time.perf_counter() - t0), 0.0)
    remaining = total_left - (last.n_iter if last is not None else 0)
    jitter_mult = last.jitter_multiplier if last is not None else 1.0
    if remaining > 0 and not stopped_early and (left is None or left > 0):
        last2 = stage(params0, False, remaining, left)
        jitter_mult = max(jitter_mult, last2.jitter_multiplier)
        last = last2
    elif last is not None and remaining > 0 and (stopped_early or (left is not None and left <= 0)):
        last = dataclasses.replace(last, converged=False, message=(
            "time budget reached" if left is not None and left <= 0 else last.message))
    if last is None:  # resumed at or beyond max_iter: nothing left to do
        last = FitResult(params=resume.params, objective_history=history, n_iter=0,
                         wall_time=0.0, converged=False,
                         message="maximum number of iterations reached")
    n_done = len(history) - 1
    return FitResult(
        params=last.params, objective_history=history, n_iter=n_done,
        wall_time=time_before + time.perf_counter() - t0, converged=last.converged,
        message=last.message, jitter_multiplier=jitter_mult,
        noise_release=int(warm_iters) if 0 < int(warm_iters) < n_done else None,
    )
