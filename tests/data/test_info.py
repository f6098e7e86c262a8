"""format_info: a readable summary block of a trace."""

import warnings

import numpy as np
import pytest

from wifislam.data import ScanTrace, format_info, load


def test_format_info_facts():
    rssi = np.array([[-50, np.nan], [-60, -70], [np.nan, -40], [-55, -45]], dtype=float)
    trace = ScanTrace(rssi=rssi, times=[0, 1.5, 3, 4.5], ap_ids=("a", "b"),
                      positions=np.zeros((4, 2)), name="demo", format="csv-wide",
                      source="demo.csv")
    text = format_info(trace)
    lines = dict(line.split(":", 1) for line in text.splitlines())
    assert lines["format"].strip() == "csv-wide"
    assert lines["scans"].strip() == "4"
    assert lines["access points"].strip() == "2"
    assert lines["duration"].strip() == "4.5 s"
    assert lines["scan interval"].strip().startswith("1.5 s")
    assert lines["APs heard per scan"].strip().startswith("1.5 on average")
    assert lines["RSSI range"].strip() == "-70 to -40 dBm"
    assert lines["ground truth"].strip() == "yes"


def test_format_info_without_ground_truth_or_splits(tmp_path):
    path = tmp_path / "wide.csv"
    path.write_text("time,a\n" + "".join(f"{t},-5{t}\n" for t in range(6)))
    text = format_info(load(path))
    assert "no" in next(l for l in text.splitlines() if l.startswith("ground truth"))
    assert "splits" not in text  # a generic CSV has no split


def test_format_info_shows_split_labels(tmp_path):
    path = tmp_path / "TwoLoops.slam"
    path.write_text("time,x,y,a,b\n" + "".join(f"{t},{t},0,-5{t},-100\n" for t in range(6)))
    text = format_info(load(path))
    assert text.rstrip().endswith("train 3 (first half), test 3 (second half)")


@pytest.mark.realdata
def test_format_info_real_ilc(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = load(shared_data / "ilc2_site2_F4" / "raw")[0]
    assert "interpolated between waypoints" in format_info(trace)
