"""Indoor Location Competition 2.0 trajectory files (Microsoft / location-competition, 2020).

Tab-separated lines ``<unix_ms>\\t<TYPE>\\t<values...>``, with ``#`` header lines. These types
are read, all others (``_UNCALIBRATED`` duplicates, beacons, ...) are ignored:

``TYPE_WIFI  ssid  bssid  rssi  frequency_MHz  last_seen_unix_ms``
    One entry of a WiFi scan; all entries of a scan share the line timestamp. The SSID is often
    empty, so fields are taken by position, counted from the end of the line (an SSID holding a
    tab therefore still parses).
``TYPE_WAYPOINT  x  y``
    A surveyor-labelled position in metres in the floor frame.
``TYPE_ACCELEROMETER x y z [accuracy]``, ``TYPE_GYROSCOPE ...``, ``TYPE_MAGNETIC_FIELD ...``
    Inertial samples (m/s^2 with gravity, rad/s, uT; phone frame), ~50 Hz; the accuracy (an
    integer sensor status) is not read.
``TYPE_ROTATION_VECTOR x y z [...]``
    Android's rotation vector: the vector part of the unit quaternion from the phone frame to
    east-north-up (yaw about magnetic north). The stored orientation is ``w, x, y, z`` with
    ``w = sqrt(max(0, 1 - x^2 - y^2 - z^2))``, as Android's ``getQuaternionFromVector`` does
    without a 4th value. The values after ``z`` are read by count: one value is the integer
    accuracy the competition app writes (``x y z accuracy``: every line of the 2020 sample data),
    or ``w`` when it is not an integer (a phone writing ``values[3]``; an integer-valued ``w``
    can only be 0 or +-1, where both readings give the same rotation); two or three values are
    ``w accuracy`` or ``w heading_accuracy accuracy`` (Android's ``values[3]``, ``values[4]``
    and the status). A norm within 1e-2 of 1 is normalised, further off is an outlier.

Rules
-----
* Times are the file's own clock in seconds: ``unix_ms / 1000`` (``ScanTrace.times`` = unix
  seconds, not shifted to start at 0), for the scans and the inertial streams alike.
* Entries are grouped into scans by timestamp (line order does not matter; a warning says when
  the WiFi lines were not in time order). Columns are the BSSIDs sorted as strings.
* ``max_age_s``: Android reports cached results, so an entry whose last-seen time is more than
  ``max_age_s`` seconds before its scan time can be dropped. **A scan left with no entry is
  dropped.** ``None`` (default) keeps every entry.
* An AP listed twice in one scan keeps its strongest reading (one warning per file).
* Ground truth: waypoints are interpolated linearly in time to the scan times; scans before the
  first / after the last waypoint are held at the nearest waypoint. ``interpolated`` is True for
  every scan whose time is not exactly a waypoint time. Waypoints that share a time are averaged.
  A file without waypoints has no ground truth.
* RSSI: finite, negative and not below the physical floor (-120 dBm); anything else is an error.
* Inertial (``inertial=True``, the default): the four streams become the trace's
  ``inertial=(InertialStreams,)``; a file without inertial lines (e.g. ``wifi_waypoint_only``)
  gives ``inertial=()``. ``inertial=False`` skips those lines (faster). A non-number, a wrong
  field count or a time earlier than the stream's previous sample is an error naming file,
  line and field; a sample no phone can measure (a non-finite value, beyond 16 g or 35 rad/s,
  a rotation vector that is not (nearly) unit) is dropped with a warning, or the file refused
  when more than 10 % of a stream are such (:mod:`._inertial`).
* Floor: a file is one floor, named in its header (``#\t...\tFloorName:F4``): every scan gets
  ``trace.floor`` = that floor's number, ``Fk`` (or ``kF``) = ``k`` and ``Bk`` (or ``kB``) =
  ``-k`` (F1 the ground floor, B1 the one below); a file without a ``FloorName``, or with a name
  of another form, gives ``floor=None``.
* No splits: the competition defines no train/test split within a trajectory.

:func:`read_floor` reads every trajectory file of a folder (one trace per file).
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np

from ...errors import DataFormatError
from ._assemble import ScanCollector, build_trace
from ._fields import Where, check_times, parse_coord, parse_rssi, parse_time
from ._inertial import StreamCollector, build_streams
from ._text import display_name, iter_lines, read_head

__all__ = ["NAME", "sniff", "read", "read_floor", "floor_number"]

NAME = "ilc2"
DESCRIPTION = "Indoor Location Competition 2.0 trajectory: '<unix_ms>\\tTYPE_...\\t...' lines"

_DATA_LINE = re.compile(r"^\d+\tTYPE_[A-Z0-9_]+(\t|$)", re.MULTILINE)
_FLOOR_NAME = re.compile(r"^(?:([FB])(\d+)|(\d+)([FB]))$", re.IGNORECASE)
_WIFI_FIELDS = ("ssid", "bssid", "rssi", "frequency", "last_seen")

#: line type -> inertial stream
INERTIAL_TYPES = {
    "TYPE_ACCELEROMETER": "accel",
    "TYPE_GYROSCOPE": "gyro",
    "TYPE_ROTATION_VECTOR": "orientation",
    "TYPE_MAGNETIC_FIELD": "magnet",
}


def sniff(head_text: str) -> bool:
    """True when the head holds a ``<unix_ms>\\tTYPE_...`` line or starts with ``#\\tstartTime``."""
    return head_text.startswith("#\tstartTime") or _DATA_LINE.search(head_text) is not None


def read(path, max_age_s: float | None = None, inertial: bool = True):
    """Read one ILC trajectory file into a :class:`~wifislam.data.trace.ScanTrace`.

    Parameters
    ----------
    max_age_s : float, optional
        Drop WiFi entries last seen more than this many seconds before their scan (scans left
        empty are dropped). None keeps all entries.
    inertial : bool
        Read the accelerometer, gyroscope, rotation vector and magnetometer lines into
        ``trace.inertial`` (default); False skips them.
    """
    max_age_ms = None if max_age_s is None else float(max_age_s) * 1000.0
    collector = ScanCollector(path)
    waypoints: dict[float, list[tuple[float, float]]] = {}
    waypoint_lines: dict[float, int] = {}
    streams = {kind: StreamCollector(path, name, ("x", "y", "z"), time_field="unix_ms")
               for kind, name in INERTIAL_TYPES.items()} if inertial else {}
    floor = None
    for number, line in iter_lines(path):
        if line.startswith("#"):
            if floor is None and "FloorName:" in line:
                floor = floor_number(line.split("FloorName:", 1)[1].split("\t", 1)[0])
            continue
        fields = line.split("\t")
        if len(fields) < 2 or not fields[1].startswith("TYPE_"):
            raise Where(path, number).error(
                "malformed line: expected '<unix_ms>\\t<TYPE_...>\\t<values>'")
        kind = fields[1]
        stream = streams.get(kind)
        if stream is not None:
            if kind == "TYPE_ROTATION_VECTOR":
                stream.add(fields[0], _rotation_values(fields, path, number), number, 1000.0)
            elif len(fields) in (5, 6):
                stream.add(fields[0], fields[2:5], number, 1000.0)
            else:
                raise Where(path, number).error(
                    f"a {kind} line has 6 fields (time, type, x, y, z, accuracy; or 5 "
                    f"without the accuracy), found {len(fields)}")
        elif kind == "TYPE_WIFI":
            where = Where(path, number)
            if len(fields) < 7:
                raise where.error(f"a TYPE_WIFI line has 7 fields (time, type, "
                                  f"{', '.join(_WIFI_FIELDS)}), found {len(fields)}")
            t_ms = parse_time(fields[0], where, "unix_ms")
            bssid = fields[-4].strip()
            if not bssid:
                raise where.error("empty BSSID", field="bssid")
            rssi = parse_rssi(fields[-3], where)
            last_seen = parse_time(fields[-1], where, "last_seen")
            if max_age_ms is not None and t_ms - last_seen > max_age_ms:
                continue
            collector.add(t_ms, bssid, rssi, number)
        elif kind == "TYPE_WAYPOINT":
            where = Where(path, number)
            if len(fields) != 4:
                raise where.error(f"a TYPE_WAYPOINT line has 4 fields (time, type, x, y), "
                                  f"found {len(fields)}")
            t_ms = parse_time(fields[0], where, "unix_ms")
            xy = (parse_coord(fields[2], where, "x"), parse_coord(fields[3], where, "y"))
            waypoints.setdefault(t_ms, []).append(xy)
            waypoint_lines.setdefault(t_ms, number)
    table = collector.finish(with_positions=False)
    positions = interpolated = None
    if waypoints:
        check_times(path, np.array(list(waypoint_lines)) / 1000.0,
                    np.array(list(waypoint_lines.values())), "unix_ms")
        positions, interpolated = _interpolate(table.times, waypoints)
    return build_trace(path, NAME, display_name(path), table.rssi, table.times / 1000.0,
                       table.ap_ids, positions=positions, interpolated=interpolated,
                       inertial=build_streams(streams.values()) if streams else None,
                       lines=table.lines, time_field="unix_ms",
                       floor=None if floor is None else np.full(len(table.times), float(floor)))


def floor_number(name: str) -> int | None:
    """The number of an ILC floor name: ``"F4"`` or ``"4F"`` -> 4, ``"B1"`` or ``"1B"`` -> -1;
    None for a name of another form."""
    m = _FLOOR_NAME.match(name.strip())
    if m is None:
        return None
    letter, digits = (m.group(1), m.group(2)) if m.group(1) else (m.group(4), m.group(3))
    return int(digits) * (-1 if letter.upper() == "B" else 1)


def _rotation_values(fields: list[str], path, number: int) -> list[str]:
    """The ``x, y, z[, w]`` texts of a ``TYPE_ROTATION_VECTOR`` line (see the module docstring)."""
    n = len(fields) - 2
    if n == 3 or n == 5 or n == 6:
        return fields[2:5] if n == 3 else fields[2:6]
    if n == 4:
        try:
            fourth = float(fields[5])
        except ValueError:
            raise Where(path, number).error(f"not a number: {fields[5][:40]!r}",
                                            "accuracy") from None
        return fields[2:5] if fourth.is_integer() else fields[2:6]
    raise Where(path, number).error(
        f"a TYPE_ROTATION_VECTOR line has 6 fields (time, type, x, y, z, accuracy; or 7-8 with "
        f"w and Android's heading accuracy after z), found {len(fields)}")


def _interpolate(scan_ms: np.ndarray, waypoints: dict[float, list[tuple[float, float]]]):
    """Positions at ``scan_ms`` from the waypoints (linear in time, held beyond the ends)."""
    wp_ms = np.array(sorted(waypoints), dtype=np.float64)
    wp_xy = np.array([np.mean(waypoints[t], axis=0) for t in wp_ms]).reshape(-1, 2)
    positions = np.column_stack([np.interp(scan_ms, wp_ms, wp_xy[:, k]) for k in (0, 1)])
    interpolated = ~np.isin(scan_ms, wp_ms)
    return positions, interpolated


def read_floor(folder, skip_invalid: bool = False, **options) -> list:
    """Read every ILC trajectory file of ``folder`` (sorted by name), one trace per file.

    Files whose content is not in the ILC format (e.g. ``floor_info.json``) are skipped. With
    ``skip_invalid``, a trajectory that cannot be made into a trace (e.g. fewer than 3 scans left
    after ``max_age_s``) is skipped with a warning instead of raising. ``options`` go to
    :func:`read`.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataFormatError("not a folder", path=folder)
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    traces = []
    for path in files:
        if not sniff(read_head(path)):
            continue
        try:
            traces.append(read(path, **options))
        except DataFormatError as exc:
            if not skip_invalid:
                raise
            warnings.warn(f"skipped {exc}", stacklevel=2)
    if not traces:
        raise DataFormatError("no readable ILC trajectory file in this folder", path=folder)
    return traces
