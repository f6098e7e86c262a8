"""Scale of the Bayesian GPLVM / DGLVM fit: full-batch L-BFGS against stochastic variational
fitting (``solver="svi"``, :mod:`wifislam.models.fit.svi`).

Parts (``--part``, several allowed; default ``scale compare``):

* ``scale``: time per epoch (SVI) / per iteration (L-BFGS) and peak memory of a fit against
  n = 10^3, 10^4, 10^5 (``--sizes``), p = 300 APs, q = 2, m = 100. Every (solver, n) runs in a
  subprocess of its own that loads the simulated trace from the cache and fits; its peak RSS is
  ``ru_maxrss`` of that subprocess (``getrusage(RUSAGE_SELF)`` at its exit, the same value as the
  parent's ``RUSAGE_CHILDREN`` when it is the largest child so far; tracemalloc does not see XLA's
  buffers). The data alone (signals n x p float64, kept by the model) is listed beside it.
  Writes ``scale.md`` (table), ``scale.json`` and ``scale.png`` (log-log).
* ``compare``: n = 4000: map ATE (kernel metric, after similarity alignment) and time of the SVI
  fit against the L-BFGS fit, same model (Bayesian GPLVM q = 2 with dynamics, m = 100).
  Writes ``compare.md`` / ``compare.json``.
* ``large``: the accuracy target: SVI at n = 10^5 within 30 min against L-BFGS at n = 10^4 on the
  same floor (same APs, walls, route; 10x the walks: the scans per metre of corridor grow 10x).
  Writes ``large.md`` / ``large.json``. Long: ~10 min of simulation (cached) plus the fits.
* ``crossover``: where ``solver="auto"`` switches (``fit.svi.AUTO_SVI_MIN_SCANS``): the CLI's default
  DGLVM, L-BFGS against SVI (default epochs), WiFi-only at 1000 / 2000 / 4000 scans and with
  odometry on 6 / 12 / 24 half-lap walks with a simulated IMU, seeds 0 and 1. Writes
  ``crossover.md`` / ``.json``; ~25 min. (The numbers in ``AUTO_SVI_MIN_SCANS`` came from the same
  fits run as scripts, with walk seeds 1 and 2 for the odometry fits and some SVI runs with 200
  epochs instead of the default 400.)

The simulated floor (same for every n): a 60 x 40 m grid of 3 x 2 corridor loops with 300 APs
(``make_floor("grid", rooms=False)``: without the room walls the simulation is ~8x faster), walks
of one lap (480 m) at 0.8 m/s scanning every second (~600 scans each), every walk from a random
start; a trace of n scans is the first n scans of ceil(n / 600) walks. Traces are cached as
``.npz`` in ``--cache`` (default ``<out>/cache``).

Measured 2026-12-15 on this repository's 2-core machine, shared with other jobs (``load avg``).
After the signals stayed on the host (only each batch's rows on the device; the fitted model's
terms and posterior streamed over chunks, ``gp.bound.streaming_stats``):

| part | solver | n | per epoch / iteration | fit total | peak RSS | RSS, trace loaded | load |
|---|---|---|---|---|---|---|---|
| scale | svi (6 epochs, b = 512) | 1000 | 0.042 s | 7.4 s | 782 MB | 233 MB | 1.3 |
| scale | svi (6 epochs) | 10000 | 0.78 s | 16 s | 901 MB | 254 MB | 1.3 |
| scale | svi (6 epochs) | 100000 | 4.6 s | 62 s | 1324 MB | 482 MB | 2.3 |
| scale | lbfgs (8 iterations) | 1000 | 0.038 s | 5.3 s | 625 MB | 233 MB | 2.8 |
| scale | lbfgs (8 iterations) | 10000 | 0.30 s | 9.7 s | 714 MB | 254 MB | 2.8 |

Per phase at n = 10^5 (MB): setup 1273 (preprocessing, PCA start, compilation), epochs 1273,
final terms 1323, posterior 1323. Peak RSS above the loaded trace, less the model's own copy of
its preprocessed training signals (n x p x 8 bytes: 2, 23, 229 MB; kept for ``save`` and
prediction): 547, 624, 613 MB at n = 10^3, 10^4, 10^5: **flat**. Before (same day, same
machine, load 1.0-2.4): peak 779, 868, 1837 MB, the epochs phase at 10^5 included the full-batch
evaluation of the fitted model on the device (~4 n x p copies in all: the device copy of the
signals, the padded psi statistics, the PCA start's SVD, the preprocessing's temporaries).

Earlier (load ~5-21):

| part | solver | n | per epoch / iteration | fit total | peak RSS | map ATE | load |
|---|---|---|---|---|---|---|---|
| compare | lbfgs, 400 iterations | 4000 | | 853 s | | 15.82 m | 18-21 |
| compare | svi, 120 epochs | 4000 | | 380 s | | 7.55 m | 21 |

At n = 4000 the L-BFGS map collapsed to one dimension (length scales 1.6 and 124); the SVI map did
not. ``--part compare --compare-n 1000 / 2000`` (this session, load 1.5-3.3, SVI 200 epochs):
n = 1000 L-BFGS 3.85 m (36 s) against SVI 8.03 m (24 s); n = 2000 L-BFGS 14.99 m (47 s, collapsed)
against SVI 7.37 m (26 s). The ``large`` part (n = 10^5 accuracy target, load ~2-3): L-BFGS at
n = 10^4, 400 iterations, map ATE 15.47 m in 231 s (785 MB); SVI at n = 10^5, 100 epochs, 6.79 m
in 550 s (1695 MB): ratio 0.44 (target <= 1.10), 9.2 min (target <= 30 min); one seed, one floor.
The n = 10^5 simulation takes 9.5 min (cached in ``--cache``).

Rerun (2-core machine, shared: timings are noisy, the load average is recorded):

    python benchmarks/scale.py --out results/scale --part compare
    python benchmarks/scale.py --out results/scale --part scale --sizes 1000 10000 100000
    python benchmarks/scale.py --out results/scale --part large
    python benchmarks/scale.py --out results/scale --part crossover
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

P_APS, Q, M = 300, 2, 100
SCANS_PER_WALK = 600


def floor():
    from wifislam.data.simulator.floor import make_floor

    return make_floor("grid", width=60.0, height=40.0, grid_shape=(3, 2), n_aps=P_APS, seed=0,
                      rooms=False, name="grid300")


def simulated_trace(n: int, cache: Path, seed: int = 0):
    """The first n scans of ceil(n / 600) one-lap walks on :func:`floor` (cached)."""
    import wifislam
    from wifislam.data.trace import ScanTrace

    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f"grid300-n{n}-s{seed}.npz"
    if path.exists():
        z = np.load(path, allow_pickle=False)
        fl = floor()
        return ScanTrace(rssi=z["rssi"], times=z["times"], ap_ids=fl.ap_ids,
                         positions=z["positions"], segment=z["segment"],
                         name=f"grid300-n{n}", format="simulated")
    walks = max(1, math.ceil(n / SCANS_PER_WALK))
    tr = wifislam.simulate(floor(), laps=1, n_traces=walks, seed=seed, speed=0.8,
                           scan_interval=1.0, concatenate=True, name=f"grid300-n{n}")
    if walks > 1 or tr.n_scans > n:
        tr = tr.subset(np.arange(min(n, tr.n_scans)))
    np.savez(path, rssi=tr.rssi, times=tr.times, positions=tr.positions, segment=tr.segment)
    return tr


def model(solver: str, max_iter: int, time_budget=None, batch_size=None, seed: int = 0):
    """The benchmark's model: Bayesian GPLVM, q = 2, dynamics prior, m = 100 (no diversity: its
    exact log det R is not the subject here); the noise held for the first quarter of the
    iterations or epochs (the default 100 of 400 L-BFGS iterations)."""
    import wifislam

    return wifislam.BayesianGPLVM(latent_dim=Q, num_inducing=M, dynamics=True, max_iter=max_iter,
                                  init_noise_iters=max(1, max_iter // 4), time_budget=time_budget,
                                  solver=solver, batch_size=batch_size, seed=seed)


def map_ate(m, trace) -> float:
    from wifislam.evaluation.metrics import absolute_trajectory_error

    return float(absolute_trajectory_error(m.latent_map(metric=True), trace.positions)["rmse"])


class RssSampler:
    """Peak resident memory (``/proc/self/statm``, every 20 ms, in a thread) per phase of a fit
    (``phase(name)`` starts the next): the baseline (process and trace), the setup, the epochs,
    the final evaluation. Linux only; empty elsewhere."""

    def __init__(self):
        import threading

        self.peaks: dict[str, float] = {}
        self._phase, self._run = "baseline", os.path.exists("/proc/self/statm")
        self._thread = threading.Thread(target=self._loop, daemon=True)
        if self._run:
            self._thread.start()

    @staticmethod
    def _rss_mb() -> float:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

    def _loop(self):
        while self._run:
            ph = self._phase
            self.peaks[ph] = max(self.peaks.get(ph, 0.0), self._rss_mb())
            time.sleep(0.02)

    def phase(self, name: str):
        if self._run:
            self.peaks[self._phase] = max(self.peaks.get(self._phase, 0.0), self._rss_mb())
        self._phase = name

    def stop(self):
        self.phase("end")
        self._run = False


def load() -> float:
    return float(os.getloadavg()[0])


# ----------------------------------------------------------------------------- one fit (child)


def child(args) -> int:
    """Fit one (solver, n) and print a JSON line: times and ATE (peak RSS is the parent's)."""
    trace = simulated_trace(args.n, Path(args.cache))
    rss = RssSampler()
    ticks = []
    m = model(args.solver, args.iters, args.time_budget, args.batch_size)

    def tick(i, obj):
        ticks.append(time.perf_counter())
        # from the end of the first epoch / iteration on; after the last one: the fitted
        # model's full-batch terms (the objective's terms, set by the estimator)
        rss.phase("final" if i >= args.iters else "epochs")

    rss.phase("setup")  # trace loaded: the fit's preprocessing, start and compilation
    t0 = time.perf_counter()
    m.fit(trace, callback=tick)
    rss.phase("posterior")
    _ = m.posterior_  # the q(U) that prediction uses (computed on demand)
    total = time.perf_counter() - t0
    rss.stop()
    steps = np.diff(ticks)
    # per iteration/epoch: the median after the first two (compilation)
    per = float(np.median(steps[2:])) if steps.size > 3 else float("nan")
    print(json.dumps({"solver": args.solver, "n": args.n, "iters": len(ticks),
                      "time_total_s": total, "time_per_iter_s": per, "ate_m": map_ate(m, trace),
                      "message": m.fit_result_.message, "elbo": m.elbo_,
                      "data_bytes": int(trace.n_scans * trace.n_aps * 8),
                      "rss_phases_mb": rss.peaks,
                      "self_maxrss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}),
          flush=True)
    return 0


def run_child(solver, n, iters, cache, time_budget=None, batch_size=None) -> dict:
    cmd = [sys.executable, __file__, "--child", "--solver", solver, "--n", str(n),
           "--iters", str(iters), "--cache", str(cache)]
    if time_budget is not None:
        cmd += ["--time-budget", str(time_budget)]
    if batch_size is not None:
        cmd += ["--batch-size", str(batch_size)]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    la = load()
    out = subprocess.run(cmd, capture_output=True, text=True)
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    if out.returncode != 0:
        raise RuntimeError(f"{solver} n={n} failed:\n{out.stderr[-3000:]}")
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    # ru_maxrss of RUSAGE_CHILDREN is the largest child's so far, so it is this child's only when
    # it grew; the child's own RUSAGE_SELF peak (the same quantity, reported at its exit) always is
    rec["peak_rss_mb"] = rec.pop("self_maxrss_kb") / 1024.0
    rec["children_maxrss_mb"] = peak_kb / 1024.0 if peak_kb > before else None
    rec["load_before"] = la
    rec["load_after"] = load()
    return rec


# ----------------------------------------------------------------------------- parts


def part_scale(args, out: Path, cache: Path):
    for n in args.sizes:  # simulate (cached) first, outside the measured children
        simulated_trace(n, cache)
    rows = []
    for solver in ("svi", "lbfgs"):
        for n in sorted(args.sizes):
            if solver == "lbfgs" and n > args.lbfgs_max_n:
                continue
            iters = args.scale_epochs if solver == "svi" else args.scale_iters
            rec = run_child(solver, n, iters, cache)
            print(f"{solver:5s} n={n:6d}: {rec['time_per_iter_s']:.3f} s per "
                  f"{'epoch' if solver == 'svi' else 'iteration'}, peak RSS "
                  f"{rec['peak_rss_mb']:.0f} MB (load {rec['load_before']:.1f})", flush=True)
            rows.append(rec)
    (out / "scale.json").write_text(json.dumps(rows, indent=1))
    lines = ["| solver | n | time per epoch / iteration (s) | fit total (s) | peak RSS (MB) | "
             "RSS with the trace loaded (MB) | peak in setup / epochs / final terms / posterior (MB) | "
             "data n x p x 8 B (MB) | load avg |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ph = r.get("rss_phases_mb", {})
        phases = " / ".join(f"{ph[k]:.0f}" if k in ph else "-"
                           for k in ("setup", "epochs", "final", "posterior"))
        lines.append(f"| {r['solver']} | {r['n']} | {r['time_per_iter_s']:.3f} | "
                     f"{r['time_total_s']:.1f} | {r['peak_rss_mb']:.0f} | "
                     f"{ph.get('baseline', float('nan')):.0f} | {phases} | "
                     f"{r['data_bytes'] / 2**20:.0f} | {r['load_before']:.1f} |")
    (out / "scale.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(9, 3.6))
    for solver, mk in (("svi", "o-"), ("lbfgs", "s--")):
        rs = [r for r in rows if r["solver"] == solver]
        if not rs:
            continue
        ns = [r["n"] for r in rs]
        ax[0].loglog(ns, [r["time_per_iter_s"] for r in rs], mk,
                     label=f"{solver} ({'epoch' if solver == 'svi' else 'iteration'})")
        ax[1].loglog(ns, [r["peak_rss_mb"] for r in rs], mk, label=f"{solver}, whole fit")
        if solver == "svi" and all("epochs" in r.get("rss_phases_mb", {}) for r in rs):
            ax[1].loglog(ns, [r["rss_phases_mb"]["epochs"] - r["rss_phases_mb"]["baseline"]
                              for r in rs], "o:", label="svi epochs, above the loaded trace")
    ns = sorted(args.sizes)
    ax[1].loglog(ns, [n * P_APS * 8 / 2**20 for n in ns], ":", color="grey", label="data n x p")
    ax[0].set(xlabel="n scans", ylabel="seconds", title="time per epoch / iteration")
    ax[1].set(xlabel="n scans", ylabel="MB", title="peak RSS of the fitting process")
    for a in ax:
        a.legend(fontsize=8)
        a.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "scale.png", dpi=120)


def part_compare(args, out: Path, cache: Path):
    n = args.compare_n
    simulated_trace(n, cache)
    rows = [run_child("lbfgs", n, args.lbfgs_iters, cache),
            run_child("svi", n, args.svi_epochs, cache, batch_size=args.batch_size)]
    ratio = rows[1]["ate_m"] / rows[0]["ate_m"]
    lines = [f"n = {n}, p = {P_APS}, q = {Q}, m = {M}: Bayesian GPLVM with dynamics", "",
             "| solver | iterations / epochs | map ATE (m) | fit time (s) | load avg |",
             "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['solver']} | {r['iters']} | {r['ate_m']:.2f} | "
                     f"{r['time_total_s']:.1f} | {r['load_before']:.1f}-{r['load_after']:.1f} |")
    lines += ["", f"SVI / L-BFGS map ATE: {ratio:.3f} (target <= 1.10)"]
    (out / "compare.json").write_text(json.dumps({"rows": rows, "ate_ratio": ratio}, indent=1))
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def part_large(args, out: Path, cache: Path):
    simulated_trace(10_000, cache)
    simulated_trace(100_000, cache)
    ref = run_child("lbfgs", 10_000, args.lbfgs_iters, cache)
    big = run_child("svi", 100_000, args.large_epochs, cache, time_budget=args.large_budget,
                    batch_size=args.batch_size)
    ratio = big["ate_m"] / ref["ate_m"]
    lines = ["| fit | n | map ATE (m) | fit time (s) | peak RSS (MB) | load avg |",
             "|---|---|---|---|---|---|",
             f"| L-BFGS ({ref['iters']} iterations) | 10000 | {ref['ate_m']:.2f} | "
             f"{ref['time_total_s']:.0f} | {ref['peak_rss_mb']:.0f} | {ref['load_before']:.1f} |",
             f"| SVI ({big['iters']} epochs) | 100000 | {big['ate_m']:.2f} | "
             f"{big['time_total_s']:.0f} | {big['peak_rss_mb']:.0f} | {big['load_before']:.1f} |",
             "", f"ATE ratio {ratio:.3f} (target <= 1.10); SVI time {big['time_total_s'] / 60:.1f} "
             "min (target <= 30)"]
    (out / "large.json").write_text(json.dumps({"lbfgs_1e4": ref, "svi_1e5": big,
                                                "ate_ratio": ratio}, indent=1))
    (out / "large.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _crossover_fit(kind: str, size: int, solver: str, seed: int, cache: Path) -> dict:
    """One fit of the crossover part with the CLI's defaults (``make_model("dglvm",
    "recommended")``; SVI with its default epochs, ``max_iter`` = 400): ``kind`` "wifi" on the
    first ``size`` scans of :func:`simulated_trace` (trace seed ``seed``), map ATE in the kernel
    metric after a similarity; "odometry" on ``size`` half-lap walks with a simulated IMU (walk
    seed ``seed``), ATE after the best rigid transform."""
    import wifislam
    from wifislam.data.trace import concatenate
    from wifislam.evaluation.metrics import umeyama
    from wifislam.models.registry import make_model

    if kind == "wifi":
        trace = simulated_trace(size, cache, seed=seed)
        model = make_model("dglvm", "recommended", solver=solver, seed=0)
    else:
        walks = wifislam.simulate(floor(), laps=0.5, n_traces=size, seed=seed, speed=0.8,
                                  scan_interval=2.0, imu=True)
        trace = concatenate(walks)
        model = make_model("dglvm", "recommended", solver=solver, seed=0, odometry=True)
    t0 = time.perf_counter()
    model.fit(trace)
    seconds = time.perf_counter() - t0
    if kind == "wifi":
        ate = map_ate(model, trace)
    else:
        tf = umeyama(model.latent_mean_, trace.positions, with_scale=False, allow_reflection=False)
        ate = float(np.sqrt(np.mean(np.sum((tf.apply(model.latent_mean_) - trace.positions) ** 2,
                                           axis=1))))
    return {"kind": kind, "size": size, "scans": int(trace.n_scans), "seed": seed,
            "solver": solver, "ate_m": ate, "fit_s": seconds, "iters": int(model.fit_result_.n_iter)}


def part_crossover(args, out: Path, cache: Path):
    """Where SVI starts to win with the defaults (``fit.svi.AUTO_SVI_MIN_SCANS``): WiFi-only DGLVM
    at ``--crossover-sizes`` scans and DGLVM + odometry on ``--crossover-walks`` walks, L-BFGS
    against SVI, for each of ``--crossover-seeds``. Writes ``crossover.md`` / ``.json``."""
    rows = []
    for seed in args.crossover_seeds:
        for kind, sizes in (("wifi", args.crossover_sizes), ("odometry", args.crossover_walks)):
            for size in sizes:
                for solver in ("lbfgs", "svi"):
                    rec = _crossover_fit(kind, size, solver, seed, cache)
                    print(json.dumps(rec), flush=True)
                    rows.append(rec)
    (out / "crossover.json").write_text(json.dumps(rows, indent=1))
    lines = ["| model | seed | scans | L-BFGS ATE (m) | SVI ATE (m) | L-BFGS s | SVI s |",
             "|---|---|---|---|---|---|---|"]
    for a, b in zip(rows[::2], rows[1::2]):
        lines.append(f"| {a['kind']} | {a['seed']} | {a['scans']} | {a['ate_m']:.2f} | "
                     f"{b['ate_m']:.2f} | {a['fit_s']:.0f} | {b['fit_s']:.0f} |")
    (out / "crossover.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="results/scale")
    ap.add_argument("--cache", default=None)
    ap.add_argument("--part", nargs="+", choices=["scale", "compare", "large", "crossover"],
                    default=["scale", "compare"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[1000, 10_000, 100_000])
    ap.add_argument("--lbfgs-max-n", type=int, default=10_000,
                    help="largest n the scale part fits with L-BFGS")
    ap.add_argument("--scale-epochs", type=int, default=6, help="SVI epochs per scale run")
    ap.add_argument("--scale-iters", type=int, default=8, help="L-BFGS iterations per scale run")
    ap.add_argument("--compare-n", type=int, default=4000)
    ap.add_argument("--lbfgs-iters", type=int, default=400)
    ap.add_argument("--svi-epochs", type=int, default=200)
    ap.add_argument("--large-epochs", type=int, default=100)
    ap.add_argument("--large-budget", type=float, default=1700.0, help="seconds (30 min target)")
    ap.add_argument("--batch-size", type=int, default=None)
    ap.add_argument("--crossover-sizes", nargs="+", type=int, default=[1000, 2000, 4000],
                    help="scans of the WiFi-only fits of the crossover part")
    ap.add_argument("--crossover-walks", nargs="+", type=int, default=[6, 12, 24],
                    help="half-lap walks (with an IMU) of the odometry fits of the crossover part")
    ap.add_argument("--crossover-seeds", nargs="+", type=int, default=[0, 1])
    # the child
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--solver", default="svi", help=argparse.SUPPRESS)
    ap.add_argument("--n", type=int, default=1000, help=argparse.SUPPRESS)
    ap.add_argument("--iters", type=int, default=5, help=argparse.SUPPRESS)
    ap.add_argument("--time-budget", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cache = Path(args.cache) if args.cache else out / "cache"
    for part in args.part:
        t = time.perf_counter()
        {"scale": part_scale, "compare": part_compare, "large": part_large,
         "crossover": part_crossover}[part](args, out, cache)
        print(f"[{part}: {time.perf_counter() - t:.0f} s, load {load():.1f}]", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
