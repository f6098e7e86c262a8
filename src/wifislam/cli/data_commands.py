"""``wifislam info``, ``simulate``, ``pdr``, ``data fetch``: work on data files, no model."""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from ..defaults import WEINBERG_K
from ..errors import WifiSlamError
from ._common import (fmt, load_inputs, nonneg_int, positive_float, positive_int, say)

EXAMPLES_INFO = """
        examples:
          wifislam info uw-floor.txt TwoLoops.slam
          wifislam info $DATA/ilc2_site2_F4/imu_wifi/   # a folder: one summary, then a line per walk"""

EXAMPLES_SIMULATE = """
        examples:
          wifislam simulate --out sim.csv
          wifislam simulate --layout two_loops --laps 3 --seed 4 --out sim.csv.gz
          wifislam simulate --traces 3 --out walks/     # one CSV per walk"""

EXAMPLES_PDR = """
        examples:
          wifislam pdr walk.txt.gz --out track.csv          # an ILC or IPIN log with its IMU lines
          wifislam pdr $DATA/ilc2_site2_F4/imu_wifi/ --out f4-steps.csv --heading gyro

        Pedestrian dead reckoning, no WiFi: steps from the accelerometer, step lengths by
        Weinberg's model, headings from the orientation sensor and the gyroscope fused
        (wifislam.walks.pdr). One row per step: trace,time,x,y,heading (metres from the walk's
        start, east/north of magnetic north; heading in degrees counter-clockwise from east),
        plus x_true,y_true where the file has ground truth. Also writes TRACK.png: the tracks,
        and each rigidly aligned to its ground truth (the shape the steps alone give)."""

EXAMPLES_DATA = """
        examples:
          wifislam data fetch --list                      # the data sets, sizes, sources, licences
          wifislam data fetch uw-floor                    # into ~/.cache/wifislam (or $WIFISLAM_CACHE)
          wifislam data fetch ilc2_site2_F4 ipin2023_track3 --dest data    # data/ilc2_site2_F4/ ...
          wifislam data fetch ipin2023_track3 --from ../shared/data --dest data   # a local copy
          wifislam data fetch uw-floor --url ~/Downloads/uw-floor.txt     # offline

        A phone data set lands in DEST/NAME/ (walks in imu_wifi/ or logfiles/, gzip, with the
        lines wifislam reads), each file checked against the registry's size and sha256, written
        to a temporary file and renamed when complete: a rerun skips the files already there.
        --from DIR installs from a local copy: a mirror in this layout (DIR/NAME/...) or a clone
        of the upstream repository."""


def cmd_info(args):
    from ..data import format_info

    for path in args.paths:
        traces, label = load_inputs([path])
        if Path(path).is_dir():
            from ..data import format_folder_info

            print(format_folder_info(traces, title=label))
        else:
            print(format_info(traces[0]))
        print()
    return 0


def cmd_simulate(args):
    from ..data.export import write_wide_csv
    from ..data.simulator import make_floor, simulate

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
        say(args, f"wrote {p}: {t.n_scans} scans, {t.n_aps} APs, ground truth x,y")
    return 0


def _pdr_walks(args):
    """``(walks, label)``: every walk of the inputs with its inertial streams, WiFi or not, as
    ``(trace or None, walk index, streams or None, name)``; walks with too few WiFi scans for a
    trace come with no trace (no ground truth)."""
    short: list = []  # PDR needs no WiFi scan
    traces, label = load_inputs(args.paths, skipped=short)
    walks = [(trace, w, streams, trace.segment_names[w]) for trace in traces
             for w, streams in enumerate(trace.inertial or (None,) * trace.n_segments)]
    walks += [(None, 0, exc.inertial, exc.name or Path(exc.path).name) for exc in short]
    if short:
        say(args, f"{len(short)} walk(s) with too few WiFi scans for a map: dead reckoning "
                   "only, no ground truth to score them")
    return walks, label


def _truth_at(trace, w, at):
    """The walk's ground truth interpolated at the step times ``at`` (None without any)."""
    import numpy as np

    if trace is None or trace.positions is None:
        return None
    idx = trace.segment == w
    t, pos = trace.times[idx], trace.positions[idx]
    ok = np.isfinite(pos).all(axis=1)
    truth = np.full((len(at), 2), np.nan)
    if ok.sum() >= 2:
        inside = (at >= t[ok][0]) & (at <= t[ok][-1])
        for d in range(2):
            truth[inside, d] = np.interp(at[inside], t[ok], pos[ok, d])
    return truth


def _floor_at(trace, w, at):
    """The walk's floor at the step times ``at`` (None without floors): the floor of the scans
    with a known floor before and after each time when both are on the same floor, NaN
    elsewhere (between floors, before the first or after the last of them)."""
    import numpy as np

    if trace is None or trace.floor is None:
        return None
    idx = trace.segment == w
    t, fl = trace.times[idx], trace.floor[idx]
    known = ~np.isnan(fl)
    t, fl = t[known], fl[known]
    out = np.full(len(at), np.nan)
    if t.size:
        before = np.searchsorted(t, at, side="right") - 1
        after = np.searchsorted(t, at, side="left")
        ok = (before >= 0) & (after < t.size)
        b, a = before[ok], after[ok]
        out[np.flatnonzero(ok)] = np.where(fl[b] == fl[a], fl[b], np.nan)
    return out


def cmd_pdr(args):
    import numpy as np

    from ..walks.pdr import pdr
    from ..io import write_text

    walks, label = _pdr_walks(args)
    rows, tracks, truths, names, floors = [], [], [], [], []
    for trace, w, streams, name in walks:
        if streams is None:
            warnings.warn(f"{name}: no inertial streams; left out")
            continue
        options = {} if args.weinberg_k is None else {"k": args.weinberg_k}
        track = pdr(streams, heading=args.heading, **options)
        at = np.concatenate([[track.start_time], track.step_times])
        xy = track.positions
        truth = _truth_at(trace, w, at)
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
        floors.append(_floor_at(trace, w, at))
    if not tracks:
        raise WifiSlamError(f"{label}: no walk has inertial streams (accelerometer, gyroscope, "
                            "orientation); PDR needs them")
    has_truth = any(t is not None for t in truths)
    header = "trace,time,x,y,heading" + (",x_true,y_true" if has_truth else "")
    body = [",".join(r + ([""] * 2 if has_truth and len(r) == 5 else [])) for r in rows]
    out = Path(args.out)
    write_text(out, "\n".join([header] + body) + "\n")
    from ..workflow import figures

    fig = figures.plot_pdr_tracks(tracks, truths if has_truth else None, names,
                                  title=f"PDR of {label} ({args.heading} heading)",
                                  floors=floors if any(f is not None for f in floors) else None)
    figure = out.with_suffix(".png")
    figures.save_figure(fig, figure)
    steps = len(rows)
    dist = sum(float(np.linalg.norm(np.diff(t, axis=0), axis=1).sum()) for t in tracks)
    say(args, f"{len(tracks)} walk(s), {steps} steps, {dist:.0f} m walked; wrote {out} and "
               f"{figure}")
    return 0


def cmd_data(args):
    from ..data.datasets import datasets, fetch_dataset
    from ..data.fetch import DATASETS, fetch

    phone = datasets()
    if args.list:
        _list_datasets(DATASETS, phone)
        return 0
    if not args.names:
        raise WifiSlamError("data fetch: give a data set NAME (wifislam data fetch --list shows "
                            "them)")
    known = sorted(DATASETS) + list(phone)
    unknown = [n for n in args.names if n not in known]
    if unknown:
        raise WifiSlamError(f"data fetch: unknown data set {unknown[0]!r} (known: "
                            f"{', '.join(known)})")
    for name in args.names:
        if name in DATASETS:
            url = args.url
            if args.source is not None and url is None:
                url = str(_single_file_in(Path(args.source).expanduser(), name,
                                          DATASETS[name]["filename"]))
            print(fetch(name, cache=args.dest, url=url, force=args.force))
            continue
        report = fetch_dataset(name, dest=args.dest, source=args.source, base_url=args.url,
                               force=args.force,
                               progress=None if args.quiet else
                               (lambda line: print(line, file=sys.stderr, flush=True)))
        print(report.summary(name))
    return 0


def _single_file_in(folder: Path, name: str, filename: str) -> Path:
    """The single-file data set ``name`` in the local copy ``folder`` (``folder/filename``, or
    in one of its sub-folders, as ``../shared/data/uw_robot_wireless/uw-floor.txt``)."""
    if (folder / filename).is_file():
        return folder / filename
    hits = sorted(folder.glob(f"*/{filename}")) if folder.is_dir() else []
    if not hits:
        raise WifiSlamError(f"data fetch: no {filename} in {folder} or its sub-folders "
                            f"(the file of {name!r})")
    return hits[0]


def _list_datasets(single, phone) -> None:
    for name, spec in single.items():
        print(f"{name:<17} {spec['filename']}: the UW robot trace (Ferris, Fox & Lawrence 2007); "
              f"sha256 {spec['sha256'][:12]}...")
        print(f"{'':<17} {spec['url']}")
    for name, ds in phone.items():
        walks = sum(f.filter is not None for f in ds.files)
        print(f"{name:<17} {ds.title}: {walks} walks + {len(ds.files) - walks} files, "
              f"{ds.size / 1e6:.0f} MB uncompressed")
        print(f"{'':<17} from {ds.homepage}")
        print(f"{'':<17} licence: {ds.licence}")
        print(f"{'':<17} cite: {ds.citation}")


def register(add) -> None:
    """Add this module's subcommands (``add(name, help, func, examples)`` makes one)."""
    p = add("info", "summarise scan files: format, scans, APs, duration, RSSI range", cmd_info, EXAMPLES_INFO)
    p.add_argument("paths", nargs="+", metavar="PATH")

    p = add("simulate", "simulate WiFi scans of walks round a building floor", cmd_simulate, EXAMPLES_SIMULATE)
    p.add_argument("--out", required=True, metavar="FILE|DIR", help="CSV file (.gz ok), or a folder for several walks")
    p.add_argument("--layout", choices=["loop", "two_loops", "grid"], default="loop")
    p.add_argument("--laps", type=positive_float, default=2.0, help="laps of the route (default 2)")
    p.add_argument("--traces", type=positive_int, default=1, help="number of walks")
    p.add_argument("--aps", type=positive_int, help="number of access points (default 30)")
    p.add_argument("--speed", type=positive_float, default=0.385, help="walking speed, m/s (default: the UW robot's)")
    p.add_argument("--max-aps", type=nonneg_int, default=15, help="cap on APs reported per scan (0 = none)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("pdr", "pedestrian dead reckoning: steps and headings from a phone's inertial "
                   "streams", cmd_pdr, EXAMPLES_PDR)
    p.add_argument("paths", nargs="+", metavar="PATH",
                   help="files or folders with inertial streams (ILC, IPIN, CSV + .imu.csv)")
    p.add_argument("--out", required=True, metavar="TRACK.csv", help="the steps (one row each)")
    p.add_argument("--heading", choices=["fused", "orientation", "gyro"], default="fused",
                   help="heading source (default fused: gyro pulled towards the orientation)")
    p.add_argument("--weinberg-k", type=positive_float, default=None, metavar="K",
                   help="Weinberg's step-length constant (default "
                        f"{WEINBERG_K:g}, fitted on training walks: see "
                        "wifislam.walks.pdr)")
    p.add_argument("--quiet", action="store_true", help="no messages on stdout")

    p = add("data", "download public data sets (checked by sha256) into the cache or a folder", cmd_data, EXAMPLES_DATA)
    dsub = p.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    f = dsub.add_parser("fetch", help="download a data set", epilog=fmt(EXAMPLES_DATA),
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("names", nargs="*", metavar="NAME",
                   help="data sets to install (--list shows them)")
    f.add_argument("--list", action="store_true", help="list the data sets and exit")
    f.add_argument("--dest", "--cache", dest="dest", metavar="DIR",
                   help="folder that gets the data (default ~/.cache/wifislam or "
                        "$WIFISLAM_CACHE); a phone set goes into DIR/NAME/")
    f.add_argument("--from", dest="source", metavar="DIR",
                   help="install from a local copy, no network: a folder in this layout "
                        "(e.g. ../shared/data) or a clone of the upstream repository")
    f.add_argument("--url", metavar="URL|PATH",
                   help="uw-floor: download from this URL, or install a file you already have "
                        "(a plain path or file:///...; offline). A phone set: the base URL of a "
                        "mirror of its upstream repository. The checksums still apply")
    f.add_argument("--quiet", action="store_true", help="no line per file on stderr")
    f.add_argument("--force", action="store_true",
                   help="install again even files already there and complete")
    f.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                   help="show tracebacks on errors")
    f.set_defaults(func=cmd_data)
