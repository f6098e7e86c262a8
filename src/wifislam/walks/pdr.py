"""Pedestrian dead reckoning (PDR): steps, step lengths and headings from a phone's inertial streams.

A walk's :class:`~wifislam.data.inertial.InertialStreams` become a :class:`PdrTrack`: one entry per
detected step (time, length, heading) and the track integrated from ``(0, 0)``.
:func:`displacements_at` turns a track into the displacement between consecutive WiFi scans of a
walk, with a variance, for a model's dynamics prior. Pure numpy/scipy.

The three parts, each a classical method:

**Steps** (:func:`detect_steps`). The accelerometer magnitude minus gravity, ``|a| - g``, is
resampled to a uniform grid (``rate_hz``, default 100 Hz: phones log at 50 or 100 Hz, often
unevenly), low-passed with a zero-phase 4th-order Butterworth filter at ``cutoff_hz`` (3 Hz: walking
is 1.5-2.2 steps/s), and its peaks at least ``min_interval_s`` (0.33 s) apart with a prominence of
at least ``prominence`` (0.6 m/s^2, within a 2 s window) are step candidates. A candidate is a step
only inside a *step train* (:func:`step_trains`): at least :data:`MIN_RUN` = 4 candidates, each at
most 1 s after the one before, every interval within a factor :data:`REGULARITY` = 1.5 of a
neighbouring one. Standing still leaves only sensor noise, far below the prominence threshold; a
standing walker handling the phone gives isolated bumps, which are not a train. Where the phone is
turned about in the hand (:func:`handling_mask`: gyro rate above :data:`HANDLING_RATE` = 3.5 rad/s
over 2 s, e.g. the magnetometer-calibration figure-eight at the start of every IPIN 2023 log) no
step is counted.

**Step length** (:func:`step_lengths`). Weinberg's model, ``K (a_max - a_min)^(1/4)``, with
``a_max`` the filtered peak of the step and ``a_min`` the lowest filtered value since the previous
step (at most 1 s back) (H. Weinberg, "Using the ADXL202 in pedometer and personal navigation
applications", Analog Devices application note AN-602, 2002), times a cadence term
``(d / 0.5 s)^b``, with ``d`` the walk's median step interval (:data:`CADENCE_WINDOW` = 0; a
positive window smooths the interval over that many steps instead)::

    L = K (a_max - a_min)^(1/4) (d / 0.5 s)^b

The bounce ``a_max - a_min`` grows with the step rate faster than the step length does, and how
much the phone bounces depends on how it is held: alone it makes a quick walker's steps too long
and a slow walker's too short (a museum's strolling visitors, 1.6 steps/s and ~3x less bounce
than a mall's 2 steps/s, came out 12 % short). ``K`` and ``b`` depend on the walkers, the phones
and the filter; :data:`WEINBERG_K` and :data:`CADENCE_EXPONENT` were fitted on training walks
(below). A per-walk ``scale`` (default 1) multiplies every length: a later model learns it.

**Heading** (:func:`heading_series`). The walking direction is the horizontal projection of the
device axis ``y_dev - z_dev`` rotated to the world frame by the orientation quaternion
(:func:`forward_yaw`): with the phone flat (screen up, top ahead) that is ``y_dev``, held upright in
front of the face it is ``-z_dev``, and it points ahead in every pose between the two. Three
sources (``heading=``):

* ``"orientation"``: the yaw of that axis from the orientation sensor alone (Android's rotation
  vector fuses gyroscope, accelerometer and magnetometer; indoors its magnetic reference is
  disturbed by steel and electronics);
* ``"gyro"``: the gyroscope's rate about the world vertical, ``(R(q) omega_dev)_z`` with ``R(q)`` the
  orientation's rotation, integrated (trapezoids at the gyro's own sample times) from the
  orientation's mean yaw over the first 2 s: smooth, but a rate bias becomes a heading drift;
* ``"fused"`` (default): a complementary filter (W. T. Higgins, "A comparison of complementary and
  Kalman filtering", IEEE Trans. Aerospace and Electronic Systems 11(3):321-325, 1975): the
  integrated gyro yaw ``G`` is pulled towards the orientation's yaw ``psi`` with time constant
  ``tau_s``, ``h = G + e`` with::

      e[k] = e[k-1] + (dt / tau_s) wrap(psi[k] - G[k] - e[k-1]),   e[0] = psi[0] - G[0]

  i.e. the gyro's high frequencies plus the orientation's below ``1 / (2 pi tau_s)``; the
  difference is wrapped to (-pi, pi], so that a 2 pi jump of either yaw does not make the filter
  turn a full circle. A gyro bias ``b`` leaves a steady heading error ``b tau_s``. Where the phone
  is handled (above) the gain is 1: the heading follows the orientation, so that the gyro
  integrated through the handling does not bias the walk that follows.

The headings are in the **world (east-north-up) frame**: radians counter-clockwise from east, a step
of length ``L`` and heading ``h`` moves by ``L (cos h, sin h)`` (x east, y north). The orientation's
yaw is relative to *magnetic* north, so a floor plan's axes differ from this frame by the magnetic
declination plus the building's orientation (and by local magnetic disturbance): **the rotation
from this frame to a map frame is not known here and is left to the model to learn** (one angle per
map, or per walk).

Defaults and where they come from (``benchmarks/pdr_accuracy.py --tune``; the 26 walks of ILC 2.0
site 2 **floor F4** are the training set; F5 and IPIN 2023 are held out):

* :data:`WEINBERG_K` = 0.385 and :data:`CADENCE_EXPONENT` = 0.9: the (K, b, window) on a grid
  (K 0.30-0.50 step 0.005, b 0-1.6 step 0.1, window 1, 5, 9, 17 or 33 steps;
  ``--tune`` also prints window 0) minimising the mean
  error of the PDR track at the waypoints after a rigid alignment of each walk (best: a 9-step
  window, mean 1.74 m; b = 0.7-1.1 all within 0.003 m of it; Weinberg alone, b = 0: K = 0.40,
  1.82 m). F4's walks all step at ~2 Hz, so F4 identifies ``b`` from the cadence changes
  *within* walks. The term is applied with the walk's median interval (:data:`CADENCE_WINDOW` =
  0) instead of the 9-step window: per step it bent the IPIN walks' shapes (their errors with a
  per-walk scale fitted: p90 3.36 -> 3.52 m; the pose graph's IPIN maps 1.54 -> 1.66 m), so for
  this one choice IPIN is not a clean held-out set. Weinberg alone, the held-out walks came out as
  median / p90 1.49 / 3.25 m on F5 and 1.72 / 4.05 m on IPIN (summed steps 0.88 of the landmark
  path); with the cadence term 1.36 / 3.05 m and 1.31 / 3.47 m (1.01 of the path); F4 1.47 /
  3.23 -> 1.46 / 3.27 m (``benchmarks/pdr_accuracy.py``). (notes.md reports K ~0.37 on ILC and
  ~0.44 on IPIN for a prototype without a cadence term.)
* :data:`TAU_S` = 30 s. F4 does **not** determine it: its walks are short (median ~40 s), gyro drift
  has no time to show, and the F4 error falls monotonically, but only slightly, with ``tau_s``
  (mean error 1.82 m at 30 s, 1.73 m at 300 s ~ gyro alone). 30 s is the value a prototype found
  best on the long IPIN walks (notes.md), where some phones' gyros drift by 1-2 deg/s; so for
  ``tau_s`` IPIN is not a clean held-out set.
* :data:`HANDLING_RATE`, :data:`MIN_RUN`, :data:`REGULARITY`: set from what walking can do (no
  walker turns at 3.5 rad/s for 2 s; the F4 walks stay below 2.4 rad/s; a train of 4 steps is two
  strides). On F4 the handling test never fires and the step trains move the error a little
  (median / p90 1.49 / 3.38 -> 1.47 / 3.23 m); they were added for the false steps of standing
  walkers (IPIN walkers stand ~40 s at some landmarks) and the calibration figure-eights seen in
  the held-out IPIN logs, so IPIN is not a clean held-out check of them either.
* Noise model of :func:`displacements_at`: per-step length sd :data:`LENGTH_SD` = 10 % and a
  heading sd :data:`HEADING_SD` = 0.25 rad common to the steps between two scans, chosen on F4 so
  that the mean squared error of the PDR displacement between consecutive waypoints (rotated by the
  walk's rigid alignment) equals the predicted mean (conservative: the waypoints' own ~1 m noise is
  counted as PDR error; with an intercept for it the F4 fit gives ~0.07 rad). The same ratio is
  ~0.95 on IPIN, whose landmarks are accurate, and 1.2 on F5.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy import ndimage, signal

from ..defaults import CADENCE_EXPONENT, REFERENCE_INTERVAL_S
from ..defaults import WEINBERG_K as _DEFAULT_K
from ..errors import WifiSlamError
from ..data.inertial import InertialStreams, Stream

__all__ = [
    "PdrTrack",
    "pdr",
    "pdr_trace",
    "detect_steps",
    "weinberg_lengths",
    "step_lengths",
    "heading_series",
    "forward_yaw",
    "positions_at",
    "displacements_at",
    "WEINBERG_K",
    "CADENCE_EXPONENT",
    "CADENCE_WINDOW",
    "REFERENCE_INTERVAL_S",
    "TAU_S",
    "LENGTH_SD",
    "HEADING_SD",
    "GRAVITY",
    "HEADINGS",
    "HANDLING_RATE",
    "handling_mask",
    "step_trains",
    "MIN_RUN",
    "REGULARITY",
]

#: Standard gravity, m/s^2.
GRAVITY = 9.80665
#: Weinberg's K (metres per (m/s^2)^(1/4)), fitted on the ILC F4 training walks (module
#: docstring); kept in :mod:`wifislam.defaults` so that the command line shows it cheaply
WEINBERG_K = _DEFAULT_K
#: Steps over which the cadence term's step interval is median-smoothed; 0: the walk's median.
CADENCE_WINDOW = 0
#: Complementary filter time constant, seconds (F4 does not determine it: module docstring).
TAU_S = 30.0
#: Per-step relative length sd of the noise model in :func:`displacements_at`.
LENGTH_SD = 0.10
#: Heading sd (radians) common to the steps between two scans (:func:`displacements_at`).
HEADING_SD = 0.25
#: A step train has at least this many peaks (:func:`step_trains`).
MIN_RUN = 4
#: Consecutive step intervals of a train differ by at most this factor (:func:`step_trains`).
REGULARITY = 1.5
#: Gyro rate (rad/s, 2 s mean) above which the phone is taken to be handled, not carried.
HANDLING_RATE = 3.5
#: The accepted values of ``heading``.
HEADINGS = ("fused", "orientation", "gyro")

#: A step's motion is spread over at most this long before its peak (longer gaps are standing).
_MAX_STEP_S = 1.0
#: Prominence is measured within this window (seconds) around a peak.
_PROMINENCE_WINDOW_S = 2.0


@dataclasses.dataclass(frozen=True, eq=False)
class PdrTrack:
    """The dead-reckoned track of one walk (see the module docstring for the methods).

    Attributes
    ----------
    step_times : (m,) array
        Time of each step (its filtered acceleration peak), seconds on the streams' clock.
    step_durations : (m,) array
        Each step's motion is taken to happen, at constant speed, over
        ``[step_times - step_durations, step_times]``: the time since the previous step, at most
        1 s (so a stop between two steps is time spent standing).
    step_lengths : (m,) array
        Metres: ``scale * k * (a_max - a_min) ** 0.25``.
    step_headings : (m,) array
        Radians counter-clockwise from east (ENU world frame, relative to magnetic north; the map
        frame's rotation is for a model to learn): the mean heading over the step's duration.
    positions : (m + 1, 2) array
        The integrated track: ``positions[0] = (0, 0)`` (at ``start_time``) and ``positions[i]``
        after step ``i``; x east, y north, metres.
    start_time, end_time : float
        The span of the accelerometer stream; positions are held constant outside the steps.
    length_sd, heading_sd : float
        The per-step noise model used by :func:`displacements_at`.
    heading : str
        The heading source, one of :data:`HEADINGS`.
    """

    step_times: np.ndarray
    step_durations: np.ndarray
    step_lengths: np.ndarray
    step_headings: np.ndarray
    positions: np.ndarray
    start_time: float
    end_time: float
    length_sd: float = LENGTH_SD
    heading_sd: float = HEADING_SD
    heading: str = "fused"

    def __post_init__(self):
        m = np.asarray(self.step_times).shape[0]
        for name in ("step_times", "step_durations", "step_lengths", "step_headings"):
            a = np.array(getattr(self, name), dtype=np.float64).reshape(-1)
            if a.shape != (m,):
                raise WifiSlamError(f"PdrTrack.{name} must have shape ({m},), got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        p = np.array(self.positions, dtype=np.float64)
        if p.shape != (m + 1, 2):
            raise WifiSlamError(f"PdrTrack.positions must have shape ({m + 1}, 2), got {p.shape}")
        p.setflags(write=False)
        object.__setattr__(self, "positions", p)

    @property
    def n_steps(self) -> int:
        return int(self.step_times.shape[0])

    @property
    def distance(self) -> float:
        """Path length, metres (the sum of the step lengths)."""
        return float(self.step_lengths.sum())

    def __repr__(self) -> str:
        return (f"PdrTrack(steps={self.n_steps}, distance={self.distance:.1f} m, "
                f"span={self.end_time - self.start_time:.1f} s, heading='{self.heading}')")


# ----------------------------------------------------------------------------- resampling


def _uniform_grid(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """(T,) times from ``t0`` to ``t1`` at ``rate_hz``."""
    n = int(np.floor((t1 - t0) * rate_hz)) + 1
    return t0 + np.arange(n) / rate_hz


def _resample(stream: Stream, grid) -> np.ndarray:
    """Linear interpolation of a stream's columns (k, d) onto ``grid`` (T,) -> (T, d)."""
    t, keep = np.unique(stream.times, return_index=True)  # drop repeated timestamps
    v = stream.values[keep]
    return np.stack([np.interp(grid, t, v[:, j]) for j in range(v.shape[1])], axis=1)


def _lowpass(x, rate_hz: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase 4th-order Butterworth low-pass of (T,) samples."""
    sos = signal.butter(4, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    padlen = min(3 * (2 * sos.shape[0] + 1), x.shape[0] - 1)
    return signal.sosfiltfilt(sos, x, padlen=max(padlen, 0))


# ----------------------------------------------------------------------------- steps


def detect_steps(
    accel: Stream,
    *,
    rate_hz: float = 100.0,
    cutoff_hz: float = 3.0,
    min_interval_s: float = 0.33,
    prominence: float = 0.6,
    min_run: int = MIN_RUN,
    max_interval_s: float = _MAX_STEP_S,
    regularity: float | None = REGULARITY,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps from the accelerometer: peaks of the low-passed ``|a| - g`` (module docstring).

    Walking is periodic, handling a standing phone is not: a peak counts as a step only inside a
    *step train* (:func:`step_trains`), a run of at least ``min_run`` peaks each at most
    ``max_interval_s`` after the one before, every interval within a factor ``regularity`` of a
    neighbouring interval (the periodicity test of walk detectors such as Brajdic & Harle,
    "Walk detection and step counting on unconstrained smartphones", UbiComp 2013).

    Parameters
    ----------
    accel : Stream
        (k, 3) accelerations in m/s^2, gravity included, any (uneven) sampling.
    rate_hz : float
        The uniform grid the magnitude is resampled to before filtering.
    cutoff_hz : float
        Low-pass cut-off.
    min_interval_s : float
        Minimum time between two steps (``find_peaks``' ``distance``).
    prominence : float
        Minimum peak prominence, m/s^2.
    min_run, max_interval_s, regularity
        The step-train test (see above); ``min_run=1`` turns it off.

    Returns
    -------
    step_times : (m,) array
        Times of the peaks.
    durations : (m,) array
        Time since the previous step (for the first step, the median step interval), at most 1 s.
    amplitude : (m,) array
        ``a_max - a_min`` of each step (m/s^2): the peak minus the lowest filtered value over the
        step's duration, for :func:`weinberg_lengths`.
    """
    empty = np.zeros(0)
    if len(accel) < 2 or accel.times[-1] - accel.times[0] < 4 * min_interval_s:
        return empty, empty, empty
    grid = _uniform_grid(accel.times[0], accel.times[-1], rate_hz)
    mag = np.linalg.norm(_resample(accel, grid), axis=1) - GRAVITY
    filt = _lowpass(mag, rate_hz, cutoff_hz)
    peaks, _ = signal.find_peaks(
        filt,
        distance=max(1, int(round(min_interval_s * rate_hz))),
        prominence=prominence,
        wlen=int(round(_PROMINENCE_WINDOW_S * rate_hz)) | 1,
    )
    peaks = peaks[step_trains(grid[peaks], min_run, max_interval_s, regularity)]
    if peaks.size == 0:
        return empty, empty, empty
    times = grid[peaks]
    gaps = np.diff(times)
    first = float(np.median(gaps)) if gaps.size else 0.5
    durations = np.minimum(np.concatenate([[min(first, times[0] - grid[0])], gaps]), _MAX_STEP_S)
    starts = np.maximum(peaks - np.round(durations * rate_hz).astype(int), 0)
    a_min = np.array([filt[s:p + 1].min() for s, p in zip(starts, peaks)])
    return times, durations, filt[peaks] - a_min


def step_trains(times, min_run: int = 4, max_interval_s: float = 1.0,
                regularity: float | None = 1.5) -> np.ndarray:
    """Which peaks belong to a step train: (m,) increasing times -> (m,) bool.

    Consecutive peaks are linked when their interval is at most ``max_interval_s`` and (unless
    ``regularity`` is None) within a factor ``regularity`` of the interval before or after it; a
    train is a maximal chain of links with at least ``min_run`` peaks.
    """
    t = np.asarray(times, dtype=np.float64).reshape(-1)
    if t.size == 0 or min_run <= 1:
        return np.ones(t.size, dtype=bool)
    iv = np.diff(t)
    link = iv <= max_interval_s
    if regularity is not None and iv.size > 1:
        ratio = iv[1:] / np.maximum(iv[:-1], 1e-9)
        similar = (ratio <= regularity) & (ratio >= 1.0 / regularity)
        regular = np.zeros(iv.size, dtype=bool)
        regular[1:] |= similar
        regular[:-1] |= similar
        link &= regular
    elif regularity is not None:
        link[:] = False
    run = np.concatenate([[0], np.cumsum(~link)])  # run id of each peak
    return np.bincount(run)[run] >= min_run


def weinberg_lengths(amplitude, k: float = WEINBERG_K) -> np.ndarray:
    """Weinberg's step length ``k * (a_max - a_min) ** (1/4)``, metres (Weinberg 2002, AN-602).

    Parameters
    ----------
    amplitude : (m,) array
        ``a_max - a_min`` per step, m/s^2 (negative values are treated as 0).
    k : float
        Weinberg's constant.

    Returns
    -------
    (m,) array
    """
    return k * np.maximum(np.asarray(amplitude, dtype=np.float64), 0.0) ** 0.25


def step_lengths(amplitude, durations, k: float = WEINBERG_K,
                 cadence_exponent: float = CADENCE_EXPONENT,
                 window: int = CADENCE_WINDOW) -> np.ndarray:
    """Step lengths ``k (a_max - a_min)^(1/4) (d / 0.5 s)^b``, metres (module docstring).

    Parameters
    ----------
    amplitude : (m,) array
        ``a_max - a_min`` per step, m/s^2, in time order.
    durations : (m,) array
        Time since the previous step, s (:func:`detect_steps`), in time order.
    k : float
        Weinberg's constant (default :data:`WEINBERG_K`, fitted on ILC F4).
    cadence_exponent : float
        ``b`` (default :data:`CADENCE_EXPONENT`, fitted on ILC F4); 0 gives Weinberg's model.
    window : int
        The step interval ``d`` is the median of all ``durations`` (0, the default: one walk's
        steps) or their running median over this many steps.

    Returns
    -------
    (m,) array
    """
    lengths = weinberg_lengths(amplitude, k)
    d = np.asarray(durations, dtype=np.float64).reshape(-1)
    if cadence_exponent == 0 or d.size == 0:
        return lengths
    if window == 0:
        d = np.full(d.shape, float(np.median(d)))
    elif window > 1:
        d = ndimage.median_filter(d, size=int(window), mode="nearest")
    return lengths * (np.maximum(d, 1e-3) / REFERENCE_INTERVAL_S) ** cadence_exponent


# ----------------------------------------------------------------------------- heading


def _rotate(q, v) -> np.ndarray:
    """Rotate vectors (k, 3) by unit quaternions (k, 4) ``(w, x, y, z)``: ``R(q) v``."""
    w, u = q[:, :1], q[:, 1:]
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def _continuous(q) -> np.ndarray:
    """Flip signs so that consecutive quaternions (k, 4) lie in the same hemisphere."""
    if q.shape[0] < 2:
        return q
    flips = np.sign(np.einsum("ij,ij->i", q[1:], q[:-1]))
    flips[flips == 0] = 1.0
    return q * np.concatenate([[1.0], np.cumprod(flips)])[:, None]


#: Rows per block where a long series goes through (T, 3) and (T, 4) temporaries: memory
#: O(block), not O(T), on a walk of hours (results do not depend on it: the work is row by row).
_BLOCK = 1 << 16


def _blocks(n: int):
    """Slices of ``range(n)``, :data:`_BLOCK` rows each."""
    return (slice(s, min(n, s + _BLOCK)) for s in range(0, n, _BLOCK))


def _nlerp(orientation: Stream):
    """The orientation (k, 4) as a function of time: ``at(times)`` (T,) -> (T, 4), normalised
    linear interpolation ('nlerp') of the sign-continuous quaternions."""
    t, keep = np.unique(orientation.times, return_index=True)  # drop repeated timestamps
    q = _continuous(orientation.values)[keep]

    def at(times) -> np.ndarray:
        out = np.stack([np.interp(times, t, q[:, j]) for j in range(4)], axis=1)
        return out / np.linalg.norm(out, axis=1, keepdims=True)

    return at


def forward_yaw(quaternions) -> np.ndarray:
    """Yaw of the walking direction, (k, 4) ``(w, x, y, z)`` -> (k,) radians from east (ENU).

    The horizontal projection of the device axis ``y_dev - z_dev`` in the world frame: ahead of
    the walker with the phone held flat, upright, or anywhere between (module docstring).
    """
    q = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
    fwd = np.broadcast_to(np.array([0.0, 1.0, -1.0]), (q.shape[0], 3))
    f = _rotate(q, fwd)
    return np.arctan2(f[:, 1], f[:, 0])


def _need(streams: InertialStreams, names: Sequence[str], why: str) -> None:
    if not isinstance(streams, InertialStreams):
        raise WifiSlamError(f"PDR needs InertialStreams, got {type(streams).__name__}")
    missing = [n for n in names if getattr(streams, n) is None or len(getattr(streams, n)) < 2]
    if missing:
        many = len(missing) > 1
        raise WifiSlamError(f"{why} needs the {' and '.join(missing)} stream{'s' if many else ''}, "
                            f"which {'are' if many else 'is'} missing (or has under 2 samples)")


def heading_series(
    streams: InertialStreams,
    grid,
    heading: str = "fused",
    tau_s: float = TAU_S,
    handling=None,
) -> np.ndarray:
    """The walking direction at ``grid`` times, (T,) -> (T,) radians from east, unwrapped.

    Parameters
    ----------
    streams : InertialStreams
        ``orientation`` is needed for every source, ``gyro`` for ``"gyro"`` and ``"fused"``.
    grid : (T,) array
        Increasing, uniformly spaced times.
    heading : {"fused", "orientation", "gyro"}
        See the module docstring.
    tau_s : float
        Time constant of the complementary filter (``"fused"``), seconds.
    handling : (T,) bool array, optional
        Where the phone is being handled (:func:`handling_mask`): there the fused heading follows
        the orientation (filter gain 1), so that the gyro integrated through, e.g., a
        magnetometer-calibration figure-eight does not bias the walk that follows.

    Returns
    -------
    (T,) array
        Continuous (unwrapped) heading: take ``np.mod`` or ``np.angle(np.exp(1j * h))`` to wrap it.
    """
    if heading not in HEADINGS:
        raise WifiSlamError(f"heading must be one of {', '.join(HEADINGS)}; got {heading!r}")
    grid = np.asarray(grid, dtype=np.float64)
    need = ("orientation",) if heading == "orientation" else ("orientation", "gyro")
    _need(streams, need, f"heading='{heading}'")
    orientation_at = _nlerp(streams.orientation)
    psi = np.empty(grid.shape[0])
    for rows in _blocks(grid.shape[0]):
        psi[rows] = forward_yaw(orientation_at(grid[rows]))
    psi = np.unwrap(psi)
    if heading == "orientation":
        return psi
    gyro = streams.gyro
    t, keep = np.unique(gyro.times, return_index=True)
    rate = np.empty(t.shape[0])
    for rows in _blocks(t.shape[0]):
        rate[rows] = _yaw_rate(orientation_at(t[rows]), gyro.values[keep[rows]])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    g = np.interp(grid, t, integral)  # integrated at the gyro's own times: no aliasing
    offset = np.angle(np.exp(1j * (psi - g)))  # the orientation's yaw minus the gyro's, wrapped
    if heading == "gyro" or grid.size < 2:
        first = grid <= grid[0] + 2.0  # start from the orientation's mean yaw over the first 2 s
        return g + float(np.angle(np.mean(np.exp(1j * offset[first]))))
    alpha = np.full(grid.shape[0], min(1.0, (grid[1] - grid[0]) / float(tau_s)))
    if handling is not None:
        alpha[np.asarray(handling, dtype=bool)] = 1.0
    return g + _complementary(offset, alpha)


def _yaw_rate(q, omega) -> np.ndarray:
    """Rate about the world vertical, (k, 4) quaternions and (k, 3) rad/s -> (k,) rad/s.

    ``(R(q) omega)_z``: the gyro rate rotated from the phone frame to the world frame. (The yaw of
    a *tilted* forward axis also changes under rotations about horizontal axes; following that
    exactly made the headings worse on the F4 walks: the phone's sway while walking is not the
    walker turning.)
    """
    return _rotate(q, omega)[:, 2]


def _complementary(offset, alpha) -> np.ndarray:
    """``e[k] = e[k-1] + alpha[k] wrap(offset[k] - e[k-1])``, ``e[0] = offset[0]``: (T,) -> (T,).

    The complementary filter's correction term (module docstring), on the wrapped difference
    between the orientation's and the integrated gyro's yaw (so that a 2 pi jump of either does
    not make the filter turn a full circle). A plain loop, ~20 ms per 100 000 samples, over
    blocks of :data:`_BLOCK` samples (Python floats for a block at a time, not for the walk).
    """
    two_pi, pi = 2.0 * math.pi, math.pi
    out = np.empty(offset.shape[0])
    e = float(offset[0])
    for rows in _blocks(offset.shape[0]):
        block = []
        for o, a in zip(offset[rows].tolist(), alpha[rows].tolist()):
            e += a * ((o - e + pi) % two_pi - pi)
            block.append(e)
        out[rows] = block
    return out


def handling_mask(gyro: Stream | None, grid, rate: float | None = HANDLING_RATE,
                  window_s: float = 2.0, pad_s: float = 2.0) -> np.ndarray:
    """Where the phone is being turned about in the hand rather than carried: (T,) -> (T,) bool.

    True where the mean gyro rate ``|omega|`` over ``window_s`` exceeds ``rate`` (rad/s), widened
    by ``pad_s`` on each side. Walking, turns included, stays below ~2.5 rad/s (2 s mean, ILC F4
    and F5 at most 2.4 and 3.1); the magnetometer-calibration figure-eight that starts every IPIN
    2023 log is ~5 rad/s. All False without a gyroscope or with ``rate=None``.
    """
    grid = np.asarray(grid, dtype=np.float64)
    if gyro is None or len(gyro) < 2 or rate is None or grid.size < 2:
        return np.zeros(grid.shape[0], dtype=bool)
    t, keep = np.unique(gyro.times, return_index=True)
    norm = np.interp(grid, t, np.linalg.norm(gyro.values[keep], axis=1))
    dt = grid[1] - grid[0]
    mean = ndimage.uniform_filter1d(norm, max(1, int(round(window_s / dt))), mode="nearest")
    pad = 2 * int(round(pad_s / dt)) + 1
    return ndimage.maximum_filter1d((mean > rate).astype(np.uint8), pad, mode="nearest") > 0


# ----------------------------------------------------------------------------- the track


def pdr(
    streams: InertialStreams,
    *,
    k: float = WEINBERG_K,
    cadence_exponent: float = CADENCE_EXPONENT,
    cadence_window: int = CADENCE_WINDOW,
    scale: float = 1.0,
    heading: str = "fused",
    tau_s: float = TAU_S,
    handling_rate: float | None = HANDLING_RATE,
    rate_hz: float = 100.0,
    cutoff_hz: float = 3.0,
    min_interval_s: float = 0.33,
    prominence: float = 0.6,
    min_run: int = MIN_RUN,
    regularity: float | None = REGULARITY,
    length_sd: float = LENGTH_SD,
    heading_sd: float = HEADING_SD,
) -> PdrTrack:
    """Dead-reckon one walk: steps, Weinberg lengths and headings integrated from ``(0, 0)``.

    Parameters
    ----------
    streams : InertialStreams
        One walk's streams: ``accel`` always, plus ``orientation`` (and ``gyro`` for ``"fused"`` and
        ``"gyro"``) for the heading.
    k, cadence_exponent, cadence_window
        The step-length model (:func:`step_lengths`; :data:`WEINBERG_K` and
        :data:`CADENCE_EXPONENT` fitted on ILC F4, :data:`CADENCE_WINDOW`: the walk's median).
    scale : float
        Per-walk step length factor (1 = none), for a model to learn.
    heading : {"fused", "orientation", "gyro"}
        Heading source (module docstring).
    tau_s : float
        Complementary filter time constant (:data:`TAU_S`).
    handling_rate : float or None
        Gyro rate (rad/s, 2 s mean) above which the phone counts as handled, not carried
        (:func:`handling_mask`): no step is counted there and the fused heading follows the
        orientation. None: never.
    rate_hz, cutoff_hz, min_interval_s, prominence, min_run, regularity
        Step detection (:func:`detect_steps`).
    length_sd, heading_sd : float
        The noise model stored in the track for :func:`displacements_at`.

    Returns
    -------
    PdrTrack

    Raises
    ------
    WifiSlamError
        A stream the chosen method needs is missing, or a parameter is out of range.
    """
    if heading not in HEADINGS:
        raise WifiSlamError(f"heading must be one of {', '.join(HEADINGS)}; got {heading!r}")
    need = ("accel", "orientation") if heading == "orientation" else ("accel", "orientation", "gyro")
    _need(streams, need, f"PDR with heading='{heading}'")
    for name, value in (("k", k), ("scale", scale), ("tau_s", tau_s), ("rate_hz", rate_hz),
                        ("cutoff_hz", cutoff_hz), ("min_interval_s", min_interval_s)):
        if not (np.isfinite(value) and value > 0):
            raise WifiSlamError(f"pdr: {name} must be a positive number, got {value!r}")
    if not cutoff_hz < rate_hz / 2:
        raise WifiSlamError(f"pdr: cutoff_hz ({cutoff_hz}) must be below rate_hz / 2 "
                            f"({rate_hz / 2})")
    if length_sd < 0 or heading_sd < 0 or prominence < 0:
        raise WifiSlamError("pdr: length_sd, heading_sd and prominence must not be negative")
    accel = streams.accel
    times, durations, amplitude = detect_steps(
        accel, rate_hz=rate_hz, cutoff_hz=cutoff_hz, min_interval_s=min_interval_s,
        prominence=prominence, min_run=min_run, regularity=regularity,
    )
    if not (np.isfinite(cadence_exponent) and int(cadence_window) >= 0):
        raise WifiSlamError("pdr: cadence_exponent must be a number and cadence_window a "
                            f"non-negative integer; got {cadence_exponent!r}, {cadence_window!r}")
    lengths = scale * step_lengths(amplitude, durations, k, cadence_exponent, int(cadence_window))
    if times.size:
        grid = _uniform_grid(min(accel.times[0], times[0] - durations[0]), accel.times[-1], rate_hz)
        handled = handling_mask(streams.gyro, grid, handling_rate)
        if handled.any():
            walking = ~handled[np.clip(np.round((times - grid[0]) * rate_hz).astype(int), 0,
                                       grid.size - 1)]
            times, durations, lengths = times[walking], durations[walking], lengths[walking]
    if times.size:
        h = heading_series(streams, grid, heading=heading, tau_s=tau_s, handling=handled)
        # mean heading over each step's duration: the cumulative integral of h, differenced
        cum = np.concatenate([[0.0], np.cumsum(0.5 * (h[1:] + h[:-1]) * np.diff(grid))])
        t0 = times - durations
        headings = ((np.interp(times, grid, cum) - np.interp(t0, grid, cum))
                    / np.maximum(durations, 1e-9))
        short = durations < 1e-6
        headings[short] = np.interp(times[short], grid, h)
        headings = np.angle(np.exp(1j * headings))
    else:
        headings = np.zeros(0)
    steps = lengths[:, None] * np.stack([np.cos(headings), np.sin(headings)], axis=1)
    positions = np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return PdrTrack(
        step_times=times, step_durations=durations, step_lengths=lengths, step_headings=headings,
        positions=positions, start_time=float(accel.times[0]), end_time=float(accel.times[-1]),
        length_sd=float(length_sd), heading_sd=float(heading_sd), heading=heading,
    )


def pdr_trace(trace, **options) -> list[PdrTrack | None]:
    """One :class:`PdrTrack` per walk of a :class:`~wifislam.data.trace.ScanTrace`.

    ``options`` go to :func:`pdr`. A walk without inertial streams (its ``trace.inertial`` entry is
    None) gets None.

    Raises
    ------
    WifiSlamError
        The trace has no inertial streams at all, or a walk's streams lack what :func:`pdr` needs
        (the message names the walk).
    """
    inertial = tuple(getattr(trace, "inertial", ()) or ())
    if not inertial:
        raise WifiSlamError(f"trace '{getattr(trace, 'name', '?')}' has no inertial streams: PDR "
                            "needs a file with accelerometer, gyroscope and orientation samples")
    names = tuple(getattr(trace, "segment_names", ())) or tuple(map(str, range(len(inertial))))
    tracks: list[PdrTrack | None] = []
    for name, streams in zip(names, inertial):
        if streams is None:
            tracks.append(None)
            continue
        try:
            tracks.append(pdr(streams, **options))
        except WifiSlamError as exc:
            raise WifiSlamError(f"walk '{name}': {exc}") from None
    return tracks


def _knots(track: PdrTrack) -> tuple[np.ndarray, np.ndarray]:
    """Times (2m + 2,) and values (2m + 2, 4) to interpolate linearly in time: x, y and the
    cumulative sums of ``L_i^2`` and of ``L_i``."""
    lengths = track.step_lengths
    cum = np.concatenate([np.zeros((1, 4)), np.column_stack(
        [track.positions[1:], np.cumsum(lengths**2), np.cumsum(lengths)])])
    t = np.empty(2 * track.n_steps + 2)
    v = np.empty((2 * track.n_steps + 2, 4))
    t[0], v[0] = min(track.start_time, track.step_times[0] - track.step_durations[0]
                     if track.n_steps else track.start_time), cum[0]
    t[1:-1:2] = track.step_times - track.step_durations  # each step starts where the last ended
    v[1:-1:2] = cum[:-1]
    t[2::2] = track.step_times
    v[2::2] = cum[1:]
    t[-1], v[-1] = max(track.end_time, t[-2]), cum[-1]
    return t, v


def positions_at(track: PdrTrack, times) -> np.ndarray:
    """The track's position at ``times`` (n,) -> (n, 2) metres.

    Each step moves at constant speed over ``[step_time - step_duration, step_time]``; the position
    is ``(0, 0)`` before the first step and constant after the last.
    """
    t, v = _knots(track)
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    return np.stack([np.interp(times, t, v[:, 0]), np.interp(times, t, v[:, 1])], axis=1)


def displacements_at(
    track: PdrTrack | Sequence[PdrTrack | None],
    scan_times,
    segment=None,
    var_floor: float = 0.01,
) -> tuple[np.ndarray, np.ndarray]:
    """Each scan's PDR displacement from the previous scan of the same walk, with a variance.

    Noise model: each step ``i`` (length ``L_i``) has an independent length error of sd
    ``length_sd * L_i``, and the steps between two scans share one heading error of sd
    ``heading_sd`` radians (heading errors change slowly: magnetic disturbance, gyro drift), a
    cross-track error of sd ``heading_sd * D`` with ``D = sum_i L_i`` the distance walked. The
    expected squared error of a displacement is then::

        length_sd^2 sum_i L_i^2 + heading_sd^2 (sum_i L_i)^2

    over the steps (fractions of a step, by time, at either end) taken between the two scans, and
    ``var`` is half of it (an isotropic variance per coordinate, m^2) plus ``var_floor``. It grows
    with the steps taken, and is ``var_floor`` for a walker standing still. The defaults (10 %,
    0.25 rad) were chosen on ILC F4 (module docstring); they are stored in the track (:func:`pdr`'s
    ``length_sd``, ``heading_sd``). Errors of successive displacements are in truth correlated
    (a heading error outlasts one scan interval); the variance treats them as independent.

    Parameters
    ----------
    track : PdrTrack, or a sequence of PdrTrack (or None), one per walk
        With a sequence, scans of walk ``s`` use ``track[s]``; a None entry (a walk without inertial
        streams) gives displacement 0 with infinite variance (no information).
    scan_times : (n,) array
        Scan times on the streams' clock, non-decreasing within each walk.
    segment : (n,) int array, optional
        Walk of each scan (``ScanTrace.segment``); default: all one walk.
    var_floor : float
        Added to every variance, m^2 (timing and step-detection slack).

    Returns
    -------
    d : (n, 2) array
        Displacement (x east, y north, metres) since the previous scan of the same walk; 0 for a
        walk's first scan.
    var : (n,) array
        Per-coordinate variance of ``d``, m^2 (``var_floor`` for a walk's first scan).
    """
    times = np.asarray(scan_times, dtype=np.float64).reshape(-1)
    n = times.shape[0]
    seg = np.zeros(n, dtype=np.int64) if segment is None else np.asarray(segment).reshape(-1)
    if seg.shape != (n,):
        raise WifiSlamError(f"segment must have shape ({n},), got {seg.shape}")
    if not np.isfinite(times).all():
        raise WifiSlamError("scan_times must be finite")
    tracks = [track] if isinstance(track, PdrTrack) else list(track)
    single = isinstance(track, PdrTrack)
    d = np.zeros((n, 2))
    var = np.full(n, float(var_floor))
    for s in np.unique(seg):
        idx = np.flatnonzero(seg == s)
        if single:
            tr = tracks[0]
        else:
            if not 0 <= s < len(tracks):
                raise WifiSlamError(f"segment {s} has no track ({len(tracks)} tracks given)")
            tr = tracks[s]
        t = times[idx]
        if (np.diff(t) < 0).any():
            raise WifiSlamError(f"scan times must not decrease within a walk (segment {s})")
        if tr is None:
            var[idx[1:]] = np.inf
            continue
        kt, kv = _knots(tr)
        cum = np.stack([np.interp(t, kt, kv[:, j]) for j in range(4)], axis=1)
        step = np.diff(cum, axis=0)
        d[idx[1:]] = step[:, :2]
        var[idx[1:]] += 0.5 * (tr.length_sd**2 * step[:, 2] + tr.heading_sd**2 * step[:, 3] ** 2)
    return d, var
