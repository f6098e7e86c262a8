"""Writing traces in the generic wide CSV (``time[,x,y],<ap_1>,...``; empty = not heard).

The file reads back with :func:`wifislam.data.load` (format ``csv-wide``). A path ending in
``.gz`` is gzip-compressed. Written atomically.
"""

from __future__ import annotations

import gzip
import io

import numpy as np

from ..io import write_bytes
from .trace import ScanTrace

__all__ = ["write_wide_csv"]


def _fmt(v: float) -> str:
    return "" if np.isnan(v) else f"{v:.10g}"


def write_wide_csv(trace: ScanTrace, path) -> None:
    """Write ``trace`` as a wide CSV (with ``x,y`` columns when it has ground truth)."""
    buf = io.StringIO()
    gt = trace.positions is not None
    header = ["time"] + (["x", "y"] if gt else []) + list(trace.ap_ids)
    buf.write(",".join(header) + "\n")
    for i in range(trace.n_scans):
        row = [f"{trace.times[i]:.6f}"]
        if gt:
            row += [_fmt(trace.positions[i, 0]), _fmt(trace.positions[i, 1])]
        row += [_fmt(v) for v in trace.rssi[i]]
        buf.write(",".join(row) + "\n")
    data = buf.getvalue().encode("utf-8")
    if str(path).endswith(".gz"):
        data = gzip.compress(data, mtime=0)
    write_bytes(path, data)
