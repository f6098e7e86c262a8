"""``wifislam fit-many``: fit many floors or buildings, listed in a manifest, with Dask."""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

from ..workflow.fit_many import SETTING_COLUMNS
from ._common import positive_int, say

EXAMPLES_FIT_MANY = """
        examples:
          wifislam fit-many buildings.csv --out runs/campus              # a LocalCluster
          wifislam fit-many buildings.csv --out runs/campus --workers 2
          wifislam fit-many buildings.csv --out runs/campus --scheduler tcp://10.0.0.5:8786
          wifislam fit-many buildings.csv --out runs/campus --scheduler tls://10.0.0.5:8786 \\
              --tls-ca-file ca.pem --tls-cert client.pem --tls-key client-key.pem
          wifislam fit-many buildings.csv --out runs/campus --force      # refit every floor

        MANIFEST is a CSV file with a header and one row per floor:

          name,paths,max_iter,seed
          floor-a,a/walk1.csv;a/walk2.csv,400,0
          floor-b,b/,,

        name: the floor's sub-folder of DIR (unique; letters, digits, '.', '_', '-'). paths:
        scan files or folders separated by ';', relative to the manifest's folder. Optional
        columns set 'wifislam fit' flags for that row (an empty cell: fit's default):
        {columns}.

        Each floor is fitted exactly as 'wifislam fit PATHS --out DIR/NAME' with its
        settings (the same seed gives the same model), and gets its own report.html. A floor
        that fails is reported (DIR/NAME/error.txt) and the others go on. A rerun skips a
        floor only when it is done (DIR/NAME/fit.json and the model) with the settings its
        row asks for now (method, preset, every option, the paths; recorded in
        DIR/NAME/fit-many.json); a floor done with other settings is refitted, replacing its
        run, and what differs is printed first. --force refits them all (also after editing
        an input file: its contents are not compared). DIR/summary.csv, summary.md and
        index.html (one page for all floors) are written at the end, also after failures.

        Without --scheduler the fits run on a LocalCluster of --workers single-threaded
        processes on this machine, listening on 127.0.0.1 only, with TLS credentials made
        for this run (other users of the machine cannot connect to it) and no dashboard or
        other HTTP server. With --scheduler (tcp://host:port or tls://host:port), the
        cluster's workers need wifislam installed and must see the input files and DIR by
        the same absolute paths; a tls:// scheduler takes --tls-ca-file, --tls-cert and
        --tls-key (PEM files; or Dask's distributed.comm.tls configuration). A tcp://
        scheduler is unauthenticated: anyone who can reach it can run code on its workers.

        Exit status: 0 when every floor is done (fitted now or earlier), 3 when one or more
        floors failed (everything else written), 2 for a bad manifest, bad usage or a
        --scheduler that cannot be used (nothing fitted)."""

#: exit status of a run in which one or more floors failed
EXIT_FLOOR_FAILED = 3


def _progress_line(k: int, n: int, result) -> str:
    """``[3/8] floor-b: done in 12.3 s, map ATE 2.10 m (kernel metric 1.90 m)``."""
    head = f"[{k}/{n}] {result.name}: "
    if result.status == "failed":
        return head + f"failed: {result.error}"
    if result.status == "skipped":
        text = head + "skipped (done by an earlier run with these settings; --force refits)"
    else:
        text = head + f"done in {result.wall_time_s:.1f} s"
    if result.map_ate_m is not None:
        text += f", map ATE {result.map_ate_m:.2f} m"
        if result.map_ate_metric_m is not None:
            text += f" (kernel metric {result.map_ate_metric_m:.2f} m)"
    return text


def cmd_fit_many(args):
    from ..errors import WifiSlamError
    from ..workflow.fit_many import (check_out, check_scheduler_address, default_workers,
                                     fit_many, floors_to_fit, read_manifest, scheduler_security)

    tls = {"--tls-ca-file": args.tls_ca_file, "--tls-cert": args.tls_cert,
           "--tls-key": args.tls_key}
    security = None
    if args.scheduler:
        check_scheduler_address(args.scheduler)
        security = scheduler_security(args.scheduler, args.tls_ca_file, args.tls_cert,
                                      args.tls_key)
    elif any(tls.values()):
        flags = ", ".join(flag for flag, value in tls.items() if value)
        raise WifiSlamError(f"{flags}: for a tls:// --scheduler (the LocalCluster makes its own)")
    floors = read_manifest(args.manifest)
    out = check_out(args.out)
    reasons = floors_to_fit(floors, out, args.force)
    todo = len(reasons)
    workers = min(args.workers, todo) if args.workers else default_workers(todo)
    if todo == 0:
        where = "nothing to fit"
    elif args.scheduler:
        where = f"fitting {todo} on the cluster at {args.scheduler}"
    else:
        where = f"fitting {todo} on a LocalCluster of {workers} worker{'s' * (workers != 1)}"
    say(args, f"{len(floors)} floor{'s' * (len(floors) != 1)} in {args.manifest}; {where}")
    for name, why in reasons.items():
        if why and why != "--force":
            say(args, f"{name}: {why}: refitting it, replacing its run")
    sys.stdout.flush()

    def report(k, n, result):
        line = _progress_line(k, n, result)
        if result.status == "failed":
            print(line, file=sys.stderr)
        else:
            say(args, line)
        for text in result.warnings:
            print(f"warning: {result.name}: {text}", file=sys.stderr)
        sys.stdout.flush()

    results = fit_many(floors, args.out, workers=workers, scheduler=args.scheduler,
                       security=security, force=args.force, on_result=report)
    failed = [r for r in results if r.status == "failed"]
    say(args, f"wrote {Path(args.out) / 'summary.csv'}, summary.md, index.html")
    if failed:
        print(f"wifislam fit-many: {len(failed)} of {len(results)} floors failed: "
              + ", ".join(r.name for r in failed), file=sys.stderr)
        return EXIT_FLOOR_FAILED
    return 0


def _examples() -> str:
    """:data:`EXAMPLES_FIT_MANY` with the manifest's setting columns (one per ``fit`` option)."""
    columns = textwrap.fill(", ".join(SETTING_COLUMNS), width=80, initial_indent=" " * 8,
                            subsequent_indent=" " * 8).strip()
    return EXAMPLES_FIT_MANY.replace("{columns}", columns)


def register(add) -> None:
    """Add this module's subcommand (``add(name, help, func, examples)`` makes one)."""
    p = add("fit-many", "fit many floors or buildings listed in a manifest, in parallel (Dask)",
            cmd_fit_many, _examples())
    p.add_argument("manifest", metavar="MANIFEST",
                   help="CSV file: a header, then one row per floor (name, paths, settings)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: one run folder per floor, the summary and index.html")
    p.add_argument("--workers", type=positive_int, metavar="N",
                   help="worker processes of the LocalCluster (default: the CPU count, at most "
                        "16 and at most the floors to fit)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler (tcp://host:port or tls://host:port; IPv6 "
                        "in brackets) instead of a LocalCluster")
    p.add_argument("--tls-ca-file", metavar="PEM",
                   help="with a tls:// --scheduler: the certificate authority that signed the "
                        "cluster's certificates")
    p.add_argument("--tls-cert", metavar="PEM",
                   help="with a tls:// --scheduler: this client's certificate, signed by that "
                        "authority")
    p.add_argument("--tls-key", metavar="PEM",
                   help="with a tls:// --scheduler: the key of --tls-cert (if not in its file)")
    p.add_argument("--force", action="store_true",
                   help="refit every floor, also those already done")
    p.add_argument("--quiet", action="store_true",
                   help="no progress lines (failures are still reported on stderr)")
