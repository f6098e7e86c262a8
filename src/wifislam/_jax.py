"""JAX set-up shared by the model code: float64 everywhere.

Importing this module turns on ``jax_enable_x64`` before any array is created. Every module that
uses ``jax.numpy`` imports ``jnp`` from here, so the setting cannot be forgotten.
"""

from __future__ import annotations

import os
import sys

# XLA's CPU thread pool: on small problems (the usual WiFi-SLAM sizes) one intra-op thread is
# faster than several, and it keeps fits reproducible and polite on shared machines. Only set
# when the user has not configured XLA and JAX is not yet initialised; WIFISLAM_XLA_THREADS=0
# leaves XLA's default.
if "XLA_FLAGS" not in os.environ and "jax" not in sys.modules and os.environ.get(
    "WIFISLAM_XLA_THREADS", "1"
) != "0":
    os.environ["XLA_FLAGS"] = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


def enable_compilation_cache(path=None) -> None:
    """Keep XLA compilations on disk (default ``<wifislam cache>/jax``), so that a second run of
    the same model sizes starts at once. The CLI turns this on; ``WIFISLAM_JAX_CACHE=0`` stops it."""
    if os.environ.get("WIFISLAM_JAX_CACHE", "1") == "0":
        return
    if path is None:
        from .paths import cache_dir

        path = cache_dir() / "jax"
    try:
        jax.config.update("jax_compilation_cache_dir", str(path))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    except Exception:  # an older JAX without these options: no cache, nothing else changes
        pass

import jax.numpy as jnp  # noqa: E402  (after the config update on purpose)

__all__ = ["jax", "jnp"]
