"""Readers of WiFi scan files, one module per format, and format detection.

Every format module has ``NAME``, ``DESCRIPTION``, ``sniff(head_text) -> bool`` (recognises the
format from the first bytes of the file's *content*, never from its extension) and
``read(path, **options) -> ScanTrace``. All readers share the same text handling (gzip, UTF-8
BOM, Windows line endings; see :mod:`._text`) and the same rules for unordered lines, repeated
APs and unusable traces (see :mod:`._assemble`); every problem with a file is raised as a
:class:`~wifislam.errors.DataFormatError` that names the file, and the line and field where known.

========== ===========================================================================
name       format
========== ===========================================================================
ilc2       Indoor Location Competition 2.0 trajectory file (:mod:`.ilc`)
ipin       GetSensorData logfile, IPIN smartphone tracks (:mod:`.ipin`)
uw-floor   UW robot long format ``unix_time_s mac x y rssi`` (:mod:`.uw`)
slam       GPmat ``.slam`` wide CSV, -100 = not heard (:mod:`.slam`)
csv        generic CSV, long (``csv-long``) or wide (``csv-wide``) (:mod:`.generic_csv`)
========== ===========================================================================

Every reader rejects an RSSI that is not finite, not negative or below the physical floor
(:data:`._fields.RSSI_FLOOR_DBM`, -120 dBm); the "not heard" markers of each format (a missing
line, an empty or ``NaN`` wide cell, the ``-100`` of ``.slam`` files) are not readings.

**Inertial streams** (:mod:`wifislam.data.inertial`): ``ilc2`` and ``ipin`` files carry them
inline, a generic CSV in a companion file ``walk.imu.csv`` (:mod:`.inertial_csv`); the trace then
has ``inertial=(InertialStreams,)``, on the scans' clock, and ``()`` without. Every format accepts
``inertial=False`` (skip them; a no-op for the formats that never have any).

**Splits.** A trace gets a ``train``/``test`` split only where its data set defines one: the UW
paper file (lap 1 / lap 2, :mod:`.uw`) and the classic ``.slam`` files (first / second half,
recognised by file name, :data:`.slam.CLASSIC_SPLITS`). Every other file has ``splits == {}``.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from types import ModuleType

from ...errors import DataFormatError
from . import generic_csv, ilc, ipin, slam, uw
from ._text import read_head, reading_session

__all__ = ["FORMATS", "ALIASES", "detect_format", "read_trace", "supported_formats"]

#: The formats in the order detection tries them (most specific first).
FORMATS: dict[str, ModuleType] = {m.NAME: m for m in (ilc, ipin, uw, slam, generic_csv)}

#: Other names accepted by ``format=``: name -> (format, options it implies).
ALIASES: dict[str, tuple[str, dict]] = {
    "csv-long": ("csv", {"layout": "csv-long"}),
    "csv-wide": ("csv", {"layout": "csv-wide"}),
    "uw": ("uw-floor", {}),
    "ilc": ("ilc2", {}),
    "getsensordata": ("ipin", {}),
}


def supported_formats() -> str:
    """A one-line list of the supported formats, for messages."""
    return "; ".join(f"{name} ({m.DESCRIPTION})" for name, m in FORMATS.items())


def detect_format(path) -> str:
    """The name of the format of the file at ``path``, recognised from its content.

    Raises :class:`~wifislam.errors.DataFormatError` for an empty file or an unknown format (the
    message lists the supported ones).
    """
    head = read_head(path)
    if not head.strip():
        raise DataFormatError("file is empty", path=path)
    for name, module in FORMATS.items():
        if module.sniff(head):
            return name
    first = head.lstrip().splitlines()[0] if head.strip() else ""
    columns = [c.strip().lower() for c in first.split(",")]
    if len(columns) > 1 and "time" not in columns:  # a CSV header without the column every layout has
        raise DataFormatError(
            "a generic CSV needs a 'time' column (long layout time,ap,rssi[,x,y]; wide layout "
            f"time[,x,y],<ap_1>,...), but the header has {len(columns)} columns: "
            f"{', '.join(columns[:8])}{', ...' if len(columns) > 8 else ''}",
            path=path, line=1, field="time")
    raise DataFormatError(f"unknown file format; supported formats: {supported_formats()}",
                          path=path, line=1)


def read_trace(path, format: str | None = None, **options):
    """Read one scan file; ``format`` (a name of :data:`FORMATS` or :data:`ALIASES`) skips
    detection. ``options`` go to the format's ``read`` (e.g. ``max_age_s`` for ``ilc2``).

    The file is read once even when it is a pipe (see :func:`._text.reading_session`)."""
    path = Path(path)
    with reading_session():
        return _read_trace(path, format, options)


def _read_trace(path: Path, format: str | None, options: dict):
    if format is None:
        format = detect_format(path)
    elif not read_head(path).strip():
        raise DataFormatError("file is empty", path=path)
    if format in ALIASES:
        format, implied = ALIASES[format]
        options = {**implied, **options}
    if format not in FORMATS:
        known = ", ".join(list(FORMATS) + list(ALIASES))
        raise DataFormatError(f"unknown format name {format!r} (known: {known})", path=path)
    reader = FORMATS[format].read
    accepted = set(inspect.signature(reader).parameters) - {"path"}
    if "inertial" not in accepted and options.get("inertial", True) in (True, False):
        options.pop("inertial", None)  # this format never has inertial streams
    unknown = sorted(set(options) - accepted)
    if unknown:
        raise DataFormatError(f"format {format!r} has no option {', '.join(unknown)} "
                              f"(options: {', '.join(sorted(accepted)) or 'none'})", path=path)
    return reader(path, **options)
