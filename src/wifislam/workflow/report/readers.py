"""What the report reads from a run folder: ``model.json``, ``fit.json``,
``evaluation*.json`` and ``results.json`` as small views, and the ``model.npz`` check.

Every key the report reads from a run's files is named in this module, and only here.
"""

from __future__ import annotations

import dataclasses
import json
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import WifiSlamError
from ..records import Evaluation as EvaluationRecord
from ..records import ExperimentResults, FitSummary
from .html import _is_number


def _get(obj: Any, *keys: str, default: Any = None) -> Any:
    for key in keys:
        if not isinstance(obj, Mapping) or key not in obj:
            return default
        obj = obj[key]
    return obj


def _read_json(path: Path, notes: list[str]) -> Any:
    """Parsed JSON, or None (with a note) when the file is missing or unreadable."""
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        notes.append(f"{path.name} could not be read ({exc}); it is left out.")
        return None


def _stat(block: Any, key: str = "mean") -> Any:
    """``block[key]`` when block is a dict, the number itself when it is one."""
    if isinstance(block, Mapping):
        return block.get(key)
    return block if _is_number(block) else None


@dataclasses.dataclass(frozen=True)
class ModelInfo:
    """What the report shows of ``model.json`` (:mod:`wifislam.models.persistence`)."""

    method: str | None
    train_name: str | None
    ap_ids: list
    arrays: list | None  # the names model.npz must hold
    settings: Mapping | None
    preprocessing: Mapping | None
    version: str | None  # wifislam version that fitted the model


def read_model(model: Mapping) -> ModelInfo:
    """The facts of a parsed ``model.json``."""
    ap_ids, arrays = model.get("ap_ids"), model.get("arrays")
    return ModelInfo(
        method=model.get("method"),
        train_name=model.get("train_name"),
        ap_ids=[str(a) for a in ap_ids] if isinstance(ap_ids, list) else [],
        arrays=[str(a) for a in arrays] if isinstance(arrays, list) else None,
        settings=_mapping(model.get("settings")),
        preprocessing=_mapping(model.get("preprocessing")),
        version=model.get("wifislam_version"),
    )


@dataclasses.dataclass(frozen=True)
class FitInfo:
    """What ``model.json`` (its ``fit`` block) and ``fit.json`` say about the fit.

    ``model.json`` wins where both have a value; every field may be None (or empty).
    """

    method: str | None
    n_iter: Any
    wall_time: Any
    converged: Any
    message: Any
    history: list
    data: Mapping | None  # fit.json "data": ScanTrace.summary() of the training scans
    ate: Mapping | None  # training map's ATE, latent coordinates
    ate_metric: Mapping | None  # the same in the kernel's metric
    fit_scans: Any  # e.g. "lap 1 of uw-floor: 215 of 394 scans"
    walks: Any  # a count, or the walks' names
    input_files: list
    latent_columns: Mapping | None  # {"z1": "latent dim 4", "z2": "latent dim 1"}
    noise_release: Any  # iteration at which the noise variance was released
    relative_change: Any  # relative objective change over the last 50 iterations
    max_iter: Any
    preset: Any
    latent_units: Any  # "m" for a map in metres (the odometry model, the pose graph)
    ate_rigid: Mapping | None  # a map in metres: ATE after the best rigid transform
    ate_absolute: Mapping | None  # ... and with no alignment, when anchors placed it
    anchors: Mapping | None  # {"file", "count"} of the anchors the fit used
    stop_note: str | None  # how the fit ended, in wifislam fit's words (FitSummary.stop_note)
    #: a map in metres of several walks: how many were joined, and the names of those not
    #: joined and not placed (:mod:`wifislam.evaluation.diagnosis`); None where not recorded
    walks_joined: Any = None
    walks_not_joined: list | None = None
    walks_not_placed: list | None = None
    walks_placed_alone: list | None = None


def read_fit(model: Mapping | None, fit: Any) -> FitInfo:
    """The fit's facts from ``model.json`` (may be None) and ``fit.json`` (a
    :class:`~wifislam.workflow.records.FitSummary`; may be None)."""
    model = model if isinstance(model, Mapping) else {}
    mfit = model.get("fit") if isinstance(model.get("fit"), Mapping) else {}
    summary = FitSummary.from_dict(fit) if isinstance(fit, dict) else FitSummary()
    history = mfit.get("objective_history")
    if not isinstance(history, list) or not history:
        history = summary.elbo_history
    files = summary.input_files

    def first(*values):
        return next((v for v in values if v is not None), None)

    ended = dataclasses.replace(summary, converged=first(mfit.get("converged"), summary.converged),
                                message=first(mfit.get("message"), summary.message))
    return FitInfo(
        method=first(model.get("method"), summary.method),
        n_iter=first(mfit.get("n_iter"), summary.iterations),
        wall_time=first(mfit.get("wall_time"), summary.wall_time_s),
        converged=first(mfit.get("converged"), summary.converged),
        message=first(mfit.get("message"), summary.message),
        history=history if isinstance(history, list) else [],
        data=_mapping(summary.data),
        ate=_mapping(summary.ate_m),
        ate_metric=_mapping(summary.ate_metric_m),
        fit_scans=_without_flags(summary.fit_scans),
        walks=summary.walks,
        input_files=[str(f) for f in files] if isinstance(files, list) else [],
        latent_columns=_mapping(summary.latent_columns),
        noise_release=first(mfit.get("noise_release"), summary.noise_release_iteration),
        relative_change=summary.relative_change_last_50,
        max_iter=summary.max_iter,
        preset=summary.preset,
        latent_units=summary.latent_units,
        ate_rigid=_mapping(summary.ate_rigid_m),
        ate_absolute=_mapping(summary.ate_absolute_m),
        anchors=_mapping(summary.anchors),
        stop_note=ended.stop_note() if ended.converged is not None else None,
        walks_joined=summary.walks_joined,
        walks_not_joined=_names(summary.walks_not_joined),
        walks_not_placed=_names(summary.walks_not_placed),
        walks_placed_alone=_names(summary.walks_placed_alone),
    )


def _names(value: Any) -> list | None:
    """A list of walk names as strings, or None (absent or not a list)."""
    return [str(v) for v in value] if isinstance(value, list) else None


def _without_flags(text: Any) -> Any:
    """fit.json's ``fit_scans`` without the command-line hint ``wifislam fit`` adds to it
    ("...: 215 of 394 scans; --all-scans for all")."""
    if isinstance(text, str) and "; --" in text:
        return text[:text.index("; --")]
    return text


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One ``evaluation*.json`` (written by :func:`wifislam.workflow.evaluate.evaluate`)."""

    file: str
    trace: Any
    n_scans: Any
    n_placed: Any
    nn: Mapping | None  # nn_error_m: mean / median / p90 (m); None without training truth
    ate: Mapping | None  # ate_m: the inferred latent trajectory's ATE (rmse, mean, ...)
    ate_metric: Mapping | None  # ate_metric_m: the same in the kernel's metric
    map_dims: Any  # 0-based latent dimensions of z1, z2
    warning: Any
    #: map_error_m (a map in metres): the localized scans' error in the map's frame
    map_error: Mapping | None = None


def read_evaluation(file: str, ev: Any) -> Evaluation | None:
    """The facts of one evaluation file (a :class:`~wifislam.workflow.records.Evaluation`), or
    None when it is not a JSON object."""
    if not isinstance(ev, dict):
        return None
    rec = EvaluationRecord.from_dict(ev)
    return Evaluation(
        file=file,
        trace=rec.trace if rec.trace is not None else file,
        n_scans=rec.n_scans,
        n_placed=rec.n_placed,
        nn=_mapping(rec.nn_error_m),
        ate=_mapping(rec.ate_m),
        ate_metric=_mapping(rec.ate_metric_m),
        map_dims=rec.map_dims or None,
        warning=rec.warning,
        map_error=_mapping(rec.map_error_m),
    )


@dataclasses.dataclass(frozen=True)
class PhoneGroup:
    """One group (a floor, an IPIN route) of the phone experiment's ``results.json``: one
    joint map per method (:func:`wifislam.workflow.experiment.phones.run_phone_groups`)."""

    name: str
    walks: Any  # walks in the group
    scans: Any
    scans_with_truth: Any
    aps: Any
    nil: Any  # the no-information level (m)
    #: method key -> {number: {"mean", "sd", "n"}} over the seeds (:data:`PHONE_COLUMNS` keys)
    methods: Mapping
    #: method key -> the first seed's walks: [{"walk", "shape_m", "joint_m", "joined"}, ...]
    per_walk: Mapping


@dataclasses.dataclass(frozen=True)
class PhoneResults:
    """The phone experiment's ``results.json`` (``wifislam reproduce --data`` on phone walks)."""

    groups: list  # of PhoneGroup, in the file's order
    labels: Mapping  # method key -> label, in table order
    joint: frozenset  # the method keys that map without labels (pdr-walk is aligned to truth)
    skipped: list  # files left out, with their reasons
    joined_rule: Any  # settings "joined": when a walk counts as joined


@dataclasses.dataclass(frozen=True)
class Results:
    """What the report shows of ``results.json`` (``wifislam reproduce``): the UW protocol's
    ``methods`` table, or (``phone`` not None, then ``methods`` is empty and ``data`` None)
    the phone experiment's groups."""

    methods: Mapping  # method key -> {"label", "label_free", "forward": {...}, "reverse": {...}}
    settings: Mapping | None
    data: Mapping | None  # ScanTrace.summary() of the whole trace, plus train/test_scans
    quick: bool
    total_time: Any
    version: str | None
    phone: PhoneResults | None = None


def read_results(results: Any) -> Results | None:
    """The facts of a parsed ``results.json`` (a
    :class:`~wifislam.workflow.records.ExperimentResults`, or the phone experiment's layout:
    ``rows`` and a per-group ``summary``), or None when it is not an object."""
    if not isinstance(results, dict):
        return None
    rec = ExperimentResults.from_dict(results)
    phone = _read_phone(rec)
    return Results(
        methods=rec.methods if isinstance(rec.methods, Mapping) and phone is None else {},
        settings=_mapping(rec.settings),
        data=_mapping(rec.data) if phone is None else None,
        quick=_get(rec.settings, "quick") is True,
        total_time=rec.total_time_s,
        version=rec.wifislam_version,
        phone=phone,
    )


def _read_phone(rec: ExperimentResults) -> PhoneResults | None:
    """The phone layout of ``results.json``, or None when it has another."""
    summary = rec.extra.get("summary")
    if rec.methods or not isinstance(summary, Mapping) or not summary \
            or not all(isinstance(_get(g, "methods"), Mapping) for g in summary.values()):
        return None
    specs = _get(rec.settings, "methods")
    specs = specs if isinstance(specs, Mapping) else {}
    keys = list(specs) + [k for g in summary.values() for k in g["methods"] if k not in specs]
    labels = {k: str(_get(specs, k, "label", default=k) or k) for k in dict.fromkeys(keys)}
    # a method with no model (pdr-walk, "method": null) is aligned to each walk's truth
    joint = frozenset(k for k in labels if k not in specs or _get(specs, k, "method") is not None)
    rows = rec.extra.get("rows")
    rows = [r for r in rows if isinstance(r, Mapping)] if isinstance(rows, list) else []
    groups = []
    for name, g in summary.items():
        data = _get(rec.data, name)
        per_walk = {}
        for r in rows:  # the first seed's row of each method
            walks = r.get("walks")
            if r.get("group") == name and r.get("method") not in per_walk \
                    and isinstance(walks, list):
                per_walk[r.get("method")] = [w for w in walks if isinstance(w, Mapping)]
        groups.append(PhoneGroup(
            name=str(name), walks=_get(data, "walks"), scans=_get(data, "scans"),
            scans_with_truth=_get(data, "scans_with_truth"), aps=_get(data, "aps"),
            nil=g.get("nil_m"), methods=g["methods"], per_walk=per_walk,
        ))
    skipped = rec.extra.get("skipped")
    return PhoneResults(groups=groups, labels=labels, joint=joint,
                        skipped=[str(x) for x in skipped] if isinstance(skipped, list) else [],
                        joined_rule=_get(rec.settings, "joined"))


@dataclasses.dataclass(frozen=True)
class PhoneColumn:
    """One column of a phone group's table: ``summary[group]["methods"][method][key]``, a
    ``{"mean", "sd", "n"}`` block over the seeds; ``best``: the lowest joint map is in bold."""

    key: str
    label: str
    digits: int = 2
    best: bool = True


#: The columns of the phone experiment's table (results.json's per-group ``summary``, written
#: by :func:`wifislam.workflow.experiment.phones.summarise`); ``joined`` is a share of walks,
#: ``joined_graph`` the pose graph's own share, shown with it.
PHONE_COLUMNS = (
    PhoneColumn("ate_sim_m", "Joint map ATE, similarity (m)"),
    PhoneColumn("ate_rigid_m", "Joint map ATE, rigid (m)"),
    PhoneColumn("ratio", "Ratio to no-information"),
    PhoneColumn("joined", "Walks joined", best=False),
    PhoneColumn("walk_shape_m", "Walk shape ATE, median (m)"),
    PhoneColumn("corner_deg", "Corners (\u00b0)", 0),
    PhoneColumn("fit_s", "Fit time (s)", 1, best=False),
)
PHONE_JOINED_GRAPH = "joined_graph"


@dataclasses.dataclass(frozen=True)
class ResultColumn:
    """One column of the reproduction table: ``methods[name][direction][key]``."""

    key: str
    label: str
    digits: int = 2


#: The columns of the reproduction table, per direction (results.json's ``methods`` blocks,
#: written by :func:`wifislam.workflow.experiment.run_experiment`). Each value is a
#: ``{"mean", "std", "runs"}`` block over the seeds (a bare number is accepted too).
RESULT_COLUMNS = (
    ResultColumn("nn_error_m", "NN error (m)"),
    ResultColumn("nn_median_m", "NN median (m)"),
    ResultColumn("ate_train_m", "Map ATE (m)"),
    ResultColumn("ate_train_metric_m", "Map ATE, metric (m)"),
    ResultColumn("ate_test_m", "Test ATE (m)"),
    ResultColumn("corners_train_deg", "Corners (\u00b0)", 0),
    ResultColumn("corners_train_metric_deg", "Corners, metric (\u00b0)", 0),
    ResultColumn("fit_time_s", "Fit time (s)", 2),
)
#: The two directions of the experiment: (key in results.json, heading).
RESULT_DIRECTIONS = (("forward", "lap 1 \u2192 lap 2 (forward)"),
                     ("reverse", "lap 2 \u2192 lap 1 (reverse)"))


def _result_block(entry: Any, direction: str, key: str) -> Any:
    return _get(entry, direction, key)


def _result_runs(entry: Any, direction: str) -> int | None:
    """Number of runs (seeds) behind a method's numbers in one direction."""
    runs = _get(entry, direction, "nn_error_m", "runs")
    return len(runs) if isinstance(runs, list) and runs else None


def _result_label(name: str, entry: Any) -> str:
    label = _get(entry, "label")
    return str(label) if isinstance(label, str) and label else str(name)


def _label_free(entry: Any) -> bool:
    return _get(entry, "label_free") is not False


@dataclasses.dataclass(frozen=True)
class Inertial:
    """The training data's inertial streams (``data.inertial`` of fit.json:
    :meth:`wifislam.data.trace.ScanTrace.inertial_summary`)."""

    walks: Any  # walks that have inertial streams
    streams: list  # (name, median rate in Hz, samples or None), in the file's order


def read_inertial(block: Any) -> Inertial | None:
    """The view of a ``data.inertial`` block, or None when it is not one. A stream's value is
    its rate in Hz, or ``{"rate_hz", "samples"}``."""
    if not isinstance(block, Mapping) or not block:
        return None
    streams = block.get("streams")
    rows = []
    for name, v in (streams.items() if isinstance(streams, Mapping) else ()):
        rate = _get(v, "rate_hz") if isinstance(v, Mapping) else v
        rows.append((str(name), rate if _is_number(rate) else None,
                     _get(v, "samples") if isinstance(v, Mapping) else None))
    return Inertial(walks=block.get("walks"), streams=rows)


def _mapping(value: Any) -> Mapping | None:
    return value if isinstance(value, Mapping) and value else None


def _walk_count(info: FitInfo) -> int | None:
    """Number of walks fitted: fit.json ``walks`` (a count or a list), else ``data.segments``."""
    walks = info.walks
    if _is_number(walks):
        return int(walks)
    if isinstance(walks, (list, tuple)):
        return len(walks)
    seg = _get(info.data, "segments")
    return int(seg) if _is_number(seg) else None


def _walk_names(info: FitInfo) -> list[str]:
    walks = info.walks
    if isinstance(walks, (list, tuple)):
        return [str(_get(w, "name", default=w)) if isinstance(w, Mapping) else str(w)
                for w in walks]
    return []


def _folder_of(info: FitInfo, data: Mapping | None) -> str | None:
    """The folder the walks came from: the one input folder, or the sources' common parent."""
    paths = list(info.input_files)
    if len(paths) != 1:
        source = _get(data, "source")
        if isinstance(source, str) and ";" in source:
            paths = [p for p in source.split(";") if p]
        if len(paths) > 1:
            try:
                common = os.path.commonpath(paths)
            except ValueError:  # mixed absolute / relative paths
                return None
            paths = [common]
    if len(paths) == 1 and paths[0]:
        return os.path.basename(os.path.normpath(paths[0])) or paths[0]
    return None


def _trace_name(model: ModelInfo | None, info: FitInfo, results: Results | None,
                run_dir: Path) -> str:
    """What the run was fitted on, in a few words: for many walks the folder and their number;
    for the phone experiment its groups."""
    if results is not None and results.phone is not None and results.phone.groups:
        names = [g.name for g in results.phone.groups]
        more = f" (+{len(names) - 3} more)" if len(names) > 3 else ""
        return ", ".join(names[:3]) + more
    data = info.data or (results.data if results else None)
    walks = _walk_count(info) if info.data is not None else _get(data, "segments")
    if _is_number(walks) and walks > 1:
        folder = _folder_of(info, data)
        if folder:
            return f"{folder}, {int(walks)} walks"
        return f"{int(walks)} walks"
    train = model.train_name if model else None
    return str(train or _get(data, "name") or run_dir.name)


# --------------------------------------------------------------------------- model.npz


def _check_model_arrays(run_dir: Path, model: ModelInfo, notes: list[str]) -> None:
    """Raise :class:`WifiSlamError` when ``model.npz`` is not a readable npz archive.

    A cheap check: the archive's table of contents and CRCs are read, the arrays are not
    loaded into a model. A missing ``model.npz`` is only noted (the report needs none).
    """
    path = run_dir / "model.npz"
    if not path.exists():
        notes.append("model.npz not found: the model cannot be loaded from this folder "
                     "(`wifislam localize`/`evaluate` need it).")
        return
    try:
        archive = np.load(path, allow_pickle=False)
        if not hasattr(archive, "files"):  # one .npy array
            raise ValueError("one array, not an archive of arrays")
        with archive:
            names = set(archive.files)
        with zipfile.ZipFile(path) as zf:
            broken = zf.testzip()  # reads every member and checks its CRC
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise WifiSlamError(f"{path}: corrupt model arrays, not a readable .npz archive ({exc}); "
                            "refit the model") from None
    if broken is not None:
        raise WifiSlamError(f"{path}: corrupt model arrays ({broken} fails its checksum); "
                            "refit the model")
    missing = sorted(set(model.arrays) - names) if model.arrays is not None else []
    if missing:
        raise WifiSlamError(f"{path}: arrays named in model.json are missing: "
                            f"{', '.join(map(str, missing[:5]))}; refit the model")


# --------------------------------------------------------------------------- model.json


def _read_model(run_dir: Path) -> Mapping | None:
    """model.json as a dict; None when it is absent but results.json is there."""
    model_path = run_dir / "model.json"
    if not model_path.is_file():
        if (run_dir / "results.json").is_file():
            return None  # a `wifislam reproduce` folder
        raise WifiSlamError(
            f"{run_dir}: no model.json (nor results.json), so this is not a run directory "
            "(write one with `wifislam fit ... --out DIR` or `wifislam reproduce --out DIR`)"
        )
    try:
        model = json.loads(model_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WifiSlamError(f"{model_path}: cannot be read as JSON ({exc})") from None
    if not isinstance(model, Mapping):
        raise WifiSlamError(f"{model_path}: expected a JSON object, got {type(model).__name__}")
    return model
