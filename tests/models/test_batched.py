"""Stacked Cholesky factors and triangular solves (wifislam.models.batched).

* Each function equals the plain (batched) jax.numpy call it replaces.
* The masked bounds and the masked posterior contain no batched ``cholesky`` or
  ``triangular_solve`` outside a loop body, in value or gradient: jaxlib's CPU kernels for those
  can deadlock when two run at once (see the module docstring). The check reads the traced
  program, so it fails deterministically where the deadlock itself is a race.
"""

import numpy as np
import pytest

from wifislam._jax import jax, jnp
from wifislam.models import batched
from wifislam.models.gp.bound import collapsed_bound, sparse_posterior
from wifislam.models.gp.map_objective import gp_log_marginal


def _spd_stack(rng, k, m):
    A = rng.standard_normal((k, m, m))
    return A @ np.swapaxes(A, 1, 2) + m * np.eye(m)


def test_cholesky_and_solves_equal_the_batched_calls():
    rng = np.random.default_rng(0)
    A = _spd_stack(rng, 4, 6)
    B = rng.standard_normal((4, 6, 3))
    L = batched.cholesky(jnp.asarray(A))
    np.testing.assert_allclose(L, np.linalg.cholesky(A), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(batched.solve_lower(L, B), np.linalg.solve(np.asarray(L), B),
                               rtol=1e-10, atol=1e-12)
    L0 = np.asarray(L[0])
    np.testing.assert_allclose(batched.solve_lower_shared(L0, B),
                               np.stack([np.linalg.solve(L0, b) for b in B]), rtol=1e-10, atol=1e-12)


def _batched_linalg(jaxpr):
    """Names of cholesky / triangular_solve equations with a stacked (ndim > 2) operand at the
    top level of ``jaxpr`` and in its nested calls, but not inside loop bodies (scan, while)."""
    found = []
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name in ("cholesky", "triangular_solve"):
            if any(getattr(v.aval, "ndim", 0) > 2 for v in eqn.invars):
                found.append(name)
        elif name not in ("scan", "while"):
            for value in eqn.params.values():
                for sub in value if isinstance(value, (tuple, list)) else (value,):
                    sub = getattr(sub, "jaxpr", sub)  # a ClosedJaxpr holds its Jaxpr
                    if hasattr(sub, "eqns"):
                        found += _batched_linalg(sub)
    return found


def _problem(seed=1, n=12, p=5, m=4, q=2):
    rng = np.random.default_rng(seed)
    Y = rng.standard_normal((n, p))
    mask = (rng.random((n, p)) > 0.3).astype(float)
    mu, S = rng.standard_normal((n, q)), 0.1 + rng.random((n, q))
    Z = rng.standard_normal((m, q))
    return Y, mask, mu, S, Z


@pytest.mark.parametrize("grad", [False, True])
def test_masked_bounds_have_no_batched_factorisations(grad):
    Y, mask, mu, S, Z = _problem()
    ls = np.ones(2)

    def bound(mu, S, Z):
        return collapsed_bound(Y, mu, S, Z, 1.0, ls, 0.1, 1e-6, mask=mask)

    def exact(X):
        return gp_log_marginal(Y, X, 1.0, ls, 0.1, 1e-6, mask=mask)

    def posterior(mu):
        return jnp.sum(sparse_posterior(Y, mu, S, Z, 1.0, ls, 0.1, 1e-6, mask=mask).Sigma_inv)

    for f, args in ((bound, (mu, S, Z)), (exact, (mu,)), (posterior, (mu,))):
        g = jax.grad(f, argnums=tuple(range(len(args)))) if grad else f
        assert _batched_linalg(jax.make_jaxpr(g)(*args).jaxpr) == []


def test_the_check_sees_a_batched_factorisation():
    A = _spd_stack(np.random.default_rng(2), 3, 4)
    assert _batched_linalg(jax.make_jaxpr(jnp.linalg.cholesky)(A).jaxpr) == ["cholesky"]
    assert _batched_linalg(jax.make_jaxpr(batched.cholesky)(A).jaxpr) == []
