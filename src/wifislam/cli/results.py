"""``wifislam localize``, ``evaluate``, ``map``, ``report``: use a fitted run folder."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

from ..errors import WifiSlamError
from ._common import (WarningsToStderr, eval_input, int_at_least, load_run, safe_name, say,
                      writing_into_run)

EXAMPLES_LOCALIZE = """
        examples:
          wifislam localize runs/uw another-walk.csv --out positions.csv   # every scan of a file
          wifislam localize runs/uw uw-floor.txt --tum est.tum     # the fitted file: its test lap
          wifislam localize runs/uw uw-floor.txt --split all --out all.csv

        APs the model never saw are ignored (a warning counts them); a scan sharing no AP with
        the model gets a row with empty cells.

        x, y are the ground-truth position of the nearest training scan in latent space when
        the model's training data had ground truth, else the 2-D latent map coordinates."""

EXAMPLES_EVALUATE = """
        examples:
          wifislam evaluate runs/uw uw-floor.txt            # the fitted file: its test lap
          wifislam evaluate runs/uw other-walk.slam --json metrics.json   # every scan
          wifislam evaluate runs/uw lap2.csv --json - | jq .nn_error_m    # JSON on stdout

        Prints a short table and writes DIR/evaluation.json and DIR/localization.png (the
        localized scans against their ground truth, and the error CDF). Scans the model was
        trained on are left out: they would be matched to themselves.

        nn_error_m: the paper's protocol (nearest training latent point's ground truth).
        ate_m: absolute trajectory error of the 2-D latent trajectory after the best
        similarity transform (Umeyama) onto the ground truth."""

EXAMPLES_MAP = """
        examples:
          wifislam map runs/uw                    # the AP with the strongest mean signal
          wifislam map runs/uw --ap 00:0f:04:02:07:f0
          wifislam map runs/uw --all --out runs/uw/maps"""

EXAMPLES_REPORT = """
        example:
          wifislam report runs/uw && xdg-open runs/uw/report.html"""


def cmd_localize(args):
    from ..evaluation.tum import write_tum

    if args.tum and Path(args.tum).exists():  # before any work: a file of the user's stays
        raise WifiSlamError(f"--tum {args.tum}: exists; remove it or choose another file")
    trace = eval_input(args)
    model = load_run(args.run)
    from ..evaluation.overlap import training_overlap
    from ..evaluation.scoring import check_frame, error_summary
    from ..workflow.outputs import write_localization_csv

    with WarningsToStderr():
        loc = model.localize(trace)
        reason = check_frame(model, trace.positions)
        if reason:
            warnings.warn(reason)
    n_placed = int(loc.placed.sum())
    if n_placed == 0:
        raise WifiSlamError(f"none of the {trace.n_scans} scans of {args.path} shares an access "
                            f"point with the model ({len(model.ap_ids_)} APs): nothing placed, "
                            "nothing written")
    out = Path(args.out) if args.out else Path(args.run) / f"localized-{safe_name(trace.name)}.csv"
    with writing_into_run(args.run, out):
        write_localization_csv(out, model, trace, loc)
    if args.tum:
        write_tum(args.tum, trace.times, loc.positions)
    say(args, f"placed {n_placed} of {trace.n_scans} scans ({loc.position_source}); "
               f"wrote {out}" + (f" and {args.tum}" if args.tum else ""))
    if model.train_positions_ is None:
        return 0
    overlap = training_overlap(model, trace)
    stats = error_summary(loc, exclude=overlap)
    if overlap.all():
        why = ("its error would not be a new walk's" if getattr(model, "map_in_metres", False)
               else "each would be matched to itself")
        say(args, f"no error reported: all {trace.n_scans} scans are the model's training "
                   f"scans ({why}); localize another walk to measure")
    elif stats is not None:
        left_out = (f"; {int(overlap.sum())} training scans left out" if overlap.any() else "")
        say(args, f"mean error {stats['mean']:.2f} m, median {stats['median']:.2f} m "
                   f"({stats['n']} scans with ground truth{left_out})")
    return 0


def _evaluation_table(result) -> str:
    """The few lines ``wifislam evaluate`` prints (the JSON holds everything)."""
    rows = [("scans", f"{result.n_placed} of {result.n_scans} placed"
             + (f", {result.n_training_scans_left_out} training scans left out"
                if result.n_training_scans_left_out else ""))]
    nn, pos = result.nn_error_m, result.map_error_m
    if pos:  # a map in metres: where the scans were placed on it, in its own frame
        rows.append(("position error (map frame)", f"mean {pos['mean']:.2f} m, median "
                     f"{pos['median']:.2f} m, p90 {pos['p90']:.2f} m ({pos['n']} scans; "
                     f"{result.map_frame})"))
    elif nn:
        rows.append(("NN error (paper protocol)", f"mean {nn['mean']:.2f} m, median "
                     f"{nn['median']:.2f} m, p90 {nn['p90']:.2f} m"))
    this = "shape ATE, this trace alone" if pos or result.map_frame else "map ATE, this trace"
    for key, name in (("ate_m", this), ("ate_metric_m", "  in kernel metric"),
                      ("train_ate_m", "map ATE, training scans"),
                      ("train_ate_metric_m", "  in kernel metric")):
        block = getattr(result, key)
        if block:
            rows.append((name, f"{block['rmse']:.2f} m rmse"))
    width = max(len(k) for k, _ in rows)
    head = f"{result.method} on {result.trace}"
    return "\n".join([head] + [f"  {k:<{width}}  {v}" for k, v in rows])


def cmd_evaluate(args):

    trace = eval_input(args)
    model = load_run(args.run)
    from ..workflow import figures
    from ..evaluation.overlap import training_overlap
    from ..workflow.evaluate import evaluate

    overlap = training_overlap(model, trace)
    if overlap.all():
        evaluate(model, trace)  # raises: nothing is held out
    with WarningsToStderr():
        loc = model.localize(trace)
        result = evaluate(model, trace, localization=loc)  # leaves out the training scans
    held_out, loc = trace.subset(~overlap), loc.subset(~overlap)
    run = Path(args.run)
    if args.json == "-":
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    path = Path(args.json) if args.json else run / "evaluation.json"
    with writing_into_run(run, path, run / "localization.png"):
        path = result.write(path)
        if loc.positions_true is not None and model.train_positions_ is not None:
            fig = figures.plot_localization(loc.positions, loc.positions_true, loc.errors,
                                            title=f"{model.method}: {held_out.name} localized",
                                            segment=held_out.segment, placed=loc.placed,
                                            position_source=loc.position_source)
            figures.save_figure(fig, run / "localization.png")
    print(_evaluation_table(result))
    say(args, f"wrote {path}" + (" and localization.png" if loc.positions_true is not None
                                  and model.train_positions_ is not None else ""))
    return 0


def cmd_map(args):
    from ..workflow.outputs import default_map_ap, draw_signal_maps

    model = load_run(args.run)
    if args.all:
        aps = list(model.ap_ids_)
    elif args.ap:
        aps = args.ap
    else:
        aps = [default_map_ap(model)]
    out = Path(args.out) if args.out else Path(args.run) / "maps"
    with writing_into_run(args.run, out):
        paths = draw_signal_maps(model, aps, out, resolution=args.resolution)
    say(args, f"wrote {len(paths)} map(s) into {out}")
    return 0


def cmd_report(args):
    from ..workflow.report import REPORT_NAME, write_report
    from ..workflow.run_folder import recover

    recover(args.run)  # a commit a killed command left half done: finished first
    with writing_into_run(args.run, Path(args.run) / REPORT_NAME):
        path = write_report(args.run)
    say(args, f"wrote {path}")
    return 0


def register(add) -> None:
    """Add this module's subcommands (``add(name, help, func, examples)`` makes one)."""
    p = add("localize", "place the scans of a new trace on a fitted model's map", cmd_localize, EXAMPLES_LOCALIZE)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    p.add_argument("path", metavar="PATH", help="scan file to localize")
    p.add_argument("--split", metavar="NAME",
                   help="split of PATH to use: train, test or all (default: 'test' when PATH is "
                        "the file the run was fitted on, else all)")
    p.add_argument("--out", metavar="FILE.csv", help="output CSV (default DIR/localized-<trace>.csv)")
    p.add_argument("--tum", metavar="FILE", help="also write the estimate in the TUM format (for evo)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("evaluate", "error metrics of a fitted model on a trace with ground truth", cmd_evaluate, EXAMPLES_EVALUATE)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    p.add_argument("path", metavar="PATH", help="scan file with ground truth to evaluate on")
    p.add_argument("--split", metavar="NAME",
                   help="split of PATH: train, test or all (default: 'test' when PATH is the file "
                        "the run was fitted on, else all)")
    p.add_argument("--quiet", action="store_true", help="no notes on stderr")
    p.add_argument("--json", metavar="FILE",
                   help="where to write the metrics as JSON (default DIR/evaluation.json; "
                        "'-' prints the JSON instead of the table)")

    p = add("map", "draw signal maps (predictive mean and std) over the latent plane", cmd_map, EXAMPLES_MAP)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--ap", action="append", metavar="ID", help="AP to draw (repeatable)")
    g.add_argument("--all", action="store_true", help="every AP of the model")
    p.add_argument("--out", metavar="DIR", help="output folder (default RUN/maps)")
    p.add_argument("--resolution", type=int_at_least(2), default=60, help="grid points per axis (default 60)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("report", "write DIR/report.html: one self-contained page with figures and metrics", cmd_report, EXAMPLES_REPORT)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")
