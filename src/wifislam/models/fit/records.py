"""What a fit did and where an unfinished one stands: plain records (numpy only), so that the
models and writers that report on fits need not load the optimiser (:mod:`.lbfgs`, JAX)."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["FitResult", "FitProgress", "relative_change"]


@dataclasses.dataclass
class FitResult:
    """What a fit did.

    Attributes
    ----------
    params : pytree of the final unconstrained parameters (all finite)
    objective_history : objective value (the bound, to maximise) after each iteration
    n_iter : iterations done (over all restarts)
    wall_time : seconds
    converged : True when L-BFGS met its tolerance (not when it hit max_iter or the time budget)
    message : the optimiser's stop reason
    jitter_multiplier : final jitter multiplier (1 unless non-finite evaluations forced a raise)
    noise_release : iteration at which a two-stage fit released the noise variance (None: one
        stage)
    """

    params: dict
    objective_history: list
    n_iter: int
    wall_time: float
    converged: bool
    message: str
    jitter_multiplier: float = 1.0
    noise_release: int | None = None

    def relative_change(self, last: int = 50) -> float:
        """Relative change of the objective over the last ``last`` iterations (see
        :func:`relative_change`)."""
        return relative_change(self.objective_history, last)


def relative_change(history, last: int = 50) -> float:
    """``|f_end - f_(end-last)| / max(|f_end|, 1)``: how much the objective still moved over the
    last ``last`` iterations (NaN with fewer than two values). A fit stopped at its iteration
    limit whose change is ~1e-6 or less was as good as converged; ~1e-3 means more iterations
    would still change the map."""
    h = np.asarray([v for v in history if np.isfinite(v)], dtype=np.float64)
    if h.size < 2:
        return float("nan")
    k = min(int(last), h.size - 1)
    return float(abs(h[-1] - h[-1 - k]) / max(abs(h[-1]), 1.0))


@dataclasses.dataclass
class FitProgress:
    """Where an unfinished fit stands: what a checkpoint holds and what ``resume`` continues.

    params : the unconstrained parameters after the last completed iteration
    objective_history : the objective before the first iteration and after each one since, so
        ``len(objective_history) - 1`` iterations are done
    wall_time : seconds spent so far
    """

    params: dict
    objective_history: list
    wall_time: float = 0.0

    @property
    def n_iter(self) -> int:
        return max(len(self.objective_history) - 1, 0)
