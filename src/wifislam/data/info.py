"""A short, readable description of a trace, as ``wifislam info`` prints it."""

from __future__ import annotations

import math

from .trace import ScanTrace

__all__ = ["format_info"]


def _seconds(value: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    if value >= 120:
        return f"{value:.0f} s ({value / 60:.1f} min)"
    return f"{value:.3g} s"


def _key_value_block(rows: list[tuple[str, str]]) -> str:
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k + ':':<{width + 1}} {v}" for k, v in rows)


def _splits_text(trace: ScanTrace) -> str:
    parts = []
    for name, index in trace.splits.items():
        label = trace.split_labels.get(name)
        parts.append(f"{name} {len(index)}" + (f" ({label})" if label else ""))
    return ", ".join(parts)


def format_info(trace: ScanTrace) -> str:
    """A block of ``key: value`` lines describing ``trace`` (from :meth:`ScanTrace.summary`)."""
    s = trace.summary()
    rate = 1.0 / s["scan_interval_s"] if s["scan_interval_s"] > 0 else float("nan")
    if s["ground_truth"]:
        truth = "yes, interpolated between waypoints" if s["interpolated_positions"] else "yes"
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
    if trace.splits:
        rows.append(("splits", _splits_text(trace)))
    return _key_value_block(rows)
