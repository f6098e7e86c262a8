"""The radio model: what turns positions into RSSI readings.

The mean RSSI of AP ``j`` at position ``x`` is the log-distance path loss with wall and floor
attenuation (Rappaport's multi-wall model; T. S. Rappaport, *Wireless Communications: Principles
and Practice*, 2nd ed., 2002, ch. 4: log-distance path loss, partition and floor losses)::

    P_j - 10 n log10(d / d0) - L_wall * walls(x, a_j) - L_floor * |level_j| + f_j(x)

* ``P_j``: the AP's power at ``d0 = 1 m`` (drawn per AP by the floor, ~ N(-37, 5^2) dBm);
* ``d``: the 3-D distance (``floor_height`` = 3.5 m per storey; 40 % of the default floor's APs are
  one storey up or down, behind a ``floor_loss_db`` = 15 dB slab), at least ``d0``;
* ``n``: the path-loss exponent (default 2.4, within the indoor range 1.6-3.5 of Rappaport's
  tables);
* ``walls``: the number of walls the straight line from ``x`` to the AP crosses
  (:func:`wall_crossings`, vectorised), ``L_wall`` = 2 dB each (light partitions);
* ``f_j``: a shadowing field (std 5 dB), a stationary Gaussian random field with squared-exponential
  covariance ``s^2 exp(-|x - x'|^2 / (2 l^2))``, ``l = 3.5 m`` (the length scale a GP fitted to the
  UW data finds). It is drawn with random Fourier features (Rahimi & Recht, "Random Features for
  Large-Scale Kernel Machines", NIPS 2007): ``f(x) = s sqrt(2/D) sum_k cos(w_k . x + b_k)``,
  ``w_k ~ N(0, I / l^2)``, ``b_k ~ U(0, 2 pi)``, ``D = 128``. Its covariance is the
  squared-exponential kernel in expectation, it is smooth and can be evaluated at any point without
  a grid, and the same seed gives the same field wherever it is looked at.

Each reading (:func:`_observe`) adds i.i.d. Gaussian noise (2.4 dB, the UW value), is rounded to
integer dBm like a real device (optional), and is *not heard* (NaN) below the sensitivity floor
(-90 dBm). Readings up to ``clip_below_db`` under the floor are reported *at* the floor (the UW
device reports 1819 of its 5503 readings as exactly -90 dBm; off by default). A scan keeps only its
``max_aps_per_scan`` strongest APs (default 15: real devices track a limited number, and the UW
scans hold 11-15 APs; ``None`` keeps all).
"""

from __future__ import annotations

import numpy as np

from .floor import Floor

__all__ = ["wall_crossings"]

_D0 = 1.0  # reference distance of the path-loss model, metres
_N_FEATURES = 128  # random Fourier features per AP shadowing field
_CHUNK = 256  # points per block in the vectorised (points x APs x ...) computations

#: Defaults of the radio environment and of the observation, as in :func:`~.simulation.simulate`.
_RADIO_DEFAULTS = dict(path_loss_exponent=2.4, wall_loss_db=2.0, shadowing_std=5.0,
                       shadowing_length=3.5)
_OBS_DEFAULTS = dict(noise_std=2.4, floor_dbm=-90.0, clip_below_db=0.0, max_aps_per_scan=15,
                     quantize=True)


def wall_crossings(points, aps, walls) -> np.ndarray:
    """(n, p) number of walls the straight segment from each point to each AP crosses.

    A wall counts when the two segments properly intersect (touching at an end point does not count).
    Vectorised over points x APs x walls, in blocks of points.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    aps = np.asarray(aps, dtype=np.float64).reshape(-1, 2)
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    n, p = points.shape[0], aps.shape[0]
    if walls.shape[0] == 0:
        return np.zeros((n, p), dtype=np.int64)
    r, s = walls[:, :2], walls[:, 2:]
    rs = s - r

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    # side of the wall line on which each AP lies: (p, m)
    side_ap = np.sign(cross(rs[None], aps[:, None, :] - r[None]))
    out = np.empty((n, p), dtype=np.int64)
    for i0 in range(0, n, _CHUNK):
        pt = points[i0:i0 + _CHUNK]
        side_pt = np.sign(cross(rs[None], pt[:, None, :] - r[None]))  # (b, m)
        straddle_wall = side_pt[:, None, :] * side_ap[None] < 0  # (b, p, m)
        pq = aps[None, :, None, :] - pt[:, None, None, :]  # (b, p, 1, 2)
        c_r = cross(pq, r[None, None] - pt[:, None, None, :])
        c_s = cross(pq, s[None, None] - pt[:, None, None, :])
        straddle_path = c_r * c_s < 0
        out[i0:i0 + _CHUNK] = (straddle_wall & straddle_path).sum(axis=2)
    return out


class _Environment:
    """The noise-free radio map of one floor: path loss, walls and one shadowing field per AP."""

    def __init__(self, floor: Floor, rng: np.random.Generator, *, path_loss_exponent: float,
                 wall_loss_db: float, shadowing_std: float, shadowing_length: float):
        if shadowing_length <= 0:
            raise ValueError("shadowing_length must be positive")
        self.floor = floor
        self.n = float(path_loss_exponent)
        self.wall_loss = float(wall_loss_db)
        self.sigma = float(shadowing_std)
        p = floor.n_aps
        self.freq = rng.standard_normal((p, _N_FEATURES, 2)) / shadowing_length
        self.phase = rng.uniform(0.0, 2 * np.pi, size=(p, _N_FEATURES))

    def shadowing(self, points: np.ndarray) -> np.ndarray:
        """(n, p) shadowing field values, dB."""
        p = self.floor.n_aps
        out = np.empty((points.shape[0], p))
        scale = self.sigma * np.sqrt(2.0 / _N_FEATURES)
        freq = self.freq.reshape(-1, 2).T  # (2, p * D)
        phase = self.phase.reshape(-1)
        for i0 in range(0, points.shape[0], _CHUNK):
            arg = points[i0:i0 + _CHUNK] @ freq + phase
            out[i0:i0 + _CHUNK] = scale * np.cos(arg).reshape(-1, p, _N_FEATURES).sum(axis=2)
        return out

    def mean_rssi(self, points) -> np.ndarray:
        """(n, p) noise-free RSSI in dBm at ``points``."""
        f = self.floor
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        d2 = ((points[:, None, :] - f.aps[None]) ** 2).sum(axis=2) + (f.ap_level * f.floor_height)[None] ** 2
        d = np.maximum(np.sqrt(d2), _D0)
        rssi = f.ap_power[None] - 10.0 * self.n * np.log10(d / _D0) - f.floor_loss_db * np.abs(f.ap_level)[None]
        if self.wall_loss:
            rssi -= self.wall_loss * wall_crossings(points, f.aps, f.walls)
        if self.sigma:
            rssi += self.shadowing(points)
        return rssi


def _observe(mean: np.ndarray, rng: np.random.Generator, *, noise_std: float, floor_dbm: float,
             clip_below_db: float, max_aps_per_scan: int | None, quantize: bool) -> np.ndarray:
    """Noisy readings of a mean RSSI array (..., p): noise, rounding, sensitivity floor, AP cap."""
    r = mean + noise_std * rng.standard_normal(mean.shape)
    if quantize:
        r = np.round(r)
    r = np.minimum(r, -1.0)  # RSSI is negative dBm; only reachable with absurd AP powers
    heard = r >= floor_dbm
    if clip_below_db > 0:
        pile = ~heard & (r >= floor_dbm - clip_below_db)
        r[pile] = floor_dbm
        heard |= pile
    r[~heard] = np.nan
    if max_aps_per_scan is not None and max_aps_per_scan < r.shape[-1]:
        if max_aps_per_scan < 1:
            raise ValueError("max_aps_per_scan must be at least 1")
        order = np.argsort(np.where(heard, -r, np.inf), axis=-1, kind="stable")
        drop = np.take_along_axis(np.ones(r.shape, dtype=bool), order, axis=-1)
        drop[..., :max_aps_per_scan] = False
        mask = np.empty_like(drop)
        np.put_along_axis(mask, order, drop, axis=-1)
        r[mask] = np.nan
    return r
