"""Collecting inertial samples while a reader walks through a file, with errors naming the line.

A reader makes one :class:`StreamCollector` per stream (``accel``, ``gyro``, ``orientation``,
``magnet``), hands it the raw text fields of each sample line (:meth:`StreamCollector.add`) and
finally asks :func:`build_streams` for the :class:`~wifislam.data.inertial.InertialStreams`.
Parsing is plain Python (``float`` on each field into preallocated-by-append lists, one
``np.array`` at the end): about 1 us per field, so the ~10^5 sample lines of a phone walk take a
fraction of a second. The checks, all raised as :class:`~wifislam.errors.DataFormatError` naming
file, line and field:

* every value is a number (a non-number names its field) and finite;
* the line has the stream's field count (the reader checks it, it knows the layout);
* the stream's times never go backwards (equal times are allowed);
* an orientation is a unit quaternion: ``w, x, y, z`` given, or ``x, y, z`` only, in which case
  ``w = sqrt(max(0, 1 - x^2 - y^2 - z^2))`` (Android's convention for a rotation vector without
  its 4th value, so ``w >= 0``). A norm within :data:`UNIT_TOLERANCE` of 1 is normalised;
  further off is an error (the values are not a quaternion: wrong columns, or Euler angles).
"""

from __future__ import annotations

import math

import numpy as np

from ..inertial import STREAMS, InertialStreams, Stream
from ._fields import Where

__all__ = ["StreamCollector", "build_streams", "UNIT_TOLERANCE", "fit_clock", "ClockFit"]

#: How far from 1 the norm of a file's orientation quaternion may be before it is an error
#: (within it, the quaternion is normalised).
UNIT_TOLERANCE = 1e-2


def _shown(text: str) -> str:
    return text if len(text) <= 40 else text[:37] + "..."


class StreamCollector:
    """The samples of one stream of one file, in file order.

    ``add(time_text, value_texts, line)``; for ``orientation`` the value texts are ``x, y, z`` or
    ``x, y, z, w`` (note the order: ``w`` last, as Android and the IPIN logs write it) and the
    stream holds ``w, x, y, z``.
    """

    __slots__ = ("path", "name", "fields", "time_field", "times", "values", "lines", "_last")

    def __init__(self, path, name: str, fields: tuple[str, ...], time_field: str = "time"):
        if name not in STREAMS:
            raise ValueError(f"unknown stream {name!r}")
        self.path = path
        self.name = name
        if name == "orientation" and len(fields) == 3:
            fields = (*fields, "w")
        self.fields = tuple(fields)  #: names of the value fields, for errors
        self.time_field = time_field
        self.times: list[float] = []
        self.values: list[list[float]] = []
        self.lines: list[int] = []
        self._last = -math.inf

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
            values.append(math.nan)  # w: from the unit norm, in build_streams
        self.times.append(t)
        self.values.append(values)
        self.lines.append(line)

    def _raise_not_a_number(self, time_text, value_texts, line):
        for text, field in zip([time_text, *value_texts], (self.time_field, *self.fields)):
            try:
                float(text)
            except ValueError:
                raise self.error(line, f"not a number: {_shown(text)!r}", field) from None
        raise AssertionError("unreachable")  # pragma: no cover

    def stream(self, times: np.ndarray | None = None) -> Stream | None:
        """The samples as a :class:`Stream` (None when there are none), after the checks;
        ``times`` replaces the file's times (e.g. mapped onto another clock)."""
        if not self.times:
            return None
        t = np.array(self.times if times is None else times, dtype=np.float64)
        v = np.array(self.values, dtype=np.float64)
        self._check_finite(t, v)
        if self.name == "orientation":
            v = self._quaternions(v)
        return Stream(t, v)

    def _check_finite(self, t: np.ndarray, v: np.ndarray) -> None:
        bad_t = ~np.isfinite(t)
        bad_v = ~np.isfinite(v)
        if self.name == "orientation":
            bad_v[:, 3] &= ~np.isnan(v[:, 3])  # a missing w is NaN on purpose
        bad = bad_t | bad_v.any(axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            if bad_t[k]:
                raise self.error(self.lines[k], f"time must be finite, got {t[k]}", self.time_field)
            j = int(np.argmax(bad_v[k]))
            field = self.fields[j]
            raise self.error(self.lines[k], f"{self.name} value must be finite, got {v[k, j]}",
                             field)

    def _quaternions(self, xyzw: np.ndarray) -> np.ndarray:
        """(k, 4) ``x, y, z, w`` (w NaN = not given) -> unit ``w, x, y, z``."""
        xyz = xyzw[:, :3]
        s = np.einsum("ij,ij->i", xyz, xyz)
        given = ~np.isnan(xyzw[:, 3])
        w = np.where(given, xyzw[:, 3], np.sqrt(np.maximum(0.0, 1.0 - s)))
        norm = np.sqrt(s + w * w)
        off = np.abs(norm - 1.0) > UNIT_TOLERANCE
        if off.any():
            k = int(np.argmax(off))
            x, y, z = xyz[k]
            if given[k]:
                what = f"the quaternion (x, y, z, w) = ({x:g}, {y:g}, {z:g}, {w[k]:g}) has norm"
            else:
                what = f"the rotation vector (x, y, z) = ({x:g}, {y:g}, {z:g}) has norm"
            raise self.error(self.lines[k], f"{what} {norm[k]:.4g}; an orientation must be a "
                             f"unit quaternion (within {UNIT_TOLERANCE:g})",
                             self.fields[3] if given[k] else self.fields[0])
        q = np.column_stack([w, xyz])
        return q / norm[:, None]


def build_streams(collectors, times: dict | None = None) -> InertialStreams | None:
    """The :class:`InertialStreams` of the collectors (by stream name), None when all are empty;
    ``times``: stream name -> times replacing the file's (see :meth:`StreamCollector.stream`)."""
    times = times or {}
    streams = {c.name: c.stream(times.get(c.name)) for c in collectors}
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
