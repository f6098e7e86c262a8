"""Censored readings on a floor with thousands of APs: what each treatment of
"not heard" costs against the -92 dBm fill, on the real ILC site 1 floor F1 (1,686 scans of 104
walks, 2,477 APs; a scan hears 353 APs on average, 14 %).

Timed (jitted; value, and value + gradient w.r.t. the latent means and variances and the
inducing inputs), all at the same point (below), q = 2 (the odometry DGLVM on phones), m = 50:

* ``fill``: the dense, unmasked collapsed bound with "not heard" filled with -92 dBm
  (preprocessing "uw-classic"; :func:`wifislam.models.gp.bound.collapsed_bound` without a mask);
* ``censored``: today's :class:`wifislam.models.gp.Censored` (the per-AP masked bound and the
  Gauss-Hermite not-heard term of :mod:`wifislam.models.gp.not_heard`), with the mask a fit passes at
  this n (:func:`wifislam.models.gp.bound.mask_for_fit`: the dense 0/1 array below 2,000 scans);
  ``censored, blocks`` the same with the mask's blocks (:func:`~wifislam.models.gp.bound.mask_blocks`);
* ``augmented``: :class:`wifislam.models.gp.CensoredAugmented` (the same model by data
  augmentation, :func:`wifislam.models.gp.not_heard.augmented_bound`), with 1 and 2 sweeps, and
  ``augmented, q(U) held``: 1 sweep with ``refit=False`` (q(U) the threshold fill's optimum, not
  re-optimised: one product fewer);
* ``local``: ``CensoredAugmented(local_depth=not_heard.FAR_DEPTH)``
  (:func:`wifislam.models.gp.not_heard.local_bound`): the held form with the not-heard cells
  outside their scan's block of 32 (APs no scan of the block heard) held at a fixed q
  (:func:`~wifislam.models.gp.not_heard.local_cells`), so the per-cell work is on 27 % of the cells.

The point: signals by preprocessing "censored" ((rssi + 85) / 15), each walk's sensitivity
(:func:`~wifislam.models.gp.not_heard.sensitivities`); latent means the scans' ground-truth positions
(interpolated between waypoints) standardised, variances 0.05-0.1, inducing inputs at 50 random
scans; kernel variance 1, length scales 1, noise 0.1, miss rate 0.05, Kuu jitter 1e-6 (relative).
Only the timing depends on the point, not on fitting anything (no test data is used to choose
anything). Median of ``--repeats`` calls after a compiling call, the variants round-robin (one
call of each in turn) so that a change of load hits all alike.

Target: ``value`` and ``value + grad`` each within 3x of the fill's. Run from the repository
root (2 shared cores under load: ~8-15 min, the censored gradients take ~30 s a call; without
them ~2-3 min; measured tables in ``benchmarks/README.md``)::

    OMP_NUM_THREADS=1 /work/venv/bin/python benchmarks/censored_many_aps.py --repeats 3
    OMP_NUM_THREADS=1 /work/venv/bin/python benchmarks/censored_many_aps.py --repeats 7 \
        --skip "censored;censored, blocks"
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from wifislam._jax import jax, jnp  # noqa: E402

jax.config.update("jax_enable_x64", True)

from wifislam import data as wdata  # noqa: E402
from wifislam.data.preprocess import Preprocessing  # noqa: E402
from wifislam.models import gp
from wifislam.models.gp import not_heard  # noqa: E402
from wifislam.models.gp.bound import collapsed_bound, mask_blocks, mask_for_fit  # noqa: E402

FLOOR = "/work/shared/data/ilc1_site1_F1/imu_wifi"
JITTER = 1e-6


def floor_point(folder, m=50, q=2, seed=0):
    """(P, data, Y_fill, stats) of the floor at the point of the module docstring."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = wdata.concatenate(wdata.load(folder))
    Y = Preprocessing("censored").fit_transform(np.asarray(trace.rssi, dtype=np.float64))
    heard = np.isfinite(Y)
    n, p = Y.shape
    rng = np.random.default_rng(seed)
    pos = np.asarray(trace.positions, dtype=np.float64)[:, :2] if trace.positions is not None \
        else np.full((n, 2), np.nan)
    ok = np.isfinite(pos).all(axis=1)
    mu = rng.standard_normal((n, q))
    if ok.any():
        mu[ok, :2] = (pos[ok] - pos[ok].mean(0)) / pos[ok].std(0)
    S = 0.05 + 0.05 * rng.random((n, q))
    Z = mu[rng.choice(n, m, replace=False)] + 0.01 * rng.standard_normal((m, q))
    fill = (-92.0 + 85.0) / 15.0
    P = {"mu": mu, "S": S, "Z": Z, "variance": 1.0, "lengthscales": np.ones(q), "noise": 0.1,
         not_heard.PARAM: np.log(0.05 / 0.95)}
    P = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in P.items()}
    data = {"Y": jnp.asarray(np.where(heard, Y, 0.0)),
            "censor_s": jnp.asarray(not_heard.sensitivities(Y, np.asarray(trace.segment)))}
    stats = {"n": n, "p": p, "m": m, "q": q, "walks": int(np.unique(trace.segment).size),
             "heard_per_scan": float(heard.sum(1).mean()), "heard_fraction": float(heard.mean()),
             "positions": int(ok.sum())}
    return P, data, heard, jnp.asarray(np.where(heard, Y, fill)), stats


def variants(P, data, heard, Y_fill):
    """{name: (objective of (mu, S, Z), its arguments' other data)}."""
    mask_fit = mask_for_fit(heard)
    blocks = mask_blocks(heard)
    rest = {k: v for k, v in P.items() if k not in ("mu", "S", "Z")}

    def term_fn(likelihood):
        def f(mu, S, Z, rest, d):
            return likelihood.terms(dict(rest, mu=mu, S=S, Z=Z), d)["data"]
        return f

    def fill(mu, S, Z, rest, d):
        return collapsed_bound(d["Y_fill"], mu, S, Z, rest["variance"], rest["lengthscales"],
                               rest["noise"], JITTER * rest["variance"])

    base = dict(data, Y_fill=Y_fill)
    return {
        "fill": (fill, base),
        "censored": (term_fn(gp.Censored(JITTER)), dict(data, mask=mask_fit)),
        "censored, blocks": (term_fn(gp.Censored(JITTER)), dict(data, mask=blocks)),
        "augmented": (term_fn(gp.CensoredAugmented(JITTER, sweeps=1)),
                      dict(data, mask=jnp.asarray(heard, dtype=jnp.float64))),
        "augmented, 2 sweeps": (term_fn(gp.CensoredAugmented(JITTER, sweeps=2)),
                                dict(data, mask=jnp.asarray(heard, dtype=jnp.float64))),
        "augmented, q(U) held": (term_fn(gp.CensoredAugmented(JITTER, sweeps=1, refit=False)),
                                 dict(data, mask=jnp.asarray(heard, dtype=jnp.float64))),
        "local": (term_fn(gp.CensoredAugmented(JITTER, local_depth=not_heard.FAR_DEPTH)),
                  dict(data, mask=jnp.asarray(heard, dtype=jnp.float64),
                       censor_cells=not_heard.local_cells(heard))),
    }, rest


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--folder", default=FLOOR)
    ap.add_argument("--m", type=int, default=50)
    ap.add_argument("--q", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip", default="", help="variants to leave out, separated by ;")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)

    P, data, heard, Y_fill, stats = floor_point(args.folder, args.m, args.q)
    print(f"floor: {stats}")
    fns, rest = variants(P, data, heard, Y_fill)
    skip = {s.strip() for s in args.skip.split(";") if s.strip()}
    fns = {k: v for k, v in fns.items() if k not in skip}
    x = (P["mu"], P["S"], P["Z"])
    jitted = {}
    for name, (f, d) in fns.items():
        val = jax.jit(f)
        vg = jax.jit(jax.value_and_grad(f, argnums=(0, 1, 2)))
        t0 = time.perf_counter()
        v0 = float(val(*x, rest, d))
        jax.block_until_ready(vg(*x, rest, d))
        print(f"  {name}: value {v0:.6g} nats, compiled in {time.perf_counter() - t0:.1f} s",
              flush=True)
        jitted[name] = (val, vg, d, v0)
    times = {k: {"value": [], "grad": []} for k in jitted}
    for r in range(args.repeats):
        for name, (val, vg, d, _) in jitted.items():
            t0 = time.perf_counter()
            jax.block_until_ready(val(*x, rest, d))
            t1 = time.perf_counter()
            jax.block_until_ready(vg(*x, rest, d))
            t2 = time.perf_counter()
            times[name]["value"].append(t1 - t0)
            times[name]["grad"].append(t2 - t1)
        print(f"  repeat {r + 1}/{args.repeats} done", flush=True)
    med = {k: {m: float(np.median(v[m])) for m in v} for k, v in times.items()}
    ref = med.get("fill")
    lines = [f"n = {stats['n']}, p = {stats['p']}, m = {args.m}, q = {args.q}, "
             f"{stats['heard_per_scan']:.0f} APs heard per scan ({100 * stats['heard_fraction']:.1f} %)",
             "", "| variant | value (s) | value+grad (s) | ratio to fill (value / v+g) | bound (nats) |",
             "|---|---|---|---|---|"]
    for name, t in med.items():
        ratio = (f"{t['value'] / ref['value']:.2f} / {t['grad'] / ref['grad']:.2f}"
                 if ref else "-")
        lines.append(f"| {name} | {t['value']:.3f} | {t['grad']:.3f} | {ratio} | "
                     f"{jitted[name][3]:.1f} |")
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"stats": stats, "median_s": med, "all_s": times,
                       "value": {k: v[3] for k, v in jitted.items()}}, fh, indent=1)


if __name__ == "__main__":
    main()
