"""The ``wifislam`` command line: a thin layer over the Python API.

Every subcommand exits 0 on success and 2 on bad usage or bad input, with a one-line reason on
stderr (add ``--debug`` for the traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import textwrap
import warnings
from pathlib import Path

from . import __version__
from .data.preprocess import PREPROCESSING_METHODS
from .defaults import DEFAULT_MAX_ITER, DEFAULT_PRESET
from .models.registry import METHODS, PRESETS
from .errors import WifiSlamError

EXAMPLES = {
    "fit": """
        examples:
          wifislam fit uw-floor.txt --method dglvm --out runs/uw
          wifislam fit walk1.csv walk2.csv --method bgplvm --latent-dim 2 --out runs/floor3
          wifislam fit big.csv.gz --method dglvm --max-iter 2000 --time-budget 600 --out runs/big
          wifislam fit uw-floor.txt --method dglvm --out runs/uw --resume   # after Ctrl-C

        Every scan of every file is fitted, except where the data set defines a protocol
        split: the UW paper file (lap 1 trains, lap 2 tests) and the classic halves of
        Trace-3rdFloor-01 and TwoLoops. The first line says which scans are fitted;
        --all-scans fits all of them, --split NAME another split. Ground truth, when the file
        has it, is never used by the fit: only to draw the aligned map and in evaluation.

        Defaults (--preset recommended): for bgplvm/dglvm a 2-D latent space with the motion
        prior, the best maps measured (see README, "Defaults"); --preset paper gives the
        paper's q=10 model, as 'reproduce' runs it. A fit stopped at --max-iter says how much
        its objective still moved. DIR must be new or empty: --force replaces the run in it,
        --resume continues an interrupted fit.""",
    "localize": """
        examples:
          wifislam localize runs/uw new-walk.csv --out new-walk-positions.csv   # every scan
          wifislam localize runs/uw uw-floor.txt --tum est.tum     # the fitted file: its test lap
          wifislam localize runs/uw uw-floor.txt --split all --out all.csv

        APs the model never saw are ignored (a warning counts them); a scan sharing no AP with
        the model gets a row with empty cells.

        x, y are the ground-truth position of the nearest training scan in latent space when
        the model's training data had ground truth, else the 2-D latent map coordinates.""",
    "evaluate": """
        examples:
          wifislam evaluate runs/uw uw-floor.txt            # the fitted file: its test lap
          wifislam evaluate runs/uw other-walk.slam --json metrics.json   # every scan
          wifislam evaluate runs/uw lap2.csv --json - | jq .nn_error_m    # JSON on stdout

        Prints a short table and writes DIR/evaluation.json and DIR/localization.png (the
        localized scans against their ground truth, and the error CDF). Scans the model was
        trained on are left out: they would be matched to themselves.

        nn_error_m: the paper's protocol (nearest training latent point's ground truth).
        ate_m: absolute trajectory error of the 2-D latent trajectory after the best
        similarity transform (Umeyama) onto the ground truth.""",
    "map": """
        examples:
          wifislam map runs/uw                    # the AP with the strongest mean signal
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
          wifislam info site2/F4/           # a folder: one summary, then a line per walk""",
    "simulate": """
        examples:
          wifislam simulate --out sim.csv
          wifislam simulate --layout two_loops --laps 3 --seed 4 --out sim.csv.gz
          wifislam simulate --traces 3 --out walks/     # one CSV per walk""",
    "pdr": """
        examples:
          wifislam pdr walk.txt.gz --out track.csv          # an ILC or IPIN log with its IMU lines
          wifislam pdr site2/F4/imu_wifi/ --out f4-steps.csv --heading gyro

        Pedestrian dead reckoning, no WiFi: steps from the accelerometer, step lengths by
        Weinberg's model, headings from the orientation sensor and the gyroscope fused
        (wifislam.data.pdr). One row per step: trace,time,x,y,heading (metres from the walk's
        start, east/north of magnetic north; heading in degrees counter-clockwise from east),
        plus x_true,y_true where the file has ground truth. Also writes TRACK.png: the tracks,
        and each rigidly aligned to its ground truth (the shape the steps alone give).""",
    "data": """
        examples:
          wifislam data fetch uw-floor          # into ~/.cache/wifislam (or $WIFISLAM_CACHE)
          wifislam data fetch uw-floor --url ~/Downloads/uw-floor.txt     # offline""",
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


def _int_at_least(lo: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < lo:
            raise argparse.ArgumentTypeError(f"must be at least {lo}, got {v}")
        return v

    parse.__name__ = f"int>={lo}"
    return parse


_positive_int = _int_at_least(1)


_nonneg_int = _int_at_least(0)


def _float_above(lo: float, inclusive: bool):
    """An argparse type: a finite float > lo (>= lo when ``inclusive``)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        ok = (v >= lo if inclusive else v > lo) and v != float("inf")  # NaN fails both
        if not ok:
            raise argparse.ArgumentTypeError(
                f"must be {'at least' if inclusive else 'more than'} {lo:g}, got {text}")
        return v

    parse.__name__ = f"float{'>=' if inclusive else '>'}{lo:g}"
    return parse


_positive_float = _float_above(0.0, inclusive=False)
_nonneg_float = _float_above(0.0, inclusive=True)


def _load_inputs(paths):
    """``(traces, label)``: every trace of ``paths`` (a folder gives one per walk, in name order)
    and a short name for messages ("uw-floor", "wifi_waypoint_only/ (26 walks)")."""
    from .data import load

    traces = []
    for p in paths:
        t = load(p)
        traces.extend(t if isinstance(t, list) else [t])
    if len(traces) == 1:
        label = traces[0].name
    elif len(paths) == 1:
        label = f"{Path(paths[0]).name}/ ({len(traces)} walks)"
    else:
        label = f"{len(traces)} walks from {len(paths)} paths"
    return traces, label


def _take_split(traces, split: str):
    """Each trace's split ``split`` (``all``: the whole trace); an error naming the file when a
    trace has no such split."""
    if split == "all":
        return list(traces)
    out = []
    for t in traces:
        if split not in t.splits:
            known = ", ".join(sorted(t.splits)) or "none"
            raise WifiSlamError(f"{t.source or t.name}: no split '{split}' (its splits: {known}); "
                                "use --split all, or leave --split out")
        out.append(t.split(split))
    return out


def _join(traces, label):
    from .data import concatenate

    if len(traces) == 1:
        return traces[0]
    return concatenate(traces, name=label.split("/")[0] if "/" in label else label)


def _fit_selection(traces, label, split: str | None):
    """The traces ``fit`` uses and the one-line description of them that it prints first.

    ``split`` None: each file's ``train`` split where its data set defines one (the UW paper
    file, the classic .slam files), else every scan; ``all``: every scan; a name: that split of
    every file (an error where a file has none). Returns ``(traces, description, fit_split)``.
    """
    n_all = sum(t.n_scans for t in traces)
    if split is None:
        split = "train" if any("train" in t.splits for t in traces) else "all"
        if split == "train" and not all("train" in t.splits for t in traces):
            parts = [t.split("train") if "train" in t.splits else t for t in traces]
            n = sum(t.n_scans for t in parts)
            return parts, (f"{label}: {n} of {n_all} scans (the 'train' split of the files that "
                           "have one, all scans of the others; --all-scans for all)"), "train"
    parts = _take_split(traces, split)
    n = sum(t.n_scans for t in parts)
    if split == "all":
        return parts, f"{label}: all {n} scans", "all"
    if len(traces) == 1:
        desc = traces[0].describe_split(split) + ("; --all-scans for all" if split == "train" else "")
    else:
        desc = f"split '{split}' of {label}: {n} of {n_all} scans"
    return parts, desc, split


class _Progress:
    """tqdm progress bar on a terminal, silent otherwise.

    Called as ``callback(iteration, objective)`` after each optimiser iteration. Iterations are
    counted here (a two-stage fit restarts its own count at each stage).
    """

    def __init__(self, total: int, enabled: bool, desc: str, label: str = "ELBO", start: int = 0):
        self.bar = None
        self.count = int(start)
        self.label = label
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total or None, desc=desc, unit="it", leave=True, file=sys.stderr,
                            initial=self.count)

    def __call__(self, iteration: int, objective: float):
        self.count += 1
        if self.bar is not None:
            self.bar.n = min(self.count, self.bar.total) if self.bar.total else self.count
            self.bar.set_postfix_str(f"{self.label} {objective:.4g}", refresh=False)
            self.bar.refresh()

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class _WarningsToStderr:
    """Context manager: hold back the warnings raised inside (a progress bar may be drawing),
    then show them through the command's warning printer (:func:`_print_warnings_as_lines`)."""

    def __enter__(self):
        self._cm = warnings.catch_warnings(record=True)  # keeps the command's filters
        self.caught = self._cm.__enter__()
        return self

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)
        for w in self.caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return False


def _print_warnings_as_lines():
    """Show every warning of a command as one ``warning: ...`` line on stderr (no library path,
    no source line, each text once). Call inside ``warnings.catch_warnings()``."""
    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message).strip()
        text = text.splitlines()[0] if text else ""
        if text and text not in seen:
            seen.add(text)
            print(f"warning: {text}", file=sys.stderr)

    warnings.showwarning = show
    warnings.simplefilter("always")
    for category in (RuntimeWarning, DeprecationWarning, FutureWarning):
        warnings.filterwarnings("ignore", category=category)


def _say(args, msg: str):
    if not getattr(args, "quiet", False):
        print(msg)


def _jax_ready():
    """Set up JAX (its compilation cache) just before the first model is made or loaded, so
    that bad input is reported before the ~2 s of importing JAX."""
    from ._jax import enable_compilation_cache

    enable_compilation_cache()


def _load_run(run_dir):
    _jax_ready()
    from .models.persistence import load_model

    return load_model(run_dir)


def _eval_input(args):
    """The trace ``localize``/``evaluate`` work on, loaded before the model (bad input first)."""
    split = _split_of(args)
    traces, label = _load_inputs([args.path])
    return _join(_take_split(traces, split), label)


# ---------------------------------------------------------------------------- commands
#: ``fit``'s model flags and the constructor setting each one sets.
FIT_FLAGS = (("--latent-dim", "latent_dim"), ("--inducing", "num_inducing"),
             ("--diversity", "diversity"), ("--no-dynamics", "dynamics"),
             ("--motion-prior", "motion_prior"), ("--init", "init"),
             ("--preprocessing", "preprocessing"), ("--seed", "seed"), ("--max-iter", "max_iter"),
             ("--time-budget", "time_budget"))


def _fit_settings(args, trace) -> dict:
    """The model settings the flags give (None = the preset's), checked against the method."""
    from .models.registry import accepts

    values = dict(latent_dim=args.latent_dim, num_inducing=args.inducing, diversity=args.diversity,
                  dynamics=False if args.no_dynamics else None, motion_prior=args.motion_prior,
                  init=args.init, preprocessing=args.preprocessing, seed=args.seed,
                  max_iter=args.max_iter, time_budget=args.time_budget)
    for flag, key in FIT_FLAGS:
        if values[key] is not None and not accepts(args.method, key):
            raise WifiSlamError(f"{flag} does not apply to --method {args.method}")
    if args.inducing is not None and args.inducing > trace.n_scans:
        warnings.warn(f"--inducing {args.inducing} is more than the {trace.n_scans} scans: "
                      f"capped at {trace.n_scans}")
    return values


def _describe_settings(model) -> str:
    """A short list of the settings that matter most, e.g. "q=2, motion prior 1, 400 iterations"."""
    p = model.settings_json()
    bits = [f"q={p['latent_dim']}"] if "latent_dim" in p else []
    if p.get("diversity"):
        bits.append(f"diversity {p['diversity']:g}")
    if "dynamics" in p:
        bits.append("dynamics prior" if p["dynamics"] else "no dynamics prior")
    if p.get("motion_prior"):
        bits.append(f"motion prior {p['motion_prior']:g}")
    if "max_iter" in p:
        bits.append(f"{p['max_iter']} iterations")
    return ", ".join(bits)


def _stop_note(summary) -> str:
    """How the fit ended, and whether stopping at the iteration limit matters (measured: from
    400 to 1000 iterations the ELBO still rises, but the maps got no better on the benchmark
    floors, README "Defaults")."""
    if summary.converged:
        return "converged"
    change = summary.relative_change_last_50
    msg = summary.message
    if change is None or not (change == change):  # NaN: too few iterations to say
        return f"not converged ({msg})"
    how = f"the objective moved by {change:.1e} (relative) over the last 50 iterations"
    if change < SETTLED_CHANGE:
        return f"stopped at the iteration limit; {how}: settled, more iterations change little"
    return (f"stopped at the iteration limit; {how}. Longer fits raise the ELBO further, but "
            "gave no better maps on the benchmark floors (README, 'Defaults'); --max-iter N "
            "runs longer")


#: a relative objective change over 50 iterations below this counts as settled
SETTLED_CHANGE = 1e-4


def cmd_fit(args):
    from .workflow.run_folder import check_run_folder, staged_run

    out = check_run_folder(args.out, force=args.force, resume=args.resume)
    split = "all" if args.all_scans else args.split
    if args.all_scans and args.split not in (None, "all"):
        raise WifiSlamError("--all-scans and --split: give one of them")
    traces, label = _load_inputs(args.paths)
    parts, desc, fit_split = _fit_selection(traces, label, split)
    trace = _join(parts, label)
    _jax_ready()
    from .models.registry import make_model
    from .workflow.outputs import (load_checkpoint, save_checkpoint, write_fit_outputs)

    with _WarningsToStderr():
        settings = _fit_settings(args, trace)
    model = make_model(args.method, args.preset, **settings)
    resumable = model.supports_resume
    if args.resume and not resumable:
        raise WifiSlamError(f"method {args.method} cannot resume an interrupted fit; "
                            "run it again without --resume")
    fit_kw, last = {}, {}
    done = 0
    if resumable:
        fit_kw["checkpoint"] = lambda progress: last.__setitem__("progress", progress)
        if args.resume:
            fit_kw["resume"] = load_checkpoint(out, model.settings_json(), trace.n_scans,
                                               trace.ap_ids, args.method)
            done = fit_kw["resume"].n_iter
    _say(args, f"fitting {args.method} ({args.preset} settings: {_describe_settings(model)}) on "
               f"{desc}; {trace.n_aps} APs"
               + (f" (resuming at iteration {done})" if args.resume else ""))
    sys.stdout.flush()  # before the progress bar starts on stderr
    has_callback = hasattr(model, "callback")
    label_obj = METHODS[args.method].objective
    progress = _Progress(getattr(model, "max_iter", 0),
                         has_callback and sys.stderr.isatty() and not args.quiet, args.method,
                         label_obj, start=done)
    if has_callback:
        model.callback = progress
    try:
        with _WarningsToStderr():
            model.fit(trace, **fit_kw)
    except KeyboardInterrupt:
        progress.close()
        if "progress" in last:
            out.mkdir(parents=True, exist_ok=True)
            path = save_checkpoint(out, last["progress"], model.settings_json(), trace.n_scans,
                                   trace.ap_ids, args.method)
            print(f"\ninterrupted at iteration {last['progress'].n_iter}: last good parameters "
                  f"saved in {path}; resume with the same command plus --resume", file=sys.stderr)
        elif resumable:
            print("\ninterrupted before the first iteration; nothing saved", file=sys.stderr)
        else:
            print(f"\ninterrupted; nothing saved (method {args.method} cannot resume)",
                  file=sys.stderr)
        return 130
    finally:
        progress.close()
        if has_callback:
            model.callback = None
    extra = {"input_files": [str(Path(p).resolve()) for p in args.paths],
             "fit_split": fit_split, "fit_scans": desc, "preset": args.preset}
    with staged_run(out) as stage:
        model.save(stage)
        summary = write_fit_outputs(stage, model, trace, extra)
    _say(args, f"{summary.iterations} iterations in {summary.wall_time_s:.1f} s, "
               f"{_stop_note(summary)}")
    if summary.objective is not None:
        _say(args, f"{label_obj} {summary.objective:.6g}")
    if summary.ate_m:
        metric = summary.ate_metric_m
        _say(args, "training map ATE after similarity alignment: "
                   f"{summary.ate_m['rmse']:.2f} m rmse (latent coordinates)"
                   + (f", {metric['rmse']:.2f} m (kernel metric)" if metric else ""))
    figs = ", elbo.png" if (out / "elbo.png").exists() else ""
    _say(args, f"wrote {out}/model.npz, model.json, latent.csv, fit.json, trajectory.png{figs}")
    return 0


def cmd_localize(args):
    from .evaluation.tum import write_tum

    trace = _eval_input(args)
    model = _load_run(args.run)
    from .workflow.scoring import check_frame, error_summary, training_overlap
    from .workflow.outputs import write_localization_csv

    with _WarningsToStderr():
        loc = model.localize(trace)
        reason = check_frame(model, trace.positions)
        if reason:
            warnings.warn(reason)
    n_placed = int(loc.placed.sum())
    if n_placed == 0:
        raise WifiSlamError(f"none of the {trace.n_scans} scans of {args.path} shares an access "
                            f"point with the model ({len(model.ap_ids_)} APs): nothing placed, "
                            "nothing written")
    out = Path(args.out) if args.out else Path(args.run) / f"localized-{_safe(trace.name)}.csv"
    write_localization_csv(out, model, trace, loc)
    if args.tum:
        write_tum(args.tum, trace.times, loc.positions)
    _say(args, f"placed {n_placed} of {trace.n_scans} scans ({loc.position_source}); "
               f"wrote {out}" + (f" and {args.tum}" if args.tum else ""))
    if model.train_positions_ is None:
        return 0
    overlap = training_overlap(model, trace)
    stats = error_summary(loc, exclude=overlap)
    if overlap.all():
        _say(args, f"no error reported: all {trace.n_scans} scans are the model's training "
                   "scans (each would be matched to itself); localize another walk to measure")
    elif stats is not None:
        left_out = (f"; {int(overlap.sum())} training scans left out" if overlap.any() else "")
        _say(args, f"mean error {stats['mean']:.2f} m, median {stats['median']:.2f} m "
                   f"({stats['n']} scans with ground truth{left_out})")
    return 0


def _split_of(args) -> str:
    """--split, or by default the held-out 'test' part of the file the run was fitted on and
    every scan of any other file."""
    if args.split:
        return args.split
    from .workflow.outputs import default_split

    split = default_split(args.run, args.path)
    if split == "test" and not getattr(args, "quiet", False):
        print(f"note: {args.path} is the run's training file: using its 'test' split "
              "(--split all for every scan)", file=sys.stderr)
    return split


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name)


def _evaluation_table(result) -> str:
    """The few lines ``wifislam evaluate`` prints (the JSON holds everything)."""
    rows = [("scans", f"{result.n_placed} of {result.n_scans} placed"
             + (f", {result.n_training_scans_left_out} training scans left out"
                if result.n_training_scans_left_out else ""))]
    nn = result.nn_error_m
    if nn:
        rows.append(("NN error (paper protocol)", f"mean {nn['mean']:.2f} m, median "
                     f"{nn['median']:.2f} m, p90 {nn['p90']:.2f} m"))
    for key, name in (("ate_m", "map ATE, this trace"), ("ate_metric_m", "  in kernel metric"),
                      ("train_ate_m", "map ATE, training scans"),
                      ("train_ate_metric_m", "  in kernel metric")):
        block = getattr(result, key)
        if block:
            rows.append((name, f"{block['rmse']:.2f} m rmse"))
    width = max(len(k) for k, _ in rows)
    head = f"{result.method} on {result.trace}"
    return "\n".join([head] + [f"  {k:<{width}}  {v}" for k, v in rows])


def cmd_evaluate(args):

    trace = _eval_input(args)
    model = _load_run(args.run)
    from .workflow import figures
    from .workflow.scoring import evaluate, training_overlap

    overlap = training_overlap(model, trace)
    if overlap.all():
        evaluate(model, trace)  # raises: nothing is held out
    with _WarningsToStderr():
        loc = model.localize(trace)
        result = evaluate(model, trace, localization=loc)  # leaves out the training scans
    held_out, loc = trace.subset(~overlap), loc.subset(~overlap)
    run = Path(args.run)
    if args.json == "-":
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    path = result.write(Path(args.json) if args.json else run / "evaluation.json")
    if loc.positions_true is not None and model.train_positions_ is not None:
        fig = figures.plot_localization(loc.positions, loc.positions_true, loc.errors,
                                        title=f"{model.method}: {held_out.name} localized",
                                        segment=held_out.segment)
        figures.save_figure(fig, run / "localization.png")
    print(_evaluation_table(result))
    _say(args, f"wrote {path}" + (" and localization.png" if loc.positions_true is not None
                                  and model.train_positions_ is not None else ""))
    return 0


def cmd_map(args):
    from .workflow.outputs import default_map_ap, draw_signal_maps

    model = _load_run(args.run)
    if args.all:
        aps = list(model.ap_ids_)
    elif args.ap:
        aps = args.ap
    else:
        aps = [default_map_ap(model)]
    out = Path(args.out) if args.out else Path(args.run) / "maps"
    paths = draw_signal_maps(model, aps, out, resolution=args.resolution)
    _say(args, f"wrote {len(paths)} map(s) into {out}")
    return 0


def cmd_report(args):
    from .workflow.report import write_report

    path = write_report(args.run)
    _say(args, f"wrote {path}")
    return 0


def cmd_info(args):
    from .data import format_info

    for path in args.paths:
        traces, label = _load_inputs([path])
        if Path(path).is_dir():
            from .data import format_folder_info

            print(format_folder_info(traces, title=label))
        else:
            print(format_info(traces[0]))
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


def cmd_pdr(args):
    import numpy as np

    from .data.pdr import pdr
    from .io import write_text

    traces, label = _load_inputs(args.paths)
    rows, tracks, truths, names = [], [], [], []
    for trace in traces:
        for w, streams in enumerate(trace.inertial or (None,) * trace.n_segments):
            name = trace.segment_names[w]
            if streams is None:
                warnings.warn(f"{name}: no inertial streams; left out")
                continue
            options = {} if args.weinberg_k is None else {"k": args.weinberg_k}
            track = pdr(streams, heading=args.heading, **options)
            at = np.concatenate([[track.start_time], track.step_times])
            xy = track.positions
            truth = None
            if trace.positions is not None:
                idx = trace.segment == w
                t, pos = trace.times[idx], trace.positions[idx]
                ok = np.isfinite(pos).all(axis=1)
                truth = np.full((len(at), 2), np.nan)
                if ok.sum() >= 2:
                    inside = (at >= t[ok][0]) & (at <= t[ok][-1])
                    for d in range(2):
                        truth[inside, d] = np.interp(at[inside], t[ok], pos[ok, d])
            headings = np.concatenate([[np.nan], np.degrees(track.step_headings)])
            for k in range(1, len(at)):
                row = [name, f"{at[k]:.3f}", f"{xy[k, 0]:.3f}", f"{xy[k, 1]:.3f}",
                       f"{headings[k]:.2f}"]
                if truth is not None:
                    row += ["" if not np.isfinite(v) else f"{v:.3f}" for v in truth[k]]
                rows.append(row)
            tracks.append(xy)
            truths.append(truth)
            names.append(name)
    if not tracks:
        raise WifiSlamError(f"{label}: no walk has inertial streams (accelerometer, gyroscope, "
                            "orientation); PDR needs them")
    has_truth = any(t is not None for t in truths)
    header = "trace,time,x,y,heading" + (",x_true,y_true" if has_truth else "")
    body = [",".join(r + ([""] * 2 if has_truth and len(r) == 5 else [])) for r in rows]
    out = Path(args.out)
    write_text(out, "\n".join([header] + body) + "\n")
    from .workflow import figures

    fig = figures.plot_pdr_tracks(tracks, truths if has_truth else None, names,
                                  title=f"PDR of {label} ({args.heading} heading)")
    figure = out.with_suffix(".png")
    figures.save_figure(fig, figure)
    steps = len(rows)
    dist = sum(float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()) for t in tracks)
    _say(args, f"{len(tracks)} walk(s), {steps} steps, {dist:.0f} m walked; wrote {out} and "
               f"{figure}")
    return 0


def cmd_data(args):
    from .data.fetch import fetch

    path = fetch(args.name, cache=args.cache, url=args.url, force=args.force)
    print(path)
    return 0


def cmd_demo(args):
    from .data.simulator import demo_trace
    from .workflow.run_folder import check_run_folder, staged_run

    out = check_run_folder(args.out, force=True)  # the demo's folder: a rerun replaces its run
    trace = demo_trace(args.seed)
    train, test = trace.train, trace.test
    _jax_ready()
    from .workflow import figures
    from .workflow.report import write_report
    from .models.registry import make_model
    from .workflow.scoring import evaluate
    from .workflow.outputs import (default_map_ap, draw_signal_maps, write_fit_outputs,
                                write_localization_csv)

    model = make_model("dglvm", "recommended", num_inducing=30, max_iter=args.max_iter,
                       seed=args.seed)
    _say(args, f"simulated floor: {trace.n_scans} scans, {trace.n_aps} APs; fitting a DGLVM "
               f"({_describe_settings(model)}) on lap 1 ({train.n_scans} scans)")
    sys.stdout.flush()
    progress = _Progress(model.max_iter, sys.stderr.isatty() and not args.quiet, "dglvm")
    model.callback = progress
    try:
        with _WarningsToStderr():
            model.fit(train)
    finally:
        progress.close()
        model.callback = None
    with _WarningsToStderr():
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
                                      title="demo: lap 2 localized on the lap-1 map"),
            stage / "localization.png")
        draw_signal_maps(model, [default_map_ap(model)], stage / "maps")
    write_report(out)
    nn, ate = result.nn_error_m, result.ate_m
    _say(args, f"lap 2 localization: mean error {nn['mean']:.2f} m (median {nn['median']:.2f} m); "
               f"trajectory ATE {ate['rmse']:.2f} m rmse")
    _say(args, f"figures: {out}/trajectory.png, {out}/elbo.png, {out}/localization.png, "
               f"{out}/maps/; positions: {out}/localized-lap2.csv; report: {out}/report.html")
    return 0


def cmd_reproduce(args):
    from .workflow.experiment import run_experiment

    run_experiment(
        data=args.data, out=args.out, runs=args.runs, methods=args.methods,
        simulated=args.simulated, quick=args.quick, verbose=not args.quiet,
        max_iter=args.max_iter, preprocessing=args.preprocessing,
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
        # SUPPRESS: without the flag here, 'wifislam --debug COMMAND' keeps the top-level value
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
        p.set_defaults(func=func)
        return p

    p = add("fit", "fit a model on one or more traces and write a run folder", cmd_fit)
    p.add_argument("paths", nargs="+", metavar="PATH", help="scan files or folders (any format)")
    p.add_argument("--method", choices=[m for m, info in METHODS.items() if info.label_free],
                   default="dglvm", help="model (default: dglvm)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=DEFAULT_PRESET,
                   help="settings of the model: 'recommended' (default; bgplvm/dglvm: q=2 with "
                        "the motion prior, the best maps measured) or 'paper' (the paper's: q=10, "
                        "no motion prior; what 'reproduce' runs). Flags below override either")
    p.add_argument("--latent-dim", type=_positive_int, metavar="Q",
                   help="latent dimensions (default: 2; 10 with --preset paper for bgplvm/dglvm)")
    p.add_argument("--inducing", type=_positive_int, metavar="M",
                   help="inducing points (bgplvm/dglvm; default 50, capped at the number of scans)")
    p.add_argument("--diversity", type=_nonneg_float, metavar="LAMBDA",
                   help="weight of the diversity prior (dglvm; default 0.01, the paper's)")
    p.add_argument("--no-dynamics", action="store_true", help="drop the dynamics prior over scan times")
    p.add_argument("--motion-prior", type=_nonneg_float, metavar="GAMMA",
                   help="bgplvm/dglvm: weight of the motion prior (few sharp turns, steady pace; "
                        "not in the paper; default 1 with --preset recommended, 0 = off)")
    p.add_argument("--init", choices=["pca", "isomap"], help="initialisation of the latent points")
    p.add_argument("--preprocessing", choices=list(PREPROCESSING_METHODS),
                   help="RSSI preprocessing (default uw-classic: absent = -92 dBm, (rssi+85)/15)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--max-iter", type=_positive_int, metavar="N",
                   help=f"L-BFGS iterations in all (default {DEFAULT_MAX_ITER}, as 'reproduce')")
    p.add_argument("--time-budget", type=_positive_float, metavar="SECONDS", help="stop fitting after this long")
    p.add_argument("--split", metavar="NAME",
                   help="fit this split of every file (an error where a file has none); default: "
                        "a file's 'train' split where its data set defines one (the UW paper "
                        "file: lap 1), else every scan")
    p.add_argument("--all-scans", action="store_true", help="fit every scan, ignoring a train split")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted fit from DIR to --max-iter iterations in all")
    p.add_argument("--force", action="store_true",
                   help="replace the run already in DIR (its model, evaluation, maps, report; "
                        "other files are kept)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="run folder to write (new or empty, unless --force or --resume)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    p = add("localize", "place the scans of a new trace on a fitted model's map", cmd_localize)
    p.add_argument("run", metavar="DIR", help="run folder written by 'wifislam fit'")
    p.add_argument("path", metavar="PATH", help="scan file to localize")
    p.add_argument("--split", metavar="NAME",
                   help="split of PATH to use: train, test or all (default: 'test' when PATH is "
                        "the file the run was fitted on, else all)")
    p.add_argument("--out", metavar="FILE.csv", help="output CSV (default DIR/localized-<trace>.csv)")
    p.add_argument("--tum", metavar="FILE", help="also write the estimate in the TUM format (for evo)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("evaluate", "error metrics of a fitted model on a trace with ground truth", cmd_evaluate)
    p.add_argument("run", metavar="DIR")
    p.add_argument("path", metavar="PATH")
    p.add_argument("--split", metavar="NAME",
                   help="split of PATH: train, test or all (default: 'test' when PATH is the file "
                        "the run was fitted on, else all)")
    p.add_argument("--quiet", action="store_true", help="no notes on stderr")
    p.add_argument("--json", metavar="FILE",
                   help="where to write the metrics as JSON (default DIR/evaluation.json; "
                        "'-' prints the JSON instead of the table)")

    p = add("map", "draw signal maps (predictive mean and std) over the latent plane", cmd_map)
    p.add_argument("run", metavar="DIR")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--ap", action="append", metavar="ID", help="AP to draw (repeatable)")
    g.add_argument("--all", action="store_true", help="every AP of the model")
    p.add_argument("--out", metavar="DIR", help="output folder (default RUN/maps)")
    p.add_argument("--resolution", type=_int_at_least(2), default=60, help="grid points per axis (default 60)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("demo", "simulate -> fit -> localize -> evaluate on the embedded default floor", cmd_demo)
    p.add_argument("--out", default="wifislam-demo", metavar="DIR", help="output folder (default ./wifislam-demo)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER, metavar="N",
                   help=f"L-BFGS iterations (default {DEFAULT_MAX_ITER})")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("report", "write DIR/report.html: one self-contained page with figures and metrics", cmd_report)
    p.add_argument("run", metavar="DIR")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("info", "summarise scan files: format, scans, APs, duration, RSSI range", cmd_info)
    p.add_argument("paths", nargs="+", metavar="PATH")

    p = add("simulate", "simulate WiFi scans of walks round a building floor", cmd_simulate)
    p.add_argument("--out", required=True, metavar="FILE|DIR", help="CSV file (.gz ok), or a folder for several walks")
    p.add_argument("--layout", choices=["loop", "two_loops", "grid"], default="loop")
    p.add_argument("--laps", type=_positive_float, default=2.0, help="laps of the route (default 2)")
    p.add_argument("--traces", type=_positive_int, default=1, help="number of walks")
    p.add_argument("--aps", type=_positive_int, help="number of access points (default 30)")
    p.add_argument("--speed", type=_positive_float, default=0.385, help="walking speed, m/s (default: the UW robot's)")
    p.add_argument("--max-aps", type=_nonneg_int, default=15, help="cap on APs reported per scan (0 = none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("pdr", "pedestrian dead reckoning: steps and headings from a phone's inertial "
                   "streams", cmd_pdr)
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="files or folders with inertial streams (ILC, IPIN, CSV + .imu.csv)")
    p.add_argument("--out", required=True, metavar="TRACK.csv", help="the steps (one row each)")
    p.add_argument("--heading", choices=["fused", "orientation", "gyro"], default="fused",
                   help="heading source (default fused: gyro pulled towards the orientation)")
    p.add_argument("--weinberg-k", type=_positive_float, default=None, metavar="K",
                   help="Weinberg's step-length constant (default 0.40, fitted on the ILC F4 walks)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("data", "download public data sets (with checksum) into the user cache", cmd_data)
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    f = dsub.add_parser("fetch", help="download a data set", epilog=_fmt(EXAMPLES["data"]),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("name", choices=["uw-floor"])
    f.add_argument("--cache", metavar="DIR", help="cache folder (default ~/.cache/wifislam)")
    f.add_argument("--url", metavar="URL|PATH",
                   help="download from this URL, or install a file you already have (a plain "
                        "path or file:///...; offline); the checksum still applies")
    f.add_argument("--force", action="store_true", help="download again even if cached")
    f.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks on errors")
    f.set_defaults(func=cmd_data)

    p = add("reproduce", "rerun the paper's experiment (all methods, both directions)", cmd_reproduce)
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--data", metavar="PATH", help="uw-floor.txt, a .slam file or any trace with ground truth")
    src.add_argument("--simulated", action="store_true", help="a simulated UW-like floor instead")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--runs", type=_positive_int, default=6, help="runs (seeds 0..runs-1), default 6 as the paper")
    p.add_argument("--methods", nargs="+", metavar="NAME", help="subset of methods (default all)")
    p.add_argument("--max-iter", type=_positive_int, default=DEFAULT_MAX_ITER, metavar="N",
                   help=f"L-BFGS iterations per fit of the iterative models (default "
                        f"{DEFAULT_MAX_ITER}, as 'fit')")
    p.add_argument("--preprocessing", choices=list(PREPROCESSING_METHODS),
                   help="RSSI preprocessing of the GP models (GPLVM, Bayesian GPLVM, DGLVM; default "
                        "uw-classic). Isomap and the labelled references keep uw-classic")
    p.add_argument("--quick", action="store_true", help="fewer iterations (a smoke test, not the numbers)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")
    return parser


_TMP_NAME = re.compile(r"(?P<dir>^|[\\/])\.(?P<name>[^\\/]+?)\.[A-Za-z0-9_]{6,}\.tmp$")


def _os_error_text(exc: OSError) -> str:
    """``reason: path`` of an OSError, naming the final file rather than a temporary one."""
    name = exc.filename
    if name is not None:
        name = _TMP_NAME.sub(lambda m: m.group("dir") + m.group("name"), str(name))
    reason = exc.strerror or str(exc)
    return f"{reason}: {name}" if name is not None else reason


def _one_line(text: str) -> str:
    return " ".join(str(text).split()) or "(no message)"


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    0 = success, 2 = bad usage or bad input (one line on stderr), 130 = interrupted, 1 = an
    unexpected internal error (one line; ``--debug`` re-raises every error with its traceback).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help/--version (0) or bad usage (2, argparse printed why)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    debug = getattr(args, "debug", False)
    name = args.command + (f" {args.data_command}" if getattr(args, "data_command", None) else "")
    try:
        with warnings.catch_warnings():
            _print_warnings_as_lines()
            if args.command == "reproduce":
                _jax_ready()
            return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. 'wifislam info DIR | head': the reader left, stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except WifiSlamError as exc:
        if debug:
            raise
        print(f"wifislam {name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # missing files, permissions, a full disk, a file where a folder goes
        if debug:
            raise
        print(f"wifislam {name}: error: {_one_line(_os_error_text(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if debug:
            raise
        print(f"\nwifislam {name}: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: still one line, the traceback with --debug
        if debug:
            raise
        print(f"wifislam {name}: internal error ({type(exc).__name__}): {_one_line(exc)}; "
              "rerun with --debug for the traceback", file=sys.stderr)
        return 1
