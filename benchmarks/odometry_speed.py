"""What the odometry terms cost per L-BFGS evaluation and iteration (issue 12: <= 20 % more).

For each data set the WiFi-only DGLVM (``make_model("dglvm", "recommended")``) and the same model
with ``odometry=True`` are fitted in turn, ``--repeats`` times each, alternating in one process
(so that a machine whose speed drifts slows both alike), ``--max-iter`` iterations each; the
odometry fits start from the WiFi-similarity vote (``odometry_placement="place_walks"``: the
placement is not what is timed). Every objective-and-gradient evaluation is timed
(:class:`odometry_maps.EvalTimer`), and each fit's iterations by an L-BFGS callback. Reported:
the median over the repeats of each fit's median ms per evaluation and per iteration, and the
ratio odometry / WiFi-only. By default each fit has its own default preprocessing (the odometry
model on up to 500 APs treats an AP not heard as a censored reading, the WiFi-only one as a
-92 dBm reading); with ``--preprocessing uw-classic`` (or ``missing``, ``censored``) both have the
same, and the ratio is the cost of the odometry terms alone.

Run from the repository root (~3 min on this 2-core CPU)::

    /work/venv/bin/python benchmarks/odometry_speed.py
    /work/venv/bin/python benchmarks/odometry_speed.py --datasets F4 --repeats 5 --json out.json
"""

from __future__ import annotations

import argparse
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["F4", "F5", "IPIN25"],
                    help="F4, F5 or IPIN02 ... IPIN26 (default F4 F5 IPIN25)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=150)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preprocessing", default="auto",
                    help="of both fits (default auto: uw-classic for WiFi only, censored with "
                         "odometry on up to 500 APs, as a user gets them; one value for both "
                         "times the odometry terms alone)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    groups = sorted({"IPIN" if d.startswith("IPIN") else d for d in args.datasets})
    traces = load_datasets(groups)
    t0 = time.perf_counter()
    rows = []
    print(f"{'data':7s} {'scans':>5s} {'APs':>5s} {'wifi ms/ev':>10s} {'odo ms/ev':>9s} "
          f"{'ratio':>6s} {'wifi ms/it':>10s} {'odo ms/it':>9s} {'ratio':>6s}")
    for name in args.datasets:
        trace = traces[name]
        runs = {False: [], True: []}
        for _ in range(int(args.repeats)):
            for odometry in (False, True):
                runs[odometry].append(timed_fit(trace, odometry, args.max_iter, args.seed,
                                                args.preprocessing))
        w = np.median(np.array(runs[False]), axis=0)
        o = np.median(np.array(runs[True]), axis=0)
        row = {"data": name, "scans": trace.n_scans, "aps": trace.n_aps,
               "wifi_ms_per_eval": float(w[0]), "odometry_ms_per_eval": float(o[0]),
               "ratio_eval": float(o[0] / w[0]), "wifi_ms_per_iter": float(w[1]),
               "odometry_ms_per_iter": float(o[1]), "ratio_iter": float(o[1] / w[1]),
               "runs": {"wifi": runs[False], "odometry": runs[True]}}
        rows.append(row)
        print(f"{name:7s} {trace.n_scans:5d} {trace.n_aps:5d} {w[0]:10.1f} {o[0]:9.1f} "
              f"{row['ratio_eval']:6.2f} {w[1]:10.1f} {o[1]:9.1f} {row['ratio_iter']:6.2f}",
              flush=True)
    worst = max(rows, key=lambda r: r["ratio_eval"])
    print(f"target: odometry / WiFi-only time per evaluation <= {TARGET_SLOWDOWN} for every "
          f"data set: {'PASS' if worst['ratio_eval'] <= TARGET_SLOWDOWN else 'FAIL'} (worst "
          f"{worst['data']} {worst['ratio_eval']:.2f})")
    finish(rows, args.json, t0)


if __name__ == "__main__":
    main()
