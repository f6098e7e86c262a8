"""A self-contained HTML report of one run directory.

:func:`write_report` reads what a run left in its folder and writes ``report.html`` beside it:
a single page with inline CSS and every figure embedded as a ``data:`` URI, so it opens offline
and can be mailed or archived as one file. A run folder of ``wifislam fit`` (``model.json``) or
of ``wifislam reproduce`` (``results.json``) is reported; each other piece is shown when present
and otherwise replaced by a one-line note.

==========================  ===============================================================
``model.json``              method, version, settings, AP list, preprocessing, fit summary
``model.npz``               checked to open as an npz archive holding the arrays model.json
                            names (not loaded); a corrupt one fails the report
``fit.json``                ELBO history, iterations, wall time, training-data summary, the
                            training map's ATE (latent and metric), the scans fitted
``evaluation*.json``        ``wifislam evaluate``: NN localization error and ATE (latent and
                            metric) on a trace, one row per file
``localization*.png``       ``wifislam evaluate``: localized scans against ground truth and
                            their error CDF, shown with the evaluation
``results.json``            ``wifislam reproduce``: method x (forward, reverse) mean ± std of
                            NN error, map ATE (latent, metric), corner angles, fit time
``*.png``, ``maps/*.png``   figures, with a caption per known file name
==========================  ===============================================================

Every key read from these files is named once, in the readers below (:func:`read_model`,
:func:`read_fit`, :func:`read_evaluation`, :func:`read_results` and :data:`RESULT_COLUMNS`).
``report.png`` (a screenshot of the report itself, see ``benchmarks/render_report.py``) is
never embedded.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as _dt
import html
import json
import math
import os
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import WifiSlamError
from ..io import write_text
from .records import Evaluation as EvaluationRecord
from .records import ExperimentResults, FitSummary

__all__ = ["write_report", "render_report", "REPORT_NAME", "read_model", "read_fit",
           "read_evaluation", "read_results", "RESULT_COLUMNS"]

REPORT_NAME = "report.html"
_SCREENSHOT_NAME = "report.png"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_DASH = "\u2014"


# --------------------------------------------------------------------------- small helpers


def _e(value: Any) -> str:
    """Escape anything for HTML text or a quoted attribute."""
    return html.escape(str(value), quote=True)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _num(value: Any, digits: int = 3) -> str:
    """A number shown with ``digits`` significant-ish decimals; anything else as text."""
    if value is None:
        return _DASH
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}".replace(",", "\u2009")
    if isinstance(value, float):
        if not math.isfinite(value):
            return _DASH if math.isnan(value) else ("\u221e" if value > 0 else "\u2212\u221e")
        a = abs(value)
        if a != 0 and (a >= 1e6 or a < 1e-3):
            return f"{value:.{digits}g}"
        if a >= 1000:
            return f"{value:,.1f}".replace(",", "\u2009")
        return f"{value:.{digits}f}" if a < 10 else f"{value:.{max(digits - 1, 1)}f}"
    return str(value)


def _value(value: Any) -> str:
    """Escaped HTML for a settings / summary value (nested containers as compact JSON)."""
    if isinstance(value, (Mapping, list, tuple)):
        try:
            text = json.dumps(value, sort_keys=True, default=str)
        except (TypeError, ValueError):
            text = str(value)
        if len(text) > 300:
            text = text[:297] + "..."
        return f"<code>{_e(text)}</code>"
    if isinstance(value, str):
        return _e(value) if value else _DASH
    if isinstance(value, float) and math.isfinite(value):
        return _e(repr(value))  # settings as given: 0.5, not 0.500
    return _e(_num(value))


def _seconds(value: Any) -> str:
    if not _is_number(value) or not math.isfinite(value):
        return _DASH
    if value >= 120:
        return f"{value:.1f} s ({value / 60:.1f} min)"
    return f"{value:.2f} s"


_LABELS = {"rmse": "RMSE", "p90": "p90", "p95": "p95", "p50": "p50", "std": "std"}


def _label(key: str) -> str:
    if str(key).lower() in _LABELS:
        return _LABELS[str(key).lower()]
    text = str(key).replace("_", " ").strip()
    return text[:1].upper() + text[1:]


def _caption(path: Path) -> str:
    text = path.stem.replace("_", " ").replace("-", " ")
    text = " ".join(text.split())
    return text[:1].upper() + text[1:]


def _note(text: str) -> str:
    return f'<p class="note">{_e(text)}</p>'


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


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    """An HTML table; ``headers`` are plain text, ``rows`` already-escaped HTML cells."""
    cls_attr = f' class="{_e(cls)}"' if cls else ""
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f"<table{cls_attr}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _kv_table(pairs: Sequence[tuple[str, str]]) -> str:
    """A two-column key/value table; keys plain text, values already-escaped HTML."""
    body = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in pairs)
    return f'<table class="kv"><tbody>{body}</tbody></table>'


def _stat(block: Any, key: str = "mean") -> Any:
    """``block[key]`` when block is a dict, the number itself when it is one."""
    if isinstance(block, Mapping):
        return block.get(key)
    return block if _is_number(block) else None


def _metres(value: Any) -> str:
    """A metric with two decimals (escaped); a dash for missing or non-finite values."""
    if not _is_number(value) or not math.isfinite(value):
        return _DASH if not isinstance(value, str) else _e(value)
    return _e(f"{float(value):.2f}")


# --------------------------------------------------------------------------- readers
#
# Every key the report reads from a run's files is named in this section, and only here.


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


# --------------------------------------------------------------------------- sections


def _section(title: str, anchor: str, body: str) -> str:
    return f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>{body}</section>'


def _splits(value: Any) -> str | None:
    """``{"train": 215, "test": 179}`` as "train 215, test 179"; None when there is none."""
    if not isinstance(value, Mapping) or not value:
        return None
    return ", ".join(f"{k} {_num(v)}" for k, v in value.items())


def _source(value: Any) -> str:
    """A trace's source; several files (joined by ';') as their number and folder."""
    if isinstance(value, str) and ";" in value:
        paths = [p for p in value.split(";") if p]
        try:
            common = os.path.commonpath(paths)
        except ValueError:
            common = ""
        where = f" in {common}" if common else ""
        return _e(f"{len(paths)} files{where}")
    return _value(value)


#: Rows of the data table: key of ScanTrace.summary() (fit.json / results.json ``data``)
#: -> (label, how to show it). Keys not listed are shown after these, by name.
_DATA_ROWS = {
    "name": ("Trace", _value),
    "source": ("Source", _source),
    "format": ("Format", _value),
    "scans": ("Scans", _value),
    "aps": ("Access points", _value),
    "segments": ("Walks", _value),
    "duration_s": ("Duration", _seconds),
    "scan_interval_s": ("Scan interval", _seconds),
    "mean_aps_per_scan": ("Mean APs per scan", lambda v: _e(_num(v, 2))),
    "rssi_min_dbm": ("RSSI min", lambda v: _e(f"{_num(v, 1)} dBm")),
    "rssi_max_dbm": ("RSSI max", lambda v: _e(f"{_num(v, 1)} dBm")),
    "ground_truth": ("Ground truth", _value),
    "interpolated_positions": ("Interpolated positions", _value),
    "splits": ("Splits", lambda v: _e(_splits(v))),
    "train_scans": ("Training scans", _value),
    "test_scans": ("Test scans", _value),
}


def _data_section(model: ModelInfo | None, info: FitInfo, results: Results | None,
                  name: str) -> str:
    data = info.data or (results.data if results else None)
    pairs: list[tuple[str, str]] = []
    if data is not None:
        many = _is_number(data.get("segments")) and data["segments"] > 1
        for key, val in list(_DATA_ROWS.items()) + [(k, None) for k in data if k not in _DATA_ROWS]:
            if key not in data:
                continue
            if key == "splits" and _splits(data[key]) is None:
                continue  # no split: no row
            if key == "segments" and not many:
                continue  # one walk: nothing to say
            if key == "name" and many:
                pairs.append(("Trace", _e(name)))  # not the walks' ids joined by '+'
                continue
            label, show = val if val is not None else (_label(key), _value)
            pairs.append((label, show(data[key])))
    if info.fit_scans is not None:
        pairs.insert(1 if pairs else 0, ("Fitted on", _value(info.fit_scans)))
    names = _walk_names(info)
    if names:
        more = f" \u2026 (+{len(names) - 6} more)" if len(names) > 6 else ""
        shown = ", ".join(names[:6]) + more
        pairs.append((f"Walks ({len(names)})", f"<code>{_e(shown)}</code>"))
    elif _is_number(info.walks) and not (data and "segments" in data):
        pairs.append(("Walks", _value(info.walks)))
    ap_ids = model.ap_ids if model else []
    if ap_ids:
        shown = ", ".join(str(a) for a in ap_ids[:8])
        more = f" \u2026 (+{len(ap_ids) - 8} more)" if len(ap_ids) > 8 else ""
        pairs.append((f"Model APs ({len(ap_ids)})", f"<code>{_e(shown + more)}</code>"))
    body = _kv_table(pairs) if pairs else ""
    if data is None:
        body += _note("No training-data summary (fit.json is missing or has no 'data').")
    return _section("Data", "data", body)


_ATE_KEYS = ("rmse", "mean", "median", "p90")


def _ate_row(title: str, ate: Mapping) -> list[str]:
    row = [_e(title)] + [_metres(ate.get(k)) for k in _ATE_KEYS]
    mirrored = ate.get("reflected")
    row.append(_e("yes" if mirrored else "no") if isinstance(mirrored, bool) else _DASH)
    return row


def _evaluation_table(evaluations: Sequence[Evaluation]) -> str:
    rows = []
    for ev in evaluations:
        scans = _num(ev.n_scans)
        if _is_number(ev.n_placed) and ev.n_placed != ev.n_scans:
            scans += f" ({_num(ev.n_placed)} placed)"
        dims = ev.map_dims
        dims_text = (", ".join(str(int(d) + 1) for d in dims)
                     if isinstance(dims, list) and all(_is_number(d) for d in dims) else _DASH)
        rows.append([
            _value(ev.trace), _e(scans),
            _metres(_get(ev.nn, "mean")), _metres(_get(ev.nn, "median")),
            _metres(_get(ev.nn, "p90")),
            _metres(_get(ev.ate, "rmse")), _metres(_get(ev.ate_metric, "rmse")),
            _metres(_get(ev.ate, "median")), _metres(_get(ev.ate_metric, "median")),
            _e(dims_text), f'<span class="n">{_e(ev.file)}</span>',
        ])
    headers = ["Trace", "Scans", "NN mean", "NN median", "NN p90", "ATE RMSE", "ATE metric RMSE",
               "ATE median", "ATE metric median", "Latent dims of z1, z2", "File"]
    html_ = _table(headers, rows, "num")
    for ev in evaluations:
        if ev.warning:
            html_ += _note(f"{ev.file}: {ev.warning}")
    return html_


def _cell(block: Any, digits: int) -> str:
    """``mean ± std`` of a results.json block (no ± for a spread of zero); a dash without one."""
    mean = _stat(block, "mean")
    if not _is_number(mean) or not math.isfinite(mean):
        return _DASH
    text = f"{float(mean):.{digits}f}"
    std = block.get("std") if isinstance(block, Mapping) else None
    if _is_number(std) and math.isfinite(std) and std > 0:
        text += f" \u00b1 {float(std):.{digits}f}"
    return _e(text)


def _results_tables(methods: Mapping) -> str:
    """One table per direction; the lowest mean of the label-free methods per column in bold."""
    parts = []
    for direction, heading in RESULT_DIRECTIONS:
        if not any(isinstance(_get(e, direction), Mapping) for e in methods.values()):
            continue
        best: dict[str, float] = {}
        for entry in methods.values():
            if not _label_free(entry):
                continue
            for col in RESULT_COLUMNS:
                m = _stat(_result_block(entry, direction, col.key))
                if _is_number(m) and math.isfinite(m):
                    best[col.key] = min(best.get(col.key, math.inf), float(m))
        rows = []
        for name, entry in methods.items():
            label = _result_label(name, entry)
            head = f"<b>{_e(label)}</b>"
            if label != name:
                head += f' <span class="n">{_e(name)}</span>'
            runs = _result_runs(entry, direction)
            row = [head, _e(str(runs)) if runs else _DASH]
            for col in RESULT_COLUMNS:
                block = _result_block(entry, direction, col.key)
                cell = _cell(block, col.digits)
                m = _stat(block)
                if (_label_free(entry) and len(methods) > 1 and _is_number(m)
                        and float(m) == best.get(col.key)):
                    cell = f'<span class="best">{cell}</span>'
                row.append(cell)
            rows.append(row)
        parts.append(f"<h4>{_e(heading)}</h4>")
        parts.append('<div class="scroll">'
                     + _table(["Method", "Runs"] + [c.label for c in RESULT_COLUMNS], rows, "num")
                     + "</div>")
    return "".join(parts)


def _metrics_section(info: FitInfo, evaluations: list[Evaluation], results: Results | None,
                     localization: list[str]) -> str:
    parts: list[str] = []

    ate_rows = [_ate_row(t, a) for t, a in (("latent map", info.ate),
                                              ("metric map", info.ate_metric)) if a]
    if ate_rows:
        parts.append("<h3>Training trajectory (ATE after similarity alignment, m)</h3>")
        parts.append(_table(["Map"] + [_label(k) for k in _ATE_KEYS] + ["Mirrored"], ate_rows,
                            "num"))
        text = "Latent map: the two map dimensions z1, z2 as fitted"
        if info.ate_metric:
            text += "; metric map: each divided by its kernel length scale"
        parts.append(_note(text + "."))

    if evaluations:
        parts.append("<h3>Evaluation (errors in metres)</h3>")
        parts.append('<div class="scroll">' + _evaluation_table(evaluations) + "</div>")
    elif results is None:
        parts.append(_note("No evaluation*.json in this run (run `wifislam evaluate`)."))
    if localization:
        parts.append("<h3>Localized test scans against ground truth, and their error CDF</h3>")
        parts.extend(localization)

    if results is not None and results.methods:
        parts.append("<h3>Reproduction (results.json): mean \u00b1 std over runs</h3>")
        if results.quick:
            parts.append(_note("Quick mode (few iterations): a smoke test, not the real numbers."))
        parts.append(_results_tables(results.methods))
        parts.append(_note("NN: the paper's protocol (each test scan takes the ground truth of "
                           "the nearest training latent point). Map ATE: the training map after "
                           "similarity alignment (metric: in the kernel's metric). Test ATE: the "
                           "other lap's inferred trajectory. Corners: mean error of the turn "
                           "angles at the true corners. Bold: the best label-free method."))
        if results.settings:
            parts.append(
                "<details><summary>Reproduction settings</summary>"
                + _kv_table([(str(k), _value(v)) for k, v in results.settings.items()])
                + "</details>"
            )
    elif results is not None:
        parts.append(_note("results.json has no 'methods' table."))
    return _section("Metrics", "metrics", "".join(parts))


def _png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels from a PNG's IHDR chunk, or None."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return (w, h) if w > 0 and h > 0 else None


#: Captions of the figures the wifislam commands write, in the order they are shown.
CAPTIONS = {
    "trajectory.png": "Latent trajectory of the training scans (z1, z2), and the same "
                      "trajectory aligned to the ground truth",
    "elbo.png": "ELBO per iteration",
    "localization.png": "Localized scans against ground truth, and their error CDF",
    "fig1_signal_map.png": "Fig. 1: GP signal map of one access point over the floor "
                           "(predictive mean and std), with the walked path",
    "fig2_latent_priors.png": "Fig. 2: latent points of lap 1 under each prior setting, "
                              "coloured by time",
    "fig3_trajectories.png": "Fig. 3: each method's map of lap 1 aligned to the ground truth",
    "fig3_trajectories_metric.png": "Fig. 3, metric: the maps in the kernel's metric, aligned "
                                    "to the ground truth",
    "fig4_errors.png": "Fig. 4: mean localization error per method (lap 1 \u2192 lap 2)",
    "fig_error_cdf.png": "Localization error CDF per method (lap 1 \u2192 lap 2, seed 0)",
}
_NON_BAYESIAN_OBJECTIVE = "Objective per iteration"


def _caption_of(rel: str, method: str | None, ap_names: Mapping[str, str]) -> str:
    """The caption of the figure at ``rel`` (a path relative to the run folder)."""
    name = rel.rsplit("/", 1)[-1]
    if rel == "elbo.png" and method not in (None, "bgplvm", "dglvm"):
        return _NON_BAYESIAN_OBJECTIVE
    if rel in CAPTIONS:
        return CAPTIONS[rel]
    if rel.startswith("maps/") and name.startswith("map_"):
        stem = name[len("map_"):-len(".png")] if name.endswith(".png") else name[len("map_"):]
        return f"Signal map of AP {ap_names.get(stem, stem)} (predictive mean and std over z1, z2)"
    if name.startswith("localization"):
        return CAPTIONS["localization.png"]
    return _caption(Path(name))


def _safe_name(ap: str) -> str:
    """The file-name form of an AP id used by ``wifislam map`` (``map_<safe>.png``)."""
    return "".join(c if c.isalnum() else "-" for c in ap)


def _figure_html(run_dir: Path, path: Path, caption: str, notes: list[str]) -> str | None:
    """A ``<figure>`` with the PNG embedded, or None (with a note) when it cannot be shown."""
    rel = path.relative_to(run_dir).as_posix()
    try:
        data = path.read_bytes()
    except OSError as exc:
        notes.append(f"{rel} could not be read ({exc}).")
        return None
    if not data.startswith(_PNG_MAGIC):
        notes.append(f"{rel} is not a PNG file; it is left out.")
        return None
    b64 = base64.b64encode(data).decode("ascii")
    size = _png_size(data)
    wide = size is not None and size[0] > 1.6 * size[1]
    dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
    fig_cls = ' class="wide"' if wide else ""
    return (
        f"<figure{fig_cls}>"
        f'<img src="data:image/png;base64,{b64}" alt="{_e(caption)}"{dims}>'
        f'<figcaption>{_e(caption)} <span class="n">{_e(rel)}</span></figcaption></figure>'
    )


def _is_localization(path: Path, run_dir: Path) -> bool:
    return path.parent == run_dir and path.name.startswith("localization")


def _ordered(paths: list[Path]) -> list[Path]:
    """Known figures in the order of :data:`CAPTIONS`, then the others by name."""
    rank = {name: i for i, name in enumerate(CAPTIONS)}
    return sorted(paths, key=lambda p: (rank.get(p.name, len(rank)), p.name))


def _figures_section(run_dir: Path, method: str | None, model: ModelInfo | None,
                     notes: list[str]) -> tuple[str, list[str], bool]:
    """The Figures section, the localization figures (shown with the metrics), and whether
    ``elbo.png`` was embedded."""
    ap_names = {_safe_name(a): a for a in model.ap_ids} if model else {}
    top = [p for p in _ordered(list(run_dir.glob("*.png"))) if p.name != _SCREENSHOT_NAME]
    groups = [("", [p for p in top if not _is_localization(p, run_dir)]),
              ("Signal maps", sorted((run_dir / "maps").glob("*.png")))]
    localization = []
    for p in (p for p in top if _is_localization(p, run_dir)):
        fig = _figure_html(run_dir, p, _caption_of(p.name, method, ap_names), notes)
        if fig:
            localization.append(f'<div class="grid">{fig}</div>')
    parts: list[str] = []
    count, elbo = 0, False
    for title, paths in groups:
        cells = []
        for p in paths:
            rel = p.relative_to(run_dir).as_posix()
            fig = _figure_html(run_dir, p, _caption_of(rel, method, ap_names), notes)
            if fig:
                cells.append(fig)
                elbo = elbo or rel == "elbo.png"
        if cells:
            if title:
                parts.append(f"<h3>{_e(title)}</h3>")
            grid_cls = "grid maps" if title else "grid"
            parts.append(f'<div class="{grid_cls}">{"".join(cells)}</div>')
            count += len(cells)
    if not count:
        parts.append(_note("No figures (*.png) in this run directory." if not localization
                           else "No other figures (*.png) in this run directory."))
    return _section("Figures", "figures", "".join(parts)), localization, elbo


def _settings_section(model: ModelInfo) -> str:
    parts = []
    for block, title in ((model.settings, "Model settings"),
                         (model.preprocessing, "Preprocessing")):
        if block:
            parts.append(f"<h3>{_e(title)}</h3>")
            parts.append(_kv_table([(str(k), _value(v)) for k, v in block.items()]))
        else:
            parts.append(_note(f"No {title.lower()} recorded in model.json."))
    return _section("Settings", "settings", "".join(parts))


def _sparkline(values: Sequence[Any], width: int = 640, height: int = 140) -> str:
    """An inline SVG line of an objective history (no external resources)."""
    ys = [float(v) for v in values if _is_number(v) and math.isfinite(v)]
    if len(ys) < 2:
        return ""
    lo, hi = min(ys), max(ys)
    span = hi - lo or 1.0
    pad = 6
    n = len(ys)
    pts = " ".join(
        f"{pad + (width - 2 * pad) * i / (n - 1):.1f},"
        f"{height - pad - (height - 2 * pad) * (y - lo) / span:.1f}"
        for i, y in enumerate(ys)
    )
    return (
        f'<figure class="spark"><svg viewBox="0 0 {width} {height}" width="100%" '
        f'preserveAspectRatio="none" role="img" aria-label="objective history">'
        f'<rect x="0" y="0" width="{width}" height="{height}" fill="#f7f8fa"/>'
        f'<polyline fill="none" stroke="#2b6cb0" stroke-width="2" points="{pts}"/></svg>'
        f"<figcaption>Objective per iteration: first {_e(_num(ys[0]))}, "
        f"last {_e(_num(ys[-1]))}, range [{_e(_num(lo))}, {_e(_num(hi))}]</figcaption></figure>"
    )


def _fit_section(info: FitInfo, has_elbo_png: bool) -> str:
    hist = info.history
    finite = [float(v) for v in hist if _is_number(v) and math.isfinite(v)]
    name = "Final ELBO (nats)" if info.method in ("bgplvm", "dglvm") else "Final objective"
    pairs = [
        ("Iterations", _value(info.n_iter)),
        ("Wall time", _seconds(info.wall_time)),
        ("Converged", _value(info.converged)),
        ("Message", _value(info.message) if info.message is not None else _DASH),
        (name, _e(_num(finite[-1])) if finite else _DASH),
    ]
    optional = (
        ("Iteration limit", info.max_iter, _value),
        ("Preset", info.preset, _value),
        ("Noise variance released at iteration", info.noise_release, _value),
        ("Relative change over the last 50 iterations", info.relative_change,
         lambda v: _e(_num(v, 2))),
        ("Map axes", info.latent_columns,
         lambda v: _e(", ".join(f"{k} = {d}" for k, d in v.items()))),
    )
    pairs += [(label, show(v)) for label, v, show in optional if v is not None]
    body = _kv_table(pairs)
    if has_elbo_png:
        body += _note("The objective per iteration is drawn in elbo.png (Figures).")
    else:
        body += _sparkline(hist)
    if not hist:
        body += _note("No objective history recorded.")
    return _section("Fit", "fit", body)


def _summary(info: FitInfo, model: ModelInfo | None, evaluations: list[Evaluation],
             results: Results | None) -> str:
    bits = []
    data = info.data or (results.data if results else None)
    scans = _get(data, "scans")
    aps = _get(data, "aps")
    if aps is None and model and model.ap_ids:
        aps = len(model.ap_ids)
    if scans is not None or aps is not None:
        bits.append(f"{_num(scans)} scans, {_num(aps)} APs")
    if info.fit_scans is not None:
        bits.append(f"fitted on {info.fit_scans}")
    if info.n_iter is not None:
        conv = info.converged
        state = "" if conv is None else (", converged" if conv else ", not converged")
        bits.append(f"{_num(info.n_iter)} iterations in {_seconds(info.wall_time)}{state}")
    for ev in evaluations[:1]:
        nn, ate, ate_m = _get(ev.nn, "mean"), _get(ev.ate, "rmse"), _get(ev.ate_metric, "rmse")
        if _is_number(nn) or _is_number(ate):
            text = f"on {ev.trace}: NN error mean {_num(nn, 2)} m, ATE RMSE {_num(ate, 2)} m"
            if _is_number(ate_m):
                text += f" (metric map {_num(ate_m, 2)} m)"
            bits.append(text)
    methods = results.methods if results else {}
    if methods:
        text = f"reproduction of {len(methods)} method(s)"
        free = {n: _stat(_result_block(e, "forward", "nn_error_m")) for n, e in methods.items()
                if _label_free(e)}
        free = {n: m for n, m in free.items() if _is_number(m) and math.isfinite(m)}
        if _is_number(results.total_time):
            text += f" in {_seconds(results.total_time)}"
        if free:
            best = min(free, key=free.get)
            text += (f"; best label-free NN error (forward): {_result_label(best, methods[best])} "
                     f"{free[best]:.2f} m")
        bits.append(text)
    return "; ".join(bits) + "." if bits else "No fit summary available."


_CSS = """
:root{--fg:#1f2933;--muted:#616e7c;--line:#d9dee3;--bg:#ffffff;--soft:#f5f7fa;--acc:#2b6cb0}
*{box-sizing:border-box}
body{margin:0;background:var(--bg);color:var(--fg);
 font:15px/1.5 system-ui,-apple-system,"Segoe UI",Roboto,"Helvetica Neue",Arial,sans-serif}
main{max-width:1120px;margin:0 auto;padding:24px 28px 8px}
header{border-bottom:3px solid var(--acc);padding-bottom:10px;margin-bottom:8px}
h1{font-size:1.55em;margin:0 0 4px}
h2{font-size:1.2em;margin:28px 0 10px;padding-bottom:4px;border-bottom:1px solid var(--line)}
h3{font-size:1em;margin:18px 0 8px;color:var(--muted)}
h4{font-size:.95em;margin:12px 0 6px;font-weight:600}
.scroll{overflow-x:auto;max-width:100%}
.summary{margin:0;color:var(--muted)}
nav{margin:8px 0 0;font-size:.9em}
nav a{color:var(--acc);text-decoration:none;margin-right:14px}
table{border-collapse:collapse;margin:4px 0 12px;font-size:.92em;max-width:100%}
th,td{border:1px solid var(--line);padding:5px 10px;text-align:left;vertical-align:top}
thead th{background:var(--soft);font-weight:600}
table.kv{min-width:min(36em,100%)}
table.kv th{background:var(--soft);font-weight:600;width:14em}
table.kv td{word-break:break-word}
table.num td{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}
table.num td:first-child{text-align:left}
table.num.values td:first-child{text-align:right}
code{font:.9em ui-monospace,SFMono-Regular,Menlo,Consolas,monospace;background:var(--soft);
 padding:1px 4px;border-radius:3px}
.n{color:var(--muted);font-size:.85em}
.best{font-weight:700}
.note{color:var(--muted);font-style:italic;margin:6px 0}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(420px,1fr));gap:16px}
.grid.maps{grid-template-columns:repeat(auto-fill,minmax(300px,1fr))}
.grid figure.wide{grid-column:1/-1}
figure{margin:0;padding:8px;border:1px solid var(--line);border-radius:6px;background:#fff}
figure img{display:block;max-width:100%;height:auto;margin:0 auto}
figcaption{margin-top:6px;font-size:.9em;text-align:center}
figure.spark{max-width:660px;margin-top:8px}
figure.spark svg{display:block;height:140px}
details{margin:4px 0 12px}
summary{cursor:pointer;color:var(--acc)}
footer{max-width:1120px;margin:24px auto 0;padding:10px 28px 24px;border-top:1px solid var(--line);
 color:var(--muted);font-size:.85em}
"""


# --------------------------------------------------------------------------- public API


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


def render_report(run_dir) -> str:
    """The report of ``run_dir`` as one HTML string (see :func:`write_report`)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise WifiSlamError(
            f"{run_dir}: not a directory (expected a run directory with model.json)"
        )
    model_json = _read_model(run_dir)
    model = read_model(model_json) if model_json is not None else None
    notes: list[str] = []
    if model is not None:
        _check_model_arrays(run_dir, model, notes)
    fit = _read_json(run_dir / "fit.json", notes)
    evaluations = []
    for p in sorted(run_dir.glob("evaluation*.json")):
        ev = read_evaluation(p.name, _read_json(p, notes))
        if ev is not None:
            evaluations.append(ev)
    results = read_results(_read_json(run_dir / "results.json", notes))
    if model is not None and fit is None and not (run_dir / "fit.json").exists():
        notes.append("fit.json not found: data summary and training ATE are left out.")

    info = read_fit(model_json, fit)
    if model is not None:
        method = info.method or "unknown method"
    else:
        n = len(results.methods) if results else 0
        method = f"reproduce, {n} method{'s' if n != 1 else ''}"
    name = _trace_name(model, info, results, run_dir)
    title = f"wifislam report \u2014 {name} ({method})"

    figures, localization, has_elbo_png = _figures_section(run_dir, info.method, model, notes)
    sections = [
        ("data", "Data", _data_section(model, info, results, name)),
        ("metrics", "Metrics", _metrics_section(info, evaluations, results, localization)),
        ("figures", "Figures", figures),
    ]
    if model is not None:
        sections += [("settings", "Settings", _settings_section(model)),
                     ("fit", "Fit", _fit_section(info, has_elbo_png))]
    notes_html = ""
    if notes:
        notes_html = '<section id="notes"><h2>Notes</h2><ul class="note">' + "".join(
            f"<li>{_e(n)}</li>" for n in notes
        ) + "</ul></section>"

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    made_with = (model.version if model else None) or (results.version if results else None)
    footer = f"Generated by wifislam {__version__} on {now}"
    if made_with and made_with != __version__:
        footer += f"; {'model fitted' if model is not None else 'results made'} with wifislam " \
                  f"{made_with}"
    footer += f". Run directory: {run_dir.resolve()}"
    nav = "".join(f'<a href="#{a}">{t}</a>' for a, t, _ in sections)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>"
        f"<header><h1>{_e(title)}</h1>"
        f'<p class="summary">{_e(_summary(info, model, evaluations, results))}</p>'
        f"<nav>{nav}</nav></header>"
        + "".join(body for _, _, body in sections)
        + notes_html
        + f"</main><footer>{_e(footer)}</footer></body></html>\n"
    )


def write_report(run_dir) -> Path:
    """Write ``run_dir/report.html`` (atomically) and return its path.

    The page is self-contained (inline CSS, figures as ``data:image/png;base64`` URIs, no
    scripts, fonts or links to other sites). Raises :class:`~wifislam.errors.WifiSlamError`
    when ``run_dir`` has neither ``model.json`` nor ``results.json``, when ``model.json`` is not
    valid JSON, or when ``model.npz`` is corrupt (naming the file).
    """
    run_dir = Path(run_dir)
    text = render_report(run_dir)
    return write_text(run_dir / REPORT_NAME, text)
