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
        fit_scans=summary.fit_scans,
        walks=summary.walks,
        input_files=[str(f) for f in files] if isinstance(files, list) else [],
        latent_columns=_mapping(summary.latent_columns),
        noise_release=first(mfit.get("noise_release"), summary.noise_release_iteration),
        relative_change=summary.relative_change_last_50,
        max_iter=summary.max_iter,
        preset=summary.preset,
    )


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One ``evaluation*.json`` (written by :func:`wifislam.slam.pipeline.evaluate`)."""

    file: str
    trace: Any
    n_scans: Any
    n_placed: Any
    nn: Mapping | None  # nn_error_m: mean / median / p90 (m); None without training truth
    ate: Mapping | None  # ate_m: the inferred latent trajectory's ATE (rmse, mean, ...)
    ate_metric: Mapping | None  # ate_metric_m: the same in the kernel's metric
    map_dims: Any  # 0-based latent dimensions of z1, z2
    warning: Any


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
    )


@dataclasses.dataclass(frozen=True)
class Results:
    """What the report shows of ``results.json`` (``wifislam reproduce``)."""

    methods: Mapping  # method key -> {"label", "label_free", "forward": {...}, "reverse": {...}}
    settings: Mapping | None
    data: Mapping | None  # ScanTrace.summary() of the whole trace, plus train/test_scans
    quick: bool
    total_time: Any
    version: str | None


def read_results(results: Any) -> Results | None:
    """The facts of a parsed ``results.json`` (a
    :class:`~wifislam.workflow.records.ExperimentResults`), or None when it is not an object."""
    if not isinstance(results, dict):
        return None
    rec = ExperimentResults.from_dict(results)
    return Results(
        methods=rec.methods if isinstance(rec.methods, Mapping) else {},
        settings=_mapping(rec.settings),
        data=_mapping(rec.data),
        quick=_get(rec.settings, "quick") is True,
        total_time=rec.total_time_s,
        version=rec.wifislam_version,
    )


@dataclasses.dataclass(frozen=True)
class ResultColumn:
    """One column of the reproduction table: ``methods[name][direction][key]``."""

    key: str
    label: str
    digits: int = 2


#: The columns of the reproduction table, per direction (results.json's ``methods`` blocks,
#: written by :func:`wifislam.evaluation.protocol.run_experiment`). Each value is a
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
    """What the run was fitted on, in a few words: for many walks the folder and their number."""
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
