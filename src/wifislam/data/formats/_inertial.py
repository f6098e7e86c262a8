"""Collecting inertial samples while a reader walks through a file, with errors naming the line.

A reader makes one :class:`StreamCollector` per stream (``accel``, ``gyro``, ``orientation``,
``magnet``), hands it the raw text fields of each sample line (:meth:`StreamCollector.add`) and
finally asks :func:`build_streams` for the :class:`~wifislam.data.inertial.InertialStreams`.
Parsing is plain Python (``float`` on each field, kept in typed arrays: 8 bytes a number, plus
the line number), one numpy view at the end: about 1 us per field, so the ~10^5 sample lines of
a phone walk take a fraction of a second. The checks, raised as
:class:`~wifislam.errors.DataFormatError` naming file, line and field:

* every value is a number (a non-number names its field);
* the line has the stream's field count (the reader checks it, it knows the layout);
* the stream's times never go backwards (equal times are allowed), are finite and plausible
  (:func:`~._fields.check_times`).

**Outliers.** A sample that no phone can measure is dropped and counted: a value that is not
finite, an acceleration component beyond :data:`ACCEL_LIMIT` (16 g, the largest accelerometer
range of phones), an angular rate component beyond :data:`GYRO_LIMIT` (35 rad/s = 2000 deg/s,
the largest gyroscope range), a magnetic field component beyond :data:`MAGNET_LIMIT` (10,000 uT;
phone magnetometers saturate near 4,900 uT, the Earth's field is 25-65 uT), or an orientation
that is not a unit quaternion. An orientation is ``w, x, y, z`` given, or ``x, y, z`` only, in
which case ``w = sqrt(max(0, 1 - x^2 - y^2 - z^2))`` (Android's convention for a rotation vector
without its 4th value, so ``w >= 0``); a norm within :data:`UNIT_TOLERANCE` of 1 is normalised,
further off (including a vector part longer than ``1 + UNIT_TOLERANCE``) is an outlier.
:func:`build_streams` warns once per file with the counts; when more than
:data:`MAX_OUTLIER_FRACTION` of a stream's samples are outliers the file is refused instead,
naming the first outlier's line and field (the values are then wrong columns or units, not
glitches).
"""

from __future__ import annotations

import math
import warnings
from array import array

import numpy as np

from ..inertial import STREAMS, InertialStreams, Stream
from ._fields import Where, check_times

__all__ = ["StreamCollector", "build_streams", "UNIT_TOLERANCE", "fit_clock", "ClockFit",
           "ACCEL_LIMIT", "GYRO_LIMIT", "MAGNET_LIMIT", "MAX_OUTLIER_FRACTION"]

#: How far from 1 the norm of a file's orientation quaternion may be before it is an outlier
#: (within it, the quaternion is normalised).
UNIT_TOLERANCE = 1e-2

#: The largest acceleration component accepted, m/s^2 (16 g).
ACCEL_LIMIT = 16 * 9.80665
#: The largest angular rate component accepted, rad/s (about 2000 deg/s).
GYRO_LIMIT = 35.0
#: The largest magnetic field component accepted, uT.
MAGNET_LIMIT = 1e4
#: A stream with more outliers than this fraction of its samples makes the file an error.
MAX_OUTLIER_FRACTION = 0.1

_LIMITS = {"accel": (ACCEL_LIMIT, "16 g"), "gyro": (GYRO_LIMIT, f"{GYRO_LIMIT:g} rad/s"),
           "magnet": (MAGNET_LIMIT, f"{MAGNET_LIMIT:g} uT")}


def _shown(text: str) -> str:
    return text if len(text) <= 40 else text[:37] + "..."


class Outliers:
    """The samples :meth:`StreamCollector.stream` dropped: how many of how many, and the first
    one's line, field and reason."""

    __slots__ = ("name", "count", "total", "line", "field", "reason")

    def __init__(self, name, count, total, line, field, reason):
        self.name, self.count, self.total = name, count, total
        self.line, self.field, self.reason = line, field, reason


class StreamCollector:
    """The samples of one stream of one file, in file order.

    ``add(time_text, value_texts, line)``; for ``orientation`` the value texts are ``x, y, z`` or
    ``x, y, z, w`` (note the order: ``w`` last, as Android and the IPIN logs write it) and the
    stream holds ``w, x, y, z``. After :meth:`stream`, ``outliers`` says what was dropped.
    """

    __slots__ = ("path", "name", "fields", "time_field", "times", "values", "lines", "_last",
                 "outliers")

    def __init__(self, path, name: str, fields: tuple[str, ...], time_field: str = "time"):
        if name not in STREAMS:
            raise ValueError(f"unknown stream {name!r}")
        self.path = path
        self.name = name
        if name == "orientation" and len(fields) == 3:
            fields = (*fields, "w")
        self.fields = tuple(fields)  #: names of the value fields, for errors
        self.time_field = time_field
        self.times = array("d")
        self.values = array("d")  # STREAMS[name] values per sample; orientation: x, y, z, w
        self.lines = array("q")
        self._last = -math.inf
        self.outliers: Outliers | None = None

    def __len__(self) -> int:
        return len(self.times)

    def error(self, line: int, message: str, field: str | None = None):
        return Where(self.path, line).error(message, field)

    def add(self, time_text: str, value_texts, line: int, divisor: float = 1.0) -> None:
        """One sample; the time is ``float(time_text) / divisor`` seconds (1000 for ms)."""
        try:
            t = float(time_text)
            values = [float(v) for v in value_texts]
        except ValueError:
            self._raise_not_a_number(time_text, value_texts, line)
        if divisor != 1.0:
            t = t / divisor
        if t < self._last:
            raise self.error(line, f"{self.name} time {time_text.strip()} goes backwards (the "
                             f"previous {self.name} sample, line {self.lines[-1]}, is later)",
                             self.time_field)
        self._last = t
        if self.name == "orientation" and len(values) == 3:
            values.append(math.nan)  # w: from the unit norm, in stream()
        if len(values) != STREAMS[self.name]:
            raise self.error(line, f"{self.name} needs {STREAMS[self.name]} values, got "
                             f"{len(values)}")
        self.times.append(t)
        self.values.extend(values)
        self.lines.append(line)

    def _raise_not_a_number(self, time_text, value_texts, line):
        for text, field in zip([time_text, *value_texts], (self.time_field, *self.fields)):
            try:
                float(text)
            except ValueError:
                raise self.error(line, f"not a number: {_shown(text)!r}", field) from None
        raise AssertionError("unreachable")  # pragma: no cover

    def stream(self, times: np.ndarray | None = None) -> Stream | None:
        """The samples as a :class:`Stream` (None when there are none), after the checks and
        without the outliers; ``times`` replaces the file's times (e.g. mapped onto another
        clock). Raises when more than :data:`MAX_OUTLIER_FRACTION` of the samples are outliers."""
        if not self.times:
            return None
        t = np.frombuffer(self.times, dtype=np.float64) if times is None else \
            np.asarray(times, dtype=np.float64)
        v = np.frombuffer(self.values, dtype=np.float64).reshape(t.size, -1)
        lines = np.frombuffer(self.lines, dtype=np.int64)
        check_times(self.path, t, lines, self.time_field)
        if self.name == "orientation":
            v, bad, why = self._quaternions(v)
        else:
            bad, why = self._out_of_range(v)
        self.outliers = None
        if bad.any():
            k = int(np.argmax(bad))
            field, reason = why(k)
            self.outliers = Outliers(self.name, int(bad.sum()), t.size, int(lines[k]), field,
                                     reason)
            if bad.sum() > MAX_OUTLIER_FRACTION * t.size:
                raise self.error(int(lines[k]), f"{reason} ({int(bad.sum())} of {t.size} "
                                 f"{self.name} samples are outliers, more than "
                                 f"{MAX_OUTLIER_FRACTION:.0%}: wrong columns or units?)", field)
            t, v = t[~bad], v[~bad]
        return Stream(t, v)

    def _out_of_range(self, v: np.ndarray):
        """(k,) outlier mask of accel / gyro / magnet values, and the reason of sample k."""
        limit, shown = _LIMITS[self.name]
        with np.errstate(invalid="ignore"):
            bad_v = ~(np.abs(v) <= limit)  # NaN, inf and beyond the limit

        def why(k):
            j = int(np.argmax(bad_v[k]))
            value = v[k, j]
            if not math.isfinite(value):
                return self.fields[j], f"{self.name} value must be finite, got {value}"
            return self.fields[j], (f"{self.name} value {value:g} is beyond what a phone "
                                    f"measures (|value| <= {shown})")
        return bad_v.any(axis=1), why

    def _quaternions(self, xyzw: np.ndarray):
        """(k, 4) ``x, y, z, w`` (w NaN = not given) -> unit ``w, x, y, z``, the outlier mask
        and the reason of sample k."""
        xyz = xyzw[:, :3]
        given = ~np.isnan(xyzw[:, 3])
        with np.errstate(invalid="ignore", over="ignore"):
            s = np.einsum("ij,ij->i", xyz, xyz)
            w = np.where(given, xyzw[:, 3], np.sqrt(np.maximum(0.0, 1.0 - s)))
            norm = np.sqrt(s + w * w)
            finite = np.isfinite(xyz).all(axis=1) & np.isfinite(w)
            off = ~finite | ~(np.abs(norm - 1.0) <= UNIT_TOLERANCE)

        def why(k):
            if not finite[k]:
                j = int(np.argmax(~np.isfinite(xyzw[k])))
                return self.fields[j], f"{self.name} value must be finite, got {xyzw[k, j]}"
            x, y, z = xyz[k]
            if given[k]:
                what = f"the quaternion (x, y, z, w) = ({x:g}, {y:g}, {z:g}, {w[k]:g}) has norm"
            else:
                what = f"the rotation vector (x, y, z) = ({x:g}, {y:g}, {z:g}) has norm"
            return (self.fields[3] if given[k] else self.fields[0],
                    f"{what} {norm[k]:.4g}; an orientation must be a unit quaternion (within "
                    f"{UNIT_TOLERANCE:g})")
        keep = ~off
        q = np.zeros_like(xyzw)
        q[keep, 0] = w[keep]
        q[keep, 1:] = xyz[keep]
        q[keep] /= norm[keep, None]
        return q, off, why


def build_streams(collectors, times: dict | None = None) -> InertialStreams | None:
    """The :class:`InertialStreams` of the collectors (by stream name), None when all are empty;
    ``times``: stream name -> times replacing the file's (see :meth:`StreamCollector.stream`).
    Warns once (one line) when outliers were dropped, with their count per stream."""
    times = times or {}
    collectors = list(collectors)
    streams = {c.name: c.stream(times.get(c.name)) for c in collectors}
    dropped = [c.outliers for c in collectors if c.outliers is not None]
    if dropped:
        path = collectors[0].path
        parts = "; ".join(f"{o.name} {o.count} of {o.total} (first: line {o.line}, {o.field}: "
                          f"{o.reason})" for o in dropped)
        warnings.warn(f"{path}: dropped {sum(o.count for o in dropped)} inertial sample(s) with "
                      f"values no phone measures: {parts}", stacklevel=3)
    if all(s is None for s in streams.values()):
        return None
    return InertialStreams(**streams)


# ---------------------------------------------------------------------------- two clocks
class ClockFit:
    """``app = slope * sensor + offset`` fitted to the samples of one sensor (see
    :func:`fit_clock`); ``residuals`` (app - fit, s) of all samples, ``kept`` those the fit used."""

    __slots__ = ("slope", "offset", "residuals", "kept")

    def __init__(self, slope, offset, residuals, kept):
        self.slope, self.offset, self.residuals, self.kept = slope, offset, residuals, kept

    def __call__(self, sensor) -> np.ndarray:
        return self.slope * np.asarray(sensor, dtype=np.float64) + self.offset

    @property
    def spread_s(self) -> float:
        """Robust standard deviation (1.4826 MAD) of the residuals, seconds."""
        r = self.residuals
        return float(1.4826 * np.median(np.abs(r - np.median(r)))) if r.size else float("nan")

    def __repr__(self) -> str:
        return (f"ClockFit(slope=1{self.slope - 1:+.2e}, offset={self.offset:.4f}, "
                f"spread={1e3 * self.spread_s:.2f} ms, kept={int(self.kept.sum())}/"
                f"{self.kept.size})")


#: Fewer samples, or a shorter span of sensor time (s), than this fits the offset only (slope 1).
CLOCK_MIN_SAMPLES = 20
CLOCK_MIN_SPAN_S = 5.0


def fit_clock(sensor: np.ndarray, app: np.ndarray, max_iter: int = 10) -> ClockFit:
    """Map a sensor's own clock onto the app clock: ``app ~ slope * sensor + offset``.

    The app stamps a sample when it reads it, so ``app`` = the true time + a delay that jitters
    by a few ms and sometimes jumps by tens of ms (batches); ``sensor`` is precise. A straight
    line is fitted by least squares, then refitted without the samples whose residual is more
    than 3 robust standard deviations (1.4826 x MAD, at least 0.1 ms) from the median, until
    the kept set no longer changes (at most ``max_iter`` rounds). The mapped times keep the
    sensor's sample intervals (times the slope, 1 within ~1e-5) and sit on the app clock within
    about a millisecond. With fewer than :data:`CLOCK_MIN_SAMPLES` samples or under
    :data:`CLOCK_MIN_SPAN_S` seconds of sensor time the slope is 1 and the offset the median of
    ``app - sensor``.
    """
    s = np.asarray(sensor, dtype=np.float64)
    a = np.asarray(app, dtype=np.float64)
    if s.size < CLOCK_MIN_SAMPLES or np.ptp(s) < CLOCK_MIN_SPAN_S:
        offset = float(np.median(a - s))
        return ClockFit(1.0, offset, a - s - offset, np.ones(s.size, dtype=bool))
    s0 = float(s.mean())
    x = s - s0
    keep = np.ones(s.size, dtype=bool)
    for _ in range(max_iter):
        slope, intercept = np.polyfit(x[keep], a[keep], 1)
        r = a - (slope * x + intercept)
        med = np.median(r[keep])
        scale = max(3.0 * 1.4826 * np.median(np.abs(r[keep] - med)), 1e-4)
        new = np.abs(r - med) <= scale
        if new.sum() < 2 or (new == keep).all():
            break
        keep = new
    return ClockFit(float(slope), float(intercept - slope * s0), r, keep)
