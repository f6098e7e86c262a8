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
from typing import Mapping

import numpy as np

from ...errors import DataFormatError, TraceValidationError
from ..inertial import InertialStreams
from ..trace import MIN_SCANS, ScanTrace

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
    """Collects the readings of a long file and groups them into scans by timestamp."""

    def __init__(self, path):
        self.path = path
        self._scans: dict[float, dict[str, float]] = {}
        self._first_line: dict[float, int] = {}
        self._position: dict[float, tuple[float, float]] = {}
        self._last_time = -np.inf
        self._out_of_order = False
        self._duplicates = 0

    def add_scan(self, time: float, line: int, position: tuple[float, float] | None = None) -> dict:
        """Register the scan at ``time`` (if new) and return its readings dict."""
        if time < self._last_time:
            self._out_of_order = True
        self._last_time = max(self._last_time, time)
        scan = self._scans.get(time)
        if scan is None:
            scan = self._scans[time] = {}
            self._first_line[time] = line
            if position is not None:
                self._position[time] = position
        elif position is not None and self._position.get(time) != position:
            first = self._first_line[time]
            raise DataFormatError(
                f"position {position} differs from {self._position.get(time)} given on line "
                f"{first} for the same scan (time {time:g})",
                path=self.path, line=line, field="x",
            )
        return scan

    def add(self, time: float, ap: str, rssi: float, line: int,
            position: tuple[float, float] | None = None) -> None:
        """One reading: AP ``ap`` heard at ``rssi`` dBm in the scan at ``time``."""
        scan = self.add_scan(time, line, position)
        old = scan.get(ap)
        if old is not None:
            self._duplicates += 1
            if rssi <= old:
                return
        scan[ap] = rssi

    def finish(self, with_positions: bool) -> LongTable:
        """The scans in time order, as arrays; emits this file's warnings."""
        if self._out_of_order:
            warnings.warn(f"{self.path}: lines are not in time order; readings were grouped by "
                          "timestamp and the scans sorted by time", stacklevel=3)
        if self._duplicates:
            warnings.warn(f"{self.path}: {self._duplicates} repeated reading(s) of an AP within one "
                          "scan; the strongest reading of each was kept", stacklevel=3)
        times = sorted(self._scans)
        ap_ids = sorted({ap for scan in self._scans.values() for ap in scan})
        column = {ap: j for j, ap in enumerate(ap_ids)}
        rssi = np.full((len(times), len(ap_ids)), np.nan)
        for i, t in enumerate(times):
            scan = self._scans[t]
            if scan:
                rssi[i, [column[a] for a in scan]] = list(scan.values())
        positions = None
        if with_positions:
            positions = np.array([self._position[t] for t in times], dtype=np.float64).reshape(-1, 2)
        lines = np.array([self._first_line[t] for t in times], dtype=np.int64)
        return LongTable(np.array(times, dtype=np.float64), rssi, ap_ids, positions, lines)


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
                inertial: InertialStreams | None = None) -> ScanTrace:
    """A validated trace read from ``path``.

    ``splits`` (and their human names ``split_labels``) are only given by a reader whose data set
    defines a protocol split; no split is ever made up here. ``inertial``: the walk's inertial
    streams, on the scans' clock (None: the file has none; the trace gets ``inertial=()``).
    """
    n, p = rssi.shape
    if n < MIN_SCANS:
        raise DataFormatError(f"{n} scan(s); a trace needs at least {MIN_SCANS}", path=path)
    if p == 0 or np.isnan(rssi).all():
        raise DataFormatError("no access point heard in any scan", path=path)
    try:
        return ScanTrace(rssi=rssi, times=times, ap_ids=tuple(ap_ids), positions=positions,
                         interpolated=interpolated, name=name, source=str(path), format=fmt,
                         splits=splits or {}, split_labels=split_labels or {},
                         inertial=(inertial,) if inertial is not None else ())
    except TraceValidationError as exc:
        raise DataFormatError(f"not a valid trace: {exc}", path=path) from exc
