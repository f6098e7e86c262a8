"""The walk: where and when a walker (or robot) following a floor's route scans.

A walk follows the route for ``laps`` laps at ``speed`` m/s, with a slowly varying speed (an AR(1)
process with coefficient 0.95, i.e. changes over ~20 scans, +-10 % by default, clipped to 0.3-1.7
times the mean) and a smooth lateral wander inside the corridor (a 1-D random Fourier feature
process in arc length, length scale 4 m, kept 0.25 m off the walls, rounding the corners), and scans
every ``scan_interval`` s (jittered slightly, within 0.5-1.5 intervals, so times strictly increase).
The default pace of :func:`~.simulation.simulate` is the UW robot's: two laps of the default floor
give ~394 scans, like ``uw-floor.txt`` (a person walks at ~0.5-1.2 m/s). A walk has at least
:data:`~wifislam.data.trace.MIN_SCANS` scans.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from ..trace import MIN_SCANS
from .floor import Floor

__all__: list[str] = []


def _walk(floor: Floor, rng: np.random.Generator, *, laps: float, speed: float, speed_jitter: float,
          scan_interval: float, interval_jitter: float, lateral_std: float, random_start: bool):
    """Scan times, positions and lap indices of one walk along the floor's route."""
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
    xy, normal = floor.route_point(start + direction * s, blend=floor.corridor_width / 2)
    if direction < 0:
        normal = -normal
    # smooth lateral wander: a 1-D random Fourier feature process in arc length (scale 4 m)
    w = rng.standard_normal(16) / 4.0
    b = rng.uniform(0, 2 * np.pi, 16)
    lateral = lateral_std * np.sqrt(2 / 16) * np.cos(np.outer(s, w) + b).sum(axis=1)
    half = max(floor.corridor_width / 2 - 0.25, 0.0)
    xy = xy + np.clip(lateral, -half, half)[:, None] * normal
    lap = np.floor(s / L + 1e-12).astype(np.int64)
    return times, xy, lap
