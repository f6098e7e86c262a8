"""The paper's experiment (section 5), rerunnable on any trace with ground truth.

Train on lap 1 (the trace's ``train`` split: UW scans 1-215, or the first half of a .slam file),
test on lap 2, and the reverse direction; every method, ``runs`` seeds (0 .. runs-1). For every
run:

* ``nn_error_m``: the paper's protocol: each test scan's latent point is matched to the nearest
  training latent point, whose ground-truth position is the estimate (mean / median / p90);
* ``ate_train_m``: absolute trajectory error of the training lap's 2-D latent map (the two most
  relevant ARD dimensions when q > 2) after the best similarity transform onto the ground truth:
  the SLAM view, how good the map is;
* ``ate_test_m``: the same for the test lap's inferred latent trajectory;
* ``fit_time_s``.

Ground truth is used only in these metrics, never by a label-free fit. The labelled references
(kNN fingerprinting, GP regression signals -> xy) do train on ground truth: they are the ceiling.
Deterministic methods (kNN, GP regression with fixed restarts, Isomap) give the same result for
every seed, so they run once per direction.

Writes ``results.json``, ``results.md`` and the figures ``fig1_signal_map.png``,
``fig2_latent_priors.png``, ``fig3_trajectories.png`` (and ``fig3_trajectories_metric.png``, the
maps in the kernel's metric), ``fig4_errors.png``, ``fig_error_cdf.png``.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import platform
import time
from pathlib import Path

from ... import __version__
from ...data.preprocess import PREPROCESSING_METHODS, Preprocessing
from ...errors import WifiSlamError
from ...io import write_text
from ..records import ExperimentResults
from .figures import draw_figures
from .runs import _task, load_experiment_trace
from .specs import FIG2, FIG3, METHODS, REPRODUCE_MAX_ITER
from .summary import markdown, summarise

__all__ = ["run_experiment"]


def run_experiment(data=None, out="results", runs: int = 6, methods=None, simulated=False,
                   quick=False, verbose=True, workers: int | None = None,
                   max_iter: int | None = REPRODUCE_MAX_ITER,
                   preprocessing: str | None = None) -> ExperimentResults:
    """Run the comparison and write results.json, results.md and the figures into ``out``
    (``preprocessing``: that of the GP models, :data:`GP_METHODS`; None = their default)."""
    if runs < 1:
        raise WifiSlamError("--runs must be at least 1")
    if preprocessing is not None and preprocessing not in PREPROCESSING_METHODS:
        raise WifiSlamError(f"unknown preprocessing '{preprocessing}'; choose one of "
                            f"{', '.join(PREPROCESSING_METHODS)}")
    keys = list(methods) if methods else list(METHODS)
    unknown = [k for k in keys if k not in METHODS]
    if unknown:
        raise WifiSlamError(f"unknown methods {unknown}; choose from {', '.join(METHODS)}")
    trace = load_experiment_trace(data, simulated)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    lap1, lap2 = trace.train, trace.test
    directions = {"forward": (lap1, lap2), "reverse": (lap2, lap1)}
    fig_keys = {k for k, _ in FIG2} | set(FIG3)
    tasks = []
    for key in keys:
        n_runs = 1 if METHODS[key].deterministic else runs
        for direction, (tr, te) in directions.items():
            for seed in range(n_runs):
                keep = direction == "forward" and seed == 0 and key in fig_keys
                tasks.append((key, direction, seed, tr, te, quick, keep, max_iter, preprocessing))
    # seed by seed (each worker meets a new model size once, and the other worker then finds its
    # compilation in the persistent cache), the slowest methods first within a round
    order = {"dglvm": 0, "dglvm-q2": 1, "dglvm-q2-motion": 1, "bgplvm-dyn": 2, "bgplvm": 3,
             "gplvm": 4}
    tasks.sort(key=lambda t: (t[2], order.get(t[0], 9), t[1]))
    workers = workers or max(1, min(2, os.cpu_count() or 1))
    t_start = time.perf_counter()
    results: dict = {}
    if verbose:
        print(f"{trace.name}: train {lap1.n_scans} scans / test {lap2.n_scans} scans; "
              f"{len(tasks)} fits on {workers} worker(s)")
    if workers == 1:
        done = map(_task, tasks)
        executor = None
    else:
        executor = cf.ProcessPoolExecutor(max_workers=workers,
                                          mp_context=multiprocessing.get_context("spawn"))
        done = (f.result() for f in cf.as_completed([executor.submit(_task, t) for t in tasks]))
    try:
        for k, (key, direction, seed, res) in enumerate(done, 1):
            results.setdefault(key, {}).setdefault(direction, {})[seed] = res
            if verbose:
                print(f"  [{k}/{len(tasks)}] {METHODS[key].label:36s} {direction:8s} seed {seed}: "
                      f"{res['nn_error_m']['mean']:.2f} m ({res['wall_s']:.1f} s)", flush=True)
    finally:
        if executor is not None:
            executor.shutdown(cancel_futures=True)
    total = time.perf_counter() - t_start
    summary = summarise(results, keys, runs)
    results_record = ExperimentResults(
        data=trace.summary() | {"train_scans": lap1.n_scans, "test_scans": lap2.n_scans},
        settings={
            "runs": runs, "seeds": list(range(runs)), "quick": quick, "workers": workers,
            "max_iter": None if quick else max_iter,
            "preprocessing": {"gp_models": preprocessing or Preprocessing().method,
                              "others": Preprocessing().method},
            "methods": {k: {"label": METHODS[k].label, "method": METHODS[k].method or METHODS[k].kind,
                            **dict(METHODS[k].settings)} for k in keys},
            "protocol": "train on lap 1 (forward) or lap 2 (reverse), localize the other lap; "
                        "nn_error_m = nearest training latent point's ground truth (paper sec. 5); "
                        "ate = 2-D latent trajectory after Umeyama similarity alignment",
        },
        methods=summary,
        total_time_s=total,
        wifislam_version=__version__,
        machine={"cpus": os.cpu_count(), "platform": platform.platform()},
    )
    results_record.write(out / ExperimentResults.FILE)
    write_text(out / "results.md", markdown(results_record.to_dict(), keys))
    draw_figures(out, results, summary, lap1, keys)
    if verbose:
        print(f"done in {total:.0f} s; wrote {out / 'results.json'}, {out / 'results.md'} and figures")
    return results_record


