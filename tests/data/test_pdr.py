"""Pedestrian dead reckoning (wifislam.walks.pdr) on synthetic IMU signals and one real ILC walk."""

import gzip
import math

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.data.inertial import InertialStreams, Stream
from wifislam.walks.pdr import (CADENCE_EXPONENT, GRAVITY, WEINBERG_K, PdrTrack, detect_steps,
                                displacements_at, forward_yaw, pdr, pdr_trace, positions_at,
                                step_lengths, step_trains, weinberg_lengths)
from wifislam.errors import WifiSlamError

STEP_HZ = 1.8  # cadence of the synthetic walker
AMPLITUDE = 2.0  # m/s^2 of the vertical acceleration's sine: a_max - a_min = 4 m/s^2


# ----------------------------------------------------------------------------- synthetic walker


def _qmul(a, b):
    """Hamilton products (k, 4) x (k, 4) -> (k, 4), (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], 1)


def _rotate_inverse(q, v):
    """R(q)^T v for (k, 4) quaternions and (k, 3) vectors."""
    qc = q * np.array([1.0, -1.0, -1.0, -1.0])
    w, u = qc[:, :1], qc[:, 1:]
    uv = np.cross(u, v)
    return v + 2.0 * w * uv + 2.0 * np.cross(u, uv)


def synthetic_walk(plan, rate_hz=50.0, jitter=0.3, phone="flat", gyro_bias=0.0,
                   accel_noise=0.03, heading_noise=0.0, seed=0):
    """InertialStreams of a walker following ``plan``; returns (streams, events).

    ``plan``: a list of ("walk", n_steps), ("stand", seconds) and ("turn", seconds, degrees) (turning
    in place). The walker starts heading east (0 rad, ENU); steps are a vertical acceleration sine
    at ``STEP_HZ`` (one peak per step). ``phone``: "flat" (screen up, top ahead) or "upright" (top up,
    screen towards the walker). Sample times are ``k / rate_hz`` plus uniform jitter of
    ``+-jitter / rate_hz``. ``heading_noise``: sd (rad) of a slowly varying error added to the
    orientation sensor's yaw (not the gyro's). ``events``: (kind, t0, t1, heading at the end).
    """
    rng = np.random.default_rng(seed)
    events, t, h = [], 0.0, 0.0
    for item in plan:
        kind = item[0]
        dur = item[1] / STEP_HZ if kind == "walk" else item[1]
        h1 = h + (math.radians(item[2]) if kind == "turn" else 0.0)
        events.append((kind, t, t + dur, h, h1))
        t, h = t + dur, h1
    n = int(t * rate_hz)
    times = np.sort(np.arange(n) / rate_hz + rng.uniform(-jitter, jitter, n) / rate_hz)
    times = times[(times >= 0) & (times <= t)]
    heading = np.zeros_like(times)
    rate = np.zeros_like(times)
    vertical = np.zeros_like(times)
    for kind, t0, t1, h0, h1 in events:
        m = (times >= t0) & (times < t1)
        tau = times[m] - t0
        heading[m] = h0 + (h1 - h0) * tau / (t1 - t0)
        rate[m] = (h1 - h0) / (t1 - t0)
        if kind == "walk":
            vertical[m] = AMPLITUDE * np.sin(2 * np.pi * STEP_HZ * tau)
    heading[times >= t] = h
    # walking direction = y_dev (flat) or -z_dev (upright): yaw psi of the phone = heading - 90 deg
    psi = heading - np.pi / 2
    q_yaw = np.stack([np.cos(psi / 2), 0 * psi, 0 * psi, np.sin(psi / 2)], 1)
    pose = {"flat": np.array([1.0, 0, 0, 0]),
            "upright": np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0])}[phone]
    q = _qmul(q_yaw, np.broadcast_to(pose, q_yaw.shape).copy())
    up = np.zeros((times.size, 3))
    up[:, 2] = 1.0
    accel = _rotate_inverse(q, up * (GRAVITY + vertical)[:, None])
    accel += rng.normal(0.0, accel_noise, accel.shape)
    gyro = _rotate_inverse(q, up * rate[:, None]) + gyro_bias * np.array([0.0, 0.0, 1.0])
    gyro = gyro + rng.normal(0.0, 0.002, gyro.shape)
    q_sensor = q
    if heading_noise:
        knots = np.arange(0.0, t + 5.0, 5.0)
        err = np.interp(times, knots, rng.normal(0.0, heading_noise, knots.size))
        q_err = np.stack([np.cos(err / 2), 0 * err, 0 * err, np.sin(err / 2)], 1)
        q_sensor = _qmul(q_err, q)
    streams = InertialStreams(accel=Stream(times, accel), gyro=Stream(times, gyro),
                              orientation=Stream(times, q_sensor))
    return streams, events


def _heading_change(track, events):
    """Mean heading (deg) of the steps after the turn minus before it."""
    t_turn = next(e[1] for e in events if e[0] == "turn")
    h = track.step_headings
    before = np.angle(np.mean(np.exp(1j * h[track.step_times < t_turn])))
    after = np.angle(np.mean(np.exp(1j * h[track.step_times > t_turn])))
    return math.degrees(np.angle(np.exp(1j * (after - before))))


PLAN = [("stand", 2.0), ("walk", 20), ("stand", 1.0), ("turn", 2.0, 90.0), ("stand", 1.0),
        ("walk", 20), ("stand", 2.0)]


# ----------------------------------------------------------------------------- steps and turns


@pytest.mark.parametrize("rate_hz", [50.0, 100.0])
@pytest.mark.parametrize("heading", ["fused", "orientation", "gyro"])
def test_straight_turn_straight(rate_hz, heading):
    streams, events = synthetic_walk(PLAN, rate_hz=rate_hz)
    track = pdr(streams, heading=heading)
    t_turn = events[3][1]
    assert abs(int((track.step_times < t_turn).sum()) - 20) <= 1
    assert abs(int((track.step_times > t_turn).sum()) - 20) <= 1
    assert abs(_heading_change(track, events) - 90.0) < 3.0
    # walking east first: the first bout's steps point east (0 rad) within a few degrees
    first = track.step_headings[track.step_times < t_turn]
    assert np.abs(np.degrees(np.angle(np.exp(1j * first)))).max() < 3.0
    # Weinberg k (a_max - a_min)^(1/4), a_max - a_min = 2 * AMPLITUDE (a little filtered), times
    # the cadence term (d / 0.5 s)^b with d = 1 / STEP_HZ
    expected = (WEINBERG_K * (2 * AMPLITUDE) ** 0.25
                * (1.0 / STEP_HZ / 0.5) ** CADENCE_EXPONENT)
    assert np.median(track.step_lengths) == pytest.approx(expected, rel=0.05)
    assert track.positions.shape == (track.n_steps + 1, 2)
    np.testing.assert_array_equal(track.positions[0], [0.0, 0.0])
    # the track goes ~20 steps east then ~20 steps north
    end = track.positions[-1]
    assert end[0] == pytest.approx(20 * expected, rel=0.1)
    assert end[1] == pytest.approx(20 * expected, rel=0.1)


@pytest.mark.parametrize("heading", ["fused", "orientation", "gyro"])
def test_blocks_do_not_change_the_track(monkeypatch, heading):
    """The heading runs over blocks of rows (memory O(block) on a walk of hours): any block size
    gives the same track, to the bit."""
    from wifislam.walks import pdr as pdr_module

    streams, _ = synthetic_walk(PLAN, rate_hz=50.0)
    whole = pdr(streams, heading=heading)
    monkeypatch.setattr(pdr_module, "_BLOCK", 97)  # many blocks, a ragged last one
    blocked = pdr(streams, heading=heading)
    np.testing.assert_array_equal(blocked.step_headings, whole.step_headings)
    np.testing.assert_array_equal(blocked.positions, whole.positions)


def test_upright_phone_gives_the_same_heading():
    flat, events = synthetic_walk(PLAN, phone="flat")
    upright, _ = synthetic_walk(PLAN, phone="upright")
    a, b = pdr(flat), pdr(upright)
    assert a.n_steps == b.n_steps
    diff = np.degrees(np.angle(np.exp(1j * (a.step_headings - b.step_headings))))
    assert np.abs(diff).max() < 2.0
    assert abs(_heading_change(b, events) - 90.0) < 3.0


def test_forward_yaw_flat_and_upright():
    # identity: phone flat, top pointing north (y_dev = north) -> 90 deg from east
    assert math.degrees(forward_yaw([1.0, 0, 0, 0])[0]) == pytest.approx(90.0)
    # upright (rotated +90 deg about x_dev): -z_dev points north
    c = math.cos(math.pi / 4)
    assert math.degrees(forward_yaw([c, c, 0, 0])[0]) == pytest.approx(90.0)


def test_standing_still_gives_no_step():
    streams, _ = synthetic_walk([("stand", 30.0)], accel_noise=0.05)
    track = pdr(streams)
    assert track.n_steps == 0
    np.testing.assert_array_equal(positions_at(track, [0.0, 10.0, 30.0]), np.zeros((3, 2)))
    assert track.distance == 0.0


def test_isolated_bumps_are_not_steps():
    # handling a standing phone: single acceleration bumps seconds apart, no step rhythm
    streams, _ = synthetic_walk([("stand", 30.0)])
    t = streams.accel.times
    bump = sum(3.0 * np.exp(-0.5 * ((t - c) / 0.08) ** 2) for c in (5.0, 9.0, 11.5, 17.0, 24.0))
    accel = streams.accel.values * (1.0 + bump / GRAVITY)[:, None]
    bumped = InertialStreams(accel=Stream(t, accel), gyro=streams.gyro,
                             orientation=streams.orientation)
    assert pdr(bumped).n_steps == 0
    # without the step-train test each bump is a peak
    assert detect_steps(bumped.accel, min_run=1)[0].size == 5


def test_step_trains():
    t = np.array([0.0, 0.55, 1.1, 1.65, 2.2, 6.0, 6.5, 10.0, 10.5, 11.0, 11.55, 12.0])
    keep = step_trains(t, min_run=4)
    np.testing.assert_array_equal(keep, [True] * 5 + [False] * 2 + [True] * 5)
    irregular = np.array([0.0, 0.4, 1.4, 1.8, 2.8, 3.2])  # 0.4 / 1.0 alternating: not walking
    assert not step_trains(irregular, min_run=4).any()
    assert step_trains(irregular, min_run=1).all()


def test_gyro_bias_fused_beats_gyro_alone():
    plan = [("walk", 180)]  # 100 s straight east
    streams, _ = synthetic_walk(plan, gyro_bias=0.005)  # 0.29 deg/s
    gyro = pdr(streams, heading="gyro").step_headings[-20:]
    fused = pdr(streams, heading="fused").step_headings[-20:]
    err_gyro = np.degrees(np.abs(np.angle(np.mean(np.exp(1j * gyro)))))
    err_fused = np.degrees(np.abs(np.angle(np.mean(np.exp(1j * fused)))))
    assert err_gyro > 20.0  # 0.29 deg/s over 100 s
    assert err_fused < err_gyro / 2


def test_orientation_noise_fused_smoother_than_orientation():
    streams, _ = synthetic_walk([("walk", 90)], heading_noise=math.radians(10.0), seed=3)
    sd = {h: np.degrees(np.std(np.angle(np.exp(1j * pdr(streams, heading=h).step_headings))))
          for h in ("orientation", "fused")}
    assert sd["fused"] < sd["orientation"] / 2


def test_weinberg_and_scale():
    np.testing.assert_allclose(weinberg_lengths([16.0, 1.0, -1.0], k=0.5), [1.0, 0.5, 0.0])
    # the cadence term: (d / 0.5 s)^b with d the running median of the step intervals
    np.testing.assert_allclose(step_lengths([16.0, 16.0], [0.5, 0.5], k=0.5), [1.0, 1.0])
    np.testing.assert_allclose(  # window 0 (the default): the walk's median interval for all
        step_lengths([1.0] * 3, [0.5, 1.0, 1.0], k=1.0, cadence_exponent=1.0), [2.0] * 3)
    np.testing.assert_allclose(step_lengths([16.0], [1.0], k=0.5, cadence_exponent=1.0), [2.0])
    np.testing.assert_allclose(  # one odd interval in a window of 3 is voted out
        step_lengths([1.0] * 5, [0.5, 0.5, 0.25, 0.5, 0.5], k=1.0, cadence_exponent=1.0,
                     window=3), [1.0] * 5)
    np.testing.assert_allclose(
        step_lengths([1.0] * 3, [0.5, 0.25, 0.5], k=1.0, cadence_exponent=1.0, window=1),
        [1.0, 0.5, 1.0])
    np.testing.assert_allclose(step_lengths([1.0], [0.7], k=0.4, cadence_exponent=0.0),
                               weinberg_lengths([1.0], k=0.4))
    with pytest.raises(WifiSlamError, match="cadence"):
        pdr(synthetic_walk([("walk", 20)])[0], cadence_window=-1)
    streams, _ = synthetic_walk([("walk", 20)])
    a, b = pdr(streams), pdr(streams, scale=1.5)
    np.testing.assert_allclose(b.step_lengths, 1.5 * a.step_lengths)
    np.testing.assert_allclose(b.positions, 1.5 * a.positions)


# ----------------------------------------------------------------------------- displacements


def test_displacements_at_shapes_and_variance_growth():
    streams, _ = synthetic_walk([("walk", 20), ("stand", 5.0), ("walk", 20)])
    track = pdr(streams)
    scans = np.array([0.5, 2.0, 4.0, 8.0, 13.0, 14.0, 16.0, 30.0])
    d, var = displacements_at(track, scans)
    assert d.shape == (8, 2) and var.shape == (8,)
    np.testing.assert_array_equal(d[0], [0.0, 0.0])
    assert var[0] == pytest.approx(0.01)  # var_floor
    # displacements add up to the track between the first and the last scan
    pos = positions_at(track, scans)
    np.testing.assert_allclose(np.cumsum(d, axis=0), pos - pos[0], atol=1e-12)
    # more walked between scans -> more variance; standing (13 -> 14 s) -> just the floor
    assert var[3] > var[2] > var[1]  # 4 s > 2 s > 1.5 s of walking
    assert var[5] == pytest.approx(0.01)
    np.testing.assert_allclose(d[5], 0.0, atol=1e-12)
    steps = track.step_lengths
    walked = np.linalg.norm(d[3])
    assert var[3] - 0.01 <= 0.5 * (0.1**2 * (steps**2).sum() + 0.25**2 * walked**2) * 1.5


def test_displacements_at_segments():
    a, _ = synthetic_walk([("walk", 20)])
    b, _ = synthetic_walk([("turn", 1.0, 180.0), ("walk", 20)])
    tracks = [pdr(a), pdr(b), None]
    times = np.array([1.0, 5.0, 10.0, 1.0, 6.0, 12.0, 0.0, 3.0])
    segment = np.array([0, 0, 0, 1, 1, 1, 2, 2])
    d, var = displacements_at(tracks, times, segment)
    assert d.shape == (8, 2)
    for first in (0, 3, 6):  # each walk's first scan
        np.testing.assert_array_equal(d[first], [0.0, 0.0])
    assert d[1, 0] > 1.0 and d[4, 0] < -1.0  # walk 0 goes east, walk 1 (turned about) west
    assert np.isinf(var[7]) and np.isfinite(var[:7]).all()  # no track: no information
    one, _ = displacements_at(tracks[0], times[:3])
    np.testing.assert_allclose(one, d[:3])
    with pytest.raises(WifiSlamError, match="must not decrease"):
        displacements_at(tracks[0], [3.0, 1.0])
    with pytest.raises(WifiSlamError, match="no track"):
        displacements_at(tracks[:1], times[:4], segment[:4])


def test_pdr_trace_per_walk():
    streams, _ = synthetic_walk([("walk", 20)])
    trace = ScanTrace(rssi=np.full((6, 2), -60.0), times=np.array([0.0, 4.0, 8.0, 0.0, 4.0, 8.0]),
                      ap_ids=("a", "b"), segment=np.array([0, 0, 0, 1, 1, 1]),
                      segment_names=("w0", "w1"), inertial=(streams, None))
    tracks = pdr_trace(trace)
    assert len(tracks) == 2 and isinstance(tracks[0], PdrTrack) and tracks[1] is None
    d, var = displacements_at(tracks, trace.times, trace.segment)
    assert d.shape == (6, 2) and np.isinf(var[4:]).all()
    bare = ScanTrace(rssi=np.full((3, 2), -60.0), times=np.arange(3.0), ap_ids=("a", "b"))
    with pytest.raises(WifiSlamError, match="no inertial streams"):
        pdr_trace(bare)
    no_accel = InertialStreams(gyro=streams.gyro, orientation=streams.orientation)
    broken = ScanTrace(rssi=np.full((3, 2), -60.0), times=np.arange(3.0), ap_ids=("a", "b"),
                       segment_names=("w0",), inertial=(no_accel,))
    with pytest.raises(WifiSlamError, match="walk 'w0'.*accel"):
        pdr_trace(broken)


# ----------------------------------------------------------------------------- bad input


def test_missing_streams_are_named():
    streams, _ = synthetic_walk([("walk", 10)])
    with pytest.raises(WifiSlamError, match="needs the accel stream, which is missing"):
        pdr(InertialStreams(gyro=streams.gyro, orientation=streams.orientation))
    with pytest.raises(WifiSlamError, match="gyro"):
        pdr(InertialStreams(accel=streams.accel, orientation=streams.orientation))
    with pytest.raises(WifiSlamError, match="accel and orientation streams"):
        pdr(InertialStreams(gyro=streams.gyro))
    # the orientation alone is enough for heading="orientation"
    only = InertialStreams(accel=streams.accel, orientation=streams.orientation)
    assert pdr(only, heading="orientation").n_steps == 10
    with pytest.raises(WifiSlamError, match="InertialStreams"):
        pdr({"accel": streams.accel})


def test_bad_parameters():
    streams, _ = synthetic_walk([("walk", 10)])
    with pytest.raises(WifiSlamError, match="heading must be one of"):
        pdr(streams, heading="compass")
    with pytest.raises(WifiSlamError, match="k must be a positive"):
        pdr(streams, k=0.0)
    with pytest.raises(WifiSlamError, match="scale must be a positive"):
        pdr(streams, scale=float("nan"))
    with pytest.raises(WifiSlamError, match="cutoff_hz"):
        pdr(streams, rate_hz=5.0)


def test_short_stream_gives_empty_track():
    streams, _ = synthetic_walk([("walk", 1)])
    track = pdr(InertialStreams(accel=streams.accel.between(0.0, 0.5), gyro=streams.gyro,
                                orientation=streams.orientation))
    assert track.n_steps == 0 and track.positions.shape == (1, 2)
    d, var = displacements_at(track, [0.0, 0.3])
    np.testing.assert_array_equal(d, np.zeros((2, 2)))


# ----------------------------------------------------------------------------- a real walk


def _read_ilc(path):
    """(InertialStreams, waypoint times, waypoints) of an ILC imu_wifi file (a minimal reader)."""
    cols = {"TYPE_ACCELEROMETER": [], "TYPE_GYROSCOPE": [], "TYPE_ROTATION_VECTOR": []}
    wp = []
    with gzip.open(path, "rt", encoding="utf-8", errors="replace") as f:
        for line in f:
            p = line.rstrip("\n").split("\t")
            if len(p) >= 5 and p[1] in cols:
                cols[p[1]].append([int(p[0]) * 1e-3] + [float(v) for v in p[2:5]])
            elif len(p) >= 4 and p[1] == "TYPE_WAYPOINT":
                wp.append((int(p[0]) * 1e-3, float(p[2]), float(p[3])))
    acc, gyr, rot = (np.array(cols[k]) for k in cols)
    xyz = rot[:, 1:]
    w = np.sqrt(np.clip(1.0 - (xyz**2).sum(1), 0.0, None))
    q = np.column_stack([w, xyz])
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    wp = np.array(wp)
    return (InertialStreams(accel=Stream(acc[:, 0], acc[:, 1:]), gyro=Stream(gyr[:, 0], gyr[:, 1:]),
                            orientation=Stream(rot[:, 0], q)), wp[:, 0], wp[:, 1:])


@pytest.mark.realdata
def test_real_f4_walk_path_length(shared_data):
    path = shared_data / "ilc2_site2_F4" / "imu_wifi" / "5dd3a32544333f00067aa5ab.txt.gz"
    if not path.is_file():
        pytest.skip(f"{path} not available")
    streams, t, waypoints = _read_ilc(path)
    track = pdr(streams)
    span = (track.step_times >= t[0]) & (track.step_times <= t[-1])
    walked = track.step_lengths[span].sum()
    truth = np.linalg.norm(np.diff(waypoints, axis=0), axis=1).sum()
    assert truth > 20.0
    assert abs(walked / truth - 1.0) < 0.3
    assert 1.4 < span.sum() / (t[-1] - t[0]) < 2.4  # steps per second
