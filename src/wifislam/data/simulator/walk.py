"""The walk: where and when a walker (or robot) following a floor's route scans.

A walk follows the route for ``laps`` laps at ``speed`` m/s, with a slowly varying speed (an AR(1)
process with coefficient 0.95, i.e. changes over ~20 scans, +-10 % by default, clipped to 0.3-1.7
times the mean) and a smooth lateral wander inside the corridor (a 1-D random Fourier feature
process in arc length, length scale 4 m, kept 0.25 m off the walls, rounding the corners), and scans
every ``scan_interval`` s (jittered slightly, within 0.5-1.5 intervals, so times strictly increase).
The default pace of :func:`~.simulation.simulate` is the UW robot's: two laps of the default floor
give ~394 scans, like ``uw-floor.txt`` (a person walks at ~0.5-1.2 m/s). A walk has at least
:data:`~wifislam.data.trace.MIN_SCANS` scans. Between two scans the walker moves at constant
speed along the same curve (:class:`_WalkPath`, what the simulated IMU of :mod:`.imu` is made from).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import lfilter

from ..trace import MIN_SCANS
from .floor import Floor

__all__: list[str] = []


@dataclasses.dataclass(frozen=True, eq=False)
class _WalkPath:
    """The continuous path of one walk, for the simulated IMU (:mod:`.imu`).

    Between two scans the walker moves at constant speed along the route (with the same lateral
    wander as at the scans): ``arc`` is the arc length walked since the walk's start at each scan
    time, and :meth:`xy` evaluates the path at any arc length, so that the positions at the scan
    times are exactly the trace's.
    """

    floor: Floor
    times: np.ndarray   # (n,) scan times
    arc: np.ndarray     # (n,) arc length walked at each scan, metres
    start: float
    direction: float
    freq: np.ndarray    # (16,) lateral wander frequencies, 1/m
    phase: np.ndarray   # (16,)
    lateral_std: float

    def arc_at(self, t) -> np.ndarray:
        """Arc length at times ``t`` (linear between scans, extrapolated at the ends' speeds)."""
        t = np.asarray(t, dtype=np.float64)
        s = np.interp(t, self.times, self.arc)
        v0 = (self.arc[1] - self.arc[0]) / (self.times[1] - self.times[0])
        v1 = (self.arc[-1] - self.arc[-2]) / (self.times[-1] - self.times[-2])
        s = np.where(t < self.times[0], self.arc[0] + v0 * (t - self.times[0]), s)
        return np.where(t > self.times[-1], self.arc[-1] + v1 * (t - self.times[-1]), s)

    def time_at(self, s) -> np.ndarray:
        """The inverse of :meth:`arc_at` (the arc length strictly increases)."""
        s = np.asarray(s, dtype=np.float64)
        t = np.interp(s, self.arc, self.times)
        v0 = (self.arc[1] - self.arc[0]) / (self.times[1] - self.times[0])
        v1 = (self.arc[-1] - self.arc[-2]) / (self.times[-1] - self.times[-2])
        t = np.where(s < self.arc[0], self.times[0] + (s - self.arc[0]) / v0, t)
        return np.where(s > self.arc[-1], self.times[-1] + (s - self.arc[-1]) / v1, t)

    def speed_at(self, t) -> np.ndarray:
        """The walker's speed at times ``t`` (constant between scans), m/s."""
        v = np.diff(self.arc) / np.diff(self.times)
        k = np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, v.size - 1)
        return v[k]

    def xy(self, s) -> np.ndarray:
        """Positions (k, 2) at arc lengths ``s`` (k,)."""
        return _path_xy(self.floor, self.start, self.direction, np.asarray(s, dtype=np.float64),
                        self.freq, self.phase, self.lateral_std)


def _path_xy(floor: Floor, start: float, direction: float, s, w, b, lateral_std: float):
    """The walk's positions at arc lengths ``s``: the route point plus the lateral wander."""
    xy, normal = floor.route_point(start + direction * s, blend=floor.corridor_width / 2)
    if direction < 0:
        normal = -normal
    lateral = lateral_std * np.sqrt(2 / 16) * np.cos(np.outer(s, w) + b).sum(axis=1)
    half = max(floor.corridor_width / 2 - 0.25, 0.0)
    return xy + np.clip(lateral, -half, half)[:, None] * normal


def _walk(floor: Floor, rng: np.random.Generator, *, laps: float, speed: float, speed_jitter: float,
          scan_interval: float, interval_jitter: float, lateral_std: float, random_start: bool,
          path: bool = False):
    """Scan times, positions and lap indices of one walk along the floor's route (and, with
    ``path=True``, its continuous :class:`_WalkPath` as a fourth value; the draws are the same)."""
    L = floor.route_length
    total = laps * L
    step_mean = speed * scan_interval
    n_max = int(np.ceil(total / (0.15 * step_mean))) + 2  # enough even at the slowest speed and interval
    start = rng.uniform(0.0, L) if random_start else 0.0
    direction = rng.choice([-1.0, 1.0]) if random_start else 1.0
    dt = scan_interval + interval_jitter * rng.standard_normal(n_max - 1)
    dt = np.clip(dt, 0.5 * scan_interval, 1.5 * scan_interval)
    rho = 0.95  # speed changes over ~20 scans
    z = lfilter([np.sqrt(1 - rho**2)], [1.0, -rho], rng.standard_normal(n_max - 1))
    v = speed * np.clip(1.0 + speed_jitter * z, 0.3, 1.7)
    s = np.concatenate([[0.0], np.cumsum(v * dt)])
    n = max(int(np.searchsorted(s, total, side="left")), MIN_SCANS)
    s, dt = s[:n], dt[: n - 1]
    times = np.concatenate([[0.0], np.cumsum(dt)])
    # smooth lateral wander: a 1-D random Fourier feature process in arc length (scale 4 m)
    w = rng.standard_normal(16) / 4.0
    b = rng.uniform(0, 2 * np.pi, 16)
    xy = _path_xy(floor, start, direction, s, w, b, lateral_std)
    lap = np.floor(s / L + 1e-12).astype(np.int64)
    if path:
        return times, xy, lap, _WalkPath(floor, times, s, float(start), float(direction), w, b,
                                          float(lateral_std))
    return times, xy, lap
