"""Finite-difference gradient check shared by the model tests."""

import numpy as np

from wifislam._jax import jax, jnp


def fd_check(f, x0, rtol=1e-5, h=1e-6):
    """Central differences of scalar f (vector -> float) against jax.grad at x0; returns grad."""
    x0 = np.asarray(x0, float)
    vg = jax.jit(jax.value_and_grad(f))  # one compilation serves values and gradient
    g = np.asarray(vg(jnp.asarray(x0))[1])
    value = lambda x: vg(x)[0]  # noqa: E731
    fd = np.empty_like(x0)
    for k in range(x0.size):
        e = np.zeros_like(x0)
        step = h * max(1.0, abs(x0[k]))
        e[k] = step
        fd[k] = (float(value(jnp.asarray(x0 + e))) - float(value(jnp.asarray(x0 - e)))) / (2 * step)
    scale = max(np.abs(g).max(), 1e-12)
    np.testing.assert_allclose(g, fd, rtol=rtol, atol=rtol * scale)
    return g


def bound_args(x, n, q, m):
    """``(mu, S, Z, variance, lengthscales, noise)`` of a bound from one flat vector ``x``
    (``mu`` and ``S`` (n, q), ``Z`` (m, q), ``variance``, ``lengthscales`` (q,), ``noise``):
    the layout the bound's finite-difference checks perturb."""
    sizes = [n * q, n * q, m * q, 1, q, 1]
    parts, o = [], 0
    for s_ in sizes:
        parts.append(x[o:o + s_])
        o += s_
    return (parts[0].reshape(n, q), parts[1].reshape(n, q), parts[2].reshape(m, q), parts[3][0],
            parts[4], parts[5][0])
