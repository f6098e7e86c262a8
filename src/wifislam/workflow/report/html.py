"""The small HTML helpers of the report: escaping, number and value formatting, tables,
key/value tables, notes, sections and the page's CSS."""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

_DASH = "\u2014"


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


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    """An HTML table; ``headers`` are plain text, ``rows`` already-escaped HTML cells."""
    cls_attr = f' class="{_e(cls)}"' if cls else ""
    head = "".join(f"<th>{_e(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    # a wide table scrolls sideways inside its box instead of running off the page
    return (f'<div class="wide-table"><table{cls_attr}><thead><tr>{head}</tr></thead>'
            f"<tbody>{body}</tbody></table></div>")


def _kv_table(pairs: Sequence[tuple[str, str]]) -> str:
    """A two-column key/value table; keys plain text, values already-escaped HTML."""
    body = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in pairs)
    return f'<table class="kv"><tbody>{body}</tbody></table>'


def _metres(value: Any) -> str:
    """A metric with two decimals (escaped); a dash for missing or non-finite values."""
    if not _is_number(value) or not math.isfinite(value):
        return _DASH if not isinstance(value, str) else _e(value)
    return _e(f"{float(value):.2f}")


def _section(title: str, anchor: str, body: str) -> str:
    return f'<section id="{_e(anchor)}"><h2>{_e(title)}</h2>{body}</section>'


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
.wide-table{overflow-x:auto;max-width:100%}
.wide-table table.num{font-size:.85em}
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
