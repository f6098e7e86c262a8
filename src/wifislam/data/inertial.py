"""Inertial streams of a walk: accelerometer, gyroscope, orientation and magnetometer samples.

A phone records these at their own rates (typically 50 or 100 Hz), each with its own timestamps.
:class:`InertialStreams` holds the streams of **one walk**, every time on the same clock as the
walk's WiFi scans (seconds on the file's own clock: ILC unix ms / 1000, IPIN ``AppTimestamp``), so
that steps and headings can be placed between scans.

==================  ========  =================================================================
stream              columns   meaning
==================  ========  =================================================================
``accel``           x, y, z   acceleration in the phone frame, m/s^2, gravity included
``gyro``            x, y, z   angular rate about the phone's axes, rad/s
``orientation``     w, x, y,  unit quaternion from the phone frame to the east-north-up world
                    z         frame (yaw relative to magnetic north)
``magnet``          x, y, z   magnetic field in the phone frame, uT
==================  ========  =================================================================

Any stream may be absent (None). A :class:`~wifislam.data.trace.ScanTrace` carries one
``InertialStreams`` (or None) per walk in its ``inertial`` field.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import TraceValidationError

__all__ = ["Stream", "InertialStreams", "STREAMS", "walks_without_inertial", "require_inertial"]

#: stream name -> number of columns
STREAMS = {"accel": 3, "gyro": 3, "orientation": 4, "magnet": 3}


@dataclasses.dataclass(frozen=True, eq=False)
class Stream:
    """Samples of one sensor: ``times`` (k,) seconds, increasing; ``values`` (k, d)."""

    times: np.ndarray
    values: np.ndarray

    def __post_init__(self):
        t = np.array(self.times, dtype=np.float64).reshape(-1)
        v = np.array(self.values, dtype=np.float64)
        if v.ndim != 2 or v.shape[0] != t.shape[0]:
            raise TraceValidationError(f"a stream needs (k,) times and (k, d) values, got "
                                       f"{t.shape} and {v.shape}")
        if not (np.isfinite(t).all() and np.isfinite(v).all()):
            raise TraceValidationError("stream samples must be finite")
        if (np.diff(t) < 0).any():
            raise TraceValidationError("stream times must not decrease")
        t.setflags(write=False)
        v.setflags(write=False)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)

    def __len__(self) -> int:
        return self.times.shape[0]

    @property
    def rate_hz(self) -> float:
        """The median sampling rate (NaN with fewer than two samples)."""
        if len(self) < 2:
            return float("nan")
        dt = np.diff(self.times)
        dt = dt[dt > 0]
        return float(1.0 / np.median(dt)) if dt.size else float("nan")

    def between(self, t0: float, t1: float) -> "Stream":
        """The samples with ``t0 <= t <= t1``."""
        keep = (self.times >= t0) & (self.times <= t1)
        return Stream(self.times[keep], self.values[keep])


@dataclasses.dataclass(frozen=True, eq=False)
class InertialStreams:
    """The inertial streams of one walk (see the module docstring); each may be None."""

    accel: Stream | None = None
    gyro: Stream | None = None
    orientation: Stream | None = None
    magnet: Stream | None = None

    def __post_init__(self):
        for name, d in STREAMS.items():
            s = getattr(self, name)
            if s is not None and s.values.shape[1] != d:
                raise TraceValidationError(f"stream '{name}' needs {d} columns, got "
                                           f"{s.values.shape[1]}")
        if self.orientation is not None and len(self.orientation):
            norm = np.linalg.norm(self.orientation.values, axis=1)
            if np.abs(norm - 1).max() > 1e-3:
                raise TraceValidationError("orientation quaternions must have unit norm")

    def present(self) -> dict[str, Stream]:
        """The streams that are there, by name."""
        return {n: getattr(self, n) for n in STREAMS if getattr(self, n) is not None}

    def summary(self) -> dict:
        """``{name: {"samples", "rate_hz"}}`` of the present streams (for ``wifislam info``)."""
        return {n: {"samples": len(s), "rate_hz": s.rate_hz} for n, s in self.present().items()}

    def between(self, t0: float, t1: float) -> "InertialStreams":
        """Every stream cut to ``t0 <= t <= t1``."""
        return InertialStreams(**{n: s.between(t0, t1) for n, s in self.present().items()})


def walks_without_inertial(trace) -> list[str]:
    """The names of the walks (segments) of a :class:`~wifislam.data.trace.ScanTrace` that have no
    inertial streams (``trace.inertial`` shorter than the walks, or None for them)."""
    inertial = tuple(getattr(trace, "inertial", ()) or ())
    names = list(trace.segment_names)
    used = np.unique(trace.segment)
    return [names[s] if s < len(names) else str(s) for s in used
            if s >= len(inertial) or inertial[s] is None]


def require_inertial(trace, needs: str, otherwise: str) -> None:
    """Raise :class:`~wifislam.errors.WifiSlamError` naming the walks of ``trace`` without inertial
    streams: "``needs`` ...; trace 'T' has none for k of W walk(s) (...). ``otherwise``"."""
    from ..errors import WifiSlamError

    missing = walks_without_inertial(trace)
    if missing:
        head = ", ".join(f"'{m}'" for m in missing[:5]) + (" ..." if len(missing) > 5 else "")
        n_walks = len(np.unique(trace.segment))
        raise WifiSlamError(f"{needs}; trace '{trace.name}' has none for {len(missing)} of "
                            f"{n_walks} walk(s) ({head}). {otherwise}")

