"""What the odometry terms cost per L-BFGS evaluation and iteration (issue 12: <= 20 % more).

Each of ``--repeats`` fresh processes fits, for each data set, the WiFi-only DGLVM
(``make_model("dglvm", "recommended")``) and then the same model with ``odometry=True``,
``--max-iter`` iterations each; the odometry fits start from the WiFi-similarity vote
(``odometry_placement="place_walks"``: the placement is not what is timed). Every
objective-and-gradient evaluation is timed (:class:`odometry_maps.EvalTimer`), and each fit's
iterations by an L-BFGS callback. Reported: the median over the processes of each fit's median ms
per evaluation and per iteration, and the median of each process's ratio odometry / WiFi-only
(with its range). A fresh process per repeat because the speed of the same compiled objective
differed from process to process on this machine (stop 23's code: ILC F5's odometry evaluation
29-32 ms in some processes, 36-48 ms in others, the WiFi-only one 25-30 ms; repeats within one
process agreed to a few per cent). The cause was glibc mmapping XLA's temporaries afresh in
every evaluation, which fits now prevent (:mod:`wifislam.models._malloc`); the fresh processes
stay, so that repeats are independent. By default each fit has its own default preprocessing
(the odometry model on up to 500 APs treats an AP not heard as a censored reading, the WiFi-only
one as a -92 dBm reading); with ``--preprocessing uw-classic`` (or ``missing``, ``censored``)
both have the same, and the ratio is the cost of the odometry terms alone.

Run from the repository root (~1 min per repeat on this 2-core CPU)::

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
              preprocessing: str = "auto") -> tuple[float, float]:
    """(ms per evaluation, ms per iteration): medians over one fit."""
    extra = {"odometry": True, "odometry_placement": "place_walks"} if odometry else {}
    extra["preprocessing"] = preprocessing
    clock = Clock()
    with EvalTimer() as timer:
        make_model("dglvm", "recommended", callback=clock, max_iter=max_iter, seed=seed,
                   **extra).fit(trace)
    return timer.ms_per_eval(), clock.ms_per_iter()


def one_process(args) -> dict:
    """``--worker``: one repeat of every data set in this process, ``{name: {"runs": [wifi,
    odometry], "scans": n, "aps": p}}``, each run (ms per evaluation, ms per iteration)."""
    groups = sorted({"IPIN" if d.startswith("IPIN") else d for d in args.datasets})
    traces = load_datasets(groups)
    return {name: {"runs": [timed_fit(traces[name], odometry, args.max_iter, args.seed,
                                      args.preprocessing) for odometry in (False, True)],
                   "scans": traces[name].n_scans, "aps": traces[name].n_aps}
            for name in args.datasets}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F4", "F5", "IPIN25"],
                    help="F4, F5 or IPIN02 ... IPIN26 (default F4 F5 IPIN25)")
    ap.add_argument("--repeats", type=int, default=3,
                    help="fresh processes, each fitting every data set once per model")
    ap.add_argument("--max-iter", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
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
              "--preprocessing", args.preprocessing]
    repeats = []
    for r in range(int(args.repeats)):
        done = subprocess.run(worker, capture_output=True, text=True)
        if done.returncode != 0:
            sys.exit(f"repeat {r + 1} failed:\n{done.stderr[-3000:]}")
        repeats.append(json.loads(done.stdout.strip().splitlines()[-1]))
        evals = {name: (v["runs"][0][0], v["runs"][1][0]) for name, v in repeats[-1].items()}
        print(f"repeat {r + 1}/{args.repeats}: " + ", ".join(
            f"{name} {o / w:.2f} ({w:.1f} / {o:.1f} ms)" for name, (w, o) in evals.items()),
            flush=True)
    rows = []
    print(f"{'data':7s} {'scans':>5s} {'APs':>5s} {'wifi ms/ev':>10s} {'odo ms/ev':>9s} "
          f"{'ratio':>6s} {'wifi ms/it':>10s} {'odo ms/it':>9s} {'ratio':>6s} {'range':>11s}")
    for name in args.datasets:
        scans, aps = repeats[0][name]["scans"], repeats[0][name]["aps"]
        wifi_runs = np.array([rep[name]["runs"][0] for rep in repeats])  # (repeats, 2)
        odo_runs = np.array([rep[name]["runs"][1] for rep in repeats])
        ratios = odo_runs / wifi_runs  # each process's own ratio (both models fitted in it)
        w, o = np.median(wifi_runs, axis=0), np.median(odo_runs, axis=0)
        ratio = np.median(ratios, axis=0)
        row = {"data": name, "scans": scans, "aps": aps,
               "wifi_ms_per_eval": float(w[0]), "odometry_ms_per_eval": float(o[0]),
               "ratio_eval": float(ratio[0]), "wifi_ms_per_iter": float(w[1]),
               "odometry_ms_per_iter": float(o[1]), "ratio_iter": float(ratio[1]),
               "ratio_iter_range": [float(ratios[:, 1].min()), float(ratios[:, 1].max())],
               "runs": {"wifi": wifi_runs.tolist(), "odometry": odo_runs.tolist()}}
        rows.append(row)
        print(f"{name:7s} {scans:5d} {aps:5d} {w[0]:10.1f} {o[0]:9.1f} "
              f"{row['ratio_eval']:6.2f} {w[1]:10.1f} {o[1]:9.1f} {row['ratio_iter']:6.2f} "
              f"{ratios[:, 1].min():5.2f}-{ratios[:, 1].max():.2f}", flush=True)
    worst = max(rows, key=lambda r: r["ratio_iter"])
    print(f"target: odometry / WiFi-only time per iteration <= {TARGET_SLOWDOWN} for every "
          f"data set (median over processes): "
          f"{'PASS' if worst['ratio_iter'] <= TARGET_SLOWDOWN else 'FAIL'} (worst "
          f"{worst['data']} {worst['ratio_iter']:.2f})")
    finish(rows, args.json, t0)


if __name__ == "__main__":
    main()
