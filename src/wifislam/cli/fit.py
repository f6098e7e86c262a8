"""``wifislam fit``: fit a model on traces and write a run folder."""

from __future__ import annotations

import contextlib
import sys

from ..errors import WifiSlamError
from ..models import stages
from ..models.registry import METHODS
from ..workflow.settings import add_fit_arguments
from ._common import Progress, WarningsToStderr, describe_settings, say

EXAMPLES_FIT = """
        examples:
          wifislam fit uw-floor.txt --method dglvm --out runs/uw
          wifislam fit walk1.csv walk2.csv --method bgplvm --latent-dim 2 --out runs/floor3
          wifislam fit big.csv.gz --method dglvm --max-iter 2000 --time-budget 600 --out runs/big
          wifislam fit uw-floor.txt --method dglvm --out runs/uw --resume   # after Ctrl-C
          wifislam fit $DATA/ilc2_site2_F4/imu_wifi/ --out runs/f4   # phone walks: WiFi + steps, metres
          wifislam fit $DATA/ipin2023_track3/logfiles/*Trial02_repetition0[123].txt.gz \\
              --anchors examples/ipin-route02-anchors.csv --out runs/route02   # building frame
          wifislam fit $DATA/ipin2023_track3/logfiles/ --method graphslam --out runs/museum-pg

        ($DATA: where 'wifislam data fetch NAME --dest DIR' put the public data sets.)

        Every scan of every file is fitted, except where the data set defines a protocol
        split: the UW paper file (lap 1 trains, lap 2 tests) and the classic halves of
        Trace-3rdFloor-01 and TwoLoops. The first line says which scans are fitted;
        --all-scans fits all of them, --split NAME another split. Ground truth, when the file
        has it, is never used by the fit: only to draw the aligned map and in evaluation.

        Defaults (--preset recommended): for bgplvm/dglvm a 2-D latent space with the motion
        prior, the best maps measured (see README, "Defaults"); --preset paper gives the
        paper's q=10 model, as 'reproduce' runs it. A fit stopped at --max-iter says how much
        its objective still moved. DIR must be new or empty: --force replaces the run in it,
        --resume continues an interrupted fit.

        Phones (--odometry auto, the default): when every walk has its accelerometer,
        gyroscope and orientation streams (ILC 2.0, IPIN logfiles, CSV + .imu.csv), bgplvm and
        dglvm fuse the steps and headings of pedestrian dead reckoning with the WiFi map: one
        map of all walks, in metres (latent.csv's z1, z2 are x, y). --anchors FILE.csv
        (trace,time,x,y: a few known positions) puts that map, or the pose graph's (--method
        graphslam), in the building's frame. Phone walks also get a signal offset per walk and
        AP, the WiFi loop closures in the objective, and (up to 500 APs) an AP not heard read
        as a censored reading: below the phone's sensitivity, or missed by the scan. The pose
        graph (PDR walks joined by WiFi loop closures, then bent by them scan by scan) is
        faster; its maps were better on the IPIN routes and about as good on the ILC floors
        (README, "Results"); the DGLVM also gives the signal map of every AP. A folder of walks fits every walk
        with enough scans (the others are named in one line), says each stage as it starts,
        and reports which walks WiFi closures joined into one map (walks.csv)."""


def cmd_fit(args):
    from ..workflow.fit_one import prepare_fit

    with WarningsToStderr():
        job = prepare_fit(args)
    with job:  # the run folder is this process's until the run is written
        summary = _fit_and_write(args, job)
    if summary is None or isinstance(summary, int):
        return summary
    return _report_fit(args, job, summary)


def _interrupted(args, job, exc, stage: str | None = None) -> int:
    """Ctrl-C, SIGTERM or SIGHUP during the fit: save the last good parameters for --resume.
    ``stage``: the stage of the fit that was running (:mod:`wifislam.models.stages`), said when
    nothing could be saved."""
    status = getattr(exc, "exit_status", 130)
    how = "terminated" if status != 130 else "interrupted"
    if job.committed:
        print(f"\n{how} after the run was written to {job.out}", file=sys.stderr)
        return status
    if job.last_progress is not None:
        path = job.save_checkpoint()
        print(f"\n{how} at iteration {job.last_progress.n_iter}: last good parameters "
              f"saved in {path}; resume with the same command plus --resume", file=sys.stderr)
        return status
    during = f" at the stage {stage}" if stage else ""
    placed = job.placement.describe() if job.placement is not None else ""
    if placed:
        print(f"\n{how}{during}: {placed} saved in {job.placement.path}; the same command "
              "plus --resume goes on from there", file=sys.stderr)
        return status
    if job.model.supports_resume:
        print(f"\n{how}{during}, before the first iteration: nothing is fitted yet, so nothing "
              "is saved (the same command starts over)", file=sys.stderr)
    else:
        print(f"\n{how}{during}; nothing saved (method {args.method} cannot resume)",
              file=sys.stderr)
    return status


def _resuming(args, job) -> str:
    if not args.resume:
        return ""
    if "resume" in job.fit_kw:
        return f" (resuming at iteration {job.start_iteration})"
    return " (resuming the placement of its walks)"


def _fit_and_write(args, job):
    """Fit, then write the run; the summary, or the exit status of an interruption."""
    model, trace = job.model, job.trace
    say(args, f"fitting {args.method} ({args.preset} settings: {describe_settings(model)}) on "
               f"{job.description}; {trace.n_aps} APs"
               + _resuming(args, job))
    sys.stdout.flush()  # before the progress bar starts on stderr
    progress = Progress(getattr(model, "max_iter", 0),
                         model.supports_callback and sys.stderr.isatty() and not args.quiet,
                         args.method, METHODS[args.method].objective, start=job.start_iteration)

    def finishing(signum):
        print("\nwriting the finished run; it stops once the run folder is complete",
              file=sys.stderr)

    running: list[str] = []  # the stage that runs now, for the message of an interruption
    try:
        with WarningsToStderr(), stages.listening(_stage_printer(args, progress, running)):
            job.run(callback=progress)
        progress.close()
        try:
            return job.write(on_signal=finishing)
        except (WifiSlamError, OSError):  # e.g. a full disk: keep the fit for --resume
            if not job.committed and job.last_progress is not None:
                with contextlib.suppress(OSError, WifiSlamError):
                    path = job.save_checkpoint()
                    print(f"the run could not be written; the fitted parameters are saved in "
                          f"{path} (--resume finishes it)", file=sys.stderr)
            raise
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP (cli._common.Terminated)
        progress.close()
        return _interrupted(args, job, exc, running[-1] if running else None)
    finally:
        progress.close()


def _stage_printer(args, progress, running: list | None = None):
    """What runs before and during the fit, one line per stage on stderr with the seconds since
    the fit started (a TTY or not; nothing with --quiet): a floor's placement can take minutes
    before the first iteration."""
    import time

    t0 = time.perf_counter()

    def said(name: str) -> None:
        if running is not None:
            running.append(f"'{name}' ({time.perf_counter() - t0:.0f} s into the fit)")
        if not args.quiet:
            progress.note(f"[{time.perf_counter() - t0:6.1f} s] {name}")

    return said


def _few(names, k: int = 4) -> str:
    """The first ``k`` of ``names``, then " ..." when there are more."""
    return ", ".join(names[:k]) + (" ..." if len(names) > k else "")


def _report_fit(args, job, summary) -> int:
    """The lines ``fit`` prints after a fit."""
    model, out = job.model, job.out
    label_obj = METHODS[args.method].objective
    if getattr(model, "placement_", None):  # phone walks: how they were placed before the fit
        say(args, model.placement_)
    if getattr(model, "miss_rate_", None) is not None:  # preprocessing "censored"
        say(args, f"APs not heard read as censored: a scan missed {100 * model.miss_rate_:.0f} % "
                   "of the APs it would hear (learned)")
    unit = "epochs" if summary.solver == "svi" else "iterations"
    say(args, f"{summary.iterations} {unit} in {summary.wall_time_s:.1f} s, "
               f"{summary.stop_note()}")
    if summary.walks_joined is not None:  # a map in metres of several walks
        lost = summary.walks_not_placed or []
        alone = summary.walks_placed_alone or []
        tied = len(summary.walks_not_joined or []) - len(lost) - len(alone)
        say(args, f"{summary.walks_joined} of {summary.walks} walks joined into one map by WiFi "
                   "closures the map agrees with"
                   + (f"; {tied} more tied to other walks by such closures, their groups "
                      "placed by the radio model" if tied > 0 else "")
                   + (f"; {len(alone)} placed by the radio model alone, no closure the map "
                      f"agrees with (their place the least sure): {_few(alone)} (walks.csv)"
                      if alone else ""))
        if lost:
            from ..evaluation.diagnosis import SHARED_APS, STRONG_DBM

            say(args, f"{len(lost)} of {summary.walks} walks not placed: they share fewer than "
                       f"{SHARED_APS} APs heard at {STRONG_DBM:g} dBm or louder with the map's "
                       "walks, so no strong reading ties them to it (drawn grey; latent.csv has "
                       f"the radio model's guess): {_few(lost)}")
    if summary.degenerate:  # said as a warning too; here beside the stop note it qualifies
        say(args, f"degenerate map: {summary.degenerate}")
    if summary.objective is not None:
        say(args, f"{label_obj} {summary.objective:.6g}")
    if summary.latent_units == "m" and summary.ate_rigid_m:
        absolute = summary.ate_absolute_m
        say(args, "training map ATE (metres): "
                   f"{summary.ate_rigid_m['rmse']:.2f} m rmse after the best rigid transform"
                   + (f", {absolute['rmse']:.2f} m with no alignment "
                      f"({job.model.frame_source_})" if absolute
                      else "") + f", {summary.ate_m['rmse']:.2f} m after a similarity")
    elif summary.ate_m:
        metric = summary.ate_metric_m
        say(args, "training map ATE after similarity alignment: "
                   f"{summary.ate_m['rmse']:.2f} m rmse (latent coordinates)"
                   + (f", {metric['rmse']:.2f} m (kernel metric)" if metric else ""))
    figs = ", elbo.png" if (out / "elbo.png").exists() else ""
    walks = ", walks.csv" if (out / "walks.csv").exists() else ""
    say(args, f"wrote {out}/model.npz, model.json, latent.csv, fit.json{walks}, "
               f"trajectory.png{figs}")
    return 0


def register(add) -> None:
    """Add this module's subcommands (``add(name, help, func, examples)`` makes one)."""
    p = add("fit", "fit a model on one or more traces and write a run folder", cmd_fit, EXAMPLES_FIT)
    p.add_argument("paths", nargs="+", metavar="PATH", help="scan files or folders (any format)")
    add_fit_arguments(p)  # the options of FIT_SETTINGS (wifislam.workflow.settings)
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")
