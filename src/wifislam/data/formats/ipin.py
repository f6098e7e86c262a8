"""GetSensorData logfiles (LOPSI, CAR-CSIC), as in the IPIN competitions' smartphone tracks.

Semicolon-separated lines ``TYPE;AppTimestamp;...``, with ``%`` header lines that document every
type. Two clocks: ``AppTimestamp`` (seconds since the app started, set when the app reads a
sample: common to all sensors, with a few ms of jitter) and ``SensorTimestamp`` (the sensor's own
clock: its differences are the accurate sampling intervals). These types are read, all others
(``MAGN`` excepted, see below: ``PRES``, ``LIGH``, ``GNSS``, ``SOUN``, ``BLUE``, ``BLE4``, ...)
are ignored:

``WIFI;AppTs;SensorTs;ssid;bssid;frequency_MHz;rss_dBm``
    One access point of one scan. Fields are counted from the end (an SSID holding ``;`` still
    parses).
``POSI;AppTs;counter;latitude;longitude;floor;building``
    Ground truth at a landmark (WGS-84 degrees; floor and building numbers).
``ACCE;AppTs;SensorTs;x;y;z;accuracy``, ``GYRO;...``, ``MAGN;...``
    Accelerometer (m/s^2, gravity included), gyroscope (rad/s), magnetometer (uT), phone frame.
``AHRS;AppTs;SensorTs;pitch_deg;roll_deg;yaw_deg;q2;q3;q4;accuracy``
    The phone's orientation: ``q2, q3, q4`` are the ``x, y, z`` of Android's rotation vector
    (the unit quaternion from the phone frame to east-north-up, yaw about magnetic north), so
    the stored orientation is ``w, x, y, z = sqrt(max(0, 1 - q2^2 - q3^2 - q4^2)), q2, q3, q4``.
    (The angle columns are not read; in the IPIN 2023 logs ``yaw`` is minus Android's azimuth
    of that quaternion, ``pitch`` minus Android's pitch and ``roll`` Android's roll.)

Rules
-----
* **Scans.** The WiFi lines are taken in ``AppTimestamp`` order (sorted, with a warning, when the
  file is not in order) and a new scan starts wherever the ``AppTimestamp`` grows by more than
  ``scan_gap_s`` (default 0.5 s) from the previous WiFi line. In the IPIN 2023 logs every line
  of a scan has the same ``AppTimestamp`` (its ``SensorTimestamp`` differs by up to 2 ms and is
  not in order within the scan), and scans are 1.8-4 s apart, so the rule finds exactly the
  scans; it also holds when an app stamps the lines of a scan a few ms apart. A scan's time is
  the ``AppTimestamp`` of its first line, in seconds (the file's own clock, not shifted). An AP
  listed twice in one scan keeps its strongest reading (one warning per file).
* **Ground truth.** Landmarks are projected to metres, ``x`` east and ``y`` north of ``origin``,
  by the equirectangular projection with the WGS-84 radii of curvature at the origin's latitude
  (``x = N cos(lat0) (lon - lon0)``, ``y = M (lat - lat0)``; within 1e-4 of the true distances
  over a few km). The default origin is the file's first landmark **rounded to 0.01 degree**
  (e.g. 49.46 N, 11.11 E for the IPIN 2023 museum), which is the same for every log of one site,
  so that all routes and repetitions share one frame, while the coordinates stay within about a
  kilometre (~100-200 m for the IPIN 2023 building). (Rounding to 0.001 degree would not do: the
  2023 routes' first landmarks round to two different longitudes.) A site that straddles a
  rounding boundary (x.xx5 degrees) would get two origins: give ``origin=(lat, lon)``
  explicitly (the same for every file) to be sure; ``origin="first"`` is the first landmark
  itself. :func:`default_origin` and :func:`project` do the same outside the reader.
  Positions at the scan times are interpolated linearly in time between consecutive landmarks
  (between two landmarks the walker went straight at a steady pace; a walker standing at a
  landmark is two landmarks at one place); ``interpolated`` is True there and False at a
  landmark's exact time. Scans before the first or after the last landmark, and between two
  landmarks on different floors, get NaN positions. Landmarks that share a time are averaged.
* **Floors.** ``trace.floor`` is each scan's floor number: the floor of the landmark at its
  time or of the two same-floor landmarks it lies between; before the first landmark the first
  landmark's floor, after the last the last's (the walk starts and ends there); ``NaN``
  between two landmarks on different floors (the stairs). A file without landmarks gives
  ``floor=None``. :func:`read_landmarks` gives the floor of each landmark. When one file's
  landmarks are on several floors, a warning says so
  and ``floor=F`` keeps only the scans between (and at) consecutive landmarks of floor ``F``
  (and the inertial samples from its first to its last kept scan). ``trim=True`` keeps only the
  scans with a position (between the first and the last landmark), likewise: for tools that
  need ground truth at every scan.
* **Inertial** (``inertial=True``, the default): ``ACCE``, ``GYRO``, ``MAGN`` and ``AHRS`` become
  ``accel``, ``gyro``, ``magnet`` and ``orientation`` of ``trace.inertial=(InertialStreams,)``.
  Each sensor's ``SensorTimestamp`` is mapped onto the app clock by a robust straight-line fit
  of ``AppTimestamp`` on it (:func:`~._inertial.fit_clock`: least squares, refitted without the
  samples more than 3 robust standard deviations off), so the samples keep the sensor's exact
  intervals and sit on the scans' clock (in the 28 IPIN 2023 logs: slope within 2e-5 of 1, the
  fit straight to 1 ms over the whole walk, residuals with a robust spread of 2-4 ms, p99 12-47
  ms and a few app stalls of up to 0.33 s, all from the app's read delays). A non-number, a
  wrong field count or a ``SensorTimestamp`` earlier than the sensor's previous one is an
  error naming file, line and field; a sample no phone can measure (a non-finite value, beyond
  16 g or 35 rad/s, an orientation that is not (nearly) unit) is dropped with a warning, or the
  file refused when more than 10 % of a stream are such (:mod:`._inertial`).
  ``inertial=False`` skips these lines (faster).
* RSSI: finite, negative and not below the physical floor (-120 dBm). No splits.
"""

from __future__ import annotations

import math
import re
import warnings
from typing import NamedTuple

import numpy as np

from ...errors import DataFormatError
from ._assemble import ScanCollector, build_trace
from ._fields import Where, check_times, parse_rssi, parse_time
from ._inertial import StreamCollector, build_streams, fit_clock
from ._text import display_name, iter_lines

__all__ = ["NAME", "sniff", "read", "read_landmarks", "Landmarks", "default_origin", "project",
           "ORIGIN_ROUNDING_DEG"]

NAME = "ipin"
DESCRIPTION = "GetSensorData logfile (IPIN smartphone tracks): 'WIFI;AppTs;SensorTs;...' lines"

#: The default origin is the first landmark rounded to this many degrees.
ORIGIN_ROUNDING_DEG = 0.01

_TYPES = ("WIFI", "POSI", "ACCE", "GYRO", "MAGN", "AHRS", "PRES", "LIGH", "PROX", "HUMI", "TEMP",
          "GNSS", "BLUE", "BLE4", "SOUN", "RFID", "IMUX", "IMUL", "IMUI")
_DATA_LINE = re.compile(r"^(?:%s);-?\d+(?:\.\d*)?;" % "|".join(_TYPES), re.MULTILINE)
_HEADER = "% LogFile created by the 'GetSensorData' App"

#: line type -> (stream, names of its value fields, field count of the line)
_INERTIAL = {
    "ACCE": ("accel", ("acc_x", "acc_y", "acc_z"), 7),
    "GYRO": ("gyro", ("gyr_x", "gyr_y", "gyr_z"), 7),
    "MAGN": ("magnet", ("mag_x", "mag_y", "mag_z"), 7),
    "AHRS": ("orientation", ("q2", "q3", "q4"), 10),
}
_LAYOUT = {
    "ACCE": "ACCE;AppTimestamp;SensorTimestamp;x;y;z;accuracy",
    "GYRO": "GYRO;AppTimestamp;SensorTimestamp;x;y;z;accuracy",
    "MAGN": "MAGN;AppTimestamp;SensorTimestamp;x;y;z;accuracy",
    "AHRS": "AHRS;AppTimestamp;SensorTimestamp;pitch;roll;yaw;q2;q3;q4;accuracy",
}

#: The floor of a scan outside the landmarks, or between landmarks of two floors (no floor).
_NO_FLOOR = -10**9

# WGS-84
_A = 6378137.0
_E2 = 6.69437999014e-3


def sniff(head_text: str) -> bool:
    """True for the GetSensorData header line or a ``TYPE;number;`` data line (``WIFI;0.66;``)."""
    return _HEADER in head_text[:4096] or _DATA_LINE.search(head_text) is not None


# ---------------------------------------------------------------------------- projection
def default_origin(lat: float, lon: float) -> tuple[float, float]:
    """The default origin for a file whose first landmark is at ``lat, lon``: both rounded to
    :data:`ORIGIN_ROUNDING_DEG` (the same for every file of one site)."""
    step = ORIGIN_ROUNDING_DEG
    return (round(round(lat / step) * step, 6), round(round(lon / step) * step, 6))


def project(lat, lon, origin: tuple[float, float]) -> np.ndarray:
    """(k, 2) metres east and north of ``origin = (lat0, lon0)`` (equirectangular projection with
    the WGS-84 meridional and prime-vertical radii of curvature at ``lat0``)."""
    lat0, lon0 = (float(v) for v in origin)
    phi = math.radians(lat0)
    w = 1.0 - _E2 * math.sin(phi) ** 2
    m = _A * (1.0 - _E2) / w ** 1.5  # meridional radius
    n = _A / math.sqrt(w)  # prime vertical radius
    lat = np.asarray(lat, dtype=np.float64)
    lon = np.asarray(lon, dtype=np.float64)
    dlon = (lon - lon0 + 180.0) % 360.0 - 180.0
    return np.column_stack([n * math.cos(phi) * np.radians(dlon), m * np.radians(lat - lat0)])


def _resolve_origin(origin, landmarks: "Landmarks", path) -> tuple[float, float] | None:
    if landmarks.times.size == 0:
        return None
    if origin is None:
        return default_origin(landmarks.lat[0], landmarks.lon[0])
    if isinstance(origin, str):
        if origin == "first":
            return (float(landmarks.lat[0]), float(landmarks.lon[0]))
        raise DataFormatError(f"origin must be (lat, lon), 'first' or None, got {origin!r}",
                              path=path)
    try:
        lat0, lon0 = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise DataFormatError(f"origin must be (lat, lon) in degrees, got {origin!r}",
                              path=path) from None
    if not (-90 <= lat0 <= 90 and -180 <= lon0 <= 360):
        raise DataFormatError(f"origin {origin!r} is not a latitude, longitude in degrees",
                              path=path)
    return (lat0, lon0)


# ---------------------------------------------------------------------------- landmarks
class Landmarks(NamedTuple):
    """The ``POSI`` lines of a file, in time order: app time (s), counter, WGS-84 degrees, floor
    and building numbers, and the line each came from."""

    times: np.ndarray
    counter: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    floor: np.ndarray
    building: np.ndarray
    lines: np.ndarray


def _integer(text: str, where: Where, field: str) -> int:
    value = parse_time(text, where, field)
    if not value.is_integer():
        raise where.error(f"{field} must be a whole number, got {text.strip()!r}", field)
    return int(value)


def _posi(fields: list[str], where: Where) -> tuple:
    if len(fields) != 7:
        raise where.error(f"a POSI line has 7 fields (POSI;AppTimestamp;counter;latitude;"
                          f"longitude;floor;building), found {len(fields)}")
    t = parse_time(fields[1], where, "AppTimestamp")
    lat = parse_time(fields[3], where, "latitude")
    lon = parse_time(fields[4], where, "longitude")
    if not -90 <= lat <= 90:
        raise where.error(f"latitude must be within -90..90 degrees, got {lat:g}", "latitude")
    if not -180 <= lon <= 360:
        raise where.error(f"longitude must be within -180..360 degrees, got {lon:g}", "longitude")
    return (t, _integer(fields[2], where, "counter"), lat, lon,
            _integer(fields[5], where, "floor"), _integer(fields[6], where, "building"),
            where.line)


def _landmarks(rows: list[tuple]) -> Landmarks:
    rows = sorted(rows, key=lambda r: r[0])
    cols = list(zip(*rows)) if rows else [()] * 7
    f, i = np.float64, np.int64
    return Landmarks(*(np.array(c, dtype=d) for c, d in zip(cols, (f, i, f, f, i, i, i))))


def read_landmarks(path) -> Landmarks:
    """The ground-truth landmarks (``POSI`` lines) of a logfile, sorted by time."""
    rows = []
    for number, line in iter_lines(path):
        if line.startswith("POSI;"):
            rows.append(_posi(_fields_of(line), Where(path, number)))
    return _landmarks(rows)


def _fields_of(line: str) -> list[str]:
    fields = line.split(";")
    if len(fields) > 1 and not fields[-1].strip():
        fields.pop()  # a trailing ';' (the header documents some lines that way)
    return fields


# ---------------------------------------------------------------------------- reading
def read(path, origin=None, scan_gap_s: float = 0.5, floor: int | None = None,
         trim: bool = False, inertial: bool = True):
    """Read one GetSensorData logfile into a :class:`~wifislam.data.trace.ScanTrace`.

    Parameters
    ----------
    origin : (lat, lon), "first" or None
        The origin of the metre frame of the ground truth (see the module docstring). None: the
        first landmark rounded to 0.01 degree, the same for all logs of one site; pass the same
        ``(lat, lon)`` to every file to be sure that they share one frame.
    scan_gap_s : float
        WiFi lines more than this many seconds (``AppTimestamp``) after the previous WiFi line
        start a new scan.
    floor : int, optional
        Keep only the scans between consecutive landmarks of this floor (for a file whose walk
        changes floors).
    trim : bool
        Keep only the scans that have a ground-truth position (between the first and the last
        landmark, on one floor), and the inertial samples from the first to the last of them;
        the default keeps every scan, with NaN positions outside the landmarks.
    inertial : bool
        Read ``ACCE``, ``GYRO``, ``MAGN`` and ``AHRS`` into ``trace.inertial`` (default); False
        skips them.
    """
    if not scan_gap_s > 0:
        raise DataFormatError(f"scan_gap_s must be positive, got {scan_gap_s!r}", path=path)
    wifi, posi, streams, app = _parse_lines(path, inertial)
    table = _scans(path, wifi, scan_gap_s)
    times = table.times
    check_times(path, times, table.lines, "AppTimestamp")
    landmarks = _landmarks(posi)
    check_times(path, landmarks.times, landmarks.lines, "AppTimestamp")
    truth = _ground_truth(path, times, landmarks, origin, floor, trim)
    if truth.keep is not None:
        times, truth = _keep_scans(path, table, times, truth, floor, landmarks)
    streams_out = _inertial_streams(path, streams, app) if streams else None
    if truth.keep is not None and streams_out is not None:
        streams_out = streams_out.between(times[0], times[-1])
    return build_trace(path, NAME, display_name(path), table.rssi, times, table.ap_ids,
                       positions=truth.positions, interpolated=truth.interpolated,
                       inertial=streams_out, floor=truth.floor)


def _parse_lines(path, inertial: bool):
    """One pass over the file: ``(wifi, posi, streams, app)``.

    ``wifi``: one ``(AppTimestamp s, line number, bssid, rss text)`` per WIFI line, in file order;
    ``posi``: one :func:`_posi` row per POSI line; with ``inertial``, ``streams`` holds one
    :class:`StreamCollector` per type of :data:`_INERTIAL` (samples on the sensor clock) and
    ``app`` the ``AppTimestamp`` texts of its samples, else both are ``{}``. A line that is not
    ``TYPE;...``, or a WIFI or inertial line of the wrong field count, is an error naming its line.
    """
    app: dict[str, list[str]] = {}
    streams: dict[str, StreamCollector] = {}
    if inertial:
        for kind, (name, names, _) in _INERTIAL.items():
            streams[kind] = StreamCollector(path, name, names, time_field="SensorTimestamp")
            app[kind] = []
    wifi: list[tuple[float, int, str, str]] = []  # app time, line, bssid, rss text
    posi: list[tuple] = []
    for number, line in iter_lines(path):
        if line[0] == "%":
            continue
        if line[4:5] != ";":
            raise Where(path, number).error(
                "malformed line: expected 'TYPE;AppTimestamp;...' (a GetSensorData logfile)")
        kind = line[:4]
        stream = streams.get(kind)
        if stream is not None:
            _add_sample(stream, app[kind], kind, _fields_of(line), path, number)
        elif kind == "WIFI":
            wifi.append(_wifi(_fields_of(line), Where(path, number)))
        elif kind == "POSI":
            posi.append(_posi(_fields_of(line), Where(path, number)))
    return wifi, posi, streams, app


def _add_sample(stream: StreamCollector, app: list[str], kind: str, fields: list[str], path,
                number: int) -> None:
    """Add one ACCE/GYRO/MAGN/AHRS line's ``fields`` to its ``stream`` (the SensorTimestamp and
    the three values: x, y, z or the AHRS q2, q3, q4) and its AppTimestamp text to ``app``."""
    if len(fields) != _INERTIAL[kind][2]:
        article = "an" if kind[0] in "AEIOU" else "a"
        raise Where(path, number).error(
            f"{article} {kind} line has {_INERTIAL[kind][2]} fields ({_LAYOUT[kind]}), "
            f"found {len(fields)}")
    stream.add(fields[2], fields[3:6] if kind != "AHRS" else fields[6:9], number)
    app.append(fields[1])


def _wifi(fields: list[str], where: Where) -> tuple[float, int, str, str]:
    """A WIFI line's ``(AppTimestamp s, line number, bssid, rss text)``; the BSSID and the RSS
    are counted from the end of the line (an SSID may hold ``;``)."""
    if len(fields) < 7:
        raise where.error("a WIFI line has 7 fields (WIFI;AppTimestamp;SensorTimestamp;"
                          f"ssid;bssid;frequency;rss), found {len(fields)}")
    bssid = fields[-3].strip()
    if not bssid:
        raise where.error("empty BSSID", field="bssid")
    return (parse_time(fields[1], where, "AppTimestamp"), where.line, bssid, fields[-1])


class _Truth(NamedTuple):
    """The ground truth at the scans: ``positions`` (n, 2) metres, ``interpolated`` (n,) bool and
    ``floor`` (n,) float64 (all None without landmarks), and ``keep``: the (n,) bool mask of the
    scans that ``floor=`` / ``trim=True`` keep, or None to keep them all."""

    positions: np.ndarray | None
    interpolated: np.ndarray | None
    floor: np.ndarray | None
    keep: np.ndarray | None


def _ground_truth(path, times: np.ndarray, landmarks: Landmarks, origin, floor: int | None,
                  trim: bool) -> _Truth:
    """The positions, flags and floors at the scan ``times`` (n,) from the ``landmarks`` (module
    docstring: Ground truth, Floors) and the scans that ``floor`` and ``trim`` keep; warns when
    the landmarks are on several floors."""
    if not landmarks.times.size:
        if floor is not None or trim:
            raise DataFormatError(f"{'floor=' if floor is not None else 'trim=True'} needs "
                                  "landmarks (POSI lines), and this file has none", path=path)
        return _Truth(None, None, None, None)
    xy = project(landmarks.lat, landmarks.lon, _resolve_origin(origin, landmarks, path))
    positions, interpolated, floor_of = _interpolate(times, landmarks, xy)
    scan_floor = np.where(floor_of == _NO_FLOOR, np.nan, floor_of.astype(np.float64))
    scan_floor[times < landmarks.times[0]] = landmarks.floor[0]
    scan_floor[times > landmarks.times[-1]] = landmarks.floor[-1]
    floors = sorted(set(landmarks.floor.tolist()))
    if len(floors) > 1:
        warnings.warn(f"{path}: the landmarks are on {len(floors)} floors "
                      f"({', '.join(map(str, floors))}); positions between landmarks of two "
                      "floors are NaN; floor=F keeps the scans of one floor", stacklevel=4)
    keep = None
    if floor is not None:
        keep = floor_of == int(floor)
    if trim:
        known = np.isfinite(positions).all(axis=1)
        keep = known if keep is None else keep & known
    return _Truth(positions, interpolated, scan_floor, keep)


def _keep_scans(path, table, times: np.ndarray, truth: _Truth, floor: int | None,
                landmarks: Landmarks) -> tuple[np.ndarray, _Truth]:
    """The scans of ``truth.keep`` only: ``table``'s readings (in place, dropping the APs no kept
    scan heard), and the kept ``times`` and ``truth``; an error when no scan is kept."""
    keep = truth.keep
    if not keep.any():
        what = (f"between landmarks of floor {floor}" if floor is not None
                else "with a position")
        floors = ", ".join(map(str, sorted(set(landmarks.floor.tolist()))))
        raise DataFormatError(f"no scan {what} (floors: {floors})", path=path)
    table.rssi = table.rssi[keep]
    heard = ~np.isnan(table.rssi).all(axis=0)
    table.rssi = table.rssi[:, heard]
    table.ap_ids = [a for a, h in zip(table.ap_ids, heard) if h]
    return times[keep], truth._replace(positions=truth.positions[keep],
                                       interpolated=truth.interpolated[keep],
                                       floor=truth.floor[keep])


def _scans(path, wifi: list[tuple], gap: float):
    """Group the WiFi lines into scans (see the module docstring)."""
    collector = ScanCollector(path)
    if any(wifi[k][0] < wifi[k - 1][0] for k in range(1, len(wifi))):
        warnings.warn(f"{path}: WIFI lines are not in AppTimestamp order; they were sorted",
                      stacklevel=4)
        wifi = sorted(wifi, key=lambda r: r[0])
    scan_time = prev = -math.inf
    for t, number, bssid, rss in wifi:
        if t - prev > gap:
            scan_time = t
        prev = t
        collector.add(scan_time, bssid, parse_rssi(rss, Where(path, number), "rss"), number)
    return collector.finish(with_positions=False)


def _interpolate(times: np.ndarray, lm: Landmarks, xy: np.ndarray):
    """Positions at ``times`` (linear in time between landmarks, NaN outside them and between
    landmarks of different floors), the interpolated flags and the floor of each scan
    (:data:`_NO_FLOOR` where it is unknown)."""
    t_u, inverse = np.unique(lm.times, return_inverse=True)
    k = t_u.size
    pts = np.zeros((k, 2))
    np.add.at(pts, inverse, xy)
    pts /= np.bincount(inverse, minlength=k)[:, None]
    fl = np.full(k, _NO_FLOOR, dtype=np.int64)
    fl[inverse] = lm.floor  # (landmarks sharing a time share a floor, or the segment is unknown)
    positions = np.full((times.size, 2), np.nan)
    interpolated = np.zeros(times.size, dtype=bool)
    floor_of = np.full(times.size, _NO_FLOOR, dtype=np.int64)
    seg = np.searchsorted(t_u, times, side="right") - 1  # landmark at or before each scan
    exact = (seg >= 0) & (t_u[np.clip(seg, 0, k - 1)] == times)
    positions[exact] = pts[seg[exact]]
    floor_of[exact] = fl[seg[exact]]
    inside = (seg >= 0) & (seg < k - 1) & ~exact
    j = seg[inside]
    same = fl[j] == fl[j + 1]
    idx = np.flatnonzero(inside)[same]
    j = j[same]
    u = (times[idx] - t_u[j]) / (t_u[j + 1] - t_u[j])
    positions[idx] = pts[j] + u[:, None] * (pts[j + 1] - pts[j])
    interpolated[idx] = True
    floor_of[idx] = fl[j]
    return positions, interpolated, floor_of


def _inertial_streams(path, streams: dict[str, StreamCollector], app: dict[str, list[str]]):
    """Map each sensor's clock onto the app clock and build the streams."""
    mapped = {}
    for kind, c in streams.items():
        if not len(c):
            continue
        try:
            a = np.array(app[kind], dtype=np.float64)
        except ValueError:
            for text, number in zip(app[kind], c.lines):
                parse_time(text, Where(path, number), "AppTimestamp")
            raise  # pragma: no cover
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.argmax(bad))
            raise Where(path, c.lines[k]).error(f"AppTimestamp must be finite, got {a[k]}",
                                                "AppTimestamp")
        sensor = np.array(c.times, dtype=np.float64)
        if not np.isfinite(sensor).all():
            c.stream()  # raises, naming the line
        fit = fit_clock(sensor, a)
        if abs(fit.slope - 1.0) > 0.01:
            raise DataFormatError(
                f"the {kind} SensorTimestamp runs at {fit.slope:.4g} times the rate of the "
                "AppTimestamp (both should be seconds); pass inertial=False to read the WiFi only",
                path=path)
        mapped[c.name] = fit(sensor)
    return build_streams(streams.values(), mapped)
