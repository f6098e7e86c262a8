"""The ``wifislam`` command line: a thin layer over the Python API.

Every subcommand exits 0 on success and 2 on bad usage or bad input, with a one-line reason on
stderr (add ``--debug`` for the traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
import warnings
from pathlib import Path

from . import __version__
from .errors import WifiSlamError

EXAMPLES = {
    "fit": """
        examples:
          wifislam fit uw-floor.txt --method dglvm --out runs/uw
          wifislam fit walk1.csv walk2.csv --method bgplvm --latent-dim 2 --out runs/floor3
          wifislam fit big.csv.gz --method dglvm --max-iter 2000 --time-budget 600 --out runs/big
          wifislam fit uw-floor.txt --method dglvm --out runs/uw --resume   # after Ctrl-C

        A file with a train/test split (the UW file, .slam files) is fitted on its 'train'
        part; use --all-scans to fit every scan. Ground truth, when the file has it, is never
        used by the fit: only to draw the aligned trajectory and in later evaluation.""",
    "localize": """
        examples:
          wifislam localize runs/uw new-walk.csv --out new-walk-positions.csv
          wifislam localize runs/uw uw-floor.txt --split test --tum est.tum

        x, y are the ground-truth position of the nearest training scan in latent space when
        the model's training data had ground truth, else the 2-D latent map coordinates.""",
    "evaluate": """
        examples:
          wifislam evaluate runs/uw uw-floor.txt            # the UW test lap
          wifislam evaluate runs/uw other-walk.slam --split all --json metrics.json

        nn_error_m: the paper's protocol (nearest training latent point's ground truth).
        ate_m: absolute trajectory error of the 2-D latent trajectory after the best
        similarity transform (Umeyama) onto the ground truth.""",
    "map": """
        examples:
          wifislam map runs/uw                    # the most often heard AP
          wifislam map runs/uw --ap 00:0f:04:02:07:f0
          wifislam map runs/uw --all --out runs/uw/maps""",
    "demo": """
        example:
          wifislam demo --out demo-run

        Simulates a small floor, fits a DGLVM on the first lap, localizes the second lap,
        evaluates it and writes figures and report.html into the folder.""",
    "report": """
        example:
          wifislam report runs/uw && xdg-open runs/uw/report.html""",
    "info": """
        examples:
          wifislam info uw-floor.txt TwoLoops.slam
          wifislam info site2/F4/           # a folder of ILC trajectory files""",
    "simulate": """
        examples:
          wifislam simulate --out sim.csv
          wifislam simulate --layout two_loops --laps 3 --seed 4 --out sim.csv.gz
          wifislam simulate --traces 3 --out walks/     # one CSV per walk""",
    "data": """
        example:
          wifislam data fetch uw-floor          # into ~/.cache/wifislam (or $WIFISLAM_CACHE)""",
    "reproduce": """
        example:
          wifislam reproduce --data uw-floor.txt --out results/uw --runs 6
          wifislam reproduce --data TwoLoops.slam --out results/twoloops --runs 2
          wifislam reproduce --simulated --out results/sim

        Trains on lap 1 (the file's 'train' split), tests on lap 2, and the reverse; every
        method, seeds 0..runs-1. Writes results.json, results.md and the paper's figures.""",
}


def _fmt(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


# ---------------------------------------------------------------------------- helpers
def _load_traces(paths, split: str | None = None):
    """Load paths (files or folders) into a flat list of traces; optionally take a split."""
    from .data import load

    traces = []
    for p in paths:
        t = load(p)
        traces.extend(t if isinstance(t, list) else [t])
    if split and split != "all":
        out = []
        for t in traces:
            if split in t.splits:
                out.append(t.split(split))
            elif split in ("train", "test"):
                out.append(t)  # no split defined: the whole trace
            else:
                raise WifiSlamError(f"{t.source or t.name}: no split '{split}'")
        traces = out
    return traces


def _one_trace(paths, split):
    from .data import concatenate

    traces = _load_traces(paths, split)
    return traces[0] if len(traces) == 1 else concatenate(traces)


class _Progress:
    """tqdm progress bar on a terminal, silent otherwise."""

    def __init__(self, total: int, enabled: bool, desc: str):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit="it", leave=True, file=sys.stderr)

    def __call__(self, iteration: int, objective: float):
        if self.bar is not None:
            self.bar.n = min(iteration, self.bar.total)
            self.bar.set_postfix_str(f"ELBO {objective:.4g}", refresh=False)
            self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _say(args, msg: str):
    if not getattr(args, "quiet", False):
        print(msg)


def _load_run(run_dir):
    from .models.persistence import load_model

    return load_model(run_dir)


# ---------------------------------------------------------------------------- commands
def cmd_fit(args):
    import inspect

    from .slam.pipeline import make_model
    from .slam.workflow import load_checkpoint, save_checkpoint, write_fit_outputs

    trace = _one_trace(args.paths, None if args.all_scans else "train")
    out = Path(args.out)
    settings = dict(
        latent_dim=args.latent_dim, num_inducing=args.inducing, diversity=args.diversity,
        seed=args.seed, max_iter=args.max_iter, time_budget=args.time_budget, init=args.init,
        preprocessing=args.preprocessing, dynamics=False if args.no_dynamics else None,
    )
    model = make_model(args.method, **settings)
    iterative = "init_params" in inspect.signature(model.fit).parameters
    fit_kw, last = {}, {}
    progress = _Progress(getattr(model, "max_iter", 0),
                         iterative and sys.stderr.isatty() and not args.quiet, args.method)
    if iterative:
        model.callback = progress
        fit_kw["checkpoint"] = lambda p: last.__setitem__("params", p)
        if args.resume:
            fit_kw["init_params"] = load_checkpoint(out, model.get_params(), trace.n_scans)
    elif args.resume:
        raise WifiSlamError(f"method {args.method} has nothing to resume (it fits in one step)")
    _say(args, f"fitting {args.method} on {trace.name}: {trace.n_scans} scans, {trace.n_aps} APs")
    try:
        model.fit(trace, **fit_kw)
    except KeyboardInterrupt:
        progress.close()
        if "params" in last:
            save_checkpoint(out, last["params"], model.get_params(), trace.n_scans)
            print(f"\ninterrupted: last good parameters saved in {out / 'checkpoint.npz'}; "
                  "resume with the same command plus --resume", file=sys.stderr)
        else:
            print("\ninterrupted before the first iteration; nothing saved", file=sys.stderr)
        return 130
    finally:
        progress.close()
        if iterative:
            model.callback = None
    model.save(out)
    summary = write_fit_outputs(out, model, trace)
    for p in (out / "checkpoint.npz", out / "checkpoint.json"):
        p.unlink(missing_ok=True)
    conv = "converged" if summary["converged"] else f"not converged ({summary['message']})"
    _say(args, f"{summary['iterations']} iterations in {summary['wall_time_s']:.1f} s, {conv}")
    if summary["objective"] is not None:
        _say(args, f"objective {summary['objective']:.6g}")
    if summary["ate_m"]:
        _say(args, "training trajectory ATE after similarity alignment: "
                   f"{summary['ate_m']['rmse']:.2f} m rmse")
    _say(args, f"wrote {out}/model.npz, model.json, latent.csv, fit.json, trajectory.png")
    return 0


def cmd_localize(args):
    from .evaluation.tum import write_tum
    from .slam.workflow import write_localization_csv

    model = _load_run(args.run)
    trace = _one_trace([args.path], args.split)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        loc = model.localize(trace)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    out = Path(args.out) if args.out else Path(args.run) / f"localized-{_safe(trace.name)}.csv"
    write_localization_csv(out, model, trace, loc)
    if args.tum:
        write_tum(args.tum, trace.times, loc.positions)
    _say(args, f"placed {int(loc.placed.sum())} of {trace.n_scans} scans ({loc.position_source}); "
               f"wrote {out}")
    if loc.errors is not None and model.train_positions_ is not None:
        import numpy as np

        e = loc.errors[loc.placed]
        _say(args, f"mean error {np.mean(e):.2f} m, median {np.median(e):.2f} m")
    return 0


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name)


def cmd_evaluate(args):
    from .io import write_json
    from .slam.pipeline import evaluate

    model = _load_run(args.run)
    trace = _one_trace([args.path], args.split)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = evaluate(model, trace)
    path = Path(args.json) if args.json else Path(args.run) / "evaluation.json"
    write_json(path, result)
    print(json.dumps(result, indent=2))
    return 0


def cmd_map(args):
    import numpy as np

    from .slam.workflow import draw_signal_maps

    model = _load_run(args.run)
    if args.all:
        aps = list(model.ap_ids_)
    elif args.ap:
        aps = args.ap
    else:
        heard = np.isfinite(model._train_signals).sum(0)
        # the AP with the strongest mean signal among the most often heard
        aps = [model.ap_ids_[int(np.argmax(np.nanmean(model._train_signals, 0) + 1e-9 * heard))]]
    out = Path(args.out) if args.out else Path(args.run) / "maps"
    paths = draw_signal_maps(model, aps, out, resolution=args.resolution)
    _say(args, f"wrote {len(paths)} map(s) into {out}")
    return 0


def cmd_report(args):
    from .evaluation.report import write_report

    path = write_report(args.run)
    _say(args, f"wrote {path}")
    return 0


def cmd_info(args):
    from .data import format_info

    for trace in _load_traces(args.paths):
        print(format_info(trace))
        print()
    return 0


def cmd_simulate(args):
    from .data.export import write_wide_csv
    from .data.simulator import make_floor, simulate

    floor = make_floor(args.layout, seed=args.seed) if args.layout != "loop" or args.aps else None
    if args.aps:
        floor = make_floor(args.layout, n_aps=args.aps, seed=args.seed)
    result = simulate(floor, laps=args.laps, n_traces=args.traces, seed=args.seed,
                      speed=args.speed, max_aps_per_scan=args.max_aps or None)
    traces = result if isinstance(result, list) else [result]
    out = Path(args.out)
    if len(traces) == 1 and not args.out.endswith("/") and not out.is_dir():
        write_wide_csv(traces[0], out)
        paths = [out]
    else:
        paths = []
        for k, t in enumerate(traces):
            p = out / f"walk{k:02d}.csv"
            write_wide_csv(t, p)
            paths.append(p)
    for p, t in zip(paths, traces):
        _say(args, f"wrote {p}: {t.n_scans} scans, {t.n_aps} APs, ground truth x,y")
    return 0


def cmd_data(args):
    from .data.fetch import fetch

    path = fetch(args.name, cache=args.cache, url=args.url, force=args.force)
    print(path)
    return 0


def cmd_demo(args):
    from .data.simulator import demo_trace
    from .evaluation.report import write_report
    from .io import write_json
    from .slam.pipeline import evaluate, make_model
    from .slam.workflow import draw_signal_maps, write_fit_outputs

    out = Path(args.out)
    trace = demo_trace(args.seed)
    train, test = trace.train, trace.test
    _say(args, f"simulated floor: {trace.n_scans} scans, {trace.n_aps} APs; "
               f"fitting a DGLVM (q = 2) on lap 1 ({train.n_scans} scans)")
    model = make_model("dglvm", latent_dim=2, num_inducing=30, max_iter=args.max_iter, seed=args.seed)
    progress = _Progress(model.max_iter, sys.stderr.isatty() and not args.quiet, "dglvm")
    model.callback = progress
    try:
        model.fit(train)
    finally:
        progress.close()
        model.callback = None
    model.save(out)
    write_fit_outputs(out, model, train)
    result = evaluate(model, test)
    write_json(out / "evaluation.json", result)
    heard = (~(train.rssi != train.rssi)).sum(0)
    draw_signal_maps(model, [model.ap_ids_[int(heard.argmax())]], out / "maps")
    write_report(out)
    nn, ate = result["nn_error_m"], result["ate_m"]
    _say(args, f"lap 2 localization: mean error {nn['mean']:.2f} m (median {nn['median']:.2f} m); "
               f"trajectory ATE {ate['rmse']:.2f} m rmse")
    _say(args, f"figures: {out}/trajectory.png, {out}/elbo.png, {out}/maps/; "
               f"report: {out}/report.html")
    return 0


def cmd_reproduce(args):
    from .evaluation.protocol import run_experiment

    run_experiment(
        data=args.data, out=args.out, runs=args.runs, methods=args.methods,
        simulated=args.simulated, quick=args.quick, verbose=not args.quiet,
    )
    return 0


# ---------------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wifislam",
        description="Label-free WiFi-SLAM: recover the walk, a signal map per access point and a "
                    "localizer from unlabelled WiFi scans.",
        epilog=_fmt("""
            typical session:
              wifislam data fetch uw-floor
              wifislam info ~/.cache/wifislam/uw-floor.txt
              wifislam fit ~/.cache/wifislam/uw-floor.txt --method dglvm --out run
              wifislam evaluate run ~/.cache/wifislam/uw-floor.txt
              wifislam report run

            run 'wifislam COMMAND --help' for the options and examples of each command."""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"wifislam {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, func):
        p = sub.add_parser(name, help=help_, description=help_, epilog=_fmt(EXAMPLES[name]),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("--debug", action="store_true", help="show tracebacks on errors")
        p.set_defaults(func=func)
        return p

    p = add("fit", "fit a model on one or more traces and write a run folder", cmd_fit)
    p.add_argument("paths", nargs="+", metavar="PATH", help="scan files or folders (any format)")
    p.add_argument("--method", choices=["isomap", "gplvm", "bgplvm", "dglvm"], default="dglvm",
                   help="model (default: dglvm)")
    p.add_argument("--latent-dim", type=int, metavar="Q",
                   help="latent dimensions (default: 10 for bgplvm/dglvm as in the paper, 2 otherwise)")
    p.add_argument("--inducing", type=int, metavar="M", help="inducing points (default 50)")
    p.add_argument("--diversity", type=float, metavar="LAMBDA",
                   help="weight of the diversity prior (dglvm; default 0.01, the paper's)")
    p.add_argument("--no-dynamics", action="store_true", help="drop the dynamics prior over scan times")
    p.add_argument("--init", choices=["pca", "isomap"], help="initialisation of the latent points")
    p.add_argument("--preprocessing", choices=["uw-classic", "nan-floor", "standardize"],
                   help="RSSI preprocessing (default uw-classic: absent = -92 dBm, (rssi+85)/15)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--max-iter", type=int, metavar="N", help="L-BFGS iterations (default 1000)")
    p.add_argument("--time-budget", type=float, metavar="SECONDS", help="stop fitting after this long")
    p.add_argument("--all-scans", action="store_true", help="fit every scan, ignoring a train split")
    p.add_argument("--resume", action="store_true", help="continue an interrupted fit from DIR")
    p.add_argument("--out", required=True, metavar="DIR", help="run folder to write")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    p = add("localize", "place the scans of a new trace on a fitted model's map", cmd_localize)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    p.add_argument("path", metavar="PATH", help="scan file to localize")
    p.add_argument("--split", default="test", help="split of PATH to use (default test; 'all' = every scan)")
    p.add_argument("--out", metavar="FILE.csv", help="output CSV (default DIR/localized-<trace>.csv)")
    p.add_argument("--tum", metavar="FILE", help="also write the estimate in the TUM format (for evo)")
    p.add_argument("--quiet", action="store_true")

    p = add("evaluate", "error metrics of a fitted model on a trace with ground truth", cmd_evaluate)
    p.add_argument("run", metavar="DIR")
    p.add_argument("path", metavar="PATH")
    p.add_argument("--split", default="test", help="split of PATH (default test; 'all' = every scan)")
    p.add_argument("--json", metavar="FILE", help="where to write the metrics (default DIR/evaluation.json)")

    p = add("map", "draw signal maps (predictive mean and std) over the latent plane", cmd_map)
    p.add_argument("run", metavar="DIR")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--ap", action="append", metavar="ID", help="AP to draw (repeatable)")
    g.add_argument("--all", action="store_true", help="every AP of the model")
    p.add_argument("--out", metavar="DIR", help="output folder (default RUN/maps)")
    p.add_argument("--resolution", type=int, default=60, help="grid points per axis (default 60)")
    p.add_argument("--quiet", action="store_true")

    p = add("demo", "simulate -> fit -> localize -> evaluate on the embedded default floor", cmd_demo)
    p.add_argument("--out", default="wifislam-demo", metavar="DIR", help="output folder (default ./wifislam-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=int, default=300)
    p.add_argument("--quiet", action="store_true")

    p = add("report", "write DIR/report.html: one self-contained page with figures and metrics", cmd_report)
    p.add_argument("run", metavar="DIR")
    p.add_argument("--quiet", action="store_true")

    p = add("info", "summarise scan files: format, scans, APs, duration, RSSI range", cmd_info)
    p.add_argument("paths", nargs="+", metavar="PATH")

    p = add("simulate", "simulate WiFi scans of walks round a building floor", cmd_simulate)
    p.add_argument("--out", required=True, metavar="FILE|DIR", help="CSV file (.gz ok), or a folder for several walks")
    p.add_argument("--layout", choices=["loop", "two_loops", "grid"], default="loop")
    p.add_argument("--laps", type=float, default=2.0)
    p.add_argument("--traces", type=int, default=1, help="number of walks")
    p.add_argument("--aps", type=int, help="number of access points (default 30)")
    p.add_argument("--speed", type=float, default=0.385, help="walking speed, m/s (default: the UW robot's)")
    p.add_argument("--max-aps", type=int, default=15, help="cap on APs reported per scan (0 = none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")

    p = add("data", "download public data sets (with checksum) into the user cache", cmd_data)
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    f = dsub.add_parser("fetch", help="download a data set", epilog=_fmt(EXAMPLES["data"]),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("name", choices=["uw-floor"])
    f.add_argument("--cache", metavar="DIR", help="cache folder (default ~/.cache/wifislam)")
    f.add_argument("--url", help="download from this URL instead (the checksum still applies)")
    f.add_argument("--force", action="store_true", help="download again even if cached")
    f.add_argument("--debug", action="store_true")
    f.set_defaults(func=cmd_data)

    p = add("reproduce", "rerun the paper's experiment (all methods, both directions)", cmd_reproduce)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="PATH", help="uw-floor.txt, a .slam file or any trace with ground truth")
    src.add_argument("--simulated", action="store_true", help="a simulated UW-like floor instead")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--runs", type=int, default=6, help="runs (seeds 0..runs-1), default 6 as the paper")
    p.add_argument("--methods", nargs="+", metavar="NAME", help="subset of methods (default all)")
    p.add_argument("--quick", action="store_true", help="fewer iterations (a smoke test, not the numbers)")
    p.add_argument("--quiet", action="store_true")
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    debug = getattr(args, "debug", False)
    try:
        if args.command in ("fit", "localize", "evaluate", "map", "demo", "reproduce"):
            from ._jax import enable_compilation_cache

            enable_compilation_cache()
        return int(args.func(args) or 0)
    except WifiSlamError as exc:
        if debug:
            raise
        print(f"wifislam {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if debug:
            raise
        print(f"wifislam {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyError as exc:
        if debug:
            raise
        print(f"wifislam {args.command}: error: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 2
