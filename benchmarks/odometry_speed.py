"""What the odometry terms cost per L-BFGS evaluation and iteration (<= 20 % more).

Each of ``--repeats`` fresh processes fits, for each data set, the WiFi-only DGLVM
(``make_model("dglvm", "recommended")``) and then the same model with ``odometry=True``,
``--max-iter`` iterations each; the odometry fits start from the WiFi-similarity vote
(``odometry_placement="place_walks"``: the placement is not what is timed). Every
objective-and-gradient evaluation is timed (:class:`odometry_maps.EvalTimer`), and each fit's
iterations by an L-BFGS callback.

Two measures of the ratio odometry / WiFi-only, each the median over the processes of each
process's own ratio (with its range):

* **paired** (the target's): after both fits, each fit's own objective-and-gradient function is
  evaluated at its last point, the two taking turns (``--rounds`` turns of 5 evaluations), so
  that the machine's slow spells hit both. A fit's time per iteration is then its evaluations per
  iteration (counted in the fit: line searches) times that evaluation time, plus L-BFGS's own
  time per iteration (measured in the fit: the iteration's interval less its evaluations; it
  grows with the number of free parameters, ~0.15 us each on this CPU);
* **fits**: the medians of the fits' own intervals between iterations. On this shared 2-core
  machine the same fit's median varies by +-20 % between fits and processes (IPIN25's
  WiFi-only fit 8.7-9.9 ms per evaluation in one process), which this ratio of two fits run
  minutes apart takes in full.

A fresh process per repeat because the speed of the same compiled objective once differed from
process to process (an older version of the code: ILC F5's odometry evaluation 29-32 ms in some processes,
36-48 ms in others): glibc mmapped XLA's temporaries afresh in every evaluation, which fits now
prevent (:mod:`wifislam.models.fit._malloc`); the fresh processes stay, so that repeats are
independent. By default each fit has its own default preprocessing (the odometry model on up to
500 APs treats an AP not heard as a censored reading, the WiFi-only one as a -92 dBm reading);
with ``--preprocessing uw-classic`` (or ``missing``, ``censored``) both have the same, and the
ratio is the cost of the odometry terms alone.

Run from the repository root (~1.5 min per repeat on this 2-core CPU)::

    /work/venv/bin/python benchmarks/odometry_speed.py
    /work/venv/bin/python benchmarks/odometry_speed.py --datasets F4 --repeats 5 --json out.json
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from odometry_maps import (DATA, TARGET_SLOWDOWN, Clock, EvalTimer,  # noqa: E402
                           finish, load_datasets)

from wifislam.models.registry import make_model  # noqa: E402


def timed_fit(trace, odometry: bool, max_iter: int, seed: int,
              preprocessing: str = "auto") -> tuple[dict, EvalTimer]:
    """One fit: its ms per evaluation and per iteration (medians), evaluations per iteration and
    the optimiser's own ms per iteration (:meth:`EvalTimer.overhead_ms`), and its timer."""
    extra = {"odometry": True, "odometry_placement": "place_walks"} if odometry else {}
    extra["preprocessing"] = preprocessing
    clock = Clock()
    with EvalTimer() as timer:
        make_model("dglvm", "recommended", max_iter=max_iter, seed=seed,
                   **extra).fit(trace, callback=clock)
    return {"ms_per_eval": timer.ms_per_eval(), "ms_per_iter": clock.ms_per_iter(),
            "evals_per_iter": timer.evals_per_iter(len(clock.t)),
            "overhead_ms": timer.overhead_ms(clock)}, timer


def paired(timers, rounds: int, block: int = 5) -> list[float]:
    """Median ms of each fit's objective-and-gradient evaluation at its last point, the fits
    taking turns ``rounds`` times, ``block`` evaluations each (so that a slow spell of the
    machine hits both); the first of each turn is not counted (it found the caches holding the
    other fit's arrays, which a fit's consecutive evaluations do not)."""
    times = [[] for _ in timers]
    for _ in range(int(rounds)):
        for k, timer in enumerate(timers):
            times[k].extend([timer.replay() for _ in range(block)][1:])
    return [1e3 * float(np.median(t)) for t in times]


def one_process(args) -> dict:
    """``--worker``: one repeat of every data set in this process, ``{name: {"fits": [wifi,
    odometry], "paired_ms": [wifi, odometry], "scans": n, "aps": p}}``."""
    groups = sorted({"IPIN" if d.startswith("IPIN") else d for d in args.datasets})
    traces = load_datasets(groups)
    out = {}
    for name in args.datasets:
        fits = [timed_fit(traces[name], odometry, args.max_iter, args.seed, args.preprocessing)
                for odometry in (False, True)]
        out[name] = {"fits": [f for f, _ in fits],
                     "paired_ms": paired([t for _, t in fits], args.rounds),
                     "scans": traces[name].n_scans, "aps": traces[name].n_aps}
    return out


def per_iteration(fit: dict, ms_eval: float) -> float:
    """ms per iteration of a fit with its evaluations at ``ms_eval``: evaluations per iteration
    times ``ms_eval`` plus the optimiser's own time."""
    return fit["evals_per_iter"] * ms_eval + fit["overhead_ms"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F4", "F5", "IPIN25"],
                    help="F4, F5 or IPIN02 ... IPIN26 (default F4 F5 IPIN25)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="fresh processes, each fitting every data set once per model")
    ap.add_argument("--max-iter", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=20,
                    help="turns of the two fitted objectives' paired evaluations (5 each)")
    ap.add_argument("--preprocessing", default="auto",
                    help="of both fits (default auto: uw-classic for WiFi only, censored with "
                         "odometry on up to 500 APs, as a user gets them; one value for both "
                         "times the odometry terms alone)")
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    if args.worker:
        print(json.dumps(one_process(args)))
        return
    t0 = time.perf_counter()
    worker = [sys.executable, str(Path(__file__).resolve()), "--worker", "--datasets",
              *args.datasets, "--max-iter", str(args.max_iter), "--seed", str(args.seed),
              "--rounds", str(args.rounds),
              "--preprocessing", args.preprocessing]
    repeats = []
    for r in range(int(args.repeats)):
        done = subprocess.run(worker, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"repeat {r + 1} failed:\n{done.stderr[-3000:]}")
        repeats.append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(f"repeat {r + 1}/{args.repeats}: " + ", ".join(
            f"{name} paired {v['paired_ms'][1] / v['paired_ms'][0]:.2f} "
            f"({v['paired_ms'][0]:.1f} / {v['paired_ms'][1]:.1f} ms), fits "
            f"{v['fits'][1]['ms_per_iter'] / v['fits'][0]['ms_per_iter']:.2f}"
            for name, v in repeats[-1].items()), flush=True)
    rows = []
    print(f"{'data':7s} {'scans':>5s} {'APs':>5s} {'wifi ms':>7s} {'odo ms':>6s} {'eval':>5s} "
          f"{'ev/it':>9s} {'iter':>5s} {'range':>9s} | {'fits: ms/it':>13s} {'iter':>5s} "
          f"{'range':>9s}")
    for name in args.datasets:
        scans, aps = repeats[0][name]["scans"], repeats[0][name]["aps"]
        fits = [[rep[name]["fits"][k] for rep in repeats] for k in (0, 1)]  # [model][repeat]
        pair = np.array([rep[name]["paired_ms"] for rep in repeats])  # (repeats, 2)
        eval_ratio = pair[:, 1] / pair[:, 0]
        iter_ratio = np.array([per_iteration(o, pair[r, 1]) / per_iteration(w, pair[r, 0])
                               for r, (w, o) in enumerate(zip(*fits))])
        fit_ratio = np.array([o["ms_per_iter"] / w["ms_per_iter"] for w, o in zip(*fits)])
        epi = [float(np.median([f["evals_per_iter"] for f in fits[k]])) for k in (0, 1)]
        fit_ms = [float(np.median([f["ms_per_iter"] for f in fits[k]])) for k in (0, 1)]
        row = {"data": name, "scans": scans, "aps": aps,
               "wifi_ms_per_eval": float(np.median(pair[:, 0])),
               "odometry_ms_per_eval": float(np.median(pair[:, 1])),
               "ratio_eval": float(np.median(eval_ratio)),
               "evals_per_iter": epi, "ratio_iter": float(np.median(iter_ratio)),
               "ratio_iter_range": [float(iter_ratio.min()), float(iter_ratio.max())],
               "fits_ms_per_iter": fit_ms, "fits_ratio_iter": float(np.median(fit_ratio)),
               "fits_ratio_iter_range": [float(fit_ratio.min()), float(fit_ratio.max())],
               "runs": {"fits": fits, "paired_ms": pair.tolist()}}
        rows.append(row)
        print(f"{name:7s} {scans:5d} {aps:5d} {row['wifi_ms_per_eval']:7.1f} "
              f"{row['odometry_ms_per_eval']:6.1f} {row['ratio_eval']:5.2f} "
              f"{epi[0]:4.2f}/{epi[1]:4.2f} {row['ratio_iter']:5.2f} "
              f"{iter_ratio.min():4.2f}-{iter_ratio.max():4.2f} | "
              f"{fit_ms[0]:6.1f}/{fit_ms[1]:6.1f} {row['fits_ratio_iter']:5.2f} "
              f"{fit_ratio.min():4.2f}-{fit_ratio.max():4.2f}", flush=True)
    worst = max(rows, key=lambda r: r["ratio_iter"])
    print(f"target: odometry / WiFi-only time per iteration <= {TARGET_SLOWDOWN} for every "
          f"data set (paired, median over processes): "
          f"{'PASS' if worst['ratio_iter'] <= TARGET_SLOWDOWN else 'FAIL'} (worst "
          f"{worst['data']} {worst['ratio_iter']:.2f})")
    finish(rows, args.json, t0)


if __name__ == "__main__":
    main()
