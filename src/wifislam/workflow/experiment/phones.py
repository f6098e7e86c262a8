"""The experiment on phone walks: ``wifislam reproduce --data FOLDER`` for phone data.

The walks of the given files and folders are mapped **jointly**, without labels, by each method;
the joint map is then compared with the ground truth of every scan that has it (IPIN logfiles
have none before their first landmark: those scans are fitted but not scored).

Groups (one joint map each)
    All the walks given form one group (a "floor", named after the folder, or its parent for a
    folder named ``imu_wifi``, ``logfiles`` and the like, or after the first file),
    except IPIN 2023 GetSensorData logfiles, which are grouped by route (``TrialNN`` in the file
    name; group ``IPINNN``), the repetitions of a route projected about **one** origin, that of
    the route's first file (:func:`wifislam.data.formats.ipin.default_origin` of its first
    landmark). Every walk needs its inertial streams and ground truth (a clear error otherwise).

Methods (the rows; :data:`PHONE_METHODS`)
    ``wifi-dglvm``, ``wifi-bgplvm``: WiFi-only DGLVM and Bayesian GPLVM with q = 2 (the
    ``recommended`` preset), a map in latent units; ``pdr-walk``: each walk's PDR track
    rigidly aligned to its own truth, no fit (the shape limit: undeformed PDR walks placed
    perfectly); ``graphslam``: the pose-graph baseline; ``dglvm-odometry``: the DGLVM fused
    with the PDR steps (a map in metres).

Metrics (per group, method and seed)
    :func:`wifislam.evaluation.map_scores.score_map`: the similarity and rigid ATE of the joint
    map (``ate_sim_m``, ``ate_rigid_m``), the no-information level and the ratio (``nil_m``,
    ``ratio``), the walks' shapes (``walk_shape_m``), the share of walks joined (``joined``) and
    the corner-angle error (``corner_deg``); ``joined_graph`` for ``graphslam``: its own
    label-free share (``GraphSLAM.joined_``); ``fit_s``: seconds of the fit.

Writes ``results.json`` (every row, the per-group summary, the settings), ``results.md`` and a
figure per group, ``fig_<group>_maps.png`` (:mod:`.phone_figures`).
"""

from __future__ import annotations

import dataclasses
import os
import platform
import re
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from ... import __version__
from ...data.trace import ScanTrace
from ...errors import DataFormatError, WifiSlamError
from ...evaluation.map_scores import JOIN_FACTOR, JOIN_SLACK_M, score_map
from ...io import write_json, write_text

__all__ = ["PHONE_METHODS", "PhoneMethod", "is_phone_data", "load_phone_groups",
           "run_phone_experiment", "run_phone_groups"]

#: iterations of the iterative methods with ``quick`` (a smoke test, not the numbers)
QUICK_MAX_ITER = 10

_IPIN_ROUTE = re.compile(r"Trial(\d+)", re.IGNORECASE)


@dataclasses.dataclass(frozen=True)
class PhoneMethod:
    """One row of the phone experiment.

    key : stable name (results.json, ``--methods``); label : for tables and figures;
    method, settings : :func:`~wifislam.models.registry.make_model` arguments (method None: no
    model, ``pdr-walk``); metric : whether the map is in metres (then a rigid ATE is reported
    and no mirroring is allowed); seeded : whether the fit depends on the seed.
    """

    key: str
    label: str
    method: str | None
    settings: tuple = ()
    metric: bool = True
    seeded: bool = True


#: The methods (rows), in table order.
PHONE_METHODS: dict[str, PhoneMethod] = {m.key: m for m in (
    PhoneMethod("wifi-dglvm", "DGLVM q=2, WiFi only", "dglvm", (("odometry", False),),
                metric=False),
    PhoneMethod("wifi-bgplvm", "Bayesian GPLVM q=2, WiFi only", "bgplvm", (("odometry", False),),
                metric=False),
    PhoneMethod("pdr-walk", "PDR, each walk aligned to its truth", None, seeded=False),
    PhoneMethod("graphslam", "Pose graph (GraphSLAM)", "graphslam", seeded=False),
    PhoneMethod("dglvm-odometry", "DGLVM + odometry", "dglvm", (("odometry", True),)),
)}


# ---------------------------------------------------------------------------- loading
def _files_of(path: Path) -> tuple[list[Path], bool]:
    """The scan files of ``path`` (a file, or a folder's scan files in name order: hidden files,
    inertial sidecar CSVs and files of no scan format, e.g. ``floor_info.json``, left out) and
    whether it was a folder."""
    from ...data.loaders import scan_files

    if not path.exists():
        raise WifiSlamError(f"{path}: no such file or folder")
    if not path.is_dir():
        return [path], False
    return scan_files(path), True


def is_phone_data(paths) -> bool:
    """Whether ``paths`` are phone walks for :func:`run_phone_experiment` rather than one trace
    for the UW protocol: several paths or a folder always are (the UW protocol takes one file;
    walks without inertial streams then get a clear error there); one file is when it carries
    inertial streams."""
    from ...data import load

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    if len(paths) != 1 or paths[0].is_dir():
        return True
    if not paths[0].exists():
        raise WifiSlamError(f"{paths[0]}: no such file or folder")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = load(paths[0])
    return bool(trace.inertial) and all(s is not None for s in trace.inertial)


def _is_ipin(path: Path) -> bool:
    from ...data.formats import ipin, read_head

    return ipin.sniff(read_head(path))


def load_phone_groups(paths) -> tuple[dict[str, ScanTrace], list[str]]:
    """``(groups, skipped)``: group name -> one trace of its walks (one segment per walk), and
    the files of folders that were left out (``"file: reason"``).

    In a folder, files that are not scan files are left out, and scan files that cannot be made
    into a trace (e.g. fewer than 3 scans) are skipped and listed (printed, and in results.md);
    a file named explicitly must load. IPIN logfiles
    are grouped by route (module docstring), everything else forms one group named after the
    first folder (or file). Raises :class:`WifiSlamError` naming the walks without inertial
    streams or without ground truth.
    """
    from ...data import concatenate, load
    from ...data.formats import ipin

    paths = [Path(p) for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths)]
    if not paths:
        raise WifiSlamError("no data paths given")
    floor_files: list[Path] = []
    routes: dict[str, list[Path]] = {}
    floor_name = None
    for path in paths:
        files, is_dir = _files_of(path)
        for f in files:
            if _is_ipin(f):
                m = _IPIN_ROUTE.search(f.name)
                routes.setdefault(f"IPIN{m.group(1)}" if m else f.name.split(".")[0], []).append(f)
            else:
                floor_files.append(f)
                if floor_name is None:
                    floor_name = _folder_name(path) if is_dir else f.name.split(".")[0]
    skipped: list[str] = []
    groups: dict[str, list[ScanTrace]] = {}
    explicit = {p.resolve() for p in paths if not p.is_dir()}

    def read(f: Path, **options):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return load(f, **options)
        except DataFormatError as exc:
            if f.resolve() in explicit:
                raise
            text = str(exc)
            skipped.append(text if text.startswith(str(f)) else f"{f}: {text}")
            return None

    if floor_files:
        walks = [t for t in (read(f) for f in floor_files) if t is not None]
        if walks:
            groups[_group_name(floor_name, groups)] = walks
    for name in sorted(routes):
        files = sorted(routes[name])
        lm = ipin.read_landmarks(files[0])
        origin = ipin.default_origin(lm.lat[0], lm.lon[0]) if lm.times.size else None
        walks = [t for t in (read(f, origin=origin) for f in files) if t is not None]
        if walks:
            groups[_group_name(name, groups)] = walks
    if not groups:
        raise WifiSlamError(f"no readable phone walk in {', '.join(map(str, paths))}"
                            + (f" (skipped: {'; '.join(skipped[:3])})" if skipped else ""))
    _check_walks([t for walks in groups.values() for t in walks])
    return {name: concatenate(walks, name=name) if len(walks) > 1 else walks[0]
            for name, walks in groups.items()}, skipped


#: folder names that say what a folder holds, not which floor: a group is named after the parent
_GENERIC_FOLDERS = {"imu_wifi", "wifi_waypoint_only", "raw", "data", "logfiles", "walks", "traces"}


def _folder_name(folder: Path) -> str:
    """A group's name from its folder (``ilc2_site2_F4/imu_wifi`` -> ``ilc2_site2_F4``)."""
    folder = folder.resolve()
    if folder.name.lower() in _GENERIC_FOLDERS and folder.parent.name:
        return folder.parent.name
    return folder.name


def _group_name(name: str, taken) -> str:
    name = re.sub(r"[^A-Za-z0-9_.-]+", "-", name or "floor").strip("-") or "floor"
    out, k = name, 2
    while out in taken:
        out, k = f"{name}-{k}", k + 1
    return out


def _check_walks(walks) -> None:
    """A clear error naming the walks without inertial streams or without ground truth."""
    no_imu = [t.source or t.name for t in walks
              if not t.inertial or any(s is None for s in t.inertial)]
    no_truth = [t.source or t.name for t in walks
                if t.positions is None or not np.isfinite(t.positions).all(axis=1).any()]
    problems = []
    for what, names in (("no inertial streams (accelerometer, gyroscope, orientation)", no_imu),
                        ("no ground truth", no_truth)):
        if names:
            head = ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
            problems.append(f"{len(names)} of {len(walks)} walk(s) have {what}: {head}")
    if problems:
        raise WifiSlamError(
            "the phone experiment needs every walk's inertial streams (for PDR) and its ground "
            "truth (to score the maps); " + "; ".join(problems) + ". Load the complete phone "
            "logs (ILC 2.0 imu_wifi files, IPIN logfiles, or a CSV with its walk.imu.csv); the UW "
            "protocol ('reproduce --data uw-floor.txt') takes one trace with ground truth")


def _check_group(name: str, trace: ScanTrace) -> None:
    if trace.positions is None or not np.isfinite(trace.positions).all(axis=1).any():
        raise WifiSlamError(f"group '{name}' has no ground truth; the phone experiment scores "
                            "the maps against it")
    inertial = tuple(trace.inertial or ())
    missing = [trace.segment_names[s] for s in np.unique(trace.segment)
               if s >= len(inertial) or inertial[s] is None]
    if missing:
        raise WifiSlamError(f"group '{name}': walk(s) {', '.join(missing[:5])} have no inertial "
                            "streams; the phone experiment needs them (PDR)")


def pdr_walk_map(trace: ScanTrace) -> np.ndarray:
    """Each walk's PDR track rigidly aligned to its own ground truth (walks with no truth keep
    their dead-reckoned track): the shape limit of undeformed PDR walks."""
    from ...evaluation.metrics import umeyama
    from ...walks.odometry import Odometry

    P = Odometry.from_trace(trace).positions()
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    out = P.copy()
    for w in np.unique(trace.segment):
        rows = trace.segment == w
        k = rows & ok
        if k.any():
            out[rows] = umeyama(P[k], T[k], with_scale=False).apply(P[rows])
    return out


# ---------------------------------------------------------------------------- fitting
def _make(spec: PhoneMethod, seed: int, max_iter: int | None):
    from ...models.registry import accepts, make_model

    kw = {k: v for k, v in spec.settings if accepts(spec.method, k)}
    if accepts(spec.method, "seed"):
        kw["seed"] = seed
    from ...models.registry import METHODS

    # the GP models' recommended settings (q = 2, the motion prior); the others have one preset
    preset = "recommended" if "recommended" in METHODS[spec.method].presets else "paper"
    return make_model(spec.method, preset, max_iter=max_iter, **kw)


def _fit_map(spec: PhoneMethod, trace: ScanTrace, seed: int, max_iter: int | None):
    """``(X (n, 2), extra)``: the joint map of ``spec`` on ``trace`` and method-specific numbers."""
    if spec.method is None:
        return pdr_walk_map(trace), {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = _make(spec, seed, max_iter).fit(trace)
    extra: dict = {}
    if hasattr(model, "joined_"):
        extra["joined_graph"] = float(np.mean(model.joined_))
    if spec.metric:
        X = np.asarray(model.latent_mean_, float)[:, :2]
    else:
        X = np.asarray(model.latent_map(), float)
    return X, extra


# ---------------------------------------------------------------------------- the experiment
def run_phone_experiment(paths, out, runs: int = 1, methods=None, max_iter: int | None = None,
                         verbose: bool = True, quick: bool = False) -> dict:
    """Load the phone walks of ``paths`` (files and folders; :func:`load_phone_groups`), map
    every group by every method, seeds ``0 .. runs-1``, and write ``results.json``,
    ``results.md`` and the figures into ``out``. Returns the results (as in results.json).

    ``methods``: keys of :data:`PHONE_METHODS` (default all); ``max_iter``: iterations of the
    iterative methods (None: each model's default); ``quick``: :data:`QUICK_MAX_ITER`
    iterations (a smoke test, not the numbers).
    """
    _check_options(runs, methods)
    groups, skipped = load_phone_groups(paths)
    if verbose:
        for name, t in groups.items():
            print(f"{name}: {t.n_segments} walk(s), {t.n_scans} scans, {t.n_aps} APs")
        if skipped:  # one line for all (results.md lists every one)
            more = f"; ... and {len(skipped) - 3} more (results.md)" if len(skipped) > 3 else ""
            print(f"skipped {len(skipped)} walk(s): {'; '.join(skipped[:3])}{more}")
    return run_phone_groups(groups, out, runs=runs, methods=methods, max_iter=max_iter,
                            verbose=verbose, quick=quick, skipped=skipped,
                            sources=[str(p) for p in ([paths] if isinstance(paths, (str, Path))
                                                      else paths)])


def _check_options(runs, methods) -> list[str]:
    if int(runs) < 1:
        raise WifiSlamError("--runs must be at least 1")
    keys = list(methods) if methods else list(PHONE_METHODS)
    unknown = [k for k in keys if k not in PHONE_METHODS]
    if unknown:
        raise WifiSlamError(f"unknown method(s) {', '.join(unknown)} for phone data; choose from "
                            f"{', '.join(PHONE_METHODS)}")
    return keys


def run_phone_groups(groups: dict[str, ScanTrace], out, runs: int = 1, methods=None,
                     max_iter: int | None = None, verbose: bool = True, quick: bool = False,
                     skipped=(), sources=(), log: Callable[[str], None] | None = None) -> dict:
    """:func:`run_phone_experiment` on already-loaded groups: name -> one trace of its walks (one
    segment per walk, inertial streams and ground truth)."""
    from .phone_figures import draw_group_maps

    keys = _check_options(runs, methods)
    if not groups:
        raise WifiSlamError("no group of phone walks to map")
    for name, trace in groups.items():
        _check_group(name, trace)
    log = log or (lambda line: print(line, flush=True))
    iters = QUICK_MAX_ITER if quick else max_iter
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    rows: list[dict] = []
    for name, trace in groups.items():
        figure_maps = {}
        for key in keys:
            spec = PHONE_METHODS[key]
            for seed in range(int(runs) if spec.seeded else 1):
                t0 = time.perf_counter()
                X, extra = _fit_map(spec, trace, seed, iters)
                seconds = time.perf_counter() - t0
                s = score_map(X, trace.positions, trace.segment, spec.metric, trace.segment_names)
                aligned = s.pop("aligned")
                if seed == 0:
                    figure_maps[key] = (aligned, s)
                rows.append({"group": name, "method": key, "seed": seed if spec.seeded else None,
                             **s, **extra, "fit_s": seconds})
                if verbose:
                    log(f"{name} {key} seed {seed}: ATE {s['ate_sim_m']:.2f} m (ratio "
                        f"{s['ratio']:.2f}), {seconds:.0f} s")
        draw_group_maps(out / f"fig_{name}_maps.png", name, trace.positions, trace.segment,
                        {PHONE_METHODS[k].label: v for k, v in figure_maps.items()},
                        trace.floor)  # the floors: a panel per floor
    total = time.perf_counter() - t_start
    summary = summarise(rows, groups, keys)
    results = {
        "experiment": "phone walks: joint maps (wifislam reproduce --data on phone data)",
        "data": {name: {"walks": t.n_segments, "scans": t.n_scans, "aps": t.n_aps,
                        "scans_with_truth": int(np.isfinite(t.positions).all(axis=1).sum()),
                        "walk_names": list(t.segment_names)} for name, t in groups.items()},
        "sources": list(sources), "skipped": list(skipped),
        "settings": {"runs": int(runs), "seeds": list(range(int(runs))), "quick": bool(quick),
                     "max_iter": iters,
                     "methods": {k: {"label": PHONE_METHODS[k].label,
                                     "method": PHONE_METHODS[k].method,
                                     **dict(PHONE_METHODS[k].settings)} for k in keys},
                     "joined": f"RMS error under the joint similarity <= {JOIN_FACTOR:g} x the "
                               f"walk's shape error + {JOIN_SLACK_M:g} m"},
        "rows": rows, "summary": summary, "total_time_s": total,
        "wifislam_version": __version__,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
    }
    results = _json_safe(results)
    write_json(out / "results.json", results)
    write_text(out / "results.md", markdown(results, keys))
    if verbose:
        log(f"done in {total:.0f} s; wrote {out / 'results.json'}, {out / 'results.md'} and "
            f"{len(groups)} figure(s)")
    return results


def _json_safe(obj):
    """NaN and infinities as None (JSON has no NaN); numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


#: the numbers of a row that the summary averages over seeds
_NUMBERS = ("ate_sim_m", "ate_rigid_m", "ratio", "joined", "joined_graph", "walk_shape_m",
            "corner_deg", "fit_s")


def summarise(rows, groups, keys) -> dict:
    """group -> method -> {number: {mean, sd, n}} over the seeds, plus ``nil_m`` per group."""
    out: dict = {}
    for name in groups:
        g = {"nil_m": None, "methods": {}}
        for key in keys:
            rs = [r for r in rows if r["group"] == name and r["method"] == key]
            if not rs:
                continue
            g["nil_m"] = rs[0]["nil_m"]
            m = {}
            for num in _NUMBERS:
                v = np.array([r[num] for r in rs if r.get(num) is not None], float)
                v = v[np.isfinite(v)]
                if v.size:
                    m[num] = {"mean": float(v.mean()),
                              "sd": float(v.std(ddof=1)) if v.size > 1 else 0.0, "n": int(v.size)}
            g["methods"][key] = m
        out[name] = g
    return out


def _fmt(cell, digits=2, sd=False) -> str:
    if not cell:
        return "-"
    v = cell["mean"] if isinstance(cell, dict) else cell
    if v is None or not np.isfinite(v):
        return "-"
    text = f"{v:.{digits}f}"
    if sd and isinstance(cell, dict) and cell.get("n", 1) > 1:
        text += f" ± {cell['sd']:.{digits}f}"
    return text


def _is_ipin_group(name: str) -> bool:
    return name.upper().startswith("IPIN")


def markdown(results: dict, keys) -> str:
    """results.md: the summary (IPIN medians over routes, the other floors' ratios), then a
    table per group."""
    s = results["settings"]
    summary = results["summary"]
    lines = ["# Joint maps of phone walks", "",
             f"{len(summary)} group(s); seeds {s['seeds']} of the seeded methods"
             + (" (quick: a smoke test, not the numbers)" if s["quick"] else "")
             + f"; iterations: {s['max_iter'] or 'each model default'}; "
               f"{results['total_time_s']:.0f} s in all.", "",
             "Every scan with ground truth is scored. **ATE sim**: RMS error after the best "
             "similarity transform (mirroring allowed only for the WiFi-only maps, which are in "
             "latent units); **rigid**: after the best rigid transform (maps in metres only); "
             "**nil**: the no-information level (RMS distance of the truth from its centroid); "
             "**ratio** = ATE sim / nil; **joined**: share of walks joined to the main map, one "
             f"definition for every method: a walk is joined when its RMS error under the joint "
             f"similarity alignment is at most {JOIN_FACTOR:g} x its own shape error + "
             f"{JOIN_SLACK_M:g} m (graphslam's own label-free share, the walks in its largest "
             "closure component, in brackets; the test is lenient with a map that bent its "
             "walks, whose own shape error is large too: read it with the walk shape column); "
             "**walk shape**: median over walks of each walk's part of the map rigidly aligned "
             "to its own truth (how much the method bent the walks); **corners**: mean absolute "
             "corner-angle error (degrees) of the aligned map; "
             "**fit s**: seconds per fit. pdr-walk is each walk's PDR track aligned to its own "
             "truth: the shape limit, not a joint map.", ""]
    lines += _summary_lines(summary, keys)
    head = ("| method | ATE sim m | rigid m | ratio | joined | walk shape m | corners ° | "
            "fit s |\n|---|---|---|---|---|---|---|---|")
    for name, g in summary.items():
        d = results["data"][name]
        lines += ["", f"## {name}", "",
                  f"{d['walks']} walks, {d['scans']} scans ({d['scans_with_truth']} with ground "
                  f"truth), {d['aps']} APs; nil = {_fmt(g['nil_m'], 1)} m. Figure: "
                  f"`fig_{name}_maps.png`.", "", head]
        for key in keys:
            m = g["methods"].get(key)
            if m is None:
                continue
            joined = _fmt(m.get("joined"))
            if "joined_graph" in m:
                joined += f" ({_fmt(m['joined_graph'])})"
            lines.append(f"| {key} | {_fmt(m.get('ate_sim_m'), sd=True)} | "
                         f"{_fmt(m.get('ate_rigid_m'))} | {_fmt(m.get('ratio'))} | {joined} | "
                         f"{_fmt(m.get('walk_shape_m'))} | {_fmt(m.get('corner_deg'), 1)} | "
                         f"{_fmt(m.get('fit_s'), 0)} |")
    if results.get("skipped"):
        lines += ["", "Skipped files:", ""] + [f"* {x}" for x in results["skipped"]]
    return "\n".join(lines) + "\n"


def _summary_lines(summary, keys) -> list[str]:
    ipin = [n for n in summary if _is_ipin_group(n)]
    floors = [n for n in summary if not _is_ipin_group(n)]
    lines = ["## Summary", "",
             "The joint maps without labels: ATE after a similarity transform (no mirror for a "
             "map in metres), and its ratio to the no-information level (the truth's RMS "
             "distance from its centroid).", ""]

    def value(name, key, num):
        cell = summary[name]["methods"].get(key, {}).get(num)
        return cell["mean"] if cell else float("nan")

    if ipin:
        lines += [f"IPIN: median over {len(ipin)} route(s) ({', '.join(ipin)}).", "",
                  "| method | median ATE sim m | median ratio | median joined |",
                  "|---|---|---|---|"]
        for key in keys:
            a = np.array([value(n, key, "ate_sim_m") for n in ipin])
            if not np.isfinite(a).any():
                continue
            r = np.array([value(n, key, "ratio") for n in ipin])
            j = np.array([value(n, key, "joined") for n in ipin])
            lines.append(f"| {key} | {_fmt(np.nanmedian(a))} | {_fmt(np.nanmedian(r))} | "
                         f"{_fmt(np.nanmedian(j))} |")
        lines.append("")
    if floors:
        lines += ["| method | " + " | ".join(f"{n} ratio (ATE m)" for n in floors) + " |",
                  "|---" * (len(floors) + 1) + "|"]
        for key in keys:
            cells = [f"{_fmt(value(n, key, 'ratio'))} ({_fmt(value(n, key, 'ate_sim_m'))})"
                     for n in floors]
            lines.append(f"| {key} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines
