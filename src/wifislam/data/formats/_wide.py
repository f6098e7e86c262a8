"""Reading wide CSV tables (one scan per row), shared by the ``.slam`` and wide-CSV formats.

The header names the columns: ``time``, optionally ``x`` and ``y``, then one column per AP. A cell
is "not heard" when it is empty, ``NaN`` or equal to the reader's sentinel value (``-100`` in
``.slam`` files); any other cell must be a reading (finite, negative, not below the physical
floor of :data:`~._fields.RSSI_FLOOR_DBM`), so ``-300`` or ``inf`` is an error. Rows are sorted by
time (with a warning when they were not); two rows with the same time are an error. Repeated AP
columns are merged, keeping the strongest reading; ``time``, ``x`` or ``y`` repeated among the AP
columns is an error.
"""

from __future__ import annotations

import csv

import numpy as np

from ._assemble import build_trace, merge_duplicate_columns, order_rows
from ...errors import DataFormatError
from ._fields import Where, is_missing, parse_coord, parse_rssi, parse_time

__all__ = ["read_wide", "split_csv_line", "shown_header", "header_error", "named_columns"]

#: Column names with a meaning of their own, which cannot also name an AP.
_RESERVED = ("time", "x", "y")


def split_csv_line(line: str, where: Where) -> list[str]:
    """The fields of one CSV line (quotes allowed), stripped of surrounding blanks."""
    try:
        fields = next(csv.reader([line], strict=True), [])
    except csv.Error as exc:
        raise where.error(f"malformed CSV line ({exc})") from None
    return [f.strip() for f in fields]


def shown_header(header: list[str], limit: int = 8) -> str:
    """The header's columns for an error message: ``"4 columns: time, ap, x, y"``."""
    shown = ", ".join(header[:limit]) + (", ..." if len(header) > limit else "")
    return f"{len(header)} column{'s' if len(header) != 1 else ''}: {shown or '(none)'}"


def header_error(path, header_line: int, header: list[str], message: str,
                 field: str | None = None) -> DataFormatError:
    """A :class:`~wifislam.errors.DataFormatError` about a CSV header: ``message`` and the columns
    the header has, at the header's line."""
    return Where(path, header_line).error(f"{message}; the header has {shown_header(header)}",
                                          field)


def named_columns(path, header_line: int, header: list[str], required: tuple, optional: tuple,
                  needs: str, sep: str = " and ") -> dict[str, int]:
    """``{name: index}`` of the ``required`` and present ``optional`` columns of a CSV header
    (case-insensitive). A missing required column or a column named twice is an error naming it:
    ``"<needs>, but 'a' and 'b' are missing"`` (the names joined by ``sep``)."""
    lowered = [h.lower() for h in header]
    missing = [name for name in required if name not in lowered]
    if missing:
        names = sep.join(f"'{name}'" for name in missing)
        raise header_error(path, header_line, header, f"{needs}, but {names} "
                           f"{'is' if len(missing) == 1 else 'are'} missing", missing[0])
    for name in required + optional:
        where = [k + 1 for k, h in enumerate(lowered) if h == name]
        if len(where) > 1:
            raise header_error(path, header_line, header, f"column '{name}' appears "
                               f"{len(where)} times (columns {', '.join(map(str, where))})", name)
    return {name: lowered.index(name) for name in required + optional if name in lowered}


def _rows(path, lines):
    """(line number, fields) of the (line number, text) pairs of non-blank lines."""
    for k, line in lines:
        yield k, split_csv_line(line, Where(path, k))


def read_wide(path, lines, fmt: str, name: str, missing: float | None = None,
              inertial=None):
    """Parse the wide table in ``lines`` (``(line number, text)`` of the non-blank lines, header
    first, as :func:`~._text.iter_lines` gives them) into a trace of format ``fmt``.

    ``missing``: a value that means "not heard" besides empty and ``NaN`` cells (None: no such
    value). ``inertial``: the walk's :class:`~wifislam.data.inertial.InertialStreams`, if any.
    The trace has no splits (a reader may add its data set's protocol split).
    """
    rows = _rows(path, lines)
    header_line, header = next(rows, (1, []))
    lowered = [h.lower() for h in header]

    def error(message: str, field: str | None = None):
        return header_error(path, header_line, header, message, field)

    if not lowered or lowered[0] != "time":
        raise error("a wide CSV header must start with a 'time' column", field="time")
    has_xy = len(lowered) >= 3 and lowered[1:3] == ["x", "y"]
    if not has_xy and ("x" in lowered[1:] or "y" in lowered[1:]):
        if ("x" in lowered[1:]) != ("y" in lowered[1:]):
            given, absent = ("x", "y") if "x" in lowered[1:] else ("y", "x")
            raise error(f"column '{given}' without '{absent}': give both (as the 2nd and "
                               "3rd columns) or neither", field=absent)
        raise error("'x' and 'y' must be the 2nd and 3rd columns", field="x")
    first_ap = 3 if has_xy else 1
    ap_ids = header[first_ap:]
    for reserved in _RESERVED:
        where_again = [k + 1 for k in range(first_ap, len(header)) if lowered[k] == reserved]
        if where_again:
            raise error(f"column '{reserved}' appears again in column {where_again[0]} "
                               "(an AP cannot be called that)", field=reserved)
    if any(not a for a in ap_ids):
        raise error(f"empty AP name in column {header.index('', first_ap) + 1}")
    width = len(header)
    times, positions, line_numbers, table = [], [], [], []
    for number, fields in rows:
        where = Where(path, number)
        if len(fields) != width:
            raise where.error(f"expected {width} fields as in the header, found {len(fields)}")
        times.append(parse_time(fields[0], where))
        if has_xy:
            positions.append((parse_coord(fields[1], where, header[1]),
                              parse_coord(fields[2], where, header[2])))
        table.append([np.nan if is_missing(cell) else _reading(cell, where, ap, missing)
                      for ap, cell in zip(ap_ids, fields[first_ap:])])
        line_numbers.append(number)
    times = np.array(times, dtype=np.float64)
    rssi = np.array(table, dtype=np.float64).reshape(len(times), len(ap_ids))
    order = order_rows(path, times, np.array(line_numbers, dtype=np.int64))
    rssi, ap_ids = merge_duplicate_columns(path, rssi[order], list(ap_ids))
    pos = np.array(positions, dtype=np.float64).reshape(-1, 2)[order] if has_xy else None
    return build_trace(path, fmt, name, rssi, times[order], ap_ids, positions=pos,
                       inertial=inertial, lines=np.array(line_numbers, dtype=np.int64)[order])


def _reading(cell: str, where: Where, ap: str, missing: float | None) -> float:
    """The RSSI in a non-empty cell, NaN when it equals the ``missing`` sentinel."""
    if missing is not None:
        try:
            if float(cell) == missing:
                return np.nan
        except ValueError:
            pass
    return parse_rssi(cell, where, ap)
