"""A generic CSV format that anyone can write, in a long or a wide layout.

Comma separated (quoted fields allowed), plain or gzip, the layout recognised from the header:

*Long* (``format="csv-long"``): one reading per row, columns named ``time``, ``ap``, ``rssi`` and
optionally ``x``, ``y`` (in any order; other columns are ignored)::

    time,ap,rssi,x,y
    0.0,aa:bb:cc:dd:ee:01,-61,1.5,2.0
    0.0,aa:bb:cc:dd:ee:02,-75,1.5,2.0
    1.5,aa:bb:cc:dd:ee:01,-58,2.1,2.0

Rows of one scan share its time (and must agree on ``x, y``); row order does not matter (a
warning says when the file was not in time order). An **empty** RSSI records a scan in which that
AP was not heard (the way to record a scan that heard nothing); any other RSSI must be a reading,
so ``NaN``, ``inf`` or a value below the physical floor (-120 dBm) is an error. An AP given twice
in one scan keeps its strongest reading (one warning per file). Columns are the AP ids sorted as
strings.

*Wide* (``format="csv-wide"``): one scan per row, header ``time[,x,y],<ap_1>,<ap_2>,...``; an empty
or ``NaN`` cell means "not heard" (the ``missing`` option adds a sentinel value such as -100).
Rows are sorted by time (with a warning); two rows with the same time are an error.

Both layouts: ``time`` in seconds, ``x, y`` in metres and finite, RSSI negative dBm and not below
:data:`~wifislam.data.formats._fields.RSSI_FLOOR_DBM`. A generic CSV has no ``train``/``test``
split (no data set protocol defines one).

**Inertial streams** of the walk may be in a second CSV next to it, ``walk.imu.csv`` for
``walk.csv`` (layout and pairing in :mod:`.inertial_csv`): it is read automatically when present
(``inertial=False`` ignores it, ``inertial_path=`` names another file) into
``trace.inertial``; its times must be on the clock of this file's ``time`` column (a warning
says when the two do not overlap at all).

The header decides the layout: one that names at least two of ``time``, ``ap``, ``rssi`` is
meant as long (a missing third column is then reported by name), one that starts with ``time``
is wide. Header problems (a missing or repeated column, ``x`` without ``y``) are errors on the
header line that show what the header holds.
"""

from __future__ import annotations

import csv
import itertools
import warnings

from ...errors import DataFormatError
from . import inertial_csv
from ._assemble import ScanCollector, build_trace
from ._fields import Where, parse_coord, parse_rssi, parse_time
from ._text import display_name, iter_lines
from ._wide import header_error, named_columns, read_wide, shown_header, split_csv_line

__all__ = ["NAME", "LAYOUTS", "sniff", "layout_of", "read"]

NAME = "csv"
DESCRIPTION = "generic CSV, long 'time,ap,rssi[,x,y]' or wide 'time[,x,y],<ap>...'"

#: Format names of the two layouts (``ScanTrace.format`` of what :func:`read` returns).
LAYOUTS = ("csv-long", "csv-wide")

_LONG_REQUIRED = ("time", "ap", "rssi")


def _header(head_text: str) -> list[str] | None:
    for line in head_text.split("\n"):
        if line.strip():
            try:
                fields = next(csv.reader([line], strict=True), [])
            except csv.Error:
                return None
            return [f.strip().lower() for f in fields]
    return None


def layout_of(header: list[str]) -> str | None:
    """``"csv-long"``, ``"csv-wide"`` or None for a (lower-cased) header.

    A header naming at least two of the long columns (``time``, ``ap``, ``rssi``) is long even
    when the third is missing, so that the reader can say which one is.
    """
    if sum(name in header for name in _LONG_REQUIRED) >= 2:
        return "csv-long"
    if len(header) >= 2 and header[0] == "time":
        return "csv-wide"
    return None


def sniff(head_text: str) -> bool:
    """True when the first non-empty line is a long or wide CSV header (and not the header of an
    inertial CSV, :mod:`.inertial_csv`)."""
    header = _header(head_text)
    return (header is not None and layout_of(header) is not None
            and not inertial_csv.is_inertial_header(header))


def read(path, layout: str | None = None, missing: float | None = None, inertial: bool = True,
         inertial_path=None):
    """Read a generic CSV file.

    Parameters
    ----------
    layout : {"csv-long", "csv-wide"}, optional
        Force a layout instead of recognising it from the header.
    missing : float, optional
        Wide layout only: an RSSI value that also means "not heard" (e.g. -100).
    inertial : bool
        Read the walk's inertial CSV (``walk.imu.csv`` next to ``walk.csv``, or
        ``inertial_path``) when there is one (default); False ignores it.
    inertial_path : path-like, optional
        The inertial CSV of this walk, when it is not named after it.
    """
    lines = iter_lines(path)
    header_line, header_text = next(lines, (None, ""))
    if header_line is None:
        raise DataFormatError("file is empty", path=path)
    header = split_csv_line(header_text, Where(path, header_line))
    if inertial_csv.is_inertial_header([h.lower() for h in header]):
        raise DataFormatError(
            "this is an inertial CSV (time,sensor,x,y,z[,w]), not a WiFi scan file: it is read "
            "with the WiFi CSV of its walk (walk.csv next to walk.imu.csv, or inertial_path=)",
            path=path, line=header_line)
    streams = _inertial_of(path, inertial, inertial_path)
    found = layout_of([h.lower() for h in header])
    if layout is None:
        layout = found
    if layout not in LAYOUTS:
        raise DataFormatError(
            "the header is neither a long CSV header (time,ap,rssi[,x,y]) nor a wide one "
            f"(time[,x,y],<ap>...); it has {shown_header(header)}" if layout is None else
            f"unknown CSV layout {layout!r} (known: {', '.join(LAYOUTS)})",
            path=path, line=header_line)
    if layout == "csv-wide":
        trace = read_wide(path, itertools.chain([(header_line, header_text)], lines), layout, display_name(path), missing=missing,
                          inertial=streams)
    else:
        if missing is not None:
            raise DataFormatError("the 'missing' option applies to the wide layout only; in a "
                                  "long CSV an empty rssi means 'not heard'", path=path)
        trace = _read_long(path, lines, header_line, header, streams)
    if streams is not None:
        _check_overlap(trace, streams, inertial_path or inertial_csv.companion_path(path))
    return trace


def _inertial_of(path, inertial: bool, inertial_path):
    """The walk's inertial streams (None without), from ``inertial_path`` or the companion."""
    if inertial_path is not None:
        if not inertial:
            raise DataFormatError("inertial=False and inertial_path= contradict each other",
                                  path=path)
        return inertial_csv.read_streams(inertial_path)
    if not inertial:
        return None
    companion = inertial_csv.companion_path(path)
    return inertial_csv.read_streams(companion) if companion is not None else None


def _check_overlap(trace, streams, source) -> None:
    """Warn when the inertial times and the scan times do not overlap at all (two clocks)."""
    t0, t1 = float(trace.times.min()), float(trace.times.max())
    spans = [(float(s.times[0]), float(s.times[-1])) for s in streams.present().values()]
    lo, hi = min(a for a, _ in spans), max(b for _, b in spans)
    if hi < t0 or lo > t1:
        warnings.warn(f"{source}: the inertial samples ({lo:g} to {hi:g} s) do not overlap the "
                      f"scans of {trace.source} ({t0:g} to {t1:g} s): they must be on the same "
                      "clock", stacklevel=4)


def _long_columns(path, header_line: int, header: list[str]) -> dict[str, int]:
    """The column index of ``time``, ``ap``, ``rssi`` (and ``x``, ``y``) in a long CSV header."""
    col = named_columns(path, header_line, header, _LONG_REQUIRED, ("x", "y"),
                        "a long CSV needs the columns time, ap and rssi")
    if ("x" in col) != ("y" in col):
        given, absent = ("x", "y") if "x" in col else ("y", "x")
        raise header_error(path, header_line, header,
                           f"column '{given}' without '{absent}': give both or neither", absent)
    return col


def _read_long(path, lines, header_line: int, header: list[str], streams=None):
    """The long table in ``lines``: the ``(line number, text)`` pairs after the header."""
    col = _long_columns(path, header_line, header)
    has_xy = "x" in col
    width = len(header)
    collector = ScanCollector(path)
    for number, line in lines:
        where = Where(path, number)
        fields = split_csv_line(line, where)
        if len(fields) != width:
            raise where.error(f"expected {width} fields as in the header, found {len(fields)}")
        t = parse_time(fields[col["time"]], where)
        position = None
        if has_xy:
            position = (parse_coord(fields[col["x"]], where, "x"),
                        parse_coord(fields[col["y"]], where, "y"))
        ap = fields[col["ap"]]
        if not ap:
            raise where.error("empty AP id", field="ap")
        if not fields[col["rssi"]]:  # empty: a scan in which this AP was not heard
            collector.add_scan(t, number, position)
        else:
            collector.add(t, ap, parse_rssi(fields[col["rssi"]], where), number, position)
    table = collector.finish(with_positions=has_xy)
    return build_trace(path, "csv-long", display_name(path), table.rssi, table.times,
                       table.ap_ids, positions=table.positions, inertial=streams, lines=table.lines)
