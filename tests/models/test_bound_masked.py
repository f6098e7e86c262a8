"""The masked collapsed bound for many APs: the faster code computes the same numbers.

* :func:`kernels.psi2_blocked` equals the dense weighted ``psi2``; :func:`bound.mask_blocks` puts
  every scan in one block and every heard AP of a block in its columns.
* The masked bound, dense (traced mask), blocked (:class:`bound.MaskBlocks`, any block size) and
  from a concrete mask, equals the formula before its rewrite (kept below as the reference) and a
  per-AP loop over unmasked bounds, value to 1e-10 and gradients to 1e-8 relative; the gradient
  of the blocked bound against central differences; the masked posterior likewise.
* The blocked bound holds no batched Cholesky or triangular solve outside a loop body (the jaxlib
  CPU deadlock, see :mod:`wifislam.models.batched`), and a few hundred jitted value-and-gradient
  calls finish (a hang fails the test after 60 s instead of blocking the run).
"""

import threading
import time

import numpy as np
import pytest

from wifislam._jax import jax, jnp
from wifislam.models.gp import kernels
from wifislam.models.gp.bound import collapsed_bound, mask_blocks, sparse_posterior
from wifislam.models.constants import LOG2PI
from gradcheck import bound_args, fd_check
from test_batched import _batched_linalg


def _reference_masked_bound(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask):
    """The masked bound as written before its rewrite: the per-AP psi2 as an explicit weighted sum
    of the (n, m, m) per-scan terms, whitened by triangular solves, one Cholesky and one solve per
    AP in a ``jax.lax.map`` loop, plain autodiff."""
    tri = lambda L, B: jax.scipy.linalg.solve_triangular(L, B, lower=True)  # noqa: E731
    m = Z.shape[0]
    Kuu = kernels.rbf_ard(Z, Z, variance, lengthscales) + kuu_jitter * jnp.eye(m)
    L = jnp.linalg.cholesky(Kuu)
    p1 = kernels.psi1(mu, S, Z, variance, lengthscales)
    M = jnp.asarray(mask, float)
    Ym = jnp.where(M > 0, Y, 0.0)
    rows = kernels._psi2_rows(mu, S, Z, variance, lengthscales).reshape(-1, m, m)  # (n, m, m)
    p2 = jnp.einsum("ij,iab->jab", M, rows)  # (p, m, m)
    rhs = tri(L, p1.T @ Ym).T  # (p, m)

    def per_ap(args):
        p2_j, r_j = args
        A = tri(L, tri(L, p2_j).T) / noise
        LB = jnp.linalg.cholesky(jnp.eye(m) + A)
        c = tri(LB, r_j) / noise
        return -jnp.sum(jnp.log(jnp.diag(LB))) + 0.5 * jnp.sum(c**2) + 0.5 * jnp.trace(A)

    n_j = jnp.sum(M, axis=0)
    return jnp.sum(jax.lax.map(per_ap, (p2, rhs))) + jnp.sum(
        -0.5 * n_j * (LOG2PI + jnp.log(noise)) - 0.5 * jnp.sum(Ym**2, axis=0) / noise
        - 0.5 * variance * n_j / noise)


def _walk_case(seed=0, n=60, p=25, m=7, q=2, heard=6):
    """A walk along a line past p APs: each scan hears its ``heard`` nearest APs (locality, so
    blocks of consecutive scans hear only some of the APs)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 10, n)
    aps = np.linspace(-1, 11, p)
    d = np.abs(t[:, None] - aps[None]) + 0.3 * rng.random((n, p))
    mask = np.zeros((n, p))
    np.put_along_axis(mask, np.argsort(d, axis=1)[:, :heard], 1.0, axis=1)
    Y = rng.normal(size=(n, p)) - d / 5
    mu = np.stack([t / 5 - 1, 0.3 * np.sin(t)], 1)[:, :q] + 0.05 * rng.normal(size=(n, q))
    S = 0.05 + 0.1 * rng.random((n, q))
    Z = mu[np.linspace(0, n - 1, m).astype(int)] + 0.1 * rng.normal(size=(m, q))
    return Y, mask, mu, S, Z, 1.3, np.array([0.8, 1.1])[:q], 0.2


def test_mask_blocks_cover_every_scan_once_and_every_heard_ap():
    _, mask, *_ = _walk_case()
    n, p = mask.shape
    B = mask_blocks(mask, block=8, buckets=3)
    scans = np.concatenate([np.asarray(s).ravel() for s in B.scan_blocks])
    assert sorted(scans[scans < n].tolist()) == list(range(n))
    for sb, ab in zip(B.scan_blocks, B.ap_blocks):
        for s, a in zip(np.asarray(sb), np.asarray(ab)):
            heard = np.flatnonzero(mask[s[s < n]].any(axis=0))
            assert set(heard) <= set(a[a < p].tolist())
    # locality: the blocks hear far fewer APs than p
    assert max(np.asarray(a).shape[1] for a in B.ap_blocks) < p / 2


@pytest.mark.parametrize("block,buckets", [(1, 1), (8, 3), (1000, 4)])
def test_psi2_blocked_equals_dense_weighted_psi2(block, buckets):
    _, mask, mu, S, Z, v, ls, _ = _walk_case(1)
    B = mask_blocks(mask, block=block, buckets=buckets)
    dense = kernels.psi2(mu, S, Z, v, ls, weights=mask)
    blocked = kernels.psi2_blocked(mu, S, Z, v, ls, B.mask, B.scan_blocks, B.ap_blocks)
    np.testing.assert_allclose(blocked, dense, rtol=1e-12, atol=1e-14)


def _grads(f, *args):
    return jax.jit(jax.value_and_grad(f, argnums=(0, 1, 2)))(*args)


def test_masked_bound_equals_reference_formula_value_and_gradient():
    Y, mask, mu, S, Z, v, ls, noise = _walk_case(0, n=40, p=16)
    args = (mu, S, Z)
    ref_v, ref_g = _grads(lambda mu, S, Z: _reference_masked_bound(
        Y, mu, S, Z, v, ls, noise, 1e-6, mask), *args)
    variants = {
        "dense (traced mask)": jax.jit(jax.value_and_grad(
            lambda mu, S, Z, M: collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=M),
            argnums=(0, 1, 2)))(*args, jnp.asarray(mask)),
        "blocks 8": jax.jit(jax.value_and_grad(
            lambda mu, S, Z, B: collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=B),
            argnums=(0, 1, 2)))(*args, mask_blocks(mask, block=8)),
        "concrete mask": _grads(lambda mu, S, Z: collapsed_bound(
            Y, mu, S, Z, v, ls, noise, 1e-6, mask=mask), *args),
    }
    for name, (val, g) in variants.items():
        assert float(val) == pytest.approx(float(ref_v), rel=1e-10), name
        for a, b in zip(g, ref_g):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8 * np.abs(b).max(), err_msg=name)


def test_masked_bound_equals_per_ap_loop_of_unmasked_bounds():
    Y, _, mu, S, Z, v, ls, noise = _walk_case(2, n=40, p=10)
    mask = np.zeros(Y.shape)
    for j in range(10):  # AP j heard in scans 3j .. 3j + 11 (one shape: one compilation)
        mask[3 * j:3 * j + 12, j] = 1
    one = jax.jit(lambda y, mu, S: collapsed_bound(y, mu, S, Z, v, ls, noise, 1e-6))
    per_ap = sum(float(one(Y[mask[:, j] > 0, j:j + 1], mu[mask[:, j] > 0], S[mask[:, j] > 0]))
                 for j in range(Y.shape[1]))
    B = mask_blocks(mask, block=6)
    blocked = float(jax.jit(lambda B: collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=B))(B))
    assert blocked == pytest.approx(per_ap, rel=1e-10)


@pytest.mark.parametrize("case", ["walk", "edge"])
def test_blocked_bound_gradient_matches_finite_differences(case):
    """The blocked bound's gradient against central differences: a walk's mask (blocks of 7) and
    the edge-case mask (an AP heard once, a silent scan, an unheard AP; blocks of 4)."""
    if case == "walk":
        Y, mask, mu, S, Z, v, ls, noise = _walk_case(3, n=16, p=10, m=4, heard=4)
        block = 7
    else:
        Y, _, mu, S, Z, v, ls, noise = _walk_case(9, n=14, p=6, m=4)
        mask, block = _edge_mask("edge", *Y.shape, np.random.default_rng(9)), 4
    n, q = mu.shape
    m = Z.shape[0]
    B = mask_blocks(mask, block=block, buckets=2)

    def f(x):
        return collapsed_bound(Y, *bound_args(x, n, q, m), 1e-6, mask=B)

    x0 = np.concatenate([mu.ravel(), S.ravel(), Z.ravel(), [v], ls, [noise]])
    assert np.abs(fd_check(f, x0)).max() > 0


def test_masked_posterior_with_blocks_equals_dense():
    Y, mask, mu, S, Z, v, ls, noise = _walk_case(4, n=30, p=10, m=5, heard=4)
    post = jax.jit(sparse_posterior)
    a = post(Y, mu, S, Z, v, ls, noise, 1e-6, jnp.asarray(mask))
    b = post(Y, mu, S, Z, v, ls, noise, 1e-6, mask_blocks(mask, block=8))
    np.testing.assert_allclose(b.beta, a.beta, rtol=1e-9, atol=1e-9 * np.abs(a.beta).max())
    np.testing.assert_allclose(b.Sigma_inv, a.Sigma_inv, rtol=1e-9,
                               atol=1e-9 * np.abs(a.Sigma_inv).max())


@pytest.mark.parametrize("grad", [False, True])
def test_blocked_bound_has_no_batched_factorisations(grad):
    Y, mask, mu, S, Z, v, ls, noise = _walk_case(5, n=20, p=8, m=4, heard=3)
    B = mask_blocks(mask, block=5)

    def f(mu, S, Z, B):
        return collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=B)

    g = jax.grad(f, argnums=(0, 1, 2)) if grad else f
    assert _batched_linalg(jax.make_jaxpr(g)(mu, S, Z, B).jaxpr) == []


def test_jitted_masked_bound_and_gradient_many_calls_do_not_hang():
    """300 calls of the jitted masked value-and-gradient, the pattern that hung with batched
    factorisations; run in a thread so that a hang fails after 60 s."""
    Y, mask, mu, S, Z, v, ls, noise = _walk_case(6, n=24, p=12, m=5, heard=4)
    B = mask_blocks(mask, block=8, buckets=1)
    vg = jax.jit(jax.value_and_grad(
        lambda mu, S, Z, M: collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=M),
        argnums=(0, 1, 2)))
    rng = np.random.default_rng(0)
    inputs = [(mu + 0.01 * rng.normal(size=mu.shape), S, Z) for _ in range(4)]
    jax.block_until_ready(vg(*inputs[0], B))  # compile outside the timed loop
    done, values = threading.Event(), []

    def work():
        for k in range(300):
            values.append(float(jax.block_until_ready(vg(*inputs[k % 4], B))[0]))
        done.set()

    start = time.perf_counter()
    threading.Thread(target=work, daemon=True).start()
    assert done.wait(60.0), f"hung after {len(values)} of 300 calls"
    assert time.perf_counter() - start < 10.0
    assert np.isfinite(values).all()
    assert values[1] == values[5] and values[2] == values[6]  # same input, same value


def test_masked_psi_blocked_statistics_equal_dense():
    Y, mask, mu, S, Z, v, ls, _ = _walk_case(7)
    B = mask_blocks(mask, block=8, buckets=3)
    upper, t, counts, y2 = kernels.masked_psi_blocked(mu, S, Z, v, ls, B.mask, B.scan_blocks,
                                                      B.ap_blocks, Y=Y)
    m = Z.shape[0]
    np.testing.assert_allclose(kernels._symmetric_from_upper(upper, m),
                               kernels.psi2(mu, S, Z, v, ls, weights=mask), rtol=1e-12, atol=1e-14)
    Ym = np.where(mask > 0, Y, 0.0)
    np.testing.assert_allclose(t, (np.asarray(kernels.psi1(mu, S, Z, v, ls)).T @ Ym).T,
                               rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(counts, mask.sum(0), rtol=0, atol=0)
    np.testing.assert_allclose(y2, (Ym**2).sum(0), rtol=1e-12)
    upper2, none_t, counts2, none_y = kernels.masked_psi_blocked(mu, S, Z, v, ls, B.mask,
                                                                 B.scan_blocks, B.ap_blocks)
    assert none_t is None and none_y is None
    np.testing.assert_array_equal(upper2, upper)
    np.testing.assert_array_equal(counts2, counts)


def _edge_mask(kind, n, p, rng):
    if kind == "all observed":
        return np.ones((n, p))
    mask = (rng.random((n, p)) < 0.4).astype(float)
    mask[:, 0] = 0.0
    mask[5, 0] = 1.0  # AP 0 heard by one scan only
    mask[3] = 0.0  # scan 3 hears nothing
    mask[:, 1] = 0.0  # AP 1 never heard
    return mask


@pytest.mark.parametrize("kind", ["all observed", "one scan, silent scan, unheard AP"])
def test_masked_bound_edge_cases_value_and_gradient(kind):
    Y, _, mu, S, Z, v, ls, noise = _walk_case(8, n=24, p=9, m=5)
    mask = _edge_mask(kind, *Y.shape, np.random.default_rng(8))
    Y = np.where(mask > 0, Y, np.nan)  # missing readings may hold anything
    ref_v, ref_g = _grads(lambda mu, S, Z: _reference_masked_bound(
        np.nan_to_num(Y), mu, S, Z, v, ls, noise, 1e-6, mask), mu, S, Z)
    for block in (1, 5, 100):
        B = mask_blocks(mask, block=block, buckets=2)
        val, g = jax.jit(jax.value_and_grad(
            lambda mu, S, Z, B: collapsed_bound(Y, mu, S, Z, v, ls, noise, 1e-6, mask=B),
            argnums=(0, 1, 2)))(mu, S, Z, B)
        assert float(val) == pytest.approx(float(ref_v), rel=1e-10), block
        for a, b in zip(g, ref_g):
            np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-8 * np.abs(b).max())
    if kind == "all observed":
        unmasked = collapsed_bound(np.nan_to_num(Y), mu, S, Z, v, ls, noise, 1e-6)
        assert float(ref_v) == pytest.approx(float(unmasked), rel=1e-10)




def test_mask_for_fit_uses_blocks_only_where_they_pay(monkeypatch):
    """A fit's mask: dense for few scans or where every block hears (nearly) every AP; blocks for
    many scans that each hear a few of many APs; the bound is the same either way."""
    import numpy as np

    from wifislam.models.gp import bound

    rng = np.random.default_rng(0)
    n, p = 400, 60
    local = np.zeros((n, p))
    for i in range(n):  # a walk: each scan hears the 6 APs around its place
        local[i, (i * p // n + np.arange(6)) % p] = 1.0
    assert not isinstance(bound.mask_for_fit(local), bound.MaskBlocks)  # n < BLOCKS_MIN_SCANS
    monkeypatch.setattr(bound, "BLOCKS_MIN_SCANS", 100)
    blocks = bound.mask_for_fit(local)
    assert isinstance(blocks, bound.MaskBlocks)
    assert not isinstance(bound.mask_for_fit((rng.random((n, p)) < 0.9).astype(float)),
                          bound.MaskBlocks)  # every block hears every AP
    Y, mu = rng.standard_normal((n, p)), rng.standard_normal((n, 2))
    S, Z = 0.1 + rng.random((n, 2)), rng.standard_normal((8, 2))
    args = (Y, mu, S, Z, 1.1, np.array([0.9, 1.2]), 0.3, 1e-6)
    assert float(bound.collapsed_bound(*args, blocks)) == pytest.approx(
        float(bound.collapsed_bound(*args, bound.jnp.asarray(local))), rel=1e-10)
