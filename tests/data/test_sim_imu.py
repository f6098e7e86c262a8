"""The simulator's phone IMU (``simulate(..., imu=True)``, wifislam.data.simulator.imu)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from wifislam.data.inertial import InertialStreams
from wifislam.walks.pdr import CADENCE_EXPONENT
from wifislam.data.simulator import IMU_DEFAULTS, default_floor, demo_floor, demo_trace, simulate
from wifislam.data.simulator.imu import GRAVITY, imu_params
from wifislam.data.simulator.simulation import _streams, _walk_inertial
from wifislam.data.simulator.walk import _walk

SPEED = 1.0  # a person's pace (the default, 0.385 m/s, is the UW robot's)


def _rotate(q, v):
    """R(q) v for (k, 4) quaternions (w, x, y, z) and (k, 3) vectors."""
    w, u = q[:, :1], q[:, 1:]
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def _forward_yaw(q):
    """Yaw of the horizontal projection of the phone's y - z axis (ahead when flat or upright)."""
    f = _rotate(q, np.broadcast_to([0.0, 1.0, -1.0], (q.shape[0], 3)))
    return np.arctan2(f[:, 1], f[:, 0])


def _wrap(a):
    return np.angle(np.exp(1j * np.asarray(a)))


def _count_peaks(accel, rate):
    """Steps the simple way: peaks of the 3 Hz low-passed |a| - g, >= 0.33 s apart."""
    mag = np.linalg.norm(accel.values, axis=1) - GRAVITY
    filt = signal.sosfiltfilt(signal.butter(4, 3.0, fs=rate, output="sos"), mag)
    peaks, _ = signal.find_peaks(filt, distance=int(0.33 * rate), prominence=0.6)
    return peaks.size


def _walk_with_truth(seed, speed=SPEED, laps=1.0, rate=50.0, **params):
    """Walk 0 of ``simulate(seed=seed, ...)`` on the default floor, with the IMU's truth."""
    times, xy, _, path = _walk(default_floor(), _streams(seed, 1)[2], laps=laps, speed=speed,
                               speed_jitter=0.1, scan_interval=1.5, interval_jitter=0.01,
                               lateral_std=0.3, random_start=False, path=True)
    streams, truth = _walk_inertial(path, seed, 0, rate, imu_params(params))
    return times, xy, streams, truth


@pytest.fixture(scope="module")
def walks():
    """Two walks of half a lap each at a person's pace, concatenated."""
    return simulate(seed=3, laps=0.5, speed=SPEED, n_traces=2, concatenate=True, imu=True)


# ----------------------------------------------------------------------------- shapes and clock


def test_streams_shapes_rate_and_clock(walks):
    assert walks.has_inertial and len(walks.inertial) == 2
    for k, st in enumerate(walks.inertial):
        assert isinstance(st, InertialStreams)
        scans = walks.times[walks.segment == k]
        n = len(st.accel)
        assert n == pytest.approx((scans[-1] - scans[0]) * 50.0, abs=2)
        for name, d in (("accel", 3), ("gyro", 3), ("orientation", 4), ("magnet", 3)):
            s = getattr(st, name)
            assert s.values.shape == (n, d)
            np.testing.assert_array_equal(s.times, st.accel.times)
        assert st.accel.rate_hz == pytest.approx(50.0, rel=1e-6)
        assert st.accel.times[0] == scans[0]  # on the scans' clock, from the first scan ...
        assert scans[-1] - 1 / 50 < st.accel.times[-1] <= scans[-1]  # ... to the last
    assert walks.inertial_summary()["walks"] == 2


def test_rate_option_and_unit_quaternions():
    tr = simulate(demo_floor(), seed=1, laps=0.3, speed=0.8, imu=True, imu_rate_hz=100)
    st = tr.inertial[0]
    assert st.gyro.rate_hz == pytest.approx(100.0, rel=1e-6)
    np.testing.assert_allclose(np.linalg.norm(st.orientation.values, axis=1), 1.0, atol=1e-9)
    assert tr.source.endswith("imu=True)")


def test_gravity_is_up_in_the_world_frame(walks):
    for st in walks.inertial:
        world = _rotate(st.orientation.values, st.accel.values)
        np.testing.assert_allclose(world.mean(axis=0), [0.0, 0.0, GRAVITY], atol=0.2)
        assert np.linalg.norm(st.accel.values, axis=1).mean() == pytest.approx(GRAVITY, abs=0.3)
        # the magnetometer agrees with the orientation: Earth's field in the world frame
        inc = math.radians(IMU_DEFAULTS["inclination_deg"])
        field = IMU_DEFAULTS["field_ut"] * np.array([0.0, math.cos(inc), -math.sin(inc)])
        np.testing.assert_allclose(_rotate(st.orientation.values, st.magnet.values).mean(axis=0),
                                   field, atol=0.5)


# ----------------------------------------------------------------------------- steps and heading


@pytest.mark.parametrize("seed, speed", [(0, 0.7), (1, 1.0), (2, 1.3)])
def test_step_count_matches_distance(seed, speed):
    times, xy, st, truth = _walk_with_truth(seed, speed=speed, laps=0.6)
    n_true = truth["step_times"].size
    distance = np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()
    # the walk ratio: L = L_w sqrt(v / step_speed), ~0.7 m at 1.3 m/s
    expected = truth["step_length"] * math.sqrt(speed / IMU_DEFAULTS["step_speed"])
    assert n_true == pytest.approx(distance / expected, rel=0.1)
    assert truth["step_lengths"].mean() == pytest.approx(expected, rel=0.1)
    assert _count_peaks(st.accel, 50.0) == pytest.approx(n_true, rel=0.1)


def test_weinberg_amplitude_gives_the_true_step_length():
    """K_w (a_max - a_min)^(1/4) (d / 0.5 s)^b of the 3 Hz low-passed |a| - g (d: the step
    interval, b: the PDR's cadence exponent) is the true step length."""
    _, _, st, truth = _walk_with_truth(4, speed=1.1, laps=0.6)
    mag = np.linalg.norm(st.accel.values, axis=1) - GRAVITY
    filt = signal.sosfiltfilt(signal.butter(4, 3.0, fs=50.0, output="sos"), mag)
    peaks, _ = signal.find_peaks(filt, distance=17, prominence=0.6)
    amp = np.array([filt[p] - filt[q:p + 1].min() for q, p in zip(peaks[:-1], peaks[1:])])
    cadence = (np.diff(peaks) / 50.0 / 0.5) ** CADENCE_EXPONENT
    lengths = truth["weinberg_k"] * amp ** 0.25 * cadence
    assert lengths.sum() == pytest.approx(truth["step_lengths"].sum(), rel=0.08)
    assert 0.02 < np.std(lengths / lengths.mean()) < 0.15  # per-step scatter ~6 %


def test_orientation_yaw_is_heading_plus_offset():
    times, xy, st, truth = _walk_with_truth(5, laps=0.8)
    assert 6.0 <= abs(math.degrees(truth["heading_offset"])) <= 12.0
    # the direction of travel between scans vs the orientation's yaw there
    mid = 0.5 * (times[1:] + times[:-1])
    heading = np.arctan2(*np.diff(xy, axis=0).T[::-1])
    q = np.stack([np.interp(mid, st.orientation.times, st.orientation.values[:, j])
                  for j in range(4)], axis=1)
    diff = _wrap(_forward_yaw(q / np.linalg.norm(q, axis=1, keepdims=True)) - heading)
    mean = np.angle(np.mean(np.exp(1j * diff)))
    assert abs(math.degrees(_wrap(mean - truth["heading_offset"]))) < 6.0
    assert np.degrees(np.median(np.abs(_wrap(diff - mean)))) < 10.0
    # without the disturbance, misalignment, wobble and noise the yaw is the heading plus the offset
    quiet = dict(magnetic_disturbance_deg=0.0, yaw_misalignment_deg=0.0, attitude_wobble_deg=0.0,
                 orientation_noise_deg=0.0, tilt_noise_deg=0.0, sway_deg=0.0)
    _, _, st, truth = _walk_with_truth(5, laps=0.8, **quiet)
    err = _wrap(_forward_yaw(st.orientation.values) - truth["heading"] - truth["heading_offset"])
    assert np.degrees(np.abs(err)).max() < 0.5


def test_gyro_is_the_orientation_rate_plus_bias():
    """Noise-free: the world-vertical gyro rate, integrated, is the orientation's yaw change
    plus the bias; with the default noise, the heading drifts by the bias."""
    quiet = dict(magnetic_disturbance_deg=0.0, orientation_noise_deg=0.0, tilt_noise_deg=0.0,
                 gyro_noise_density_dps=0.0, gyro_bias_walk_dps=0.0, gyro_bias_dps=0.0)
    _, _, st, _ = _walk_with_truth(6, laps=0.5, **quiet)
    q, t = st.orientation.values, st.gyro.times
    rate = _rotate(q, st.gyro.values)[:, 2]
    gyro_yaw = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(t))])
    # the yaw of the phone's y axis flat, -z upright: compare changes over 2 s windows
    yaw = np.unwrap(_forward_yaw(q))
    lag = 100
    err = _wrap((gyro_yaw[lag:] - gyro_yaw[:-lag]) - (yaw[lag:] - yaw[:-lag]))
    assert np.degrees(np.median(np.abs(err))) < 2.0
    _, _, st, truth = _walk_with_truth(6, laps=0.5, gyro_bias_dps=(0.5, 0.5))
    assert np.abs(np.degrees(truth["gyro_bias"])) == pytest.approx(0.5)


def test_the_phone_changes_attitude():
    """Flat (pitch ~20 deg) and upright (~75 deg) both occur; the pose changes within a walk."""
    _, _, st, _ = _walk_with_truth(7, laps=1.0, pose_dwell_s=30.0)
    y_axis = _rotate(st.orientation.values, np.broadcast_to([0.0, 1.0, 0.0], (len(st.orientation), 3)))
    pitch = np.degrees(np.arcsin(np.clip(y_axis[:, 2], -1, 1)))
    assert (pitch < 35).mean() > 0.1 and (pitch > 60).mean() > 0.1


# ----------------------------------------------------------------------------- seeds and defaults


def test_determinism_and_independence(walks):
    again = simulate(seed=3, laps=0.5, speed=SPEED, n_traces=2, concatenate=True, imu=True)
    for a, b in zip(walks.inertial, again.inertial):
        for name, s in a.present().items():
            np.testing.assert_array_equal(s.values, getattr(b, name).values)
    one = simulate(seed=3, laps=0.5, speed=SPEED, imu=True)  # walk 0 alone: the same streams
    np.testing.assert_array_equal(one.inertial[0].accel.values, walks.inertial[0].accel.values)
    other = simulate(seed=4, laps=0.5, speed=SPEED, imu=True)
    assert not np.array_equal(other.inertial[0].gyro.values[:100], one.inertial[0].gyro.values[:100])


def test_imu_changes_no_wifi_output(walks):
    plain = simulate(seed=3, laps=0.5, speed=SPEED, n_traces=2, concatenate=True)
    assert plain.inertial == () and not plain.has_inertial
    np.testing.assert_array_equal(np.nan_to_num(plain.rssi, nan=1), np.nan_to_num(walks.rssi, nan=1))
    np.testing.assert_array_equal(plain.times, walks.times)
    np.testing.assert_array_equal(plain.positions, walks.positions)
    assert {k: list(v) for k, v in plain.splits.items()} == {k: list(v) for k, v in walks.splits.items()}


def test_demo_trace_imu():
    plain, with_imu = demo_trace(2), demo_trace(2, imu=True)
    assert plain.inertial == () and with_imu.has_inertial
    np.testing.assert_array_equal(plain.positions, with_imu.positions)
    assert plain.source == "wifislam.simulate(floor='demo', seed=2)"


def test_bad_options():
    with pytest.raises(TypeError, match="unknown imu_params"):
        simulate(laps=0.2, imu=True, imu_params={"stp_length": 0.7})
    with pytest.raises(TypeError, match="unknown imu_params"):
        simulate(laps=0.2, imu_params={"stp_length": 0.7})
    with pytest.raises(ValueError, match="imu_rate_hz"):
        simulate(laps=0.2, imu=True, imu_rate_hz=5)
    st = simulate(laps=0.2, speed=SPEED, imu=True, imu_params={"magnet": False}).inertial[0]
    assert st.magnet is None and st.accel is not None


# ----------------------------------------------------------------------------- the project's PDR


def test_pdr_recovers_the_walk_like_a_phone():
    """The PDR of wifislam.walks.pdr on simulated walks: its steps within 10 %, and realistic, not
    perfect, errors after a rigid alignment (phones: 1.5-2.1 m median, notes.md)."""
    pdr_mod = pytest.importorskip("wifislam.walks.pdr")
    from wifislam.evaluation.metrics import umeyama

    errors = []
    for seed in (1, 2):
        times, xy, st, truth = _walk_with_truth(seed, laps=1.0)
        track = pdr_mod.pdr(st)
        assert track.n_steps == pytest.approx(truth["step_times"].size, rel=0.1)
        est = pdr_mod.positions_at(track, times)
        tf = umeyama(est, xy, with_scale=False, allow_reflection=False)
        errors.append(np.linalg.norm(tf.apply(est) - xy, axis=1))
    e = np.concatenate(errors)
    assert 0.3 < np.median(e) < 4.0 and np.percentile(e, 90) < 8.0
