"""Cholesky factors and triangular solves of a stack of matrices, one matrix at a time.

The missing-data bounds need one factor per AP (``(p, m, m)`` stacks). Called on a stack,
jaxlib's CPU ``cholesky`` and ``triangular_solve`` (jaxlib 0.10.2, the newest at the time of
writing) split the batch over XLA's intra-op thread pool and wait for the pieces. When two such
calls run at once (independent operations of one compiled program), each can hold a pool thread
while waiting for pieces queued behind the other, and the program never finishes (with the one
intra-op thread that :mod:`wifislam._jax` sets by default, and with XLA's default). Measured on a
2-core machine: a masked DGLVM fit hung with every thread idle within 100 L-BFGS iterations, and
a jitted function with two independent batched Cholesky factors (30 x 50 x 50) hung within 3000
calls. ``jax.lax.map`` runs one unbatched LAPACK call per matrix inside a loop, which uses no
pool, so these functions do that. The arithmetic is the same; only the matrices of one stack are
no longer factored in parallel (which the one default thread does not do anyway).

A triangular solve against one shared factor needs no batch at all: :func:`solve_lower_shared`
stacks the right-hand sides into one matrix (one BLAS-3 call).
"""

from __future__ import annotations

from .._jax import jax, jnp

__all__ = ["cholesky", "solve_lower", "solve_lower_shared"]


def cholesky(A):
    """Lower Cholesky factors of a stack: (k, m, m) -> (k, m, m)."""
    return jax.lax.map(jnp.linalg.cholesky, A)


def solve_lower(L, B):
    """``L_i^-1 B_i`` for lower-triangular ``L`` (k, m, m) and ``B`` (k, m, r) -> (k, m, r)."""
    return jax.lax.map(lambda LB: jax.scipy.linalg.solve_triangular(LB[0], LB[1], lower=True), (L, B))


def solve_lower_shared(L, B):
    """``L^-1 B_i`` for one lower-triangular ``L`` (m, m) and a stack ``B`` (k, m, r) -> (k, m, r)."""
    k, m, r = B.shape
    flat = jnp.transpose(B, (1, 0, 2)).reshape(m, k * r)  # [B_1 ... B_k], (m, k r)
    X = jax.scipy.linalg.solve_triangular(L, flat, lower=True)
    return jnp.transpose(X.reshape(m, k, r), (1, 0, 2))
