"""Turning parsed readings into a validated :class:`~wifislam.data.trace.ScanTrace`.

Two shapes of file exist:

*Long* files (UW, ILC, long CSV) give one reading per line; the lines of one scan share its
timestamp. :class:`ScanCollector` groups them by timestamp, so the order of the lines does not
matter, and warns once per file when the lines were not in time order. Columns are the AP ids
sorted as strings.

*Wide* files (``.slam``, wide CSV) give one scan per row. :func:`order_rows` sorts the rows by time
(with a warning) and refuses two rows with the same time, which would be ambiguous.

Both apply the same rule to an AP heard twice in one scan (a repeated reading in a long file, a
repeated column in a wide one): **the strongest reading is kept**, with one warning per file.

:func:`build_trace` finally checks that the trace is usable (at least
:data:`~wifislam.data.trace.MIN_SCANS` scans, at least one AP) and turns any remaining validation
problem into a :class:`~wifislam.errors.DataFormatError` naming the file. (A wide file may
have AP columns that are never heard, but not *only* such columns.) It makes no ``train``/``test``
split: only a reader whose data set defines one passes it in.
"""

from __future__ import annotations

import dataclasses
import warnings
from array import array
from typing import Mapping

import numpy as np

from ...errors import DataFormatError, ShortWalkError, TraceValidationError
from ..inertial import InertialStreams
from ..trace import MIN_SCANS, ScanTrace
from ._fields import check_times

__all__ = ["ScanCollector", "LongTable", "order_rows", "merge_duplicate_columns", "build_trace"]


@dataclasses.dataclass
class LongTable:
    """Readings grouped into scans, in time order."""

    times: np.ndarray  #: (n,) scan times, in the file's unit
    rssi: np.ndarray  #: (n, p) dBm, NaN = not heard
    ap_ids: list  #: (p,) AP ids, sorted as strings
    positions: np.ndarray | None  #: (n, 2) per-scan positions, when the file gives them
    lines: np.ndarray  #: (n,) line of the file where each scan first appears


class ScanCollector:
    """Collects the readings of a long file and groups them into scans by timestamp.

    Memory: each reading is kept as three numbers (scan, AP, RSSI: 16 bytes) in typed arrays,
    each scan as its time, position and first line, each AP id once; the dense ``(scans, APs)``
    table is only built by :meth:`finish`.
    """

    def __init__(self, path):
        self.path = path
        self._scan_of: dict[float, int] = {}  # time -> scan number (in order of appearance)
        self._times = array("d")
        self._first_line = array("q")
        self._xy = array("d")  # (x, y) per scan, NaN when the scan has none
        self._ap_of: dict[str, int] = {}
        self._r_scan = array("i")
        self._r_ap = array("i")
        self._r_rssi = array("d")
        self._last_time = -np.inf
        self._out_of_order = False

    def add_scan(self, time: float, line: int, position: tuple[float, float] | None = None) -> int:
        """Register the scan at ``time`` (if new) and return its number."""
        if time < self._last_time:
            self._out_of_order = True
        elif time > self._last_time:
            self._last_time = time
        k = self._scan_of.get(time)
        if k is None:
            k = self._scan_of[time] = len(self._times)
            self._times.append(time)
            self._first_line.append(line)
            self._xy.extend(position if position is not None else (np.nan, np.nan))
        elif position is not None and (self._xy[2 * k], self._xy[2 * k + 1]) != tuple(position):
            first = self._first_line[k]
            known = (self._xy[2 * k], self._xy[2 * k + 1])
            raise DataFormatError(
                f"position {tuple(position)} differs from "
                f"{None if np.isnan(known[0]) else known} given on line {first} for the same "
                f"scan (time {time:g})", path=self.path, line=line, field="x",
            )
        return k

    def add(self, time: float, ap: str, rssi: float, line: int,
            position: tuple[float, float] | None = None) -> None:
        """One reading: AP ``ap`` heard at ``rssi`` dBm in the scan at ``time``."""
        k = self.add_scan(time, line, position)
        j = self._ap_of.get(ap)
        if j is None:
            j = self._ap_of[ap] = len(self._ap_of)
        self._r_scan.append(k)
        self._r_ap.append(j)
        self._r_rssi.append(rssi)

    def finish(self, with_positions: bool) -> LongTable:
        """The scans in time order, as arrays; emits this file's warnings.

        An AP read more than once in one scan keeps its strongest reading. Raises when the table
        would be far larger than the readings (:data:`MAX_CELLS_PER_READING`).
        """
        if self._out_of_order:
            warnings.warn(f"{self.path}: lines are not in time order; readings were grouped by "
                          "timestamp and the scans sorted by time", stacklevel=3)
        times = np.frombuffer(self._times, dtype=np.float64) if self._times else np.zeros(0)
        order = np.argsort(times, kind="stable")
        row = np.empty(order.size, dtype=np.int64)
        row[order] = np.arange(order.size)
        names = list(self._ap_of)
        ap_order = sorted(range(len(names)), key=names.__getitem__)
        column = np.empty(len(names), dtype=np.int64)
        column[ap_order] = np.arange(len(names))
        n, p = order.size, len(names)
        readings = len(self._r_rssi)
        if n * p > max(MIN_CELLS, MAX_CELLS_PER_READING * readings):
            raise DataFormatError(
                f"{n} scans x {p} access points would make a table of {n * p:.3g} cells for "
                f"only {readings} readings: not a scan file (or one scan per reading?)",
                path=self.path)
        rssi = np.full((n, p), np.nan)
        if readings:
            cell = (row[np.frombuffer(self._r_scan, dtype=np.int32)] * p
                    + column[np.frombuffer(self._r_ap, dtype=np.int32)])
            values = np.frombuffer(self._r_rssi, dtype=np.float64)
            by = np.lexsort((values, cell))  # by cell, the strongest reading last
            cell, values = cell[by], values[by]
            last = np.ones(cell.size, dtype=bool)
            last[:-1] = cell[1:] != cell[:-1]
            duplicates = int(cell.size - last.sum())
            if duplicates:
                warnings.warn(f"{self.path}: {duplicates} repeated reading(s) of an AP within one "
                              "scan; the strongest reading of each was kept", stacklevel=3)
            rssi.reshape(-1)[cell[last]] = values[last]
        positions = None
        if with_positions:
            positions = np.frombuffer(self._xy, dtype=np.float64).reshape(-1, 2)[order].copy()
        lines = np.frombuffer(self._first_line, dtype=np.int64)[order].copy()
        return LongTable(times[order].copy(), rssi, [names[j] for j in ap_order], positions,
                         lines)


#: :meth:`ScanCollector.finish` refuses a ``(scans, APs)`` table of more cells than this many
#: per reading (and more than :data:`MIN_CELLS`): real files hear 5-50 % of their APs per scan.
MAX_CELLS_PER_READING = 1000
MIN_CELLS = 10**7


def order_rows(path, times: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """The permutation that sorts the rows of a wide file by time.

    Warns when the file was not in time order; raises when two rows share a time.
    """
    order = np.argsort(times, kind="stable")
    sorted_t = times[order]
    same = np.flatnonzero(np.diff(sorted_t) == 0)
    if same.size:
        a, b = sorted(lines[order[same[0]: same[0] + 2]])
        raise DataFormatError(f"same time {sorted_t[same[0]]:g} as line {a}: two scans at one time "
                              "are ambiguous", path=path, line=int(b), field="time")
    if (np.diff(times) < 0).any():
        warnings.warn(f"{path}: rows are not in time order; they were sorted by time", stacklevel=3)
    return order


def merge_duplicate_columns(path, rssi: np.ndarray, ap_ids: list[str]) -> tuple[np.ndarray, list[str]]:
    """Merge columns of a wide file that name the same AP, keeping the strongest reading."""
    unique = list(dict.fromkeys(ap_ids))
    if len(unique) == len(ap_ids):
        return rssi, ap_ids
    warnings.warn(f"{path}: AP column(s) repeated in the header; the strongest reading of each "
                  "scan was kept", stacklevel=3)
    merged = np.full((rssi.shape[0], len(unique)), np.nan)
    column = {ap: j for j, ap in enumerate(unique)}
    for k, ap in enumerate(ap_ids):
        j = column[ap]
        merged[:, j] = np.fmax(merged[:, j], rssi[:, k])
    return merged, unique


def build_trace(path, fmt: str, name: str, rssi: np.ndarray, times: np.ndarray, ap_ids,
                positions: np.ndarray | None = None, interpolated: np.ndarray | None = None,
                splits: Mapping[str, np.ndarray] | None = None,
                split_labels: Mapping[str, str] | None = None,
                inertial: InertialStreams | None = None, lines=None,
                time_field: str = "time", floor: np.ndarray | None = None) -> ScanTrace:
    """A validated trace read from ``path``.

    ``splits`` (and their human names ``split_labels``) are only given by a reader whose data set
    defines a protocol split; no split is ever made up here. ``inertial``: the walk's inertial
    streams, on the scans' clock (None: the file has none; the trace gets ``inertial=()``).
    ``times`` are seconds and checked by :func:`~._fields.check_times` (``lines``: the line of each
    scan, ``time_field``: the name of the time field in the file, for the error). ``floor``:
    (n,) floor number of each scan (NaN where unknown), when the file gives floors.
    """
    check_times(path, times, lines, time_field)
    n, p = rssi.shape
    if n < MIN_SCANS:
        raise ShortWalkError(f"{n} scan(s); a trace needs at least {MIN_SCANS}", path=path,
                             n_scans=n, min_scans=MIN_SCANS, inertial=inertial, name=name)
    if p == 0 or np.isnan(rssi).all():
        raise DataFormatError("no access point heard in any scan", path=path)
    try:
        return ScanTrace(rssi=rssi, times=times, ap_ids=tuple(ap_ids), positions=positions,
                         interpolated=interpolated, name=name, source=str(path), format=fmt,
                         splits=splits or {}, split_labels=split_labels or {},
                         inertial=(inertial,) if inertial is not None else (), floor=floor)
    except TraceValidationError as exc:
        raise DataFormatError(f"not a valid trace: {exc}", path=path) from exc
