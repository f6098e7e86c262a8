"""Short, readable descriptions of traces, as ``wifislam info`` prints them.

:func:`format_info` describes one trace; :func:`format_folder_info` describes the list of walks
that loading a folder gives (a summary block, then one table row per walk). Both say which
inertial streams the walks carry and at what rates (``inertial: accel 50 Hz, gyro 100 Hz, ...``;
a range such as ``50-100 Hz`` where the walks differ), or ``none``.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .trace import ScanTrace

__all__ = ["format_info", "format_folder_info"]


def _seconds(value: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    if value >= 120:
        return f"{value:.0f} s ({value / 60:.1f} min)"
    return f"{value:.3g} s"


def _short_seconds(value: float) -> str:
    """A duration in few characters, for tables: ``"58.1 s"``, ``"2.1 min"``."""
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.1f} s" if value < 120 else f"{value / 60:.1f} min"


def _key_value_block(rows: list[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k + ':':<{width + 1}} {v}" for k, v in rows)


def _splits_text(trace: ScanTrace) -> str:
    parts = []
    for name, index in trace.splits.items():
        label = trace.split_labels.get(name)
        parts.append(f"{name} {len(index)}" + (f" ({label})" if label else ""))
    return ", ".join(parts)


def _rate(hz: float) -> str:
    return f"{hz:.0f}" if hz >= 10 else f"{hz:.2g}"


def _inertial_text(traces: Sequence[ScanTrace]) -> str:
    """``"accel 50 Hz, gyro 50-100 Hz, ..."`` over the walks of ``traces`` that have streams,
    with ``"k of n walks: "`` in front when not all do; ``"none"`` without any."""
    walks = [s for t in traces for s in (t.inertial or (None,) * t.n_segments)]
    have = [s for s in walks if s is not None]
    if not have:
        return "none"
    rates: dict[str, list[float]] = {}
    for s in have:
        for name, info in s.summary().items():
            rates.setdefault(name, []).append(info["rate_hz"])
    parts = []
    for name, values in rates.items():
        values = [v for v in values if math.isfinite(v)]
        if not values:
            parts.append(f"{name} (1 sample)")
            continue
        lo, hi = min(values), max(values)
        span = _rate(lo) if _rate(lo) == _rate(hi) else f"{_rate(lo)}-{_rate(hi)}"
        parts.append(f"{name} {span} Hz")
    text = ", ".join(parts)
    return text if len(have) == len(walks) else f"{len(have)} of {len(walks)} walks: {text}"


def _floors_text(trace: ScanTrace) -> str:
    """``"-2 (98 scans), 0 (120 scans); 20 scans on no known floor"`` (each floor's scans, then
    the scans without a floor); ``"unknown"`` when no scan has a known floor."""
    if not trace.floors:
        return "unknown"
    parts = [f"{f} ({int((trace.floor == f).sum())} scans)" for f in trace.floors]
    text = ", ".join(parts)
    unknown = int(np.isnan(trace.floor).sum())
    if unknown:
        text += f"; {unknown} scan{'s' if unknown != 1 else ''} on no known floor"
    return text


def format_info(trace: ScanTrace) -> str:
    """A block of ``key: value`` lines describing ``trace`` (from :meth:`ScanTrace.summary`)."""
    s = trace.summary()
    rate = 1.0 / s["scan_interval_s"] if s["scan_interval_s"] > 0 else float("nan")
    if s["ground_truth"]:
        truth = "yes, interpolated between waypoints" if s["interpolated_positions"] else "yes"
        known = int(np.isfinite(trace.positions).all(axis=1).sum())
        if known < trace.n_scans:
            truth = truth.replace("yes", f"yes for {known} of {trace.n_scans} scans", 1)
    else:
        truth = "no"
    if math.isfinite(s["rssi_min_dbm"]):
        rssi = f"{s['rssi_min_dbm']:g} to {s['rssi_max_dbm']:g} dBm"
    else:
        rssi = "n/a (nothing heard)"
    rows = [
        ("trace", s["name"]),
        ("source", s["source"] or "-"),
        ("format", s["format"] or "-"),
        ("scans", f"{s['scans']}" + (f" in {s['segments']} walks" if s["segments"] > 1 else "")),
        ("access points", f"{s['aps']}"),
        ("duration", _seconds(s["duration_s"])),
        ("scan interval", _seconds(s["scan_interval_s"])
         + (f" ({rate:.2g} Hz)" if math.isfinite(rate) else "")),
        ("APs heard per scan", f"{s['mean_aps_per_scan']:.1f} on average "
                               f"({100 * s['mean_aps_per_scan'] / s['aps']:.0f} %)"),
        ("RSSI range", rssi),
        ("ground truth", truth),
    ]
    if trace.floor is not None:
        rows.append(("floors", _floors_text(trace)))
    rows.append(("inertial", _inertial_text([trace])))
    if trace.splits:
        rows.append(("splits", _splits_text(trace)))
    return _key_value_block(rows)


# ---------------------------------------------------------------------------- folders
def _truth_of(trace: ScanTrace) -> str:
    """``"yes"``, ``"interpolated"`` (between waypoints) or ``"no"`` for one walk."""
    if not trace.has_ground_truth:
        return "no"
    return "interpolated" if trace.interpolated is not None and trace.interpolated.any() else "yes"


def _min_median_max(values, fmt) -> str:
    values = np.asarray(values, dtype=float)
    return " / ".join(fmt(v) for v in (values.min(), np.median(values), values.max()))


def _folder_truth(truths: list[str]) -> str:
    with_truth = [t for t in truths if t != "no"]
    if not with_truth:
        return "no"
    how = " (interpolated between waypoints)" if "interpolated" in with_truth else ""
    if len(with_truth) == len(truths):
        return "yes" + how
    return f"partly: {len(with_truth)} of {len(truths)} walks" + how


def _folder_floors(traces: Sequence[ScanTrace]) -> str:
    """``"-2 (4 walks), 0 (4 walks)"``: each known floor and the walks with scans on it, then
    how many walks have no floor information."""
    floors = sorted({f for t in traces for f in t.floors})
    parts = [f"{f} ({n} walk{'s' if n != 1 else ''})"
             for f in floors for n in [sum(f in t.floors for t in traces)]]
    text = ", ".join(parts) or "unknown"
    unknown = sum(not t.floors for t in traces)
    if unknown and floors:
        text += f"; {unknown} walk{'s' if unknown != 1 else ''} without"
    return text


def _shorten(name: str, width: int = 40) -> str:
    return name if len(name) <= width else name[: width - 3] + "..."


def format_folder_info(traces: Sequence[ScanTrace], title: str) -> str:
    """A description of the walks of a folder (the list :func:`wifislam.load` returns for one).

    First a summary block (``title``, number of walks, scans, APs in the union of the walks,
    scans and duration per walk, APs heard per scan, ground truth, inertial streams and their
    rates, formats), then a table with one row per walk: name, scans, APs, duration, mean APs
    heard per scan and ground truth (``yes``, ``interpolated`` between waypoints, or ``no``),
    and, when some walk has inertial streams, an ``inertial`` column (``yes``/``no``).
    """
    traces = list(traces)
    if not traces:
        raise ValueError("format_folder_info needs at least one trace")
    scans = [t.n_scans for t in traces]
    durations = [t.duration for t in traces]
    per_scan = np.concatenate([t.heard.sum(axis=1) for t in traces])
    truths = [_truth_of(t) for t in traces]
    union = set().union(*(t.ap_ids for t in traces))
    formats = sorted({t.format for t in traces if t.format})
    summary = _key_value_block([
        ("folder", title),
        ("walks", f"{len(traces)}"),
        ("scans", f"{sum(scans)} in all; per walk {_min_median_max(scans, lambda v: f'{v:g}')} "
                  "(min / median / max)"),
        ("access points", f"{len(union)} in all walks together"),
        ("duration per walk", f"{_min_median_max(durations, _short_seconds)} (min / median / max); "
                              f"{_short_seconds(sum(durations))} in all"),
        ("APs heard per scan", f"{per_scan.mean():.1f} on average "
                               f"(min {per_scan.min()}, max {per_scan.max()})"),
        ("ground truth", _folder_truth(truths)),
        *([("floors", _folder_floors(traces))] if any(t.floor is not None for t in traces)
          else []),
        ("inertial", _inertial_text(traces)),
        ("formats", ", ".join(formats) or "-"),
    ])
    with_inertial = any(t.inertial for t in traces)
    header = ("walk", "scans", "APs", "duration", "APs/scan", "ground truth") + (
        ("inertial",) if with_inertial else ())
    rows = [(_shorten(t.name), f"{t.n_scans}", f"{t.n_aps}", _short_seconds(t.duration),
             f"{t.heard.sum(axis=1).mean():.1f}", truth)
            + ((("yes" if t.has_inertial else "partly" if t.inertial else "no"),)
               if with_inertial else ())
            for t, truth in zip(traces, truths)]
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    n_text = 2 if with_inertial else 1  # left-aligned text columns at the end

    def line(cells) -> str:
        name, numbers, texts = cells[0], cells[1:-n_text], cells[-n_text:]
        right = [f"{c:>{w}}" for c, w in zip(numbers, widths[1:-n_text])]
        left = [f"{c:<{w}}" for c, w in zip(texts, widths[-n_text:])]
        return "  ".join([f"{name:<{widths[0]}}", *right, *left]).rstrip()

    table = "\n".join(line(r) for r in [header, *rows])
    return f"{summary}\n\n{table}"
