"""Parsing single fields of a scan file, with errors that name file, line and field.

Each helper takes the raw text of one field and where it came from, and either returns a clean
value or raises :class:`~wifislam.errors.DataFormatError` saying exactly what is wrong.
"""

from __future__ import annotations

import math

import numpy as np

from ...errors import DataFormatError

__all__ = ["Where", "parse_time", "parse_coord", "parse_rssi", "is_missing", "MISSING_TOKENS",
           "RSSI_FLOOR_DBM", "MAX_COORD_M", "MAX_ABS_TIME_S", "MAX_TIME_SPREAD_S", "check_times"]

#: Cell contents that mean "not heard" in wide files (compared case-insensitively, stripped).
MISSING_TOKENS = frozenset({"", "nan"})

#: The weakest RSSI (dBm) accepted as a reading; anything below it is a broken value.
#:
#: Why -120: the thermal noise of a 20 MHz WiFi channel is about -101 dBm (-174 dBm/Hz + 73 dB),
#: so receivers report down to about -100..-110 dBm; the weakest readings in the real data are
#: -90 (UW robot files), -93 (ILC 2.0 site 2) and -98 dBm (IPIN 2023 track 3). Android uses -127
#: dBm as its "invalid RSSI" value (``WifiInfo.INVALID_RSSI``), which must not pass as a weak
#: reading, and -300 or -1e308 are unit or export errors. (The "not heard" sentinels of the wide
#: files, such as -100 in ``.slam`` files, are recognised before this check.)
RSSI_FLOOR_DBM = -120.0

#: The largest position coordinate accepted, metres (a building's frame, or a projected frame
#: such as the ``.slam`` files' ~4e5 m offsets; 1e7 m is Earth's scale).
MAX_COORD_M = 1e7

#: The largest time accepted, seconds (after the format's unit conversion): unix time is ~1.7e9
#: s, app-relative clocks start at 0; 1e13 s is 300,000 years.
MAX_ABS_TIME_S = 1e13

#: How far (seconds) a time may lie from the median time of its file (about 116 days: one file
#: records one walk or one survey).
MAX_TIME_SPREAD_S = 1e7


class Where:
    """The file and line a field comes from; builds the errors for it."""

    __slots__ = ("path", "line")

    def __init__(self, path, line: int | None = None):
        self.path = path
        self.line = line

    def error(self, message: str, field: str | None = None) -> DataFormatError:
        return DataFormatError(message, path=self.path, line=self.line, field=field)


def _number(text: str, where: Where, field: str) -> float:
    try:
        return float(text)
    except ValueError:
        shown = text if len(text) <= 40 else text[:37] + "..."
        raise where.error(f"not a number: {shown!r}", field) from None


def parse_time(text: str, where: Where, field: str = "time", scale: float = 1.0) -> float:
    """A finite time; ``scale`` converts the file's unit to seconds (e.g. 1e-3 for ms)."""
    value = _number(text, where, field)
    if not math.isfinite(value):
        raise where.error(f"time must be finite, got {text.strip()!r}", field)
    return value * scale


def parse_coord(text: str, where: Where, field: str) -> float:
    """A finite position coordinate (metres), at most :data:`MAX_COORD_M` in magnitude."""
    value = _number(text, where, field)
    if not math.isfinite(value):
        raise where.error(f"position must be finite, got {text.strip()!r}", field)
    if abs(value) > MAX_COORD_M:
        raise where.error(f"position {value:g} m is out of any plausible range (|{field}| <= "
                          f"{MAX_COORD_M:g} m)", field)
    return value


def parse_rssi(text: str, where: Where, field: str = "rssi") -> float:
    """A heard RSSI reading: finite, negative and not below :data:`RSSI_FLOOR_DBM` (dBm)."""
    value = _number(text, where, field)
    if not math.isfinite(value):
        raise where.error(f"RSSI must be finite, got {text.strip()!r}", field)
    if value >= 0:
        raise where.error(f"RSSI must be negative dBm, got {value:g}", field)
    if value < RSSI_FLOOR_DBM:
        raise where.error(f"RSSI {value:g} dBm is below the physical floor of "
                          f"{RSSI_FLOOR_DBM:g} dBm (receivers report down to about -110 dBm; "
                          "-127 is Android's 'invalid' value)", field)
    return value


def is_missing(text: str) -> bool:
    """True for an empty or ``NaN`` cell (AP not heard)."""
    return text.strip().lower() in MISSING_TOKENS


def check_times(path, times, lines=None, field: str = "time") -> None:
    """Raise for a time (seconds, ``(k,)``) that is not finite, beyond :data:`MAX_ABS_TIME_S`, or
    more than :data:`MAX_TIME_SPREAD_S` from the median of ``times``; ``lines`` ``(k,)``: the
    line of each time, for the error (the earliest offending line is named)."""
    t = np.asarray(times, dtype=np.float64)
    if t.size == 0:
        return
    with np.errstate(invalid="ignore"):
        finite = np.isfinite(t)
        median = float(np.median(t[finite])) if finite.any() else 0.0
        bad = ~finite | (np.abs(t) > MAX_ABS_TIME_S) | (np.abs(t - median) > MAX_TIME_SPREAD_S)
    if not bad.any():
        return
    candidates = np.flatnonzero(bad)
    k = int(candidates[np.argmin(np.asarray(lines)[candidates])] if lines is not None
            else candidates[0])
    line = None if lines is None else int(lines[k])
    value = t[k]
    if not finite[k]:
        why = f"time must be finite, got {value}"
    elif abs(value) > MAX_ABS_TIME_S:
        why = f"time {value:g} s is out of any plausible range (|t| <= {MAX_ABS_TIME_S:g} s)"
    else:
        why = (f"time {value:g} s is {abs(value - median):.3g} s from the median time of the file "
               f"({median:g} s); a file's times lie within {MAX_TIME_SPREAD_S:g} s of it")
    raise DataFormatError(why, path=path, line=line, field=field)
