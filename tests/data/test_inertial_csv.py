"""The inertial CSV (``walk.imu.csv`` next to ``walk.csv``): layout, pairing, every bad line."""

import gzip
import math

import numpy as np
import pytest

from wifislam.data import load
from wifislam.data.formats import detect_format
from wifislam.data.formats.inertial_csv import companion_path, read_streams
from wifislam.errors import DataFormatError

WIFI_LONG = "time,ap,rssi,x,y\n" + "".join(
    f"{t}.0,ap1,-6{t},{t}.0,0.0\n{t}.0,ap2,-7{t},{t}.0,0.0\n" for t in range(4))
WIFI_WIDE = "time,x,y,ap1,ap2\n" + "".join(f"{t}.0,{t}.0,0.0,-6{t},-7{t}\n" for t in range(4))

IMU = """\
time,sensor,x,y,z,w
0.00,accel,0.1,0.2,9.8,
0.00,gyro,0.01,0.02,0.03,
0.00,orientation,0.1,0.2,0.3,
0.00,magnet,-25,7.5,-31.5,
0.02,accel,0.2,0.2,9.8,
0.02,orientation,0.1,0.2,0.3,0.927362
0.04,accel,0.3,0.2,9.8,
"""


def write(folder, name, text, gz=False):
    path = folder / name
    path.write_bytes(gzip.compress(text.encode()) if gz else text.encode())
    return path


def test_companion_is_loaded_automatically(tmp_path):
    wifi = write(tmp_path, "walk.csv", WIFI_LONG)
    write(tmp_path, "walk.imu.csv", IMU)
    trace = load(wifi)
    assert trace.format == "csv-long" and trace.has_inertial
    s = trace.inertial[0]
    np.testing.assert_array_equal(s.accel.times, [0.0, 0.02, 0.04])
    np.testing.assert_allclose(s.accel.values[2], [0.3, 0.2, 9.8])
    np.testing.assert_allclose(s.gyro.values, [[0.01, 0.02, 0.03]])
    np.testing.assert_allclose(s.magnet.values, [[-25, 7.5, -31.5]])
    w = math.sqrt(1 - 0.14)
    np.testing.assert_allclose(s.orientation.values, [[w, 0.1, 0.2, 0.3]] * 2, atol=1e-6)
    assert load(wifi, inertial=False).inertial == ()


@pytest.mark.parametrize("wifi_name, imu_name, wifi_gz, imu_gz", [
    ("walk.csv", "walk.imu.csv", False, False),
    ("walk.csv.gz", "walk.imu.csv", True, False),
    ("walk.csv.gz", "walk.imu.csv.gz", True, True),
    ("walk.txt", "walk.imu.csv.gz", False, True),
])
def test_pairing_by_name(tmp_path, wifi_name, imu_name, wifi_gz, imu_gz):
    wifi = write(tmp_path, wifi_name, WIFI_WIDE, gz=wifi_gz)
    imu = write(tmp_path, imu_name, IMU, gz=imu_gz)
    assert companion_path(wifi) == imu
    assert load(wifi).format == "csv-wide" and load(wifi).has_inertial


def test_no_companion_and_two_companions(tmp_path):
    wifi = write(tmp_path, "walk.csv", WIFI_LONG)
    assert companion_path(wifi) is None and load(wifi).inertial == ()
    write(tmp_path, "other.imu.csv", IMU)  # another walk's
    assert load(wifi).inertial == ()
    write(tmp_path, "walk.imu.csv", IMU)
    write(tmp_path, "walk.imu.csv.gz", IMU, gz=True)
    with pytest.raises(DataFormatError, match="two inertial files"):
        load(wifi)


def test_inertial_path_option(tmp_path):
    wifi = write(tmp_path, "walk.csv", WIFI_LONG)
    imu = write(tmp_path, "sensors.csv", IMU)
    trace = load(wifi, inertial_path=imu)
    assert len(trace.inertial[0].accel) == 3
    with pytest.raises(DataFormatError, match="contradict"):
        load(wifi, inertial_path=imu, inertial=False)
    with pytest.raises(DataFormatError, match="no such file"):
        load(wifi, inertial_path=tmp_path / "missing.csv")


def test_columns_in_any_order_without_w_and_extra_columns(tmp_path):
    imu = "sensor,accuracy,z,y,x,time\naccel,3,9.8,0.2,0.1,0.5\norientation,3,0.3,0.2,0.1,0.5\n"
    s = read_streams(write(tmp_path, "a.imu.csv", imu))
    np.testing.assert_allclose(s.accel.values, [[0.1, 0.2, 9.8]])
    assert s.accel.times.tolist() == [0.5]
    assert s.orientation.values[0, 0] == pytest.approx(math.sqrt(0.86))
    assert s.gyro is None and s.magnet is None
    quoted = 'time,sensor,x,y,z\n0.5,"accel",0.1,0.2,9.8\n'
    assert read_streams(write(tmp_path, "q.imu.csv", quoted)).accel.values.shape == (1, 3)


def test_an_inertial_csv_is_not_a_scan_file(tmp_path):
    imu = write(tmp_path, "walk.imu.csv", IMU)
    with pytest.raises(DataFormatError, match="unknown file format"):
        detect_format(imu)
    with pytest.raises(DataFormatError, match="inertial CSV"):
        load(imu, format="csv")
    write(tmp_path, "walk.csv", WIFI_LONG)
    write(tmp_path, "other.csv", WIFI_WIDE)
    for fmt in (None, "csv"):
        traces = load(tmp_path, format=fmt)  # the folder's companions are skipped
        assert [t.name for t in traces] == ["other", "walk"]
        assert traces[0].inertial == () and traces[1].has_inertial


def test_clock_mismatch_warns(tmp_path):
    wifi = write(tmp_path, "walk.csv", WIFI_LONG)
    header, *rows = IMU.splitlines()
    shifted = [f"{float(r.split(',')[0]) + 1.7e9},{r.split(',', 1)[1]}" for r in rows]
    write(tmp_path, "walk.imu.csv", "\n".join([header, *shifted]) + "\n")
    with pytest.warns(UserWarning, match="same clock"):
        load(wifi)


def test_inertial_false_is_accepted_by_every_format(tmp_path):
    uw = write(tmp_path, "scans.txt", "".join(f"{t}.0 aa:00 {t}.0 0.0 -60\n" for t in range(4)))
    assert load(uw, inertial=False).inertial == ()
    with pytest.raises(DataFormatError, match="no option"):
        load(uw, inertial_path="x.csv")


BAD = [
    ("0.06,accel,0.1,abc,9.8,", "not a number: 'abc'", "y"),
    ("0.06,accel,0.1,,9.8,", "not a number: ''", "y"),
    ("0.06,gyro,0.1,0.2,inf,", "must be finite", "z"),
    ("0.06,magnet,0.1,0.2,nan,", "must be finite", "z"),
    ("later,accel,0.1,0.2,9.8,", "not a number", "time"),
    ("0.06,accel,0.1,0.2,9.8", "expected 6 fields", None),
    ("0.06,accel,0.1,0.2,9.8,1,2", "expected 6 fields", None),
    ("0.06,pressure,1013,0,0,", "unknown sensor 'pressure'", "sensor"),
    ("0.06,accel,0.1,0.2,9.8,1", "w is for orientation rows only", "w"),
    ("0.01,accel,0.1,0.2,9.8,", "goes backwards", "time"),
    ("0.06,orientation,0.9,0.9,0.1,", "norm 1.277", "x"),
    ("0.06,orientation,0.1,0.2,0.3,0.5", "norm 0.6245", "w"),
    ("0.06,orientation,0.1,0.2,0.3,w", "not a number", "w"),
    ('0.06,"accel,0.1,0.2,9.8,', "malformed CSV line", None),
]


@pytest.mark.parametrize("bad, message, field", BAD)
def test_bad_lines_name_file_line_and_field(tmp_path, bad, message, field):
    wifi = write(tmp_path, "walk.csv", WIFI_LONG)
    text = IMU + bad + "\n"
    imu = write(tmp_path, "walk.imu.csv", text)
    with pytest.raises(DataFormatError) as info:
        load(wifi)
    err = info.value
    assert message in err.reason, err.reason
    assert err.path == str(imu)
    assert err.line == len(text.splitlines())
    assert err.field == field
    assert load(wifi, inertial=False).inertial == ()


@pytest.mark.parametrize("header, message", [
    ("time,sensor,x,y", "'z' is missing"),
    ("time,sensor,x,y,z,x", "column 'x' appears 2 times"),
    ("time,sensor,y", "'x', 'z' are missing"),
])
def test_bad_headers(tmp_path, header, message):
    with pytest.raises(DataFormatError, match=message) as info:
        read_streams(write(tmp_path, "a.imu.csv", header + "\n0,accel,1,2,3\n"))
    assert info.value.line == 1


def test_empty_inertial_csv(tmp_path):
    with pytest.raises(DataFormatError, match="empty"):
        read_streams(write(tmp_path, "a.imu.csv", "\n"))
    assert read_streams(write(tmp_path, "b.imu.csv", "time,sensor,x,y,z\n")) is None
