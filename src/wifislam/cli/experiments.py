"""``wifislam demo`` and ``reproduce``: whole experiments in one command."""

from __future__ import annotations

import sys

from ..data.preprocess import PREPROCESSING_METHODS
from ..defaults import DEFAULT_MAX_ITER
from ._common import (Progress, WarningsToStderr, describe_settings, jax_ready, positive_int, say)

EXAMPLES_DEMO = """
        example:
          wifislam demo --out demo-run

        Simulates a small floor, fits a DGLVM on the first lap, localizes the second lap,
        evaluates it and writes figures and report.html into the folder."""

EXAMPLES_REPRODUCE = """
        examples:
          wifislam reproduce --data uw-floor.txt --out results/uw --runs 6
          wifislam reproduce --data TwoLoops.slam --out results/twoloops --runs 2
          wifislam reproduce --simulated --out results/sim
          wifislam reproduce --data $DATA/ipin2023_track3/logfiles --out results/ipin
          wifislam reproduce --data $DATA/ilc2_site2_F4/imu_wifi --out results/f4 --methods pdr-walk graphslam

        One trace with ground truth (UW robot data, a .slam file): the paper's protocol. Trains
        on lap 1 (the file's 'train' split), tests on lap 2, and the reverse; every method, seeds
        0..runs-1. Writes results.json, results.md and the paper's figures.

        Phone walks (a folder or several files whose walks carry inertial streams and ground
        truth: ILC 2.0 imu_wifi files, IPIN logfiles): every walk mapped jointly, IPIN logfiles
        one joint map per route. Methods wifi-dglvm, wifi-bgplvm, pdr-walk, graphslam,
        dglvm-odometry; joint-map ATE (similarity, rigid), its ratio to the no-information
        level, walks joined, per-walk shape ATE, corners. Writes results.json, results.md and a
        figure per group (fig_<group>_maps.png)."""


def cmd_demo(args):
    from ..data.simulator import demo_trace
    from ..workflow.run_folder import check_run_folder, staged_run

    out = check_run_folder(args.out, force=True)  # the demo's folder: a rerun replaces its run
    trace = demo_trace(args.seed)
    train, test = trace.train, trace.test
    jax_ready()
    from ..workflow import figures
    from ..workflow.report import write_report
    from ..models.registry import make_model
    from ..workflow.evaluate import evaluate
    from ..workflow.outputs import (default_map_ap, draw_signal_maps, write_fit_outputs,
                                write_localization_csv)

    model = make_model("dglvm", "recommended", num_inducing=30, max_iter=args.max_iter,
                       seed=args.seed)
    say(args, f"simulated floor: {trace.n_scans} scans, {trace.n_aps} APs; fitting a DGLVM "
               f"({describe_settings(model)}) on lap 1 ({train.n_scans} scans)")
    sys.stdout.flush()
    progress = Progress(model.max_iter, sys.stderr.isatty() and not args.quiet, "dglvm")
    try:
        with WarningsToStderr():
            model.fit(train, callback=progress)
    finally:
        progress.close()
    with WarningsToStderr():
        loc = model.localize(test)
        result = evaluate(model, test, localization=loc)
    with staged_run(out) as stage:
        model.save(stage)
        write_fit_outputs(stage, model, train, {"fit_scans": f"lap 1 of the demo floor: "
                                                f"{train.n_scans} of {trace.n_scans} scans"})
        write_localization_csv(stage / "localized-lap2.csv", model, test, loc)
        result.write(stage / "evaluation.json")
        figures.save_figure(
            figures.plot_localization(loc.positions, loc.positions_true, loc.errors,
                                      title="demo: lap 2 localized on the lap-1 map",
                                      placed=loc.placed, position_source=loc.position_source),
            stage / "localization.png")
        draw_signal_maps(model, [default_map_ap(model)], stage / "maps")
        write_report(stage)  # the report is part of the run
    nn, ate = result.nn_error_m, result.ate_m
    say(args, f"lap 2 localization: mean error {nn['mean']:.2f} m (median {nn['median']:.2f} m); "
               f"trajectory ATE {ate['rmse']:.2f} m rmse")
    say(args, f"figures: {out}/trajectory.png, {out}/elbo.png, {out}/localization.png, "
               f"{out}/maps/; positions: {out}/localized-lap2.csv; report: {out}/report.html")
    return 0


def cmd_reproduce(args):
    from ..errors import WifiSlamError
    from ..workflow.experiment import is_phone_data, run_experiment, run_phone_experiment

    if args.data and is_phone_data(args.data):
        if args.preprocessing:
            raise WifiSlamError("--preprocessing is for the UW protocol; the phone experiment "
                                "uses each model's own")
        jax_ready()
        with WarningsToStderr():
            run_phone_experiment(args.data, args.out, runs=args.runs or 1, methods=args.methods,
                                 max_iter=args.max_iter, verbose=not args.quiet,
                                 quick=args.quick)
        return 0
    run_experiment(
        data=args.data[0] if args.data else None, out=args.out, runs=args.runs or 6,
        methods=args.methods, simulated=args.simulated, quick=args.quick,
        verbose=not args.quiet, max_iter=args.max_iter or DEFAULT_MAX_ITER,
        preprocessing=args.preprocessing,
    )
    return 0


def register(add) -> None:
    """Add this module's subcommands (``add(name, help, func, examples)`` makes one)."""
    p = add("demo", "simulate -> fit -> localize -> evaluate on the embedded default floor", cmd_demo, EXAMPLES_DEMO)
    p.add_argument("--out", default="wifislam-demo", metavar="DIR", help="output folder (default ./wifislam-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=positive_int, default=DEFAULT_MAX_ITER, metavar="N",
                   help=f"L-BFGS iterations (default {DEFAULT_MAX_ITER})")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("reproduce", "rerun the paper's experiment (all methods, both directions)", cmd_reproduce, EXAMPLES_REPRODUCE)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", nargs="+", metavar="PATH",
                     help="uw-floor.txt, a .slam file or any trace with ground truth (the UW "
                          "protocol); or phone walks: a folder or files with inertial streams and "
                          "ground truth (the phone experiment)")
    src.add_argument("--simulated", action="store_true", help="a simulated UW-like floor instead")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--runs", type=positive_int, metavar="N",
                   help="runs (seeds 0..runs-1); default 6 for the UW protocol (as the paper), "
                        "1 for phone walks")
    p.add_argument("--methods", nargs="+", metavar="NAME",
                   help="subset of methods (default all); phone walks: wifi-dglvm, wifi-bgplvm, "
                        "pdr-walk, graphslam, dglvm-odometry")
    p.add_argument("--max-iter", type=positive_int, metavar="N",
                   help=f"iterations per fit of the iterative models (default {DEFAULT_MAX_ITER}, "
                        f"as 'fit'; phone walks: each model's default, {DEFAULT_MAX_ITER} for the "
                        "GP models, 100 for graphslam)")
    p.add_argument("--preprocessing", choices=list(PREPROCESSING_METHODS),
                   help="RSSI preprocessing of the GP models (GPLVM, Bayesian GPLVM, DGLVM; default "
                        "uw-classic). Isomap and the labelled references keep uw-classic")
    p.add_argument("--quick", action="store_true", help="fewer iterations (a smoke test, not the numbers)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")
