"""ILC 2.0 files with inertial lines: the four streams, their clock, and every bad inertial line."""

import math
import time

import numpy as np
import pytest

from wifislam.data import load
from wifislam.errors import DataFormatError

T0 = 1574149352000  # unix ms


def _wifi(t_ms, ap="aa:01", rssi=-60):
    return f"{t_ms}\tTYPE_WIFI\tnet\t{ap}\t{rssi}\t2437\t{t_ms - 100}"


def ilc_text(inertial_lines=(), n_samples=5, rot="\t0.1\t0.2\t0.3\t3"):
    """Four scans 2 s apart, two waypoints, and ``n_samples`` of each stream at 50 Hz."""
    lines = ["#\tstartTime:%d" % T0, f"{T0}\tTYPE_WAYPOINT\t0.0\t0.0"]
    for k in range(n_samples):
        t = T0 + 20 * k
        lines += [f"{t}\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3",
                  f"{t}\tTYPE_MAGNETIC_FIELD\t-25.0\t7.5\t-31.5\t3",
                  f"{t}\tTYPE_GYROSCOPE\t0.01\t0.02\t0.03\t3",
                  f"{t}\tTYPE_ROTATION_VECTOR{rot}",
                  f"{t}\tTYPE_ACCELEROMETER_UNCALIBRATED\t0.1\t0.2\t9.8\t0\t0\t0\t3"]
    lines += list(inertial_lines)
    lines += [_wifi(T0 + 1000 + 2000 * k) for k in range(4)]
    lines += [f"{T0 + 8000}\tTYPE_WAYPOINT\t8.0\t0.0", "#\tendTime:%d" % (T0 + 8000)]
    return "\n".join(lines) + "\n"


def write(tmp_path, text, name="traj.txt"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_streams_are_read_on_the_scans_clock(tmp_path):
    trace = load(write(tmp_path, ilc_text()))
    assert trace.format == "ilc2"
    assert len(trace.inertial) == 1 and trace.has_inertial
    s = trace.inertial[0]
    assert set(s.present()) == {"accel", "gyro", "orientation", "magnet"}
    np.testing.assert_array_equal(s.accel.times, (T0 + 20 * np.arange(5)) / 1000)
    np.testing.assert_array_equal(trace.times, (T0 + 1000 + 2000 * np.arange(4)) / 1000)
    assert trace.times[0] == (T0 + 1000) / 1000  # unix seconds, not shifted to 0
    np.testing.assert_allclose(s.accel.values[0], [0.1, 0.2, 9.8])
    np.testing.assert_allclose(s.gyro.values[0], [0.01, 0.02, 0.03])
    np.testing.assert_allclose(s.magnet.values[0], [-25.0, 7.5, -31.5])
    # x, y, z -> w, x, y, z with w = sqrt(1 - x^2 - y^2 - z^2)
    np.testing.assert_allclose(s.orientation.values[0], [math.sqrt(1 - 0.14), 0.1, 0.2, 0.3])
    assert s.accel.rate_hz == pytest.approx(50.0, rel=1e-4)
    # the _UNCALIBRATED duplicates are not read
    assert len(s.accel) == 5


def test_inertial_false_skips_and_files_without_inertial_lines(tmp_path):
    path = write(tmp_path, ilc_text())
    assert load(path, inertial=False).inertial == ()
    no_imu = "\n".join(l for l in ilc_text().splitlines() if "TYPE_WIFI" in l or "WAYPOINT" in l)
    trace = load(write(tmp_path, no_imu + "\n", "wifi_only.txt"))
    assert trace.inertial == () and not trace.has_inertial
    # the rest of the trace does not depend on the option
    a, b = load(path), load(path, inertial=False)
    np.testing.assert_array_equal(a.rssi, b.rssi)
    np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.parametrize("rot, expected", [
    ("\t0.1\t0.2\t0.3", [math.sqrt(0.86), 0.1, 0.2, 0.3]),  # x y z
    ("\t0.1\t0.2\t0.3\t2", [math.sqrt(0.86), 0.1, 0.2, 0.3]),  # x y z accuracy (the ILC app)
    ("\t0.1\t0.2\t0.3\t-0.927362", [-0.927362, 0.1, 0.2, 0.3]),  # x y z w (negative w kept)
    ("\t0.1\t0.2\t0.3\t0.927362\t3", [0.927362, 0.1, 0.2, 0.3]),  # x y z w accuracy
    ("\t0.1\t0.2\t0.3\t0.927362\t0.5236\t3", [0.927362, 0.1, 0.2, 0.3]),  # + heading accuracy
    ("\t0\t0\t0\t1", [1, 0, 0, 0]),  # an integer 4th value is the accuracy: same rotation
])
def test_rotation_vector_layouts(tmp_path, rot, expected):
    q = load(write(tmp_path, ilc_text(rot=rot))).inertial[0].orientation.values[0]
    np.testing.assert_allclose(q, np.array(expected) / np.linalg.norm(expected), atol=1e-6)
    assert np.linalg.norm(q) == pytest.approx(1.0)


def test_nearly_unit_rotation_is_normalised(tmp_path):
    # |xyz| slightly above 1 (rounding in the file): w = 0 and the vector is normalised
    q = load(write(tmp_path, ilc_text(rot="\t0.6\t0.8\t0.004\t3"))).inertial[0].orientation
    np.testing.assert_allclose(np.linalg.norm(q.values, axis=1), 1.0)
    assert q.values[0, 0] == 0.0


BAD_LINES = [
    (f"{T0 + 200}\tTYPE_ACCELEROMETER\t0.1\tabc\t9.8\t3", "not a number: 'abc'", "y"),
    (f"{T0 + 200}\tTYPE_GYROSCOPE\t0.1\t0.2", "has 6 fields", None),
    (f"{T0 + 200}\tTYPE_GYROSCOPE\t0.1\t0.2\t0.3\t3\t4", "has 6 fields", None),
    (f"{T0 + 200}\tTYPE_MAGNETIC_FIELD\t0.1\t0.2\tinf\t3", "must be finite", "z"),
    (f"{T0 + 200}\tTYPE_MAGNETIC_FIELD\t0.1\t0.2\tnan\t3", "must be finite", "z"),
    (f"1x{T0}\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3", "not a number", "unix_ms"),
    (f"{T0 + 10}\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3", "goes backwards", "unix_ms"),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.9\t0.9\t0.1\t3", "norm 1.277", "x"),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\t0.2\t0.3\t0.5\t3", "norm 0.6245", "w"),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\t0.2\t0.3\t0.5", "norm 0.6245", "w"),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\t0.2\t0.3\tbad", "not a number", "accuracy"),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\t0.2", "TYPE_ROTATION_VECTOR line has 6 fields",
     None),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\t0.2\t0.3\t1\t2\t3\t4", "has 6 fields", None),
    (f"{T0 + 200}\tTYPE_ROTATION_VECTOR\t0.1\tx\t0.3\t3", "not a number: 'x'", "y"),
]


@pytest.mark.parametrize("bad, message, field", BAD_LINES)
def test_bad_inertial_line_names_file_line_and_field(tmp_path, bad, message, field):
    text = ilc_text(inertial_lines=[bad])
    path = write(tmp_path, text)
    with pytest.raises(DataFormatError) as info:
        load(path)
    err = info.value
    assert message in err.reason
    assert err.path == str(path)
    assert err.line == text.splitlines().index(bad) + 1
    assert err.field == field
    # with inertial=False the same file reads (the bad line is an inertial one)
    assert load(path, inertial=False).inertial == ()


# ---------------------------------------------------------------------------- real files
def _rotate(q, v):
    """Rotate the vectors ``v`` (k, 3) by the unit quaternions ``q`` (k, 4: w, x, y, z)."""
    w, u = q[:, :1], q[:, 1:]
    t = 2 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


@pytest.fixture(scope="module")
def f4_walk(shared_data):
    path = sorted((shared_data / "ilc2_site2_F4" / "imu_wifi").glob("*.txt.gz"))[0]
    start = time.perf_counter()
    trace = load(path)
    return trace, time.perf_counter() - start, path


@pytest.mark.realdata
def test_real_f4_imu_wifi(f4_walk):
    trace, seconds, path = f4_walk
    assert seconds < 2.0
    assert trace.has_inertial and len(trace.inertial) == 1
    s = trace.inertial[0]
    assert set(s.present()) == {"accel", "gyro", "orientation", "magnet"}
    for stream in s.present().values():
        assert stream.rate_hz == pytest.approx(50, rel=0.05)
        # the streams cover the walk, on the scans' clock (unix seconds)
        assert abs(stream.times[0] - trace.times[0]) < 5
        assert stream.times[-1] > trace.times[-1] - 5
    assert trace.times[0] > 1.5e9  # unix seconds, not shifted
    np.testing.assert_allclose(np.linalg.norm(s.orientation.values, axis=1), 1, atol=1e-9)
    # phone frame -> east-north-up: gravity (the accelerometer's +g) points up in the world
    n = min(len(s.accel), len(s.orientation))
    assert np.array_equal(s.accel.times[:n], s.orientation.times[:n])
    up = _rotate(s.orientation.values[:n], s.accel.values[:n]).mean(axis=0)
    assert up[2] == pytest.approx(9.8, abs=0.3) and np.hypot(up[0], up[1]) < 0.5
    assert np.linalg.norm(s.magnet.values, axis=1).mean() == pytest.approx(45, abs=25)  # uT


@pytest.mark.realdata
def test_real_f4_raw_file_same_streams(shared_data, f4_walk):
    """The complete raw file (with _UNCALIBRATED, beacon lines) gives the imu_wifi streams."""
    trace, _, path = f4_walk
    raw = load(shared_data / "ilc2_site2_F4" / "raw" / path.name[:-3])
    for name, stream in trace.inertial[0].present().items():
        other = getattr(raw.inertial[0], name)
        np.testing.assert_array_equal(stream.times, other.times)
        np.testing.assert_array_equal(stream.values, other.values)
    np.testing.assert_array_equal(trace.times, raw.times)


@pytest.mark.realdata
def test_real_wifi_only_file_has_no_inertial(shared_data, f4_walk):
    trace = load(shared_data / "ilc2_site2_F4" / "wifi_waypoint_only" / f4_walk[2].name[:-3])
    assert trace.inertial == ()
    np.testing.assert_array_equal(trace.times, f4_walk[0].times)
