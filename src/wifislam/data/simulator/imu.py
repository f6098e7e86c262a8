"""The simulated phone IMU: accelerometer, gyroscope, orientation and magnetometer of a walk.

:func:`~.simulation.simulate` with ``imu=True`` gives every walk an
:class:`~wifislam.data.inertial.InertialStreams`, sampled at ``imu_rate_hz`` (default 50 Hz, a
phone's usual rate) from the first to the last scan on the scans' clock, generated from the walk's
**true continuous path** (:class:`~.walk._WalkPath`: constant speed between two scans along the
route with its lateral wander, so the path passes exactly through the scan positions). Frames:
the floor frame (x, y of the trace, z up) is the true world frame; the phone's axes are Android's
(x right, y to the top, z out of the screen). Every number below is a key of :data:`IMU_DEFAULTS`
(override any of them with ``imu_params``); where it comes from is in brackets.

**The path.** The path is smoothed in time with a Gaussian of ``turn_s`` = 0.4 s (a walker turns
a corridor corner in ~1-2 s, peak yaw rate ~1.5-2 rad/s), which moves it by at most ~0.1-0.2 m at
the corners. Its velocity gives the direction of travel ``theta(t)`` and its second derivative the
horizontal (turning, speeding up) acceleration.

**Steps.** A walker's step length at speed ``v`` is ``L = L_w sqrt(v / step_speed)``: a constant
*walk ratio* ``L / cadence`` (Sekiya & Nagasaki 1998, Gait & Posture 7:225-227: ~0.0064 m per
step/min, i.e. 0.38 m s, for adults), so ``L_w`` = ``step_length`` = 0.70 m at ``step_speed`` =
1.3 m/s is 1.86 steps/s (ILC phones: ~1.9 steps/s, notes.md); 0.6 m/s (the demo) is 0.48 m at
1.26 steps/s, and the UW robot's 0.385 m/s (:func:`~.simulation.simulate`'s default pace) would be
0.38 m at ~1 step/s, slower than people walk and at the edge of what a step detector accepts: use
``speed`` >= 0.6 for a person. ``L_w`` varies per walker (``step_length_sd`` = 7 %: body height
sd ~4 %, step length ~0.41-0.45 x height) and each step by ``step_sd`` = 3 % (stride length
variability of healthy adults, 2-4 %; Hausdorff, J. Neuroeng. Rehabil. 2:19, 2005). Steps are laid
along the walk's arc length, so their times follow the walk's own speed changes.

**Accelerometer.** Per step, the vertical acceleration is ``A (cos 2 pi phi + 0.3 cos 4 pi phi)``
(``phi`` the step phase, 0 at heel strike: a sharp peak at heel strike, a flat trough in
mid-stance) plus a heel-strike transient ``0.3 A e^(-tau / 0.03 s) (cos w tau - sin w tau / (w 0.03 s))``
(``w = 2 pi 15 Hz``: a damped 15 Hz ring starting with a jump, of zero net impulse). The
amplitude is chosen so that the 3 Hz low-passed peak-to-peak (the filter with which Weinberg's K
was measured: a zero-phase 4th-order Butterworth, as in :mod:`wifislam.walks.pdr`) is
``(L / (K_w (d / 0.5 s)^b))^4 e^eta``: the step-length model of :mod:`wifislam.walks.pdr`
(Weinberg, AN-602, 2002, times a cadence term of the step interval ``d``, ``b`` =
:data:`~wifislam.walks.pdr.CADENCE_EXPONENT`) run backwards, with the walker's ``K_w`` =
``weinberg_k`` 0.385 (:data:`~wifislam.walks.pdr.WEINBERG_K`) x ``L_w / step_length`` x
(1 + ``weinberg_k_sd`` 6 % N(0, 1)). The factor ``L_w / step_length``
makes a walker's bounce independent of their leg length (a taller walker's steps are longer for
the same bounce); the walks' spread of log bounce is then 4 x 6 % = 0.24, as on ILC F4 and F5
(0.22; IPIN 0.12), where independent draws of ``L_w`` and ``K_w`` gave 0.37 and left the
shortest-stepping walkers below the step detector's threshold. The 6 % is the spread of the
per-walk scales that best fit the IPIN 2023 walks' and the longer ILC F5 walks' PDR tracks to
their truth, 6.1 % and 6.7 % (estimation noise included; ``benchmarks/pdr_accuracy.py``'s "scale
fitted"), so a PDR with one K has a per-walk step-length scale error of ~6 %. (Without the
cadence term the fitted K was ~0.37 on ILC and ~0.44 on IPIN, notes.md: that gap is the cadence
term's.) ``eta ~ N(0, amplitude_sd = 0.2)`` is a per-step scatter (5 % in length).
Horizontally: a forward surge
``0.35 A sin 2 pi phi`` and a lateral sway ``0.25 A sin(pi phi)`` at the stride frequency (half the
step rate: left and right feet), the path's own acceleration, and hand/body *motion noise*,
band-limited 0.3-5 Hz with ``motion_noise`` = 0.2 m/s^2 per axis. The sensor adds white noise of
``accel_noise_density`` = 150 ug/sqrt(Hz) (0.0015 m/s^2/sqrt(Hz), a phone MEMS accelerometer's
datasheet figure, e.g. Bosch BMI160 180 ug/sqrt(Hz)) and a per-walk bias of sd ``accel_bias`` =
0.05 m/s^2 per axis. The sample is ``R_F^T (a + (0, 0, g))`` (specific force in the phone frame,
g = 9.80665), with ``R_F`` the phone's true attitude.

**Attitude.** The phone is held *flat* (pitch ``flat_pitch_deg`` = 20 deg from horizontal, screen
up, top ahead) or *upright* (``upright_pitch_deg`` = 75 deg, in front of the face): a walk starts
upright with probability ``upright_fraction`` = 0.5 and changes pose after exponential dwell times
of mean ``pose_dwell_s`` = 90 s (each change ~1.5 s, ~1 rad/s: below any 'handling' threshold).
On top: a slow wobble of pitch and roll (sd ``attitude_wobble_deg`` = 5 deg, time scale 5 s), a
slow yaw misalignment of the phone against the walking direction (sd ``yaw_misalignment_deg`` =
3 deg, time scale 20 s) and the body's sway per stride (yaw ``sway_deg`` = 3 deg at the stride
frequency, pitch 1.5 deg at the step frequency, roll 2 deg at the stride frequency; the pelvis
turns +-4-5 deg per stride). ``R_F = Rz(theta + misalignment + sway - 90 deg) Rx(pitch) Ry(roll)``.

**Gyroscope.** The true body rate of ``R_F`` (analytic, from the angles' derivatives) plus a
per-walk bias, each phone axis log-uniform in ``gyro_bias_dps`` = 0.05-1.0 deg/s (median
0.22) with a random sign (some IPIN phones show 1-2 deg/s, notes.md; on the short ILC walks the gyro
alone was the best heading, i.e. small biases there), slowly random-walking by
``gyro_bias_walk_dps`` = 0.002 deg/s per sqrt(s), and white noise of ``gyro_noise_density_dps`` =
0.01 deg/s/sqrt(Hz) (BMI160: 0.007). A constant bias in the phone frame is a different yaw bias
flat and upright.

**Orientation.** The unit quaternion (w, x, y, z) of ``Rtilt Rz(e(t)) R_F`` (phone -> magnetic
east-north-up): ``e = delta + d(t) + noise``, with ``delta`` the walk's constant magnetic offset of
``heading_offset_deg`` = 6-12 deg (uniform, random sign: the magnetic heading puts a walk 6-12 deg
from the floor frame, notes.md), ``d`` the building's magnetic disturbance along the path (a smooth
random field over the floor, shared by the walks of one seed: sd ``magnetic_disturbance_deg`` =
5 deg, length scale ``magnetic_length_m`` = 3 m; steel and electronics) seen through the sensor
fusion's lag (first order, ``orientation_lag_s`` = 2 s), and white noise ``orientation_noise_deg``
= 0.5 deg; ``Rtilt`` a slow tilt error (sd ``tilt_noise_deg`` = 0.3 deg per horizontal axis, time
scale 2 s). The accelerometer then equals ``R^T (a_world + g)`` for the reported ``R`` (world =
magnetic frame) up to the tilt error.

**Magnetometer** (``magnet`` = True). Earth's field in the reported world frame, ``field_ut`` =
50 uT at inclination ``inclination_deg`` = 65 deg (mid-latitudes; Seattle ~53 uT, 69 deg), i.e.
``(0, 50 cos 65, -50 sin 65)`` uT, in the phone frame by the reported orientation (so consistent
with it: the orientation's yaw error is the field's disturbance), plus ``magnet_noise_ut`` = 0.4 uT
white noise.

Randomness: the disturbance field comes from one generator per seed and the rest from one per walk
(:func:`~.simulation.simulate` spawns them apart from the WiFi streams, so ``imu=True`` changes no
WiFi reading or position); the draws of a walk are made in a fixed order.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy import ndimage, signal

from ..inertial import InertialStreams, Stream
from ...defaults import CADENCE_EXPONENT, REFERENCE_INTERVAL_S, WEINBERG_K
from .walk import _WalkPath

__all__ = ["IMU_DEFAULTS", "GRAVITY"]

#: Standard gravity, m/s^2.
GRAVITY = 9.80665

#: The IMU model's parameters (module docstring for each and where it comes from); ``imu_params``
#: of :func:`~.simulation.simulate` overrides any of them. A pair is a range to draw from per walk
#: (uniform; log-uniform for ``gyro_bias_dps``).
IMU_DEFAULTS = {
    # the path
    "turn_s": 0.4,
    # steps
    "step_length": 0.70,
    "step_speed": 1.3,
    "step_length_sd": 0.07,
    "step_sd": 0.03,
    "weinberg_k": WEINBERG_K,
    "weinberg_k_sd": 0.06,
    "amplitude_sd": 0.2,
    # accelerometer
    "motion_noise": 0.2,
    "accel_noise_density": 0.0015,
    "accel_bias": 0.05,
    # attitude
    "upright_fraction": 0.5,
    "pose_dwell_s": 90.0,
    "flat_pitch_deg": 20.0,
    "upright_pitch_deg": 75.0,
    "attitude_wobble_deg": 5.0,
    "yaw_misalignment_deg": 3.0,
    "sway_deg": 3.0,
    # gyroscope
    "gyro_bias_dps": (0.05, 1.0),  # log-uniform
    "gyro_bias_walk_dps": 0.002,
    "gyro_noise_density_dps": 0.01,
    # orientation
    "heading_offset_deg": (6.0, 12.0),
    "magnetic_disturbance_deg": 5.0,
    "magnetic_length_m": 3.0,
    "orientation_lag_s": 2.0,
    "orientation_noise_deg": 0.5,
    "tilt_noise_deg": 0.3,
    # magnetometer
    "magnet": True,
    "field_ut": 50.0,
    "inclination_deg": 65.0,
    "magnet_noise_ut": 0.4,
}

_PAD_S = 3.0        # the path is evaluated this far beyond the first and last scan, for smoothing
_N_FIELD = 48       # random Fourier features of the magnetic disturbance field
_HARMONIC = 0.3     # the second harmonic of the vertical step waveform
_SURGE, _SWAY = 0.35, 0.25   # forward and lateral step accelerations, relative to the vertical
_HEEL, _HEEL_TAU, _HEEL_HZ = 0.3, 0.03, 15.0  # heel-strike transient: amplitude, decay, frequency
_CUTOFF_HZ = 3.0    # the low-pass of Weinberg's K (module docstring)
_DEG = math.pi / 180.0


def imu_params(params: dict | None) -> dict:
    """:data:`IMU_DEFAULTS` updated with ``params`` (a TypeError names unknown keys)."""
    params = dict(params or {})
    unknown = set(params) - set(IMU_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown imu_params {sorted(unknown)}; known: {sorted(IMU_DEFAULTS)}")
    return {**IMU_DEFAULTS, **params}


# ----------------------------------------------------------------------------- quaternions


def _q_axis(angle, axis: int) -> np.ndarray:
    """Quaternions (k, 4) of rotations by ``angle`` (k,) about the x (0), y (1) or z (2) axis."""
    angle = np.asarray(angle, dtype=np.float64)
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(angle / 2)
    q[..., 1 + axis] = np.sin(angle / 2)
    return q


def _q_mul(a, b) -> np.ndarray:
    """Hamilton products (k, 4) x (k, 4), (w, x, y, z)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw],
                    axis=-1)


def _rotate(q, v, inverse: bool = False) -> np.ndarray:
    """``R(q) v`` (or ``R(q)^T v``) for quaternions (k, 4) and vectors (k, 3)."""
    w, u = q[:, :1], (-q[:, 1:] if inverse else q[:, 1:])
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def _rot_x(angle, v) -> np.ndarray:
    """``Rx(angle)^T v`` for (k,) angles and (k, 3) vectors."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([v[:, 0], c * v[:, 1] + s * v[:, 2], -s * v[:, 1] + c * v[:, 2]], axis=1)


def _rot_y(angle, v) -> np.ndarray:
    """``Ry(angle)^T v`` for (k,) angles and (k, 3) vectors."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[:, 0] - s * v[:, 2], v[:, 1], s * v[:, 0] + c * v[:, 2]], axis=1)


# ----------------------------------------------------------------------------- random processes


def _smooth_noise(rng: np.random.Generator, n: int, scale_samples: float) -> np.ndarray:
    """(n,) stationary Gaussian noise of unit sd and a Gaussian correlation of ``scale_samples``."""
    z = rng.standard_normal(n)
    sigma = max(float(scale_samples), 1e-9)
    if sigma < 0.5:
        return z
    return ndimage.gaussian_filter1d(z, sigma, mode="wrap") * math.sqrt(2.0 * math.sqrt(math.pi) * sigma)


def _band_noise(rng: np.random.Generator, shape, rate_hz: float, low: float, high: float) -> np.ndarray:
    """Noise of unit sd band-limited to ``low``-``high`` Hz (a 2nd-order Butterworth), per column."""
    z = rng.standard_normal(shape)
    high = min(high, 0.45 * rate_hz)
    sos = signal.butter(2, [low, high], btype="band", fs=rate_hz, output="sos")
    x = signal.sosfilt(sos, z, axis=0)
    return x / max(float(x.std()), 1e-12)


def _lowpass_gain(f) -> np.ndarray:
    """Gain of the zero-phase 4th-order Butterworth low-pass at :data:`_CUTOFF_HZ`."""
    return 1.0 / (1.0 + (np.asarray(f) / _CUTOFF_HZ) ** 8)


def _filtered_pp(f) -> np.ndarray:
    """Peak-to-peak of the low-passed step waveform of unit amplitude at step rates ``f`` (k,)."""
    phi = np.linspace(0.0, 1.0, 129)[None, :]
    f = np.asarray(f, dtype=np.float64)[:, None]
    w = (_lowpass_gain(f) * np.cos(2 * np.pi * phi)
         + _HARMONIC * _lowpass_gain(2 * f) * np.cos(4 * np.pi * phi))
    return w.max(axis=1) - w.min(axis=1)


class _MagneticField:
    """The building's magnetic heading disturbance over the floor: a smooth random field of unit sd
    (random Fourier features, Gaussian kernel), shared by the walks of one seed."""

    def __init__(self, rng: np.random.Generator):
        self.freq = rng.standard_normal((_N_FIELD, 2))
        self.phase = rng.uniform(0.0, 2 * np.pi, _N_FIELD)

    def __call__(self, xy, length_m: float) -> np.ndarray:
        arg = np.asarray(xy) @ (self.freq.T / max(length_m, 1e-9)) + self.phase
        return math.sqrt(2.0 / _N_FIELD) * np.cos(arg).sum(axis=1)


def _uniform(rng: np.random.Generator, value, log: bool = False) -> float:
    """A draw from a ``(low, high)`` pair (uniform, or log-uniform with ``log``), or the value
    itself (the draw is made either way)."""
    u = rng.uniform()
    if isinstance(value, (tuple, list)):
        lo, hi = float(value[0]), float(value[1])
        if log and lo > 0 and hi > 0:
            return float(lo * (hi / lo) ** u)
        return lo + (hi - lo) * u
    return float(value)


# ----------------------------------------------------------------------------- one walk


class _Walker(NamedTuple):
    """The per-walk constants of :func:`_draw_walker`: ``step_length`` (``L_w``, m),
    ``weinberg_k`` (``K_w``), ``heading_offset`` (rad), ``gyro_bias`` (3,) rad/s and
    ``accel_bias`` (3,) m/s^2 (phone axes), ``upright`` (the starting pose), ``step_phase0``
    (the phase of the first step at the start, 0..1), ``foot`` (+-1: the side of the first
    sway) and ``sway_phase`` (3,) rad (yaw, pitch, roll sway)."""

    step_length: float
    weinberg_k: float
    heading_offset: float
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    upright: bool
    step_phase0: float
    foot: float
    sway_phase: np.ndarray


def _draw_walker(rng: np.random.Generator, p: dict) -> _Walker:
    """The walk's constants, drawn from ``rng`` in a fixed order (module docstring: Steps,
    Accelerometer, Gyroscope, Orientation)."""
    step_length = p["step_length"] * max(1.0 + p["step_length_sd"] * rng.standard_normal(), 0.3)
    k_w = (p["weinberg_k"] * step_length / p["step_length"]
           * max(1.0 + p["weinberg_k_sd"] * rng.standard_normal(), 0.3))
    offset = _uniform(rng, p["heading_offset_deg"]) * _DEG * rng.choice([-1.0, 1.0])
    bias0 = np.array([_uniform(rng, p["gyro_bias_dps"], log=True) for _ in range(3)]) * _DEG
    bias0 = bias0 * rng.choice([-1.0, 1.0], size=3)
    accel_bias = p["accel_bias"] * rng.standard_normal(3)
    upright = rng.uniform() < p["upright_fraction"]
    step_phase0 = rng.uniform()
    foot = rng.choice([-1.0, 1.0])
    sway_phase = rng.uniform(0.0, 2 * np.pi, 3)
    return _Walker(step_length, k_w, offset, bias0, accel_bias, upright, step_phase0, foot,
                   sway_phase)


def _sample_grid(path: _WalkPath, rate_hz: float) -> tuple[np.ndarray, slice, int]:
    """``(tp, inner, pad)``: the (m,) sample times (s, the scans' clock) at ``rate_hz`` from
    :data:`_PAD_S` before the first scan to as long after the last, ``tp[inner]`` the samples
    from the first scan to the last (none after it) and ``pad`` the samples before them."""
    t_first, t_last = float(path.times[0]), float(path.times[-1])
    n = int(math.floor((t_last - t_first) * rate_hz + 1e-9)) + 1
    if n > 1 and t_first + (n - 1) / rate_hz > t_last:
        n -= 1  # no sample after the last scan
    pad = int(math.ceil(_PAD_S * rate_hz))
    tp = t_first + np.arange(-pad, n + pad) / rate_hz
    return tp, slice(pad, pad + n), pad


def _smoothed_path(path: _WalkPath, tp: np.ndarray, rate_hz: float, turn_s: float):
    """``(arc, xy, acc_h, theta)`` at the (m,) times ``tp``: the arc length (m,) m, the path
    (m, 2) m smoothed with a Gaussian of ``turn_s`` seconds, its horizontal acceleration (m, 2)
    m/s^2 and the direction of travel (m,) rad (unwrapped)."""
    dt = 1.0 / rate_hz
    arc = path.arc_at(tp)
    xy = ndimage.gaussian_filter1d(path.xy(arc), turn_s * rate_hz, axis=0, mode="nearest")
    vel = np.gradient(xy, dt, axis=0)
    acc_h = np.gradient(vel, dt, axis=0)
    theta = np.unwrap(np.arctan2(vel[:, 1], vel[:, 0]))
    return arc, xy, acc_h, theta


def _step_bounds(path: _WalkPath, arc: np.ndarray, walker: _Walker, rng: np.random.Generator,
                 p: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(bounds, eta)``: the arc lengths (k + 1,) m of the heel strikes over ``arc`` (step ``i``
    from ``bounds[i]`` to ``bounds[i + 1]``, ``L = L_w sqrt(v / step_speed) (1 + step_sd eps)``
    at the walk's speed ``v`` there) and the per-step amplitude scatter draws ``eta`` (at least
    k,), N(0, 1) clipped to +-3; the first step starts ``step_phase0`` of a step before ``arc[0]``."""
    step_length = walker.step_length
    arc0, arc1 = float(arc[0]), float(arc[-1])
    v_min = float(np.min(np.diff(path.arc) / np.diff(path.times)))
    l_min = 0.5 * step_length * math.sqrt(v_min / p["step_speed"])
    n_max = int(math.ceil((arc1 - arc0) / l_min)) + 4
    eps = np.clip(rng.standard_normal(n_max), -3.0, 3.0)
    eta = np.clip(rng.standard_normal(n_max), -3.0, 3.0)
    knots_s, knots_t = path.arc, path.times
    speeds = np.diff(knots_s) / np.diff(knots_t)
    s = arc0 - walker.step_phase0 * step_length * math.sqrt(speeds[0] / p["step_speed"])
    bounds = [s]
    k = 0
    while s <= arc1 and k < n_max:
        j = min(max(int(np.searchsorted(knots_s, s, side="right")) - 1, 0), speeds.size - 1)
        length = step_length * math.sqrt(speeds[j] / p["step_speed"]) * (1.0 + p["step_sd"] * eps[k])
        s += length
        bounds.append(s)
        k += 1
    return np.asarray(bounds), eta


def _step_accelerations(tp: np.ndarray, t_bounds: np.ndarray, lengths: np.ndarray,
                        eta: np.ndarray, walker: _Walker, p: dict):
    """``(phi, a_vert, a_fwd, a_lat)`` at the (m,) times ``tp``: the step phase (m,) (step ``i``
    from ``i`` at heel strike ``t_bounds[i]`` to ``i + 1``) and the step's vertical, forward and
    lateral accelerations (m,) m/s^2, whose amplitude gives each step of ``lengths`` (k,) m its
    Weinberg bounce (module docstring: Accelerometer)."""
    rate = 1.0 / np.diff(t_bounds)
    cadence = (np.diff(t_bounds) / REFERENCE_INTERVAL_S) ** CADENCE_EXPONENT
    pp = (lengths / (walker.weinberg_k * cadence)) ** 4 * np.exp(p["amplitude_sd"] * eta[: lengths.size])
    amp = pp / _filtered_pp(rate)  # the step's waveform amplitude, at its ending heel strike
    amp_t = np.interp(tp, t_bounds[1:], amp)
    phi = np.interp(tp, t_bounds, np.arange(t_bounds.size, dtype=np.float64))
    last = np.clip(np.searchsorted(t_bounds, tp, side="right") - 1, 0, t_bounds.size - 1)
    tau = np.maximum(tp - t_bounds[last], 0.0)  # time since the last heel strike
    wt = 2 * np.pi * _HEEL_HZ * tau
    heel = _HEEL * amp_t * np.exp(-tau / _HEEL_TAU) * (np.cos(wt) - np.sin(wt) / (2 * np.pi * _HEEL_HZ
                                                                                   * _HEEL_TAU))
    a_vert = amp_t * (np.cos(2 * np.pi * phi) + _HARMONIC * np.cos(4 * np.pi * phi)) + heel
    a_fwd = _SURGE * amp_t * np.sin(2 * np.pi * phi)
    a_lat = walker.foot * _SWAY * amp_t * np.sin(np.pi * phi)
    return phi, a_vert, a_fwd, a_lat


def _attitude(rng: np.random.Generator, tp: np.ndarray, phi: np.ndarray, theta: np.ndarray,
              walker: _Walker, rate_hz: float, p: dict):
    """``(psi, pitch, roll, q_true)``: the phone's true yaw, pitch and roll (m,) rad at the times
    ``tp`` (pose, wobble, misalignment against the direction of travel ``theta`` and the sway of
    the step phase ``phi``) and its attitude ``R_F = Rz(psi) Rx(pitch) Ry(roll)`` as (m, 4)
    quaternions, phone -> floor frame (module docstring: Attitude)."""
    m = tp.size
    duration = tp[-1] - tp[0]
    n_switch = int(math.ceil(3 * duration / max(p["pose_dwell_s"], 1e-9))) + 3
    switches = tp[0] + np.cumsum(rng.exponential(p["pose_dwell_s"], n_switch))
    state = (np.searchsorted(switches, tp, side="right") + int(walker.upright)) % 2
    state = ndimage.gaussian_filter1d(state.astype(np.float64), 0.4 * rate_hz, mode="nearest")
    pitch = (p["flat_pitch_deg"] + (p["upright_pitch_deg"] - p["flat_pitch_deg"]) * state) * _DEG
    pitch = pitch + p["attitude_wobble_deg"] * _DEG * _smooth_noise(rng, m, 5.0 * rate_hz)
    roll = p["attitude_wobble_deg"] * _DEG * _smooth_noise(rng, m, 5.0 * rate_hz)
    misalign = p["yaw_misalignment_deg"] * _DEG * _smooth_noise(rng, m, 20.0 * rate_hz)
    sway = p["sway_deg"] * _DEG
    sway_phase = walker.sway_phase
    yaw_sway = sway * np.sin(np.pi * phi + sway_phase[0])
    pitch = pitch + 0.5 * sway * np.sin(2 * np.pi * phi + sway_phase[1])
    roll = roll + (2.0 / 3.0) * sway * np.sin(np.pi * phi + sway_phase[2])
    psi = theta + misalign + yaw_sway - np.pi / 2  # the phone's yaw: its y axis points ahead
    q_true = _q_mul(_q_mul(_q_axis(psi, 2), _q_axis(pitch, 0)), _q_axis(roll, 1))
    return psi, pitch, roll, q_true


def _gyroscope(rng: np.random.Generator, psi: np.ndarray, pitch: np.ndarray, roll: np.ndarray,
               walker: _Walker, pad: int, rate_hz: float, p: dict) -> np.ndarray:
    """(m, 3) rad/s, phone axes: the body rate of ``Rz(psi) Rx(pitch) Ry(roll)`` (m,) rad plus
    the walker's bias (at sample ``pad``, the first scan), its random walk and white noise."""
    dt = 1.0 / rate_hz
    m = psi.size
    zeros = np.zeros(m)
    d_psi, d_pitch, d_roll = (np.gradient(a, dt) for a in (psi, pitch, roll))
    omega = (_rot_y(roll, _rot_x(pitch, np.stack([zeros, zeros, d_psi], axis=1)))
             + _rot_y(roll, np.stack([d_pitch, zeros, zeros], axis=1))
             + np.stack([zeros, d_roll, zeros], axis=1))
    bias_walk = np.cumsum(rng.standard_normal((m, 3)), axis=0) * (p["gyro_bias_walk_dps"] * _DEG
                                                                   * math.sqrt(dt))
    bias_walk -= bias_walk[pad]
    gyro_sd = p["gyro_noise_density_dps"] * _DEG * math.sqrt(rate_hz / 2.0)
    return omega + walker.gyro_bias + bias_walk + gyro_sd * rng.standard_normal((m, 3))


def _accelerometer(rng: np.random.Generator, q_true: np.ndarray, theta: np.ndarray,
                   acc_h: np.ndarray, steps, walker: _Walker, rate_hz: float,
                   p: dict) -> np.ndarray:
    """(m, 3) m/s^2, phone axes: ``R_F^T (a + g z)`` for the attitude ``q_true`` (m, 4), with
    ``a`` the path's acceleration ``acc_h`` (m, 2), the ``steps``' ``(a_vert, a_fwd, a_lat)``
    (m,) each, forward along ``theta`` (m,) rad, and the motion noise; plus bias and white noise."""
    a_vert, a_fwd, a_lat = steps
    m = theta.size
    c, sn = np.cos(theta), np.sin(theta)
    motion = p["motion_noise"] * _band_noise(rng, (m, 3), rate_hz, 0.3, 5.0)
    a_world = np.stack([acc_h[:, 0] + a_fwd * c - a_lat * sn, acc_h[:, 1] + a_fwd * sn + a_lat * c,
                        a_vert + GRAVITY], axis=1) + motion
    accel_sd = p["accel_noise_density"] * math.sqrt(rate_hz / 2.0)
    return (_rotate(q_true, a_world, inverse=True) + walker.accel_bias
            + accel_sd * rng.standard_normal((m, 3)))


def _orientation(rng: np.random.Generator, field: _MagneticField, xy: np.ndarray,
                 q_true: np.ndarray, walker: _Walker, rate_hz: float, p: dict) -> np.ndarray:
    """(m, 4) unit quaternions (w >= 0), phone -> magnetic east-north-up: ``Rtilt Rz(delta + d +
    noise) R_F`` for the attitude ``q_true`` (m, 4), the walker's offset ``delta`` and the lagged
    disturbance ``d`` of ``field`` along the path ``xy`` (m, 2) m (module docstring: Orientation)."""
    dt = 1.0 / rate_hz
    m = xy.shape[0]
    d = p["magnetic_disturbance_deg"] * _DEG * field(xy, p["magnetic_length_m"])
    lag = max(p["orientation_lag_s"], 0.0)
    if lag > 0:
        alpha = 1.0 - math.exp(-dt / lag)
        d = signal.lfilter([alpha], [1.0, alpha - 1.0], d, zi=[(1.0 - alpha) * d[0]])[0]
    yaw_err = walker.heading_offset + d + p["orientation_noise_deg"] * _DEG * rng.standard_normal(m)
    tilt = p["tilt_noise_deg"] * _DEG * np.stack([_smooth_noise(rng, m, 2.0 * rate_hz)
                                                  for _ in range(2)], axis=1)
    q_err = _q_mul(_q_mul(_q_axis(tilt[:, 0], 0), _q_axis(tilt[:, 1], 1)), _q_axis(yaw_err, 2))
    q_rep = _q_mul(q_err, q_true)
    q_rep /= np.linalg.norm(q_rep, axis=1, keepdims=True)
    q_rep *= np.where(q_rep[:, :1] < 0, -1.0, 1.0)  # w >= 0, like Android's rotation vector
    return q_rep


def _magnetometer(rng: np.random.Generator, q_rep: np.ndarray, p: dict) -> np.ndarray | None:
    """(m, 3) uT, phone axes: Earth's field in the reported frame ``q_rep`` (m, 4) plus white
    noise; None when ``p["magnet"]`` is off (the noise is drawn either way)."""
    m = q_rep.shape[0]
    mag_noise = rng.standard_normal((m, 3))
    if not p["magnet"]:
        return None
    inc = p["inclination_deg"] * _DEG
    b_world = np.broadcast_to(p["field_ut"] * np.array([0.0, math.cos(inc), -math.sin(inc)]), (m, 3))
    return _rotate(q_rep, b_world, inverse=True) + p["magnet_noise_ut"] * mag_noise


def _inertial(path: _WalkPath, field: _MagneticField, rng: np.random.Generator, rate_hz: float,
              params: dict) -> tuple[InertialStreams, dict]:
    """The inertial streams of one walk and the truth they were made from (for tests).

    The truth: ``step_times`` (ends of the steps), ``step_lengths``, ``heading_offset`` (rad),
    ``gyro_bias`` (rad/s, phone axes, at the start), ``weinberg_k``, ``step_length`` (``L_w``),
    ``heading`` (the direction of travel, rad, at the sample times) and ``xy`` (the smoothed path).
    """
    p = params
    tp, inner, pad = _sample_grid(path, rate_hz)
    walker = _draw_walker(rng, p)  # the per-walk constants first (a fixed order of draws)
    arc, xy, acc_h, theta = _smoothed_path(path, tp, rate_hz, p["turn_s"])
    bounds, eta = _step_bounds(path, arc, walker, rng, p)
    t_bounds = path.time_at(bounds)  # heel strikes; step i runs from t_bounds[i] to t_bounds[i + 1]
    lengths = np.diff(bounds)
    phi, a_vert, a_fwd, a_lat = _step_accelerations(tp, t_bounds, lengths, eta, walker, p)
    psi, pitch, roll, q_true = _attitude(rng, tp, phi, theta, walker, rate_hz, p)
    gyro = _gyroscope(rng, psi, pitch, roll, walker, pad, rate_hz, p)
    accel = _accelerometer(rng, q_true, theta, acc_h, (a_vert, a_fwd, a_lat), walker, rate_hz, p)
    q_rep = _orientation(rng, field, xy, q_true, walker, rate_hz, p)
    magnet = _magnetometer(rng, q_rep, p)

    t = tp[inner]
    streams = InertialStreams(
        accel=Stream(t, accel[inner]), gyro=Stream(t, gyro[inner]),
        orientation=Stream(t, q_rep[inner]),
        magnet=None if magnet is None else Stream(t, magnet[inner]),
    )
    within = (t_bounds[1:] >= t[0]) & (t_bounds[1:] <= t[-1])
    truth = dict(step_times=t_bounds[1:][within], step_lengths=lengths[within],
                 heading_offset=float(walker.heading_offset), gyro_bias=walker.gyro_bias,
                 weinberg_k=float(walker.weinberg_k), step_length=float(walker.step_length),
                 heading=theta[inner], xy=xy[inner], upright=bool(walker.upright))
    return streams, truth
