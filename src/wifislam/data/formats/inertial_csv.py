"""Inertial streams in a CSV file anyone can write, next to a WiFi CSV of the same walk.

One sample per row, comma separated (quoted fields allowed), plain or gzip; a header naming the
columns ``time``, ``sensor``, ``x``, ``y``, ``z`` and optionally ``w`` (in any order; other
columns, e.g. ``accuracy``, are ignored)::

    time,sensor,x,y,z,w
    0.00,accel,0.12,9.79,0.31,
    0.00,gyro,0.001,-0.002,0.0005,
    0.00,orientation,0.0948,-0.0483,-0.5352,0.8380
    0.02,magnet,-25.1,7.59,-31.5,
    0.02,accel,0.14,9.80,0.30,

=============== ======================================================================
``time``        seconds, **on the clock of the WiFi CSV's** ``time`` **column**
``sensor``      ``accel`` (m/s^2, gravity included), ``gyro`` (rad/s), ``magnet`` (uT),
                all in the phone frame; or ``orientation``: the unit quaternion from the
                phone frame to east-north-up, ``x, y, z`` its vector part and ``w`` its
                scalar part (Android's rotation vector order)
``x, y, z``     the three values (the vector part for ``orientation``)
``w``           ``orientation`` only: the scalar part; empty (or no ``w`` column) means
                ``w = sqrt(max(0, 1 - x^2 - y^2 - z^2))``, as Android does. Must be empty
                on the other sensors' rows.
=============== ======================================================================

Rows of the sensors may interleave in any way, but each sensor's times must not go backwards.
A quaternion whose norm is within 1e-2 of 1 is normalised. A non-number, a wrong field count
and an unknown sensor name are errors naming file, line and field; a sample no phone can
measure (a non-finite value, beyond 16 g or 35 rad/s, a quaternion that is not (nearly) unit)
is dropped with a warning, or the file refused when more than 10 % of a stream are such
(:mod:`._inertial`).

**Pairing.** The inertial file of ``walk.csv`` is ``walk.imu.csv`` (or ``walk.imu.csv.gz``) in
the same folder: the WiFi file's name without ``.gz`` and without its last suffix, plus
``.imu.csv``. Loading the WiFi CSV (:mod:`.generic_csv`) reads it automatically when it is there;
``inertial_path=`` names another file, ``inertial=False`` ignores it. An inertial CSV is not a
scan file: format detection does not take it for a WiFi CSV, and loading a folder skips it.
"""

from __future__ import annotations

from pathlib import Path

from ...errors import DataFormatError
from ..inertial import STREAMS, InertialStreams
from ._fields import Where
from ._inertial import StreamCollector, build_streams
from ._text import iter_lines
from ._wide import named_columns, split_csv_line

__all__ = ["SUFFIX", "is_inertial_header", "sniff", "companion_path", "read_streams"]

#: What replaces the last suffix of a WiFi file's name to name its inertial file.
SUFFIX = ".imu.csv"

_REQUIRED = ("time", "sensor", "x", "y", "z")


def is_inertial_header(header) -> bool:
    """True for a (lower-cased) header naming ``time`` and ``sensor`` (an inertial CSV)."""
    return "sensor" in header and "time" in header


def sniff(head_text: str) -> bool:
    """True when the first non-empty line is an inertial CSV header."""
    for line in head_text.split("\n"):
        if line.strip():
            fields = [f.strip().lower() for f in line.split(",")]
            return is_inertial_header(fields)
    return False


def companion_path(path) -> Path | None:
    """The inertial file that goes with the WiFi file ``path`` (``walk.csv`` ->
    ``walk.imu.csv`` or ``walk.imu.csv.gz``), None when there is none."""
    path = Path(path)
    name = path.name[:-3] if path.name.lower().endswith(".gz") else path.name
    stem = Path(name).stem
    found = [p for p in (path.with_name(stem + SUFFIX), path.with_name(stem + SUFFIX + ".gz"))
             if p.is_file() and p != path]
    if len(found) > 1:
        raise DataFormatError(f"two inertial files for one walk: {found[0].name} and "
                              f"{found[1].name}; keep one (or pass inertial_path=)", path=path)
    return found[0] if found else None


def _columns(path, header_line: int, header: list[str]) -> dict[str, int]:
    return named_columns(path, header_line, header, _REQUIRED, ("w",),
                         "an inertial CSV needs the columns time, sensor, x, y, z (and optionally "
                         "w)", sep=", ")


def read_streams(path) -> InertialStreams | None:
    """The inertial streams of the CSV at ``path`` (None when it has no sample)."""
    lines = iter_lines(path)
    header_line, header_text = next(lines, (None, ""))
    if header_line is None:
        raise DataFormatError("inertial CSV is empty (it needs a header: time,sensor,x,y,z,w)",
                              path=path)
    header = split_csv_line(header_text, Where(path, header_line))
    col = _columns(path, header_line, header)
    width = len(header)
    it, isens, ix, iy, iz = (col[n] for n in _REQUIRED)
    iw = col.get("w")
    streams = {name: StreamCollector(path, name, ("x", "y", "z")) for name in STREAMS}
    for number, line in lines:
        fields = (split_csv_line(line, Where(path, number)) if '"' in line
                  else [f.strip() for f in line.split(",")])
        if len(fields) != width:
            raise Where(path, number).error(
                f"expected {width} fields as in the header, found {len(fields)}")
        sensor = fields[isens].lower()
        stream = streams.get(sensor)
        if stream is None:
            raise Where(path, number).error(
                f"unknown sensor {fields[isens][:40]!r} (known: {', '.join(STREAMS)})", "sensor")
        values = [fields[ix], fields[iy], fields[iz]]
        if iw is not None and fields[iw]:
            if sensor != "orientation":
                raise Where(path, number).error(
                    f"w is for orientation rows only; leave it empty on {sensor} rows", "w")
            values.append(fields[iw])
        stream.add(fields[it], values, number)
    return build_streams(streams.values())
