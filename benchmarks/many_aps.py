"""Many APs: the masked collapsed bound against the unmasked one, before and after.

A simulated mall-like floor: ``p`` APs (default 2,000) spread over 200 m x 100 m, one walk of ``n``
scans (default 5,000, 1 m apart, bouncing off the walls), log-distance path loss with a spatially
smooth shadowing field per AP plus 2 dB of per-scan noise; each scan hears its ``--heard``
strongest APs (default 200) above -95 dBm. ``q = 2``; the latent means are the scaled true
positions, ``m`` inducing points at random scans. All arrays are arguments of the jitted
functions (closing over them lets XLA constant-fold the products at compile time).

Timed, for each m in ``--m`` (default 50 and 100): value, and value + gradient (w.r.t. mu, S, Z),
of

* ``unmasked``: :func:`wifislam.models.gp.bound.collapsed_bound` without a mask (dense Y, same n, p);
* ``masked, before``: the implementation before the masked bound's rewrite (kept below as :func:`_old_masked_bound`:
  the dense per-AP psi2 ``M^T psi2_rows``, ``jax.lax.map`` Choleskies and solves, differentiated
  by JAX through the loops);
* ``masked, dense``: the current code with a traced mask array (no block structure: the dense
  psi2, the hand-written per-AP log-det gradient);
* ``masked, blocks``: the current code with :func:`wifislam.models.gp.bound.mask_blocks` (blocks of
  consecutive scans, each touching only the APs it heard; the block loop also accumulates
  psi1^T Y, the counts and ||y_j||^2 per AP, so no (n, p) product is dense);
* with ``--breakdown``, its two halves: ``blocks: loop`` (:func:`wifislam.models.gp.kernels.
  masked_psi_blocked`) and ``blocks: per-AP`` (whitening by L, the per-AP Cholesky loop, traces;
  from the loop's outputs).

Measured (2 cores shared with other jobs, load average 2-4 during the runs, so
+-30 %; ``--m 50 --breakdown`` and ``--m 100 --breakdown --skip before,dense``)::

    n     p     m    variant          value (s)  value+grad (s)  ratio to unmasked (value / v+g)
    5000  2000  50   unmasked         0.099      0.150           1.00 / 1.00
    5000  2000  50   masked, before   1.345      2.548           13.56 / 17.00
    5000  2000  50   masked, dense    1.228      2.013           12.39 / 13.43
    5000  2000  50   masked, blocks   0.623      1.235           6.28 / 8.24
    5000  2000  50   blocks: loop     0.476      0.826           4.80 / 5.51
    5000  2000  50   blocks: per-AP   0.144      0.354           1.45 / 2.36
    5000  2000  100  unmasked         0.143      0.201           1.00 / 1.00
    5000  2000  100  masked, blocks   1.589      3.649           11.10 / 18.17
    5000  2000  100  blocks: loop     1.217      2.046           8.51 / 10.18
    5000  2000  100  blocks: per-AP   0.420      1.377           2.94 / 6.85

(blocks of 32 scans, 4 buckets 40x522 .. 39x618 blocks x APs; blocks vs before: value 5.9e-12,
gradients 8.7e-9 relative at m = 50, cond(Kuu) ~ 2e7.) Side by side with the code before this change
(commit c895cf5: psi1^T Y as a dense product, per-AP traces), round-robin in one process at m = 50
(load 2.8): unmasked 0.142 / 0.191 s, before 0.731 / 1.332 s (5.15 / 6.97), now 0.663 / 1.273 s
(4.67 / 6.66): ~5-10 % faster, within the noise of this machine. The target (masked within 3x of unmasked) is not
reached. Why, by operation counts: the unmasked bound is one (m, n) by (n, p) product, n m p
multiply-adds (5e8 at m = 50); the exact masked psi2 needs m (m + 1) / 2 per observed (scan, AP)
pair, nnz m^2 / 2 = 1.3e9 at m = 50 (2.5x) and 5e9 at m = 100 (5x), before any padding; blocks
of 32 scans are 36 % dense (so 2.8x that), and smaller blocks, denser, were slower (smaller
products, one accumulator update per block; see :func:`wifislam.models.gp.bound.mask_blocks`). The
per-AP part is p (2 m^3 + m^3 / 3) forward (whitening, Cholesky), about n m p itself at m = 50
and 4 n m p at m = 100, and roughly twice that backward. Factoring Kuu + psi2_j / sigma2 without
whitening would halve it but was measured 1e-9 relative off (not exact enough).

Median of ``--repeats`` (default 5) calls after a compiling call; the variants run round-robin
(one call of each in turn) so that a load change hits all alike. The machine these numbers come
from is shared (2 cores, other jobs running): the medians are noisy. Also checked: the value of
every masked variant against ``before`` (relative difference) and the gradients.

Run from the repository root::

    /work/venv/bin/python benchmarks/many_aps.py                    # ~5-10 min on 2 shared cores
    /work/venv/bin/python benchmarks/many_aps.py --m 50 --repeats 5 --out many_aps.md --json many_aps.json
    /work/venv/bin/python benchmarks/many_aps.py --quick            # n = 1000, p = 400: ~1 min
    /work/venv/bin/python benchmarks/many_aps.py --m 100 --breakdown --skip before,dense

AP pruning (``--pruning``): the choice of ``min_ap_scans`` (APs heard in fewer training scans are
dropped before fitting) on simulated floors with many rarely heard APs, never on test data: a 3 x 3
grid of corridors (60 m x 60 m, 600 APs, each scan keeps its 40 strongest readings, one lap at
1 m/s), seeds 0 and 1; the CLI's default DGLVM (``make_model("dglvm", "recommended")``) with
``--pruning-iters`` iterations (default 150) for each k in ``--pruning-k`` (default 1,3,5,10,20); the
training map's ATE (kernel metric, ``training_ate``), the APs dropped and the fit time::

    /work/venv/bin/python benchmarks/many_aps.py --pruning          # ~10 min on 2 shared cores
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from wifislam._jax import jax, jnp  # noqa: E402
from wifislam.models.gp import bound as _bound, kernels  # noqa: E402
from wifislam.models.gp.bound import collapsed_bound, mask_blocks  # noqa: E402
from wifislam.models.constants import LOG2PI  # noqa: E402


# ------------------------------------------------------------------ the data
def mall_floor(n, p, heard=200, m=50, q=2, seed=0):
    """(Y, mask, mu, S, Z) of a simulated mall-like floor (see the module docstring)."""
    rng = np.random.default_rng(seed)
    W, H = 200.0, 100.0
    aps = rng.uniform([0, 0], [W, H], size=(p, 2))
    pos = np.empty((n, 2))
    x, h = np.array([W / 2, H / 2]), 0.0
    for i in range(n):
        h += rng.normal(0, 0.3)
        x = x + np.array([np.cos(h), np.sin(h)])
        if not 0 < x[0] < W:
            h, x[0] = np.pi - h, np.clip(x[0], 0, W)
        if not 0 < x[1] < H:
            h, x[1] = -h, np.clip(x[1], 0, H)
        pos[i] = x
    d = np.linalg.norm(pos[:, None] - aps[None], axis=2)
    F = 8  # shadowing: random Fourier features, ~8 m correlation, 5 dB
    wf = rng.normal(0, 1 / 8.0, size=(p, F, 2))
    bf = rng.uniform(0, 2 * np.pi, size=(p, F))
    shadow = np.zeros((n, p))
    for f in range(F):
        shadow += np.cos(pos @ wf[:, f].T + bf[:, f])
    shadow *= 5.0 * np.sqrt(2.0 / F)
    rssi = -35 - 25 * np.log10(np.maximum(d, 1)) + shadow + rng.normal(0, 2, size=d.shape)
    mask = np.zeros((n, p), bool)
    np.put_along_axis(mask, np.argsort(-rssi, axis=1)[:, :heard], True, axis=1)
    mask &= rssi > -95
    Y = np.where(mask, (rssi + 85) / 15, 0.0)
    mu = (pos - pos.mean(0)) / pos.std(0)
    if q > 2:
        mu = np.concatenate([mu, rng.normal(0, 0.1, (n, q - 2))], 1)
    mu = mu[:, :q]
    S = 0.05 + 0.05 * rng.random((n, q))
    Z = mu[rng.choice(n, m, replace=False)] + 0.01 * rng.standard_normal((m, q))
    return Y, mask.astype(np.float64), mu, S, Z


# ------------------------------------------------------------------ the old implementation
def _old_psi2(mu, S, Z, variance, lengthscales, weights):
    """kernels.psi2 with weights as before the masked bound's rewrite (chunked dense product, scatter to (k, m, m))."""
    n, m = mu.shape[0], Z.shape[0]
    iu, ju = np.triu_indices(m)
    P = iu.size
    n_chunks = max(1, -(-n * P // kernels.PSI2_CHUNK_ELEMENTS))
    chunk = -(-n // n_chunks)
    if chunk >= n:
        upper = weights.T @ kernels._psi2_rows_upper(mu, S, Z, variance, lengthscales, iu, ju)
    else:
        n_chunks = -(-n // chunk)
        pad = n_chunks * chunk - n
        mu_p = jnp.pad(mu, ((0, pad), (0, 0))).reshape(n_chunks, chunk, -1)
        S_p = jnp.pad(S, ((0, pad), (0, 0)), constant_values=1.0).reshape(n_chunks, chunk, -1)
        W_p = jnp.pad(weights, ((0, pad), (0, 0))).reshape(n_chunks, chunk, -1)

        def body(acc, xs):
            mu_c, S_c, W_c = xs
            rows = kernels._psi2_rows_upper(mu_c, S_c, Z, variance, lengthscales, iu, ju)
            return acc + W_c.T @ rows, None

        upper, _ = jax.lax.scan(jax.checkpoint(body), jnp.zeros((weights.shape[1], P), mu.dtype),
                                (mu_p, S_p, W_p))
    out = jnp.zeros((upper.shape[0], m, m), mu.dtype).at[:, iu, ju].set(upper)
    return out + jnp.swapaxes(out, 1, 2) - out * jnp.eye(m, dtype=mu.dtype)[None]


def _old_masked_bound(Y, mu, S, Z, variance, lengthscales, noise, kuu_jitter, mask):
    """The masked collapsed bound as it was before the masked bound's rewrite (commit 45cee9b)."""
    tri = lambda L, B: jax.scipy.linalg.solve_triangular(L, B, lower=True)  # noqa: E731
    m = Z.shape[0]
    Kuu = kernels.rbf_ard(Z, Z, variance, lengthscales) + kuu_jitter * jnp.eye(m, dtype=Z.dtype)
    L = jnp.linalg.cholesky(Kuu)
    p1 = kernels.psi1(mu, S, Z, variance, lengthscales)
    eye = jnp.eye(m, dtype=Y.dtype)
    M = mask.astype(Y.dtype)
    Ym = jnp.where(M > 0, Y, 0.0)
    n_j = jnp.sum(M, axis=0)
    p0 = variance * jnp.sum(M, axis=0)
    p2 = _old_psi2(mu, S, Z, variance, lengthscales, M)

    def shared(P):  # L^-1 P_k for a stack
        k, mm, r = P.shape
        X = tri(L, jnp.transpose(P, (1, 0, 2)).reshape(mm, k * r))
        return jnp.transpose(X.reshape(mm, k, r), (1, 0, 2))

    A = shared(jnp.swapaxes(shared(p2), 1, 2)) / noise
    LB = jax.lax.map(jnp.linalg.cholesky, eye[None] + A)
    rhs = tri(L, p1.T @ Ym).T[:, :, None]
    c = jax.lax.map(lambda a: tri(a[0], a[1]), (LB, rhs))[..., 0] / noise
    logdet_B = 2.0 * jnp.sum(jnp.log(jnp.diagonal(LB, axis1=1, axis2=2)), axis=1)
    per_ap = (-0.5 * n_j * (LOG2PI + jnp.log(noise)) - 0.5 * logdet_B
              - 0.5 * jnp.sum(Ym**2, axis=0) / noise + 0.5 * jnp.sum(c**2, axis=1)
              - 0.5 * p0 / noise + 0.5 * jnp.trace(A, axis1=1, axis2=2))
    return jnp.sum(per_ap)


# ------------------------------------------------------------------ timing
HYPER = (1.0, np.ones(2), 0.1, 1e-6)  # variance, (q,) length scales, noise, Kuu jitter


def _variants(q):
    ls = jnp.ones(q)
    v, _, noise, jit_ = HYPER

    def unmasked(Y, M, mu, S, Z):
        return collapsed_bound(Y, mu, S, Z, v, ls, noise, jit_)

    def before(Y, M, mu, S, Z):
        return _old_masked_bound(Y, mu, S, Z, v, ls, noise, jit_, M)

    def dense(Y, M, mu, S, Z):
        return collapsed_bound(Y, mu, S, Z, v, ls, noise, jit_, mask=M)

    def blocks(Y, B, mu, S, Z):
        return collapsed_bound(Y, mu, S, Z, v, ls, noise, jit_, mask=B)

    return {"unmasked": unmasked, "masked, before": before, "masked, dense": dense,
            "masked, blocks": blocks}


def _parts(q, m):
    """The two halves of the blocked masked bound, for the cost breakdown: the block loop
    (:func:`kernels.masked_psi_blocked`: psi2 upper triangles, psi1^T Y, counts, ||y||^2 per AP)
    and the per-AP part (whitening, the lax.map Cholesky loop, traces) from its outputs."""
    ls = jnp.ones(q)
    v, _, noise, jit_ = HYPER
    eye = jnp.eye(m)

    def loop(Y, B, mu, S, Z):
        upper, t, cnt, y2 = kernels.masked_psi_blocked(mu, S, Z, v, ls, B.mask, B.scan_blocks,
                                                       B.ap_blocks, Y=Y)
        return jnp.sum(upper**2) + jnp.sum(t**2)  # a scalar that uses every output

    def per_ap(upper, t, Z):
        L = _bound._chol_kuu(Z, v, ls, jit_)
        A = _bound._batched_whiten_sym(L, kernels._symmetric_from_upper(upper, m)) / noise
        ld, quad = _bound._logdet_quad(eye[None] + A, _bound._tri(L, t.T).T)
        return jnp.sum(ld) + jnp.sum(quad) + jnp.trace(jnp.sum(A, axis=0))

    return loop, per_ap


def run_size(n, p, m, heard, repeats, skip, log, breakdown=False):
    q = 2
    Y, M, mu, S, Z = mall_floor(n, p, heard, m, q)
    t0 = time.perf_counter()
    B = mask_blocks(M)
    t_blocks = time.perf_counter() - t0
    Ks = [int(a.shape[1]) for a in B.ap_blocks]
    nb = [int(a.shape[0]) for a in B.ap_blocks]
    log(f"n={n} p={p} m={m}: {M.sum(1).mean():.0f} heard per scan; blocks of "
        f"{B.scan_blocks[0].shape[1]} scans, buckets (blocks x APs) "
        f"{', '.join(f'{b}x{k}' for b, k in zip(nb, Ks))}; mask_blocks {t_blocks:.2f} s")
    Yd = jnp.asarray(Y)  # the unmasked bound reads every entry (0 where not heard)
    args = {"unmasked": (Yd, jnp.asarray(M)), "masked, before": (jnp.asarray(Y), jnp.asarray(M)),
            "masked, dense": (jnp.asarray(Y), jnp.asarray(M)), "masked, blocks": (jnp.asarray(Y), B)}
    lat = tuple(jnp.asarray(a) for a in (mu, S, Z))
    fns = {k: f for k, f in _variants(q).items() if k not in skip}
    if breakdown:
        loop, per_ap = _parts(q, m)
        upper, t, _, _ = jax.jit(lambda Y, B, mu, S, Z: kernels.masked_psi_blocked(
            mu, S, Z, HYPER[0], jnp.ones(q), B.mask, B.scan_blocks, B.ap_blocks, Y=Y))(
            jnp.asarray(Y), B, *(jnp.asarray(a) for a in (mu, S, Z)))
        fns["blocks: loop"] = loop
        fns["blocks: per-AP"] = lambda upper, t, mu, S, Z: per_ap(upper, t, Z)
        args["blocks: loop"] = (jnp.asarray(Y), B)
        args["blocks: per-AP"] = (upper, t)
    compiled, values, grads, compile_s = {}, {}, {}, {}
    for name, f in fns.items():
        for mode in ("value", "value+grad"):
            g = jax.jit(f) if mode == "value" else jax.jit(jax.value_and_grad(f, argnums=(2, 3, 4)))
            t0 = time.perf_counter()
            out = jax.block_until_ready(g(*args[name], *lat))
            compile_s[(name, mode)] = time.perf_counter() - t0
            compiled[(name, mode)] = g
            if mode == "value+grad" and not name.startswith("blocks:"):
                values[name] = float(out[0])
                grads[name] = [np.asarray(x) for x in out[1]]
        log(f"  compiled {name} ({compile_s[(name, 'value')]:.1f} + "
            f"{compile_s[(name, 'value+grad')]:.1f} s)")
    times = {k: [] for k in compiled}
    for r in range(repeats):
        for key, g in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(g(*args[key[0]], *lat))
            times[key].append(time.perf_counter() - t0)
        log(f"  round {r + 1}/{repeats} done")
    med = {k: float(np.median(v)) for k, v in times.items()}
    ref = "masked, before" if "masked, before" in values else "masked, dense"
    checks = {}
    for name in values:
        if name == "unmasked" or name == ref or ref not in values:
            continue
        rel_v = abs(values[name] - values[ref]) / abs(values[ref])
        rel_g = max(float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))
                    for a, b in zip(grads[name], grads[ref]))
        checks[name] = {"value_rel_diff": rel_v, "grad_rel_diff": rel_g}
    return {"n": n, "p": p, "m": m, "q": q, "heard_per_scan": float(M.sum(1).mean()),
            "blocks": {"scans_per_block": int(B.scan_blocks[0].shape[1]), "buckets": list(zip(nb, Ks)),
                       "build_s": t_blocks},
            "median_s": {f"{a} | {b}": v for (a, b), v in med.items()},
            "times_s": {f"{a} | {b}": v for (a, b), v in times.items()},
            "compile_s": {f"{a} | {b}": v for (a, b), v in compile_s.items()},
            "checks_against": ref, "checks": checks}


def table(results):
    lines = ["| n | p | m | variant | value (s) | value+grad (s) | ratio to unmasked (value / v+g) |",
             "|---|---|---|---|---|---|---|"]
    for r in results:
        med = r["median_s"]
        u_v, u_g = med.get("unmasked | value"), med.get("unmasked | value+grad")
        for name in ("unmasked", "masked, before", "masked, dense", "masked, blocks", "blocks: loop",
                     "blocks: per-AP"):
            if f"{name} | value" not in med:
                continue
            v, g = med[f"{name} | value"], med[f"{name} | value+grad"]
            ratio = (f"{v / u_v:.2f} / {g / u_g:.2f}" if u_v else "")
            lines.append(f"| {r['n']} | {r['p']} | {r['m']} | {name} | {v:.3f} | {g:.3f} | {ratio} |")
    out = "\n".join(lines)
    notes = []
    for r in results:
        for name, c in r["checks"].items():
            notes.append(f"- n={r['n']} m={r['m']}: {name} vs {r['checks_against']}: value rel. diff "
                         f"{c['value_rel_diff']:.1e}, gradient max rel. diff {c['grad_rel_diff']:.1e}")
        notes.append(f"- n={r['n']} m={r['m']}: blocks of {r['blocks']['scans_per_block']} scans, "
                     f"buckets (blocks x APs) {r['blocks']['buckets']}, built in "
                     f"{r['blocks']['build_s']:.2f} s")
    return out + "\n\n" + "\n".join(notes)


def pruning(ks, iters, seeds, log):
    """Rows (seed, k, APs, dropped, ATE, fit s) of the min_ap_scans experiment (module docstring)."""
    import warnings

    from wifislam.data.simulator import make_floor, simulate
    from wifislam.models.registry import make_model
    from wifislam.evaluation.scoring import training_ate

    rows = []
    for seed in seeds:
        fl = make_floor("grid", width=60.0, height=60.0, grid_shape=(3, 3), n_aps=600, seed=seed)
        trace = simulate(fl, seed=seed, speed=1.0, laps=1, max_aps_per_scan=40)
        counts = trace.heard.sum(axis=0)
        for k in ks:
            model = make_model("dglvm", "recommended", max_iter=iters, min_ap_scans=k, seed=0)
            t0 = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(trace)
            row = {"seed": seed, "k": k, "scans": trace.n_scans, "aps": trace.n_aps,
                   "heard_aps": int((counts >= 1).sum()), "dropped": int((counts < k).sum()),
                   "ate_metric_m": training_ate(model, metric=True)["rmse"],
                   "fit_s": time.perf_counter() - t0}
            rows.append(row)
            log(f"  seed {seed} k={k}: {row}")
    return rows


def pruning_table(rows):
    lines = ["| seed | scans | APs | k | dropped | map ATE (m, kernel metric) | fit (s) |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['scans']} | {r['aps']} | {r['k']} | {r['dropped']} | "
                     f"{r['ate_metric_m']:.2f} | {r['fit_s']:.0f} |")
    ks = sorted({r["k"] for r in rows})
    med = {k: float(np.median([r["ate_metric_m"] for r in rows if r["k"] == k])) for k in ks}
    lines.append("")
    lines.append("median ATE by k: " + ", ".join(f"k={k}: {v:.2f} m" for k, v in med.items()))
    return "\n".join(lines)


def _report(md: str, payload: dict, out: str | None, json_path: str | None) -> None:
    """Print the table; write it to ``out`` and ``payload`` to ``json_path`` when given."""
    print(md)
    if out:
        with open(out, "w") as fh:
            fh.write(md + "\n")
    if json_path:
        with open(json_path, "w") as fh:
            json.dump(payload, fh, indent=1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=5000)
    ap.add_argument("--p", type=int, default=2000)
    ap.add_argument("--m", default="50,100", help="inducing points, comma-separated")
    ap.add_argument("--heard", type=int, default=200, help="APs heard per scan")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--skip", default="", help="variants to skip, comma-separated "
                    "(unmasked, 'masked, before', ...); e.g. --skip before")
    ap.add_argument("--breakdown", action="store_true", help="also time the two halves of the "
                    "blocked bound (block loop, per-AP part) round-robin with the rest")
    ap.add_argument("--quick", action="store_true", help="n = 1000, p = 400, heard 40, m = 30")
    ap.add_argument("--pruning", action="store_true", help="the min_ap_scans experiment instead")
    ap.add_argument("--pruning-k", default="1,3,5,10,20")
    ap.add_argument("--pruning-iters", type=int, default=150)
    ap.add_argument("--pruning-seeds", default="0,1")
    ap.add_argument("--out", help="write the markdown table here too")
    ap.add_argument("--json", help="write every timing here")
    a = ap.parse_args(argv)
    if a.quick:
        a.n, a.p, a.heard, a.m, a.repeats = 1000, 400, 40, "30", 3
    skip = {f"masked, {s.strip()}" if s.strip() in ("before", "dense", "blocks") else s.strip()
            for s in a.skip.split(",") if s.strip()}
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731
    if a.pruning:
        rows = pruning([int(k) for k in a.pruning_k.split(",")], a.pruning_iters,
                       [int(s) for s in a.pruning_seeds.split(",")], log)
        _report(pruning_table(rows), {"pruning": rows}, a.out, a.json)
        return
    results = [run_size(a.n, a.p, int(m), a.heard, a.repeats, skip, log, a.breakdown)
               for m in a.m.split(",")]
    md = table(results)
    md += (f"\n\nMedians of {a.repeats} calls after compilation, variants interleaved; "
           f"jax {jax.__version__} on {jax.devices()[0].device_kind}, XLA_FLAGS="
           f"'{os.environ.get('XLA_FLAGS', '')}'; shared machine, noisy (load average at the "
           f"end {', '.join(f'{x:.1f}' for x in os.getloadavg())}).")
    _report(md, {"results": results, "jax": jax.__version__,
                 "xla_flags": os.environ.get("XLA_FLAGS", "")}, a.out, a.json)


if __name__ == "__main__":
    main()
