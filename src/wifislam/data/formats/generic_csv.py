"""A generic CSV format that anyone can write, in a long or a wide layout.

Comma separated (quoted fields allowed), plain or gzip, the layout recognised from the header:

*Long* (``format="csv-long"``): one reading per row, columns named ``time``, ``ap``, ``rssi`` and
optionally ``x``, ``y`` (in any order; other columns are ignored)::

    time,ap,rssi,x,y
    0.0,aa:bb:cc:dd:ee:01,-61,1.5,2.0
    0.0,aa:bb:cc:dd:ee:02,-75,1.5,2.0
    1.5,aa:bb:cc:dd:ee:01,-58,2.1,2.0

Rows of one scan share its time (and must agree on ``x, y``); row order does not matter (a
warning says when the file was not in time order). An empty or ``NaN`` RSSI records a scan in
which that AP was not heard. An AP given twice in one scan keeps its strongest reading (one
warning per file). Columns are the AP ids sorted as strings.

*Wide* (``format="csv-wide"``): one scan per row, header ``time[,x,y],<ap_1>,<ap_2>,...``; an empty
or ``NaN`` cell means "not heard" (the ``missing`` option adds a sentinel value such as -100).
Rows are sorted by time (with a warning); two rows with the same time are an error.

Both layouts: ``time`` in seconds, ``x, y`` in metres and finite, RSSI negative dBm; splits
``train``/``test`` = first/second half of the scans.
"""

from __future__ import annotations

import csv

from ...errors import DataFormatError
from ._assemble import ScanCollector, build_trace
from ._fields import Where, is_missing, parse_coord, parse_rssi, parse_time
from ._text import display_name, read_lines
from ._wide import read_wide, split_csv_line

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
    """``"csv-long"``, ``"csv-wide"`` or None for a (lower-cased) header."""
    if len(header) >= 3 and all(name in header for name in _LONG_REQUIRED):
        return "csv-long"
    if len(header) >= 2 and header[0] == "time":
        return "csv-wide"
    return None


def sniff(head_text: str) -> bool:
    """True when the first non-empty line is a long or wide CSV header."""
    header = _header(head_text)
    return header is not None and layout_of(header) is not None


def read(path, layout: str | None = None, missing: float | None = None):
    """Read a generic CSV file.

    Parameters
    ----------
    layout : {"csv-long", "csv-wide"}, optional
        Force a layout instead of recognising it from the header.
    missing : float, optional
        Wide layout only: an RSSI value that also means "not heard" (e.g. -100).
    """
    lines = read_lines(path)
    header_line = next((k for k, line in enumerate(lines, start=1) if line.strip()), None)
    if header_line is None:
        raise DataFormatError("file is empty", path=path)
    header = split_csv_line(lines[header_line - 1], Where(path, header_line))
    found = layout_of([h.lower() for h in header])
    if layout is None:
        layout = found
    if layout not in LAYOUTS:
        raise DataFormatError(
            "the header is neither a long CSV header (time,ap,rssi[,x,y]) nor a wide one "
            "(time[,x,y],<ap>...)" if layout is None else
            f"unknown CSV layout {layout!r} (known: {', '.join(LAYOUTS)})",
            path=path, line=header_line)
    if layout == "csv-wide":
        return read_wide(path, lines, layout, display_name(path), missing=missing)
    return _read_long(path, lines, header_line, header)


def _read_long(path, lines: list[str], header_line: int, header: list[str]):
    lowered = [h.lower() for h in header]
    for name in _LONG_REQUIRED:
        if name not in lowered:
            raise DataFormatError(f"long CSV header lacks a '{name}' column", path=path,
                                  line=header_line, field=name)
    if ("x" in lowered) != ("y" in lowered):
        raise DataFormatError("give both 'x' and 'y' columns or neither", path=path,
                              line=header_line, field="x" if "x" in lowered else "y")
    col = {name: lowered.index(name) for name in ("time", "ap", "rssi", "x", "y") if name in lowered}
    has_xy = "x" in col
    width = len(header)
    collector = ScanCollector(path)
    for number in range(header_line + 1, len(lines) + 1):
        line = lines[number - 1]
        if not line.strip():
            continue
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
        if is_missing(fields[col["rssi"]]):
            collector.add_scan(t, number, position)
        else:
            collector.add(t, ap, parse_rssi(fields[col["rssi"]], where), number, position)
    table = collector.finish(with_positions=has_xy)
    return build_trace(path, "csv-long", display_name(path), table.rssi, table.times,
                       table.ap_ids, positions=table.positions, splits="halves")
