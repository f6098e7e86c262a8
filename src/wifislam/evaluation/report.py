"""A self-contained HTML report of one run directory.

:func:`write_report` reads what a run left in its folder and writes ``report.html`` beside it:
a single page with inline CSS and every figure embedded as a ``data:`` URI, so it opens offline
and can be mailed or archived as one file. Only ``model.json`` is required; each other piece is
shown when present and otherwise replaced by a one-line note.

==========================  ===============================================================
``model.json``              method, version, settings, AP list, preprocessing, fit summary
``fit.json``                ELBO history, iterations, wall time, training-data summary, ATE
``evaluation*.json``        NN localization error and ATE on a trace (one row per file)
``results.json``            ``wifislam reproduce``: method x (forward, reverse) mean ± std
``*.png``, ``maps/*.png``   figures, sorted by name, captioned from the file name
==========================  ===============================================================

``report.png`` (a screenshot of the report itself, see ``benchmarks/render_report.py``) is never
embedded.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import WifiSlamError
from ..io import write_text

__all__ = ["write_report", "render_report", "REPORT_NAME"]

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


def _mean_std(block: Any) -> str:
    """Escaped ``mean ± std (n=runs)`` of a results.json block; a dash when there is no mean."""
    mean = _stat(block, "mean")
    if not _is_number(mean) or not math.isfinite(mean):
        return _DASH
    text = _metres(mean)
    std = block.get("std") if isinstance(block, Mapping) else None
    if _is_number(std) and math.isfinite(std):
        text += f" \u00b1 {_metres(std)}"
    runs = block.get("runs") if isinstance(block, Mapping) else None
    if isinstance(runs, list) and runs:
        text += f' <span class="n">(n={len(runs)})</span>'
    return text


# --------------------------------------------------------------------------- sections


def _section(title: str, anchor: str, body: str) -> str:
    return f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>{body}</section>'


def _data_section(model: Mapping, fit: Any) -> str:
    data = _get(fit, "data")
    pairs: list[tuple[str, str]] = []
    if isinstance(data, Mapping):
        fmt = {
            "name": ("Trace", _value),
            "format": ("Format", _value),
            "scans": ("Scans", _value),
            "aps": ("Access points", _value),
            "duration_s": ("Duration", _seconds),
            "scan_interval_s": ("Scan interval", _seconds),
            "mean_aps_per_scan": ("Mean APs per scan", lambda v: _e(_num(v, 2))),
            "rssi_min_dbm": ("RSSI min", lambda v: _e(f"{_num(v, 1)} dBm")),
            "rssi_max_dbm": ("RSSI max", lambda v: _e(f"{_num(v, 1)} dBm")),
            "ground_truth": ("Ground truth", _value),
        }
        for key, (label, show) in fmt.items():
            if key in data:
                pairs.append((label, show(data[key])))
        for key, val in data.items():
            if key not in fmt:
                pairs.append((_label(key), _value(val)))
    ap_ids = model.get("ap_ids")
    if isinstance(ap_ids, list) and ap_ids:
        shown = ", ".join(str(a) for a in ap_ids[:8])
        more = f" \u2026 (+{len(ap_ids) - 8} more)" if len(ap_ids) > 8 else ""
        pairs.append((f"Model APs ({len(ap_ids)})", f"<code>{_e(shown + more)}</code>"))
    body = _kv_table(pairs) if pairs else ""
    if not isinstance(data, Mapping):
        body += _note("No training-data summary (fit.json is missing or has no 'data').")
    return _section("Data", "data", body)


_EVAL_COLS = (
    ("nn_error_m", "mean", "NN mean"),
    ("nn_error_m", "median", "NN median"),
    ("nn_error_m", "p90", "NN p90"),
    ("ate_m", "rmse", "ATE RMSE"),
    ("ate_m", "mean", "ATE mean"),
    ("ate_m", "median", "ATE median"),
    ("ate_m", "p90", "ATE p90"),
)


def _metrics_section(fit: Any, evaluations: list[tuple[str, Any]], results: Any) -> str:
    parts: list[str] = []

    train_ate = _get(fit, "ate_m")
    if isinstance(train_ate, Mapping) and train_ate:
        keys = [k for k in ("rmse", "mean", "median", "p90", "max") if k in train_ate]
        keys += [k for k in train_ate if k not in keys]
        parts.append("<h3>Training trajectory (ATE after alignment, m)</h3>")
        cells = [[_metres(train_ate[k]) for k in keys]]
        parts.append(_table([_label(k) for k in keys], cells, "num values"))

    if evaluations:
        rows = []
        for fname, ev in evaluations:
            if not isinstance(ev, Mapping):
                continue
            row = [_value(ev.get("trace", fname)), _value(ev.get("n_scans"))]
            row += [_metres(_get(ev, grp, key)) for grp, key, _ in _EVAL_COLS]
            dims = ev.get("map_dims")
            row.append(_e(", ".join(str(d) for d in dims)) if isinstance(dims, list) else _DASH)
            row.append(f'<span class="n">{_e(fname)}</span>')
            rows.append(row)
        headers = ["Trace", "Scans"] + [c[2] for c in _EVAL_COLS] + ["Map dims", "File"]
        parts.append("<h3>Evaluation (errors in metres)</h3>")
        parts.append(_table(headers, rows, "num"))
    else:
        parts.append(_note("No evaluation*.json in this run (run `wifislam evaluate`)."))

    methods = _get(results, "methods")
    if isinstance(methods, Mapping) and methods:
        cols = [
            ("forward", "nn_error_m", "Forward NN (m)"),
            ("forward", "ate_m", "Forward ATE (m)"),
            ("reverse", "nn_error_m", "Reverse NN (m)"),
            ("reverse", "ate_m", "Reverse ATE (m)"),
            (None, "fit_time_s", "Fit time (s)"),
        ]
        # lowest mean per column is shown in bold
        best: dict[int, float] = {}
        for j, (direction, metric, _) in enumerate(cols):
            for entry in methods.values():
                block = _get(entry, metric) if direction is None else _get(entry, direction, metric)
                m = _stat(block)
                if _is_number(m) and math.isfinite(m):
                    best[j] = min(best.get(j, math.inf), float(m))
        rows = []
        for name, entry in methods.items():
            row = [f"<b>{_e(name)}</b>"]
            for j, (direction, metric, _) in enumerate(cols):
                block = _get(entry, metric) if direction is None else _get(entry, direction, metric)
                cell = _mean_std(block)
                m = _stat(block)
                if j in best and _is_number(m) and float(m) == best[j] and len(methods) > 1:
                    cell = f'<span class="best">{cell}</span>'
                row.append(cell)
            rows.append(row)
        parts.append("<h3>Reproduction (results.json): mean \u00b1 std over runs</h3>")
        parts.append(_table(["Method"] + [c[2] for c in cols], rows, "num"))
        rsettings = _get(results, "settings")
        if isinstance(rsettings, Mapping) and rsettings:
            parts.append(
                "<details><summary>Reproduction settings</summary>"
                + _kv_table([(str(k), _value(v)) for k, v in rsettings.items()])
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


def _figures_section(run_dir: Path, notes: list[str]) -> str:
    groups = [
        ("", sorted(run_dir.glob("*.png"))),
        ("Signal maps", sorted((run_dir / "maps").glob("*.png"))),
    ]
    parts: list[str] = []
    count = 0
    for title, paths in groups:
        cells = []
        for p in paths:
            if p.parent == run_dir and p.name == _SCREENSHOT_NAME:
                continue
            try:
                data = p.read_bytes()
            except OSError as exc:
                notes.append(f"{p.name} could not be read ({exc}).")
                continue
            if not data.startswith(_PNG_MAGIC):
                notes.append(f"{p.relative_to(run_dir)} is not a PNG file; it is left out.")
                continue
            b64 = base64.b64encode(data).decode("ascii")
            cap = _caption(p)
            size = _png_size(data)
            wide = size is not None and size[0] > 1.6 * size[1]
            dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
            fig_cls = ' class="wide"' if wide else ""
            cells.append(
                f"<figure{fig_cls}>"
                f'<img src="data:image/png;base64,{b64}" alt="{_e(cap)}"{dims}>'
                f'<figcaption>{_e(cap)} <span class="n">{_e(p.relative_to(run_dir).as_posix())}'
                f"</span></figcaption></figure>"
            )
        if cells:
            if title:
                parts.append(f"<h3>{_e(title)}</h3>")
            grid_cls = "grid maps" if title else "grid"
            parts.append(f'<div class="{grid_cls}">{"".join(cells)}</div>')
            count += len(cells)
    if not count:
        parts.append(_note("No figures (*.png) in this run directory."))
    return _section("Figures", "figures", "".join(parts))


def _settings_section(model: Mapping) -> str:
    parts = []
    for key, title in (("settings", "Model settings"), ("preprocessing", "Preprocessing")):
        block = model.get(key)
        if isinstance(block, Mapping) and block:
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


def _fit_info(model: Mapping, fit: Any) -> dict[str, Any]:
    mfit = model.get("fit") if isinstance(model.get("fit"), Mapping) else {}
    history = mfit.get("objective_history")
    if not isinstance(history, list) or not history:
        history = _get(fit, "elbo_history")
    return {
        "n_iter": mfit.get("n_iter", _get(fit, "iterations")),
        "wall_time": mfit.get("wall_time", _get(fit, "wall_time_s")),
        "converged": mfit.get("converged", _get(fit, "converged")),
        "message": mfit.get("message"),
        "history": history if isinstance(history, list) else [],
    }


def _fit_section(info: Mapping[str, Any]) -> str:
    hist = info["history"]
    finite = [float(v) for v in hist if _is_number(v) and math.isfinite(v)]
    pairs = [
        ("Iterations", _value(info["n_iter"])),
        ("Wall time", _seconds(info["wall_time"])),
        ("Converged", _value(info["converged"])),
        ("Message", _value(info["message"]) if info["message"] is not None else _DASH),
        ("Final objective", _e(_num(finite[-1])) if finite else _DASH),
    ]
    body = _kv_table(pairs) + _sparkline(hist)
    if not hist:
        body += _note("No objective history recorded.")
    return _section("Fit", "fit", body)


def _summary(model: Mapping, fit: Any, info: Mapping, evaluations: list, results: Any) -> str:
    bits = []
    data = _get(fit, "data")
    scans = _get(data, "scans")
    aps = _get(data, "aps")
    if aps is None and isinstance(model.get("ap_ids"), list):
        aps = len(model["ap_ids"])
    if scans is not None or aps is not None:
        bits.append(f"{_num(scans)} scans, {_num(aps)} APs")
    if info["n_iter"] is not None:
        conv = info["converged"]
        state = "" if conv is None else (", converged" if conv else ", not converged")
        bits.append(f"{_num(info['n_iter'])} iterations in {_seconds(info['wall_time'])}{state}")
    for fname, ev in evaluations[:1]:
        nn = _get(ev, "nn_error_m", "mean")
        ate = _get(ev, "ate_m", "rmse")
        if _is_number(nn) or _is_number(ate):
            bits.append(
                f"on {_get(ev, 'trace', default=fname)}: NN error mean {_num(nn, 2)} m, "
                f"ATE RMSE {_num(ate, 2)} m"
            )
    methods = _get(results, "methods")
    if isinstance(methods, Mapping) and methods:
        bits.append(f"reproduction of {len(methods)} method(s)")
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


def render_report(run_dir) -> str:
    """The report of ``run_dir`` as one HTML string (see :func:`write_report`)."""
    run_dir = Path(run_dir)
    model_path = run_dir / "model.json"
    if not run_dir.is_dir():
        raise WifiSlamError(
            f"{run_dir}: not a directory (expected a run directory with model.json)"
        )
    if not model_path.is_file():
        raise WifiSlamError(
            f"{run_dir}: no model.json, so this is not a run directory "
            "(write one with `wifislam fit ... --out DIR`)"
        )
    try:
        model = json.loads(model_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WifiSlamError(f"{model_path}: cannot be read as JSON ({exc})") from None
    if not isinstance(model, Mapping):
        raise WifiSlamError(f"{model_path}: expected a JSON object, got {type(model).__name__}")

    notes: list[str] = []
    fit = _read_json(run_dir / "fit.json", notes)
    evaluations = []
    for p in sorted(run_dir.glob("evaluation*.json")):
        ev = _read_json(p, notes)
        if ev is not None:
            evaluations.append((p.name, ev))
    results = _read_json(run_dir / "results.json", notes)
    if fit is None and not (run_dir / "fit.json").exists():
        notes.append("fit.json not found: data summary and training ATE are left out.")

    method = model.get("method") or "unknown method"
    train = model.get("train_name") or _get(fit, "data", "name") or run_dir.name
    info = _fit_info(model, fit)
    title = f"wifislam report \u2014 {train} ({method})"

    figures = _figures_section(run_dir, notes)
    sections = [
        _data_section(model, fit),
        _metrics_section(fit, evaluations, results),
        figures,
        _settings_section(model),
        _fit_section(info),
    ]
    notes_html = ""
    if notes:
        notes_html = '<section id="notes"><h2>Notes</h2><ul class="note">' + "".join(
            f"<li>{_e(n)}</li>" for n in notes
        ) + "</ul></section>"

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    model_version = model.get("wifislam_version")
    footer = f"Generated by wifislam {__version__} on {now}"
    if model_version and model_version != __version__:
        footer += f"; model fitted with wifislam {model_version}"
    footer += f". Run directory: {run_dir.resolve()}"
    nav = "".join(
        f'<a href="#{a}">{t}</a>'
        for a, t in (("data", "Data"), ("metrics", "Metrics"), ("figures", "Figures"),
                     ("settings", "Settings"), ("fit", "Fit"))
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>"
        f"<header><h1>{_e(title)}</h1>"
        f'<p class="summary">{_e(_summary(model, fit, info, evaluations, results))}</p>'
        f"<nav>{nav}</nav></header>"
        + "".join(sections)
        + notes_html
        + f"</main><footer>{_e(footer)}</footer></body></html>\n"
    )


def write_report(run_dir) -> Path:
    """Write ``run_dir/report.html`` (atomically) and return its path.

    The page is self-contained (inline CSS, figures as ``data:image/png;base64`` URIs, no
    scripts, fonts or links to other sites). Raises :class:`~wifislam.errors.WifiSlamError`
    when ``run_dir`` has no ``model.json``.
    """
    run_dir = Path(run_dir)
    text = render_report(run_dir)
    return write_text(run_dir / REPORT_NAME, text)
