"""``wifislam info`` on walks with inertial streams: the streams, their rates, how many walks."""

import numpy as np
import pytest

from wifislam.data import ScanTrace, concatenate, format_folder_info, format_info, load
from wifislam.data.inertial import InertialStreams, Stream


def _streams(rate_accel=50.0, rate_gyro=50.0, with_magnet=True):
    def stream(rate, d=3):
        t = np.arange(0, 10, 1 / rate)
        v = np.zeros((t.size, d))
        if d == 4:
            v[:, 0] = 1
        return Stream(t, v)

    return InertialStreams(accel=stream(rate_accel), gyro=stream(rate_gyro),
                           orientation=stream(rate_accel, 4),
                           magnet=stream(rate_accel) if with_magnet else None)


def _walk(name, inertial=None):
    rssi = np.full((4, 2), -60.0)
    return ScanTrace(rssi=rssi, times=np.arange(4) * 2.0, ap_ids=("a", "b"), name=name,
                     format="csv-wide", inertial=(inertial,) if inertial else ())


def _rows(text):
    return dict(line.split(":", 1) for line in text.split("\n\n")[0].splitlines())


def test_format_info_lists_streams_and_rates():
    text = format_info(_walk("w", _streams()))
    assert _rows(text)["inertial"].strip() == (
        "accel 50 Hz, gyro 50 Hz, orientation 50 Hz, magnet 50 Hz")
    assert _rows(format_info(_walk("w")))["inertial"].strip() == "none"
    both = concatenate([_walk("a", _streams(with_magnet=False)), _walk("b")])
    assert _rows(format_info(both))["inertial"].strip() == (
        "1 of 2 walks: accel 50 Hz, gyro 50 Hz, orientation 50 Hz")


def test_format_folder_info_counts_walks_and_rate_ranges():
    walks = [_walk("a", _streams(rate_gyro=100.0)), _walk("b", _streams()), _walk("c")]
    text = format_folder_info(walks, "f")
    assert _rows(text)["inertial"].strip() == (
        "2 of 3 walks: accel 50 Hz, gyro 50-100 Hz, orientation 50 Hz, magnet 50 Hz")
    table = text.split("\n\n")[1].splitlines()
    assert table[0].split()[-1] == "inertial"
    assert [row.split()[-1] for row in table[1:]] == ["yes", "yes", "no"]
    assert len({row.rindex(row.split()[-1]) for row in table}) == 1  # aligned column
    # without any inertial walk the table has no such column
    plain = format_folder_info([_walk("a"), _walk("b")], "f")
    assert "inertial" not in plain.split("\n\n")[1]
    assert _rows(plain)["inertial"].strip() == "none"


def test_ground_truth_of_part_of_the_scans():
    pos = np.array([[0, 0], [1, 0], [np.nan, np.nan], [np.nan, np.nan]], dtype=float)
    trace = ScanTrace(rssi=np.full((4, 1), -60.0), times=np.arange(4.0), ap_ids=("a",),
                      positions=pos, interpolated=[False, True, False, False])
    assert _rows(format_info(trace))["ground truth"].strip() == (
        "yes for 2 of 4 scans, interpolated between waypoints")


@pytest.mark.realdata
def test_info_real_ipin_logfile(shared_data):
    path = (shared_data / "ipin2023_track3" / "logfiles"
            / "IPIN2023_T3_TrainingTrial23_repetition03.txt.gz")
    if not path.is_file():
        pytest.skip(f"{path} not available")
    rows = _rows(format_info(load(path)))
    assert rows["format"].strip() == "ipin"
    assert rows["inertial"].strip() == "accel 50 Hz, gyro 50 Hz, orientation 50 Hz"
    assert rows["ground truth"].strip().startswith("yes for 40 of 72 scans")
