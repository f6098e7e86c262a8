"""Positive transforms for unconstrained optimisation: ``softplus`` and its inverse."""

from __future__ import annotations

import numpy as np

from .._jax import jax

__all__ = ["positive", "inverse_positive"]


def positive(raw, floor: float = 0.0):
    """softplus(raw) + floor: maps R to (floor, inf) smoothly (GPy's 'Logexp')."""
    return jax.nn.softplus(raw) + floor


def inverse_positive(value, floor: float = 0.0):
    """Inverse of :func:`positive` (numpy, for initial values)."""
    v = np.asarray(value, float) - floor
    if np.any(v <= 0):
        raise ValueError("inverse_positive needs values above the floor")
    return np.where(v > 30, v, np.log(np.expm1(np.minimum(v, 30))))
