"""Anchors: a few known positions (an entrance, a landmark) that put a map in the building's frame.

A label-free map is only defined up to a rotation and a translation (and, without odometry, a
scale). A handful of places whose building coordinates are known fixes that: the odometry model
(:class:`~wifislam.models.dglvm.DGLVM` with ``odometry=True``) then puts the map in building
coordinates, with no alignment afterwards.

File layout (CSV, optionally gzipped; ``#`` lines are comments)::

    trace,time,x,y
    walk_03,1587134500.25,12.5,40.0
    walk_11,1587135210.00,3.0,7.5

* ``trace``: the walk's name (a file's stem, as ``wifislam info`` lists it);
* ``time``: seconds on the walk's own clock, as the scans' ``time`` (ILC: unix ms / 1000; IPIN:
  AppTimestamp);
* ``x``, ``y``: metres in the building's frame.

Each anchor is tied to the scan of its walk nearest in time, which must be within
``max_gap_s`` seconds (default 5 s) of it. Errors name the file, line and field.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from ..errors import DataFormatError, WifiSlamError
from .formats._fields import Where, parse_coord, parse_time
from .formats._text import iter_lines

__all__ = ["Anchors", "read_anchors", "MAX_GAP_S"]

#: the most seconds between an anchor and the nearest scan of its walk
MAX_GAP_S = 5.0
_COLUMNS = ("trace", "time", "x", "y")


@dataclasses.dataclass(frozen=True)
class Anchors:
    """Known positions: ``traces`` (k,) walk names, ``times`` (k,) seconds, ``xy`` (k, 2) metres,
    ``lines`` (k,) the line of each in ``source`` (for messages)."""

    traces: tuple
    times: np.ndarray
    xy: np.ndarray
    source: str = ""
    lines: tuple = ()

    def __len__(self) -> int:
        return len(self.traces)

    def match(self, trace, max_gap_s: float = MAX_GAP_S) -> tuple[np.ndarray, np.ndarray]:
        """``(scan index (k,), xy (k, 2))``: each anchor's scan in ``trace`` (the scan of the
        walk named ``trace`` nearest in time). An anchor whose walk is not in the trace, or with
        no scan within ``max_gap_s`` seconds, is an error naming its line."""
        names = list(trace.segment_names)
        index = np.empty(len(self), dtype=np.int64)
        for a, (name, t) in enumerate(zip(self.traces, self.times)):
            where = Where(self.source or "anchors", self.lines[a] if self.lines else None)
            if name not in names:
                shown = ", ".join(names[:5]) + (" ..." if len(names) > 5 else "")
                raise where.error(f"no walk named '{name}' in the fitted data (walks: {shown})",
                                  field="trace")
            rows = np.flatnonzero(trace.segment == names.index(name))
            gaps = np.abs(trace.times[rows] - t)
            k = int(np.argmin(gaps))
            if gaps[k] > max_gap_s:
                raise where.error(f"no scan of '{name}' within {max_gap_s:g} s of time {t:.3f} "
                                  f"(the nearest is {gaps[k]:.1f} s away; the walk's scans run "
                                  f"{trace.times[rows].min():.3f}-{trace.times[rows].max():.3f})",
                                  field="time")
            index[a] = rows[k]
        if len(set(index.tolist())) < len(index):
            raise WifiSlamError(f"{self.source or 'anchors'}: two anchors fall on the same scan; "
                                "give each a different place or time")
        return index, np.asarray(self.xy, float)

    def subset(self, k: int) -> "Anchors":
        """The first ``k`` anchors."""
        return Anchors(self.traces[:k], self.times[:k], self.xy[:k], self.source, self.lines[:k])


def read_anchors(path) -> Anchors:
    """Read an anchors CSV (module docstring); clear errors naming file, line and field."""
    path = Path(path)
    rows = [(k, line) for k, line in iter_lines(path) if not line.lstrip().startswith("#")]
    if not rows:
        raise DataFormatError("empty anchors file: expected a header 'trace,time,x,y' and rows",
                              path=path)
    number, header = rows[0]
    cols = [c.strip().lower() for c in header.split(",")]
    missing = [c for c in _COLUMNS if c not in cols]
    if missing:
        raise DataFormatError(f"the header lacks the column(s) {', '.join(missing)} (it has: "
                              f"{', '.join(cols)}); expected trace,time,x,y", path=path,
                              line=number)
    at = {c: cols.index(c) for c in _COLUMNS}
    traces, times, xy, where_lines = [], [], [], []
    for number, line in rows[1:]:
        fields = [f.strip() for f in line.split(",")]
        where = Where(path, number)
        if len(fields) != len(cols):
            raise where.error(f"{len(fields)} fields, the header has {len(cols)}")
        name = fields[at["trace"]]
        if not name:
            raise where.error("empty walk name", field="trace")
        traces.append(name)
        times.append(parse_time(fields[at["time"]], where))
        xy.append((parse_coord(fields[at["x"]], where, "x"), parse_coord(fields[at["y"]], where, "y")))
        where_lines.append(number)
    if not traces:
        raise DataFormatError("no anchor rows after the header", path=path)
    return Anchors(tuple(traces), np.asarray(times, float), np.asarray(xy, float).reshape(-1, 2),
                   str(path), tuple(where_lines))
