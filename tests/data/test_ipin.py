"""GetSensorData logfiles (IPIN smartphone tracks): scans, landmarks in metres, inertial streams
on the app clock, and every bad line."""

import gzip
import math
import time

import numpy as np
import pytest

from wifislam.data import load
from wifislam.data.formats import detect_format
from wifislam.data.formats._inertial import fit_clock
from wifislam.data.formats.ipin import default_origin, project, read_landmarks
from wifislam.errors import DataFormatError

HEADER = "% LogFile created by the 'GetSensorData' App for Android.\n% Version 2.21\n"
LAT0, LON0 = 49.4612, 11.1105  # -> default origin (49.46, 11.11)
Q = (0.41266751, 0.05111048, 0.02786284)  # an AHRS q2, q3, q4 of the real data


def ipin_text(*, scans=15, scan_dt=2.0, t_first=1.0, spread=0.0, landmarks=None, extra=(),
              inertial=True, sensor_offset=1000.0, drift=1e-5, seed=0):
    """A log of ``scans`` WiFi scans (3 APs each, the lines of a scan ``spread`` s apart),
    landmarks (t, lat, lon, floor) and 30 s of ACCE/GYRO/AHRS at 50 Hz whose app times carry
    read delays; ``extra`` lines are inserted after the header."""
    rng = np.random.default_rng(seed)
    rows = []  # (app time, order, text)
    for k in range(scans):
        t = t_first + scan_dt * k
        for j, (ap, rss) in enumerate((("aa:01", -60), ("bb:01", -70), ("cc:01", -80 - k % 3))):
            a = t + j * spread
            rows.append((a, 1, f"WIFI;{a:.4f};{a + sensor_offset:.4f};SSID_{j};{ap};2437;{rss}"))
    if landmarks is None:
        landmarks = [(5.0, LAT0, LON0, 0), (15.0, LAT0 + 1e-4, LON0, 0),
                     (25.0, LAT0 + 1e-4, LON0 + 1e-4, 0)]
    for c, (t, lat, lon, fl) in enumerate(landmarks, start=1):
        rows.append((t, 2, f"POSI;{t:.4f};{c};{lat:.9f};{lon:.9f};{fl};100"))
    if inertial:
        a = -math.inf
        for k in range(1500):
            true = 0.02 * k
            sensor = true * (1 + drift) + sensor_offset
            delay = 0.004 + rng.exponential(0.002) + (0.05 if k % 97 == 5 else 0.0)
            a = max(a + 1e-4, true + delay)  # the app reads the samples in order
            rows.append((a, 0, f"ACCE;{a:.4f};{sensor:.4f};0.1;0.2;9.8;3"))
            rows.append((a, 0, f"GYRO;{a:.4f};{sensor:.4f};0.01;0.02;0.03;3"))
            rows.append((a, 0, f"AHRS;{a:.4f};{sensor:.4f};5.0;6.0;7.0;{Q[0]};{Q[1]};{Q[2]};3"))
    rows.sort(key=lambda r: (r[0], r[1]))
    return HEADER + "".join(f"{line}\n" for line in extra) + "".join(r[2] + "\n" for r in rows)


def write(tmp_path, text, name="log.txt", gz=False):
    path = tmp_path / (name + (".gz" if gz else ""))
    path.write_bytes(gzip.compress(text.encode()) if gz else text.encode())
    return path


# ---------------------------------------------------------------------------- scans
def test_detection_by_content(tmp_path):
    text = ipin_text()
    assert detect_format(write(tmp_path, text, "a.csv")) == "ipin"
    assert detect_format(write(tmp_path, text, "b.txt", gz=True)) == "ipin"
    no_header = "".join(l + "\n" for l in text.splitlines() if not l.startswith("%"))
    assert detect_format(write(tmp_path, no_header, "c.log")) == "ipin"
    assert load(write(tmp_path, text), format="getsensordata").format == "ipin"


@pytest.mark.parametrize("spread", [0.0, 0.003, 0.1])
def test_scans_grouped_by_app_time_gaps(tmp_path, spread):
    trace = load(write(tmp_path, ipin_text(spread=spread)))
    assert trace.format == "ipin" and trace.name == "log"
    assert trace.n_scans == 15 and trace.ap_ids == ("aa:01", "bb:01", "cc:01")
    np.testing.assert_allclose(trace.times, 1.0 + 2.0 * np.arange(15), atol=1e-9)  # first line
    assert trace.heard.all()
    assert trace.rssi[4, 2] == -81


def test_scan_gap_option(tmp_path):
    path = write(tmp_path, ipin_text(spread=0.3))
    assert load(path).n_scans == 15
    assert load(path, scan_gap_s=0.2).n_scans == 45  # every line its own scan
    with pytest.raises(DataFormatError, match="scan_gap_s must be positive"):
        load(path, scan_gap_s=0)


def test_repeated_ap_in_a_scan_keeps_the_strongest(tmp_path):
    extra = ["WIFI;0.2000;1000.2;x;aa:01;2437;-75", "WIFI;0.2000;1000.2;x;aa:01;2437;-65",
             "WIFI;0.2000;1000.2;x;bb:01;2437;-90"]
    with pytest.warns(UserWarning, match="1 repeated reading"):
        trace = load(write(tmp_path, ipin_text(extra=extra)))
    assert trace.n_scans == 16 and trace.times[0] == 0.2
    assert trace.rssi[0, 0] == -65


def test_unordered_wifi_lines_are_sorted_with_a_warning(tmp_path):
    extra = ["WIFI;40.0000;1040.0;x;aa:01;2437;-75"]
    with pytest.warns(UserWarning, match="not in AppTimestamp order"):
        trace = load(write(tmp_path, ipin_text(extra=extra)))
    assert trace.times[-1] == 40.0 and np.all(np.diff(trace.times) > 0)


# ---------------------------------------------------------------------------- ground truth
def _metres_per_degree(lat):
    """The textbook series for the length of a degree of latitude and of longitude (WGS-84)."""
    p = math.radians(lat)
    return (111132.954 - 559.822 * math.cos(2 * p) + 1.175 * math.cos(4 * p),
            111412.84 * math.cos(p) - 93.5 * math.cos(3 * p) + 0.118 * math.cos(5 * p))


def test_projection():
    per_lat, per_lon = _metres_per_degree(49.46)
    xy = project([49.461, 49.46], [11.11, 11.111], (49.46, 11.11))
    assert xy[0, 0] == 0 and xy[0, 1] == pytest.approx(per_lat / 1000, abs=1e-4)
    assert xy[1, 1] == 0 and xy[1, 0] == pytest.approx(per_lon / 1000, abs=1e-4)
    # 1 km off the origin the error stays ~1e-4 of the distance
    far = project([49.47], [11.11], (49.46, 11.11))[0, 1]
    assert far == pytest.approx(_metres_per_degree(49.465)[0] * 0.01, rel=2e-4)
    assert default_origin(49.461052766818, 11.111052038421) == (49.46, 11.11)
    assert default_origin(49.460900209670, 11.110491385369) == (49.46, 11.11)
    assert default_origin(-33.8688, 151.2093) == (-33.87, 151.21)


def test_positions_interpolated_between_landmarks(tmp_path):
    trace = load(write(tmp_path, ipin_text()))
    lm = project([LAT0, LAT0 + 1e-4, LAT0 + 1e-4], [LON0, LON0, LON0 + 1e-4], (49.46, 11.11))
    t = trace.times
    before, after = t < 5, t > 25
    assert np.isnan(trace.positions[before | after]).all()
    inside = ~(before | after)
    assert np.isfinite(trace.positions[inside]).all()
    assert trace.has_ground_truth
    # linear in time: scan at t=9 is 40 % of the way from landmark 1 to landmark 2
    k = int(np.flatnonzero(t == 9.0)[0])
    np.testing.assert_allclose(trace.positions[k], lm[0] + 0.4 * (lm[1] - lm[0]), atol=1e-9)
    # a scan at a landmark's time is not interpolated; NaN rows are not either
    k5 = int(np.flatnonzero(t == 5.0)[0])
    np.testing.assert_allclose(trace.positions[k5], lm[0], atol=1e-9)
    assert not trace.interpolated[k5] and not trace.interpolated[before | after].any()
    assert trace.interpolated[inside & (t != 5) & (t != 15) & (t != 25)].all()
    # metres east and north of the default origin, the first landmark rounded to 0.01 degree
    per_lat, per_lon = _metres_per_degree(49.46)
    assert lm[0] == pytest.approx([0.0005 * per_lon, 0.0012 * per_lat], abs=0.01)


def test_trim_keeps_the_scans_with_a_position(tmp_path):
    path = write(tmp_path, ipin_text())
    trace = load(path, trim=True)
    np.testing.assert_array_equal(trace.times, np.arange(5.0, 26.0, 2.0))
    assert np.isfinite(trace.positions).all()
    np.testing.assert_array_equal(trace.positions, load(path).positions[2:13])
    acc = trace.inertial[0].accel.times
    assert acc[0] >= 5 and acc[-1] <= 25
    with pytest.raises(DataFormatError, match="trim=True needs landmarks"):
        load(write(tmp_path, ipin_text(landmarks=[]), "none.txt"), trim=True)


def test_origin_options(tmp_path):
    path = write(tmp_path, ipin_text())
    default = load(path).positions
    first = load(path, origin="first").positions
    ok = np.isfinite(default).all(axis=1)
    shift = project([LAT0], [LON0], (49.46, 11.11))[0]
    # (the radii of curvature differ a little between the two origins' latitudes)
    np.testing.assert_allclose(default[ok] - first[ok], np.tile(shift, (ok.sum(), 1)), atol=1e-3)
    explicit = load(path, origin=(49.46, 11.11)).positions
    np.testing.assert_array_equal(explicit, default)
    for bad in ("centre", (1, 2, 3), (95.0, 0.0)):
        with pytest.raises(DataFormatError, match="origin"):
            load(path, origin=bad)


def test_repetitions_share_the_default_frame(tmp_path):
    """Two logs that start at different landmarks of one site get the same origin."""
    a = ipin_text()  # landmarks P1 (t=5), P2 (t=15), P3 (t=25)
    b = ipin_text(landmarks=[(5.0, LAT0 + 1e-4, LON0 + 1e-4, 0), (25.0, LAT0, LON0, 0)])
    pa = load(write(tmp_path, a, "a.txt")).positions
    pb = load(write(tmp_path, b, "b.txt")).positions
    np.testing.assert_allclose(pa[12], pb[2], atol=1e-9)  # P3: a's scan at 25 s, b's at 5 s
    np.testing.assert_allclose(pa[2], pb[12], atol=1e-9)  # P1


def test_landmarks_sharing_a_time_are_averaged_and_read_landmarks(tmp_path):
    lms = [(5.0, LAT0, LON0, 0), (5.0, LAT0 + 2e-4, LON0, 0), (25.0, LAT0, LON0, 0)]
    path = write(tmp_path, ipin_text(landmarks=lms))
    trace = load(path, origin=(LAT0, LON0))
    k5 = int(np.flatnonzero(trace.times == 5.0)[0])
    assert trace.positions[k5, 1] == pytest.approx(project([LAT0 + 1e-4], [LON0], (LAT0, LON0))
                                                   [0, 1])
    lm = read_landmarks(path)
    assert lm.times.tolist() == [5.0, 5.0, 25.0] and lm.floor.tolist() == [0, 0, 0]
    assert lm.building.tolist() == [100] * 3 and lm.counter.tolist() == [1, 2, 3]


def test_file_without_landmarks_has_no_ground_truth(tmp_path):
    trace = load(write(tmp_path, ipin_text(landmarks=[])))
    assert trace.positions is None and not trace.has_ground_truth
    with pytest.raises(DataFormatError, match="floor= needs landmarks"):
        load(write(tmp_path, ipin_text(landmarks=[])), floor=0)


def test_several_floors_warn_and_floor_option(tmp_path):
    lms = [(5.0, LAT0, LON0, 0), (11.0, LAT0 + 1e-4, LON0, 0), (17.0, LAT0 + 1e-4, LON0, -1),
           (25.0, LAT0, LON0, -1)]
    path = write(tmp_path, ipin_text(landmarks=lms))
    with pytest.warns(UserWarning, match=r"on 2 floors \(-1, 0\)"):
        trace = load(path)
    t = trace.times
    stairs = (t > 11) & (t < 17)
    assert np.isnan(trace.positions[stairs]).all()  # between landmarks of two floors
    assert np.isfinite(trace.positions[(t >= 5) & (t <= 11)]).all()
    with pytest.warns(UserWarning):
        upper = load(path, floor=0)
        lower = load(path, floor=-1)
    np.testing.assert_array_equal(upper.times, [5, 7, 9, 11])
    np.testing.assert_array_equal(lower.times, [17, 19, 21, 23, 25])
    assert np.isfinite(lower.positions).all()
    acc = lower.inertial[0].accel.times
    assert acc[0] >= 17 and acc[-1] <= 25
    with pytest.warns(UserWarning), pytest.raises(DataFormatError, match="no scan between"):
        load(path, floor=3)


# ---------------------------------------------------------------------------- inertial
def test_inertial_streams_on_the_app_clock(tmp_path):
    trace = load(write(tmp_path, ipin_text()))
    s = trace.inertial[0]
    assert set(s.present()) == {"accel", "gyro", "orientation"}
    true = 0.02 * np.arange(1500)
    for stream in s.present().values():
        # the sensor clock (offset 1000 s, drift 1e-5) is mapped onto the app clock: the
        # mapped times sit within the read delay (~6 ms) of the truth, and keep its intervals
        err = stream.times - true
        assert abs(np.median(err) - 0.006) < 0.003 and np.ptp(err) < 1e-3
        np.testing.assert_allclose(np.diff(stream.times), 0.02, atol=2e-4)
        assert stream.rate_hz == pytest.approx(50, rel=1e-3)
    np.testing.assert_allclose(s.accel.values[0], [0.1, 0.2, 9.8])
    w = math.sqrt(1 - sum(v * v for v in Q))
    np.testing.assert_allclose(s.orientation.values[0], [w, *Q], atol=1e-8)
    assert load(write(tmp_path, ipin_text()), inertial=False).inertial == ()
    assert load(write(tmp_path, ipin_text(inertial=False), "none.txt")).inertial == ()


def test_fit_clock_is_robust_to_read_delays():
    rng = np.random.default_rng(1)
    true = np.arange(0, 200, 0.01)
    sensor = 5e4 + true * (1 - 2e-5)
    app = true + 0.003 + rng.exponential(0.002, true.size)
    app[::50] += rng.uniform(0.02, 0.3, app[::50].size)  # stalls of the app
    fit = fit_clock(sensor, app)
    assert fit.slope == pytest.approx(1 / (1 - 2e-5), abs=1e-6)
    mapped = fit(sensor)  # within 0.1 ms of the truth + the typical delay, over 200 s
    assert np.ptp(mapped - true) < 1e-4 and abs(np.median(mapped - true) - 0.0045) < 0.001
    assert 0.8 < fit.kept.mean() < 1 and fit.spread_s < 0.003
    short = fit_clock(sensor[:10], app[:10])  # too few samples: offset only
    assert short.slope == 1.0


def test_sensor_clock_in_other_units_is_an_error(tmp_path):
    text = ipin_text(drift=1e6 - 1)  # SensorTimestamp in microseconds
    with pytest.raises(DataFormatError, match="inertial=False"):
        load(write(tmp_path, text))


# sensor times before the samples' (1000 s on): only the bad line can be wrong
GOOD = "ACCE;0.0000;999.6;0.1;0.2;9.8;3"


@pytest.mark.parametrize("bad, message, field", [
    ("ACCE;0.0000;999.7;0.1;x;9.8;3", "not a number: 'x'", "acc_y"),
    ("GYRO;0.0000;999.7;0.1;0.2;3", "a GYRO line has 7 fields", None),
    ("MAGN;0.0000;999.7;0.1;0.2;0.3;3;4", "a MAGN line has 7 fields", None),
    ("AHRS;0.0000;999.7;1;2;3;0.1;0.2;3", "an AHRS line has 10 fields", None),
    ("ACCE;0.5000;999.0;0.1;0.2;9.8;3", "goes backwards", "SensorTimestamp"),
    ("ACCE;0.0000;abc;0.1;0.2;9.8;3", "not a number", "SensorTimestamp"),
    ("ACCE;zz;999.7;0.1;0.2;9.8;3", "not a number", "AppTimestamp"),
    ("ACCE;inf;999.7;0.1;0.2;9.8;3", "must be finite", "AppTimestamp"),
    ("WIFI;0.5000;1000.5;ssid;aa:01;2437", "a WIFI line has 7 fields", None),
    ("WIFI;0.5000;1000.5;ssid;aa:01;2437;strong", "not a number", "rss"),
    ("WIFI;0.5000;1000.5;ssid;aa:01;2437;-127", "below the physical floor", "rss"),
    ("WIFI;0.5000;1000.5;ssid; ;2437;-60", "empty BSSID", "bssid"),
    ("WIFI;soon;1000.5;ssid;aa:01;2437;-60", "not a number", "AppTimestamp"),
    ("POSI;3.0;1;49.46;11.11;0", "a POSI line has 7 fields", None),
    ("POSI;3.0;1;94.46;11.11;0;100", "latitude must be within", "latitude"),
    ("POSI;3.0;1;49.46;east;0;100", "not a number", "longitude"),
    ("POSI;3.0;1;49.46;11.11;0.5;100", "floor must be a whole number", "floor"),
    ("this is not a log line", "malformed line", None),
])
def test_bad_lines_name_file_line_and_field(tmp_path, bad, message, field):
    # inserted right after the header: ahead of every other sample of its stream but one
    text = ipin_text(extra=[GOOD, bad] if bad.startswith("ACCE") else [bad])
    path = write(tmp_path, text)
    with pytest.raises(DataFormatError) as info:
        load(path)
    err = info.value
    assert message in err.reason, err.reason
    assert err.path == str(path)
    assert err.line == text.splitlines().index(bad) + 1
    assert err.field == field


@pytest.mark.parametrize("bad, message, field", [
    ("AHRS;0.0000;999.7;1;2;3;0.9;0.9;0.1;3", "norm 1.277", "q2"),
    ("AHRS;0.0000;999.7;1;2;3;0.1;nan;0.3;3", "must be finite", "q3"),
    ("ACCE;0.0000;999.7;0.1;1e20;9.8;3", "beyond what a phone measures", "acc_y"),
])
def test_one_impossible_inertial_sample_is_dropped_with_a_warning(tmp_path, bad, message, field):
    text = ipin_text(extra=[GOOD, bad] if bad.startswith("ACCE") else [bad])
    path = write(tmp_path, text)
    clean = load(write(tmp_path, ipin_text(extra=[GOOD] if bad.startswith("ACCE") else []),
                       "clean.txt"))
    with pytest.warns(UserWarning, match="dropped 1 inertial sample") as caught:
        trace = load(path)
    text_of = str(caught[0].message)
    line = text.splitlines().index(bad) + 1
    assert str(path) in text_of and message in text_of and f"line {line}, {field}:" in text_of
    stream = "orientation" if bad.startswith("AHRS") else "accel"
    assert len(getattr(trace.inertial[0], stream)) == len(getattr(clean.inertial[0], stream))


def test_bad_inertial_lines_do_not_matter_with_inertial_false(tmp_path):
    path = write(tmp_path, ipin_text(extra=["AHRS;0.0;999.7;1;2;3;0.9;0.9;0.1;3"]))
    assert load(path, inertial=False).n_scans == 15


# ---------------------------------------------------------------------------- real files
def _rotation_matrices(q):
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


@pytest.fixture(scope="module")
def real_log(shared_data):
    path = (shared_data / "ipin2023_track3" / "logfiles"
            / "IPIN2023_T3_TrainingTrial23_repetition03.txt.gz")
    if not path.is_file():
        pytest.skip(f"{path} not available")
    start = time.perf_counter()
    trace = load(path)
    seconds = time.perf_counter() - start
    raw = {"WIFI": [], "AHRS": [], "ACCE": []}
    with gzip.open(path, "rt") as fh:
        for line in fh:
            kind = line[:4]
            if kind in raw:
                raw[kind].append(line.rstrip("\n").split(";"))
    return trace, seconds, raw, path


@pytest.mark.realdata
def test_real_logfile_scans_and_ground_truth(real_log):
    trace, seconds, raw, path = real_log
    assert seconds < 2.0
    app_times = sorted({float(f[1]) for f in raw["WIFI"]})
    assert trace.n_scans == len(app_times) == 72
    np.testing.assert_array_equal(trace.times, app_times)
    assert 10 <= trace.heard.sum(axis=1).mean() <= 20  # ~15 APs per scan
    lm = read_landmarks(path)
    assert 12 <= lm.times.size <= 26 and set(lm.floor.tolist()) == {-2}
    ok = np.isfinite(trace.positions).all(axis=1)
    inside = (trace.times >= lm.times[0]) & (trace.times <= lm.times[-1])
    np.testing.assert_array_equal(ok, inside)
    assert np.abs(trace.positions[ok]).max() < 200  # metres from the default origin
    step = np.linalg.norm(np.diff(trace.positions[ok], axis=0), axis=1)
    dt = np.diff(trace.times[ok])
    assert 20 < step.sum() < 300 and (step / dt).max() < 2.5  # walking, <= 2.5 m/s
    assert 140 <= np.ptp(trace.times) <= 300


@pytest.mark.realdata
def test_real_logfile_inertial(real_log):
    trace, _, raw, _ = real_log
    s = trace.inertial[0]
    assert set(s.present()) == {"accel", "gyro", "orientation"}
    for stream in s.present().values():
        assert 45 <= stream.rate_hz <= 105
        assert abs(stream.times[0] - trace.times[0]) < 5  # on the scans' (app) clock
    app = np.array([float(f[1]) for f in raw["ACCE"]])
    assert np.median(np.abs(s.accel.times - app)) < 0.005
    # the quaternion is q2, q3, q4 with w >= 0, phone -> ENU; the file's angle columns are
    # yaw = -(Android azimuth), pitch = -(Android pitch), roll = Android roll
    angles = np.array([[float(v) for v in f[3:6]] for f in raw["AHRS"]])
    R = _rotation_matrices(s.orientation.values)
    azimuth = np.degrees(np.arctan2(R[:, 0, 1], R[:, 1, 1]))
    pitch = np.degrees(np.arcsin(-R[:, 2, 1]))
    roll = np.degrees(np.arctan2(-R[:, 2, 0], R[:, 2, 2]))
    wrap = lambda a: (a + 180) % 360 - 180  # noqa: E731
    assert np.abs(wrap(angles[:, 2] + azimuth)).max() < 1.0
    assert np.abs(wrap(angles[:, 0] + pitch)).max() < 1.0
    assert np.abs(wrap(angles[:, 1] - roll)).max() < 1.0
    # and gravity: the accelerometer's +g, rotated to the world, points up
    acc = np.array([[float(v) for v in f[3:6]] for f in raw["ACCE"]])
    n = min(len(acc), len(R))
    up = np.einsum("kij,kj->ki", R[:n], acc[:n]).mean(axis=0)
    assert up[2] == pytest.approx(9.8, abs=0.5) and np.hypot(up[0], up[1]) < 0.5
