"""Where do the models' optima lie? The same fit started from PCA and from the ground truth.

A diagnostic, not a method: it uses the labels of the training lap to start the fit. If a model
started at the true positions stays there, a bad map is a search problem (initialisation, local
optima); if it moves away to a map as distorted as the one it reaches from PCA, the model itself
(likelihood plus priors) prefers the distorted shape, and no better search can fix that.

Usage::

    python benchmarks/truth_start.py [--data ../shared/data/uw_robot_wireless/uw-floor.txt]
                                     [--seeds 0,1,2,3,4,5] [--max-iter 400] [--out FILE.md]

For each method (DGLVM q = 2 with and without the motion prior, the Bayesian GPLVM q = 2, the
settings and iteration budget of ``wifislam reproduce``) and seed it fits the training lap twice, from the model's own
initialisation and from the training truth (``init=positions``: centred and scaled as a whole, with
the seed's small perturbation), and prints the ATE (m) and the mean corner error (degrees) of the
map in the kernel's metric, aligned to the truth, with the mean over seeds. The start itself scores
ATE ~0 and corners ~0.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy loads
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
from wifislam.data import load  # noqa: E402
from wifislam.evaluation.corners import corner_angles  # noqa: E402
from wifislam.evaluation.metrics import align_trajectory  # noqa: E402
from wifislam.workflow.experiment import METHODS  # noqa: E402
from wifislam.models.registry import make_model  # noqa: E402

CASES = ("dglvm-q2-motion", "dglvm-q2", "bgplvm-q2")


def _score(latent, truth):
    aligned = align_trajectory(latent, truth)[0]
    ate = float(np.sqrt(np.mean(np.sum((aligned - truth) ** 2, axis=1))))
    return ate, float(corner_angles(aligned, truth)["mean_abs_error_deg"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default="../shared/data/uw_robot_wireless/uw-floor.txt")
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    ap.add_argument("--max-iter", type=int, default=400,
                    help="L-BFGS iterations (default 400, as wifislam reproduce)")
    ap.add_argument("--out", help="also write the table (markdown) here")
    args = ap.parse_args(argv)
    trace = load(args.data)
    if not trace.has_ground_truth:
        sys.exit(f"{args.data}: no ground truth, nothing to start from")
    train = trace.train
    truth = np.asarray(train.positions, float)
    seeds = [int(s) for s in args.seeds.split(",")]
    lines = [f"# Fits started from PCA and from the ground truth ({trace.name}, training lap, "
             f"{train.n_scans} scans, {args.max_iter} iterations)", "",
             "| method | start | ATE (m), per seed | mean | corners (deg), per seed | mean |",
             "|---|---|---|---|---|---|"]
    for key in CASES:
        spec = METHODS[key]
        for start in ("own", "truth"):
            ates, corners = [], []
            t0 = time.perf_counter()
            for seed in seeds:
                kw = dict(spec.settings, seed=seed, max_iter=args.max_iter)
                if start == "truth":
                    kw["init"] = truth
                model = make_model(spec.method, **kw).fit(train)
                a, c = _score(model.latent_map(metric=True), truth)
                ates.append(a)
                corners.append(c)
            label = "PCA" if start == "own" else "ground truth"
            lines.append(f"| {spec.label} | {label} | {' '.join(f'{a:.2f}' for a in ates)} | "
                         f"{np.mean(ates):.2f} | {' '.join(f'{c:.0f}' for c in corners)} | "
                         f"{np.mean(corners):.0f} |")
            print(lines[-1], f"({time.perf_counter() - t0:.0f} s)", flush=True)
    text = "\n".join(lines) + "\n"
    if args.out:
        tmp = args.out + ".tmp"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
