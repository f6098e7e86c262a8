"""Reading every supported format: real files (when present) and small self-written ones."""

import gzip
import time
import warnings

import numpy as np
import pytest

from wifislam.data import ScanTrace, load, load_many
from wifislam.data.formats import FORMATS, detect_format, read_trace
from wifislam.data.formats.ilc import read_floor
from wifislam.data.formats.slam import CLASSIC_SPLITS
from wifislam.data.trace import MissingSplitError
from wifislam.errors import WifiSlamError

UW = "uw_robot_wireless"
ILC = "ilc2_site2_F4"

# --------------------------------------------------------------------------- small valid files
UW_TEXT = """\
10.0 aa:00 1.0 2.0 -60
10.0 bb:00 1.0 2.0 -70
11.5 aa:00 1.5 2.0 -61
13.0 bb:00 2.0 2.0 -72
13.0 cc:00 2.0 2.0 -80
14.5 aa:00 2.5 2.0 -65
"""

SLAM_TEXT = """\
time,x,y,aa:00,bb:00,cc:00
0.0,10.0,20.0,-60.0,-100.0,-70.0
0.5,10.5,20.0,-61.0,-100.0,-100.0
1.0,11.0,20.0,-100.0,-55.0,-71.0
1.5,11.5,20.0,-62.0,-56.0,-100.0
"""

ILC_TEXT = (
    "#\tstartTime:1000000\n"
    "1000000\tTYPE_WAYPOINT\t0.0\t0.0\n"
    "1001000\tTYPE_ACCELEROMETER\t0.1\t0.2\t9.8\t3\n"
    "1002000\tTYPE_WIFI\t\tbb:01\t-50\t2437\t1001900\n"
    "1002000\tTYPE_WIFI\tcafe\taa:01\t-60\t2437\t1001900\n"
    "1002000\tTYPE_WIFI\tcafe\tcc:01\t-80\t5220\t990000\n"
    "1004000\tTYPE_WAYPOINT\t4.0\t8.0\n"
    "1004000\tTYPE_WIFI\t\taa:01\t-62\t2437\t1003900\n"
    "1006000\tTYPE_WIFI\t\taa:01\t-63\t2437\t1005900\n"
    "1006000\tTYPE_WIFI\t\tcc:01\t-81\t5220\t1005000\n"
    "1008000\tTYPE_WIFI\t\tbb:01\t-52\t2437\t1000000\n"
    "#\tendTime:1008000\n"
)

IPIN_TEXT = """\
% LogFile created by the 'GetSensorData' App for Android.
ACCE;0.010;500.000;0.1;0.2;9.8;3
WIFI;1.000;501.000;net;aa:01;2437;-60
WIFI;1.000;501.001;net;bb:01;2412;-70
POSI;2.000;1;49.4600;11.1100;0;100
WIFI;3.000;503.000;net;aa:01;2437;-61
WIFI;5.000;505.000;;cc:01;5220;-80
WIFI;5.000;505.000;net;bb:01;2412;-72
POSI;6.000;2;49.4601;11.1100;0;100
WIFI;7.000;507.000;net;aa:01;2437;-65
"""

CSV_LONG_TEXT = """\
time,ap,rssi,x,y
0.0,ap1,-60,0.0,0.0
0.0,ap2,-70,0.0,0.0
1.0,ap1,-61,1.0,0.0
2.0,ap2,-72,2.0,0.0
2.0,ap3,-80,2.0,0.0
"""

CSV_WIDE_TEXT = """\
time,x,y,ap1,ap2,ap3
0.0,0.0,0.0,-60,,-70
1.0,1.0,0.0,NaN,-55,
2.0,2.0,0.0,-62,-56,-75
"""

SAMPLES = {
    "uw-floor": ("scans.txt", UW_TEXT, (4, 3)),
    "slam": ("walk.slam", SLAM_TEXT, (4, 3)),
    "ilc2": ("traj.txt", ILC_TEXT, (4, 3)),
    "ipin": ("log.txt", IPIN_TEXT, (4, 3)),
    "csv-long": ("long.csv", CSV_LONG_TEXT, (3, 3)),
    "csv-wide": ("wide.csv", CSV_WIDE_TEXT, (3, 3)),
}


def write(tmp_path, name, text, *, gz=False, bom=False, crlf=False):
    if crlf:
        text = text.replace("\n", "\r\n")
    data = (b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8")
    path = tmp_path / name
    path.write_bytes(gzip.compress(data) if gz else data)
    return path


# --------------------------------------------------------------------------- real files
@pytest.mark.realdata
def test_uw_floor_shape_and_classic_split(shared_data):
    t0 = time.perf_counter()
    trace = load(shared_data / UW / "uw-floor.txt")
    elapsed = time.perf_counter() - t0
    assert (trace.n_scans, trace.n_aps) == (394, 30)
    assert trace.format == "uw-floor"
    assert list(trace.ap_ids) == sorted(trace.ap_ids)
    assert trace.has_ground_truth and not trace.interpolated.any()
    np.testing.assert_array_equal(trace.splits["train"], np.arange(215))
    np.testing.assert_array_equal(trace.splits["test"], np.arange(215, 394))
    assert (len(trace.train), len(trace.test)) == (215, 179)
    assert trace.split_labels == {"train": "lap 1", "test": "lap 2"}
    assert trace.describe_split("train") == "lap 1 of uw-floor: 215 of 394 scans"
    assert trace.describe_split("test") == "lap 2 of uw-floor: 179 of 394 scans"
    assert trace.heard.sum() == 5503
    assert np.nanmin(trace.rssi) == -90 and np.nanmax(trace.rssi) == -34
    assert trace.positions[0].tolist() == [23.40, 5.55]
    assert elapsed < 1.0


@pytest.mark.realdata
def test_uw_file_other_than_the_papers_gets_no_split(shared_data, tmp_path):
    lines = (shared_data / UW / "uw-floor.txt").read_text().splitlines(keepends=True)
    last_time = lines[-1].split()[0]
    kept = "".join(line for line in lines if line.split()[0] != last_time)  # drop the last scan
    shorter = write(tmp_path, "uw-floor.txt", kept)
    trace = load(shorter)
    assert trace.n_scans == 393 and trace.splits == {}


@pytest.mark.realdata
@pytest.mark.parametrize("name, n", [("TwoLoops.slam", 1755), ("Trace-3rdFloor-01.uwar.slam", 269)])
def test_slam_files(shared_data, name, n):
    trace = load(shared_data / UW / name)
    assert (trace.n_scans, trace.n_aps) == (n, 40)
    assert trace.format == "slam"
    assert trace.has_ground_truth
    assert (len(trace.train), len(trace.test)) == (n // 2, n - n // 2)
    assert trace.describe_split("train").startswith(f"first half of {trace.name}: {n // 2} of")
    assert not (trace.rssi == -100).any()
    assert 10 < trace.heard.sum(axis=1).mean() < 16


@pytest.mark.realdata
def test_third_floor_aps_never_heard_in_first_half(shared_data):
    trace = load(shared_data / UW / "Trace-3rdFloor-01.uwar.slam")
    # README: AP columns 3, 4 and 38 (1-based) are never heard in the first half.
    np.testing.assert_array_equal(np.flatnonzero(~trace.train.heard.any(axis=0)), [2, 3, 37])


@pytest.fixture(scope="module")
def ilc_floor(shared_data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a few files repeat a BSSID within one scan
        return load(shared_data / ILC / "wifi_waypoint_only")


@pytest.mark.realdata
def test_ilc_floor(shared_data, ilc_floor):
    traces = ilc_floor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        same = read_floor(shared_data / ILC / "wifi_waypoint_only")
    assert isinstance(traces, list) and len(traces) == 26 == len(same)
    assert all(a.ap_ids == b.ap_ids for a, b in zip(traces, same))
    assert all(isinstance(t, ScanTrace) and t.format == "ilc2" for t in traces)
    assert all(t.splits == {} for t in traces)  # the competition defines no split in a walk
    assert sum(t.n_scans for t in traces) == 416
    assert all(t.has_ground_truth and t.interpolated.all() for t in traces)
    per_scan = np.concatenate([t.heard.sum(axis=1) for t in traces])
    assert 150 < np.median(per_scan) < 200
    assert len(set().union(*(t.ap_ids for t in traces))) == 1958
    assert [t.name for t in traces] == sorted(t.name for t in traces)
    gaps = np.concatenate([np.diff(t.times) for t in traces])
    assert 1.5 < np.median(gaps) < 2.5  # times in seconds


@pytest.mark.realdata
def test_ilc_max_age_drops_stale_entries(shared_data, ilc_floor):
    folder = shared_data / ILC / "wifi_waypoint_only"
    every = ilc_floor
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fresh = load(folder, max_age_s=2.0)
    heard_all = sum(t.heard.sum() for t in every)
    heard_fresh = sum(t.heard.sum() for t in fresh)
    assert heard_fresh < 0.5 * heard_all  # README: ~64 % of the entries are older than 2 s


@pytest.mark.realdata
def test_ilc_raw_files_give_the_same_traces(shared_data):
    for raw in sorted((shared_data / ILC / "raw").glob("*.txt")):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            a = load(raw)
            b = load(shared_data / ILC / "wifi_waypoint_only" / raw.name)
        assert a.ap_ids == b.ap_ids
        np.testing.assert_array_equal(a.rssi, b.rssi)
        np.testing.assert_array_equal(a.positions, b.positions)


@pytest.mark.realdata
def test_detect_real_formats(shared_data):
    assert detect_format(shared_data / UW / "uw-floor.txt") == "uw-floor"
    assert detect_format(shared_data / UW / "TwoLoops.slam") == "slam"
    assert detect_format(next((shared_data / ILC / "raw").glob("*.txt"))) == "ilc2"


# --------------------------------------------------------------------------- small files
@pytest.mark.parametrize("fmt", list(SAMPLES))
@pytest.mark.parametrize("variant", ["plain", "gzip", "bom-crlf", "gzip-bom-crlf"])
def test_small_files_every_variant(tmp_path, fmt, variant):
    name, text, shape = SAMPLES[fmt]
    path = write(tmp_path, name, text, gz="gzip" in variant, bom="bom" in variant,
                 crlf="crlf" in variant)
    trace = load(path)
    assert trace.format == fmt
    assert (trace.n_scans, trace.n_aps) == shape
    assert trace.source == str(path)
    assert trace.splits == {}


# --------------------------------------------------------------------------- splits
LONG_WALKS = {  # 8 scans each: long enough for halves, which no format makes up any more
    "scans.txt": "".join(f"{t}.0 aa:00 {t}.0 0.0 -60\n" for t in range(8)),
    "walk.slam": "time,x,y,aa:00,bb:00\n" + "".join(f"{t},{t},0,-60,-100\n" for t in range(8)),
    "long.csv": "time,ap,rssi\n" + "".join(f"{t},ap1,-60\n" for t in range(8)),
    "wide.csv": "time,ap1\n" + "".join(f"{t},-60\n" for t in range(8)),
    "traj.txt": "#\tstartTime:1000\n" + "".join(
        f"{1000 + 2000 * t}\tTYPE_WIFI\t\taa:01\t-60\t2437\t{1000 + 2000 * t}\n" for t in range(8)),
}


@pytest.mark.parametrize("name", list(LONG_WALKS))
def test_no_automatic_first_half_second_half_split(tmp_path, name):
    trace = load(write(tmp_path, name, LONG_WALKS[name]))
    assert trace.n_scans == 8
    assert trace.splits == {} and trace.split_labels == {}
    with pytest.raises(MissingSplitError, match="has no split 'train' \\(known: none\\)"):
        trace.train
    with pytest.raises(KeyError):  # code written for the KeyError keeps working
        trace.test
    with pytest.raises(WifiSlamError):
        trace.describe_split("train")


@pytest.mark.parametrize("stem", sorted(CLASSIC_SPLITS))
@pytest.mark.parametrize("gz", [False, True])
def test_classic_slam_files_get_halves_by_file_name(tmp_path, stem, gz):
    text = LONG_WALKS["walk.slam"]
    trace = load(write(tmp_path, f"{stem}.slam" + (".gz" if gz else ""), text, gz=gz))
    assert trace.name == stem
    assert (len(trace.train), len(trace.test)) == (4, 4)
    assert trace.split_labels == {"train": "first half", "test": "second half"}
    assert trace.describe_split("test") == f"second half of {stem}: 4 of 8 scans"
    renamed = load(write(tmp_path, f"{stem}-copy.slam", text))
    assert renamed.splits == {}


def test_classic_slam_name_too_short_for_halves(tmp_path):
    trace = load(write(tmp_path, "TwoLoops.slam", SLAM_TEXT))
    assert trace.n_scans == 4 and trace.splits == {}


def test_gzip_detected_by_content_not_name(tmp_path):
    path = tmp_path / "no_extension"
    path.write_bytes(gzip.compress(UW_TEXT.encode()))
    assert detect_format(path) == "uw-floor"
    assert load(path).n_scans == 4


def test_uw_small_file_values(tmp_path):
    trace = load(write(tmp_path, "scans.txt", UW_TEXT))
    assert trace.ap_ids == ("aa:00", "bb:00", "cc:00")
    np.testing.assert_array_equal(trace.times, [10.0, 11.5, 13.0, 14.5])
    np.testing.assert_array_equal(trace.rssi[2], [np.nan, -72, -80])
    np.testing.assert_array_equal(trace.positions[:, 0], [1.0, 1.5, 2.0, 2.5])
    assert trace.name == "scans"


def test_uw_train_scans_option(tmp_path):
    lines = "".join(f"{t}.0 aa:00 {t}.0 0.0 -60\n" for t in range(8))
    trace = load(write(tmp_path, "scans.txt", lines), train_scans=5)
    assert (len(trace.train), len(trace.test)) == (5, 3)
    assert trace.describe_split("train") == "scans 1-5 of scans: 5 of 8 scans"
    assert trace.describe_split("test") == "scans 6-8 of scans: 3 of 8 scans"
    with pytest.raises(ValueError, match="train_scans"):
        load(write(tmp_path, "scans.txt", lines), train_scans=6)


def test_slam_sentinel_and_option(tmp_path):
    path = write(tmp_path, "walk.slam", SLAM_TEXT)
    trace = load(path)
    assert np.isnan(trace.rssi[0, 1]) and trace.rssi[0, 0] == -60
    assert trace.heard.sum() == 7
    kept = read_trace(path, format="slam", missing=None)
    assert kept.heard.all() and kept.rssi[0, 1] == -100


def test_slam_empty_cells_are_not_heard(tmp_path):
    text = SLAM_TEXT.replace("-70.0\n", "\n", 1)
    trace = load(write(tmp_path, "walk.slam", text))
    assert np.isnan(trace.rssi[0, 2])


def test_ilc_small_file(tmp_path):
    trace = load(write(tmp_path, "traj.txt", ILC_TEXT))
    assert trace.ap_ids == ("aa:01", "bb:01", "cc:01")
    np.testing.assert_allclose(trace.times, [1002.0, 1004.0, 1006.0, 1008.0])
    np.testing.assert_array_equal(trace.rssi[0], [-60, -50, -80])
    # linear in time between the waypoints (0,0)@1000 s and (4,8)@1004 s, held after the last one
    np.testing.assert_allclose(trace.positions, [[2, 4], [4, 8], [4, 8], [4, 8]])
    np.testing.assert_array_equal(trace.interpolated, [True, False, True, True])


def test_ilc_max_age_drops_entries_and_empty_scans(tmp_path):
    path = write(tmp_path, "traj.txt", ILC_TEXT)
    trace = load(path, max_age_s=2.0)
    # the cc:01 entry of the first scan is 12 s old; the last scan's only entry is 8 s old
    assert trace.n_scans == 3
    np.testing.assert_allclose(trace.times, [1002.0, 1004.0, 1006.0])
    assert np.isnan(trace.rssi[0, 2])
    assert trace.rssi[2, 2] == -81  # 1 s old: kept


def test_ilc_without_waypoints_has_no_ground_truth(tmp_path):
    text = "\n".join(l for l in ILC_TEXT.split("\n") if "WAYPOINT" not in l)
    trace = load(write(tmp_path, "traj.txt", text))
    assert trace.positions is None and not trace.has_ground_truth


def test_ilc_ssid_with_tab(tmp_path):
    text = ILC_TEXT.replace("\tcafe\taa:01", "\tca\tfe\taa:01")
    trace = load(write(tmp_path, "traj.txt", text))
    assert trace.rssi[0, 0] == -60


def test_read_floor_skips_other_files(tmp_path):
    for k in range(3):
        write(tmp_path, f"t{k}.txt", ILC_TEXT)
    write(tmp_path, "floor_info.json", '{"map_info": {"height": 1, "width": 2}}')
    traces = read_floor(tmp_path)
    assert [t.name for t in traces] == ["t0", "t1", "t2"]


def test_read_floor_skip_invalid(tmp_path):
    write(tmp_path, "a.txt", ILC_TEXT)
    write(tmp_path, "b.txt", "#\tstartTime:1\n1\tTYPE_WIFI\t\taa\t-50\t1\t1\n")
    with pytest.warns(UserWarning, match="b.txt"):
        traces = read_floor(tmp_path, skip_invalid=True)
    assert len(traces) == 1


def test_csv_long_values(tmp_path):
    trace = load(write(tmp_path, "long.csv", CSV_LONG_TEXT))
    assert trace.format == "csv-long"
    assert trace.ap_ids == ("ap1", "ap2", "ap3")
    np.testing.assert_array_equal(trace.rssi[1], [-61, np.nan, np.nan])
    np.testing.assert_array_equal(trace.positions[:, 0], [0, 1, 2])


def test_csv_long_without_positions_and_other_column_order(tmp_path):
    text = "rssi,ap,time,channel\n-60,a,0,6\n-61,a,1,6\n-62,b,2,11\n,b,3,11\n"
    trace = load(write(tmp_path, "long.csv", text))
    assert trace.positions is None
    assert trace.n_scans == 4 and not trace.heard[3].any()  # empty RSSI: scan with nothing heard


def test_csv_wide_values(tmp_path):
    trace = load(write(tmp_path, "wide.csv", CSV_WIDE_TEXT))
    assert trace.format == "csv-wide"
    np.testing.assert_array_equal(trace.rssi[1], [np.nan, -55, np.nan])


def test_csv_wide_without_positions_and_missing_option(tmp_path):
    text = "time,a,b\n0,-50,-100\n1,-51,-60\n2,-100,-61\n"
    path = write(tmp_path, "wide.csv", text)
    assert load(path).positions is None
    assert load(path).heard.all()
    assert load(path, missing=-100).heard.sum() == 4


def test_quoted_csv_fields(tmp_path):
    text = 'time,"ap,1",ap2\n0,-50,-60\n1,"-51",-61\n2,-52,\n'
    trace = load(write(tmp_path, "wide.csv", text))
    assert trace.ap_ids == ("ap,1", "ap2")


def test_forced_format_and_aliases(tmp_path):
    path = write(tmp_path, "wide.csv", CSV_WIDE_TEXT)
    assert load(path, format="csv-wide").format == "csv-wide"
    assert load(path, format="csv").format == "csv-wide"
    assert load(write(tmp_path, "s.txt", UW_TEXT), format="uw").format == "uw-floor"


def test_registry_order_and_sniffers():
    assert list(FORMATS) == ["ilc2", "ipin", "uw-floor", "slam", "csv"]
    for fmt, (_, text, _) in SAMPLES.items():
        hits = [name for name, m in FORMATS.items() if m.sniff(text)]
        assert hits[0] == fmt.split("-")[0] if fmt.startswith("csv") else hits[0] == fmt


def test_load_folder_and_load_many(tmp_path):
    for fmt, (name, text, _) in SAMPLES.items():
        write(tmp_path, name, text)
    (tmp_path / "README.md").write_text("# not scans\n")
    traces = load(tmp_path)
    assert sorted(t.format for t in traces) == sorted(SAMPLES)
    many = load_many([tmp_path / "scans.txt", tmp_path])
    assert len(many) == 1 + len(SAMPLES)
    assert many[0].format == "uw-floor"
