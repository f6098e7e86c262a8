"""format_info and format_folder_info: readable summaries of a trace and of a folder of walks."""

import warnings

import numpy as np
import pytest

from wifislam.data import ScanTrace, format_folder_info, format_info, load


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


# ---------------------------------------------------------------------------- folders
def _walk(name, n, p, heard, positions=None, interpolated=None, fmt="csv-wide"):
    rssi = np.full((n, p), np.nan)
    rssi[:, :heard] = -60.0
    return ScanTrace(rssi=rssi, times=np.arange(n) * 2.0, ap_ids=[f"{name}-{k}" for k in range(p)],
                     positions=positions, interpolated=interpolated, name=name, format=fmt)


def _split_summary(text):
    summary, table = text.split("\n\n")
    return dict(line.split(":", 1) for line in summary.splitlines()), table.splitlines()


def test_format_folder_info_synthetic():
    walks = [
        _walk("a", 3, 4, 2, positions=np.zeros((3, 2))),
        _walk("walk-with-a-long-name", 5, 6, 3),
        _walk("c", 10, 2, 1, positions=np.zeros((10, 2)), interpolated=np.ones(10, bool),
              fmt="ilc2"),
    ]
    summary, table = _split_summary(format_folder_info(walks, "my-floor"))
    assert summary["folder"].strip() == "my-floor"
    assert summary["walks"].strip() == "3"
    assert summary["scans"].strip() == "18 in all; per walk 3 / 5 / 10 (min / median / max)"
    assert summary["access points"].strip() == "12 in all walks together"
    assert summary["duration per walk"].strip() == (
        "4.0 s / 8.0 s / 18.0 s (min / median / max); 30.0 s in all")
    assert summary["APs heard per scan"].strip() == "1.7 on average (min 1, max 3)"
    assert summary["ground truth"].strip() == (
        "partly: 2 of 3 walks (interpolated between waypoints)")
    assert summary["formats"].strip() == "csv-wide, ilc2"
    assert table[0].split() == ["walk", "scans", "APs", "duration", "APs/scan", "ground", "truth"]
    assert table[1].split() == ["a", "3", "4", "4.0", "s", "2.0", "yes"]
    assert table[2].split() == ["walk-with-a-long-name", "5", "6", "8.0", "s", "3.0", "no"]
    assert table[3].split() == ["c", "10", "2", "18.0", "s", "1.0", "interpolated"]
    # aligned columns: every row puts its ground truth at the same column
    starts = {line.index(line.split()[-1], len("walk-with-a-long-name")) for line in table[1:]}
    assert len(starts) == 1


def test_format_folder_info_ground_truth_yes_and_no():
    gt = [_walk(k, 3, 2, 1, positions=np.zeros((3, 2))) for k in "ab"]
    assert _split_summary(format_folder_info(gt, "f"))[0]["ground truth"].strip() == "yes"
    none = [_walk(k, 3, 2, 1) for k in "ab"]
    assert _split_summary(format_folder_info(none, "f"))[0]["ground truth"].strip() == "no"


def test_format_folder_info_needs_a_walk():
    with pytest.raises(ValueError, match="at least one trace"):
        format_folder_info([], "empty")


@pytest.mark.realdata
def test_format_folder_info_real_ilc_floor(shared_data):
    folder = shared_data / "ilc2_site2_F4" / "wifi_waypoint_only"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a few files repeat a BSSID within one scan
        traces = load(folder)
    summary, table = _split_summary(format_folder_info(traces, folder.name))
    assert summary["walks"].strip() == "26"
    assert summary["scans"].strip().startswith("416 in all")
    assert summary["access points"].strip().startswith("1958 ")
    assert summary["ground truth"].strip() == "yes (interpolated between waypoints)"
    assert summary["formats"].strip() == "ilc2"
    assert len(table) == 1 + 26
    assert [line.split()[0] for line in table[1:]] == [t.name for t in traces]
    assert all(line.endswith("interpolated") for line in table[1:])
    assert len({len(line) for line in table[1:]}) == 1  # aligned
    assert max(len(line) for line in table) < 100
