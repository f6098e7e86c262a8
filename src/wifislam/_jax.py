"""JAX set-up shared by the model code: float64 everywhere.

Importing this module turns on ``jax_enable_x64`` before any array is created. Every module that
uses ``jax.numpy`` imports ``jnp`` from here, so the setting cannot be forgotten.
"""

from __future__ import annotations

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402  (after the config update on purpose)

__all__ = ["jax", "jnp"]
