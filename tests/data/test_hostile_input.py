"""Hostile and broken input: decompression bombs, impossible values, cut files, pipes.

Every problem is a DataFormatError naming the file (the CLI exits 2 with it); a lone impossible
inertial sample is dropped with a one-line warning; a pipe is read once.
"""

import gzip
import os
import threading
import time
import warnings

import numpy as np
import pytest

from wifislam.cli import main
from wifislam.data import load
from wifislam.walks.pdr import pdr
from wifislam.data.simulator import simulate
from wifislam.errors import DataFormatError

def uw_text(scans=6, aps=4, t0=1135214648.0) -> str:
    return "".join(f"{t0 + 1.5 * k:.3f} 00:0f:04:02:07:{a:02x} {k:.2f} 5.55 -{60 + a}\n"
                   for k in range(scans) for a in range(aps))


def write(tmp_path, data, name="f.txt"):
    path = tmp_path / name
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def fails(path, match, line=None, field=None, **kw):
    with pytest.raises(DataFormatError, match=match) as info:
        load(path, **kw)
    err = info.value
    assert err.path == str(path), str(err)
    if line is not None:
        assert err.line == line, str(err)
    if field is not None:
        assert err.field == field, str(err)
    return err


# --------------------------------------------------------------------------- 8: bombs
def test_newline_bomb_fails_fast_naming_the_file(tmp_path):
    text = uw_text().encode()
    path = write(tmp_path, gzip.compress(text + b"\n" * 10_000_000 + text, mtime=0), "b.txt.gz")
    assert path.stat().st_size < 100_000
    start = time.perf_counter()
    fails(path, "blank lines")
    assert time.perf_counter() - start < 5.0


def test_comment_bomb_is_refused_for_its_compression_ratio(tmp_path):
    head = b"#\tstartTime:1000\n"
    path = write(tmp_path, gzip.compress(head + b"#\n" * 10_000_000, mtime=0), "c.txt.gz")
    start = time.perf_counter()
    fails(path, "decompression bomb")
    assert time.perf_counter() - start < 10.0


def test_endless_line_is_refused(tmp_path):
    path = write(tmp_path, b"time,ap,rssi\n0,aa,-50\n" + b"1" * (6 << 20), "l.csv")
    fails(path, "line longer than", line=3)


def test_cli_exits_2_on_a_bomb(tmp_path, capsys):
    text = uw_text().encode()
    path = write(tmp_path, gzip.compress(text + b"\n" * 5_000_000 + text, mtime=0), "b.gz")
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "blank lines" in err


def test_blank_lines_among_data_are_fine(tmp_path):
    text = "".join(line + "\n\n\n" for line in uw_text().splitlines())
    assert load(write(tmp_path, text)).n_scans == 6


# --------------------------------------------------------------------------- 13: ranges, cuts
def test_one_absurd_time_is_refused_naming_line_and_field(tmp_path):
    lines = uw_text().splitlines()
    lines[9] = "4.5e15" + lines[9][lines[9].index(" "):]
    fails(write(tmp_path, "\n".join(lines) + "\n"), "out of any plausible range", line=10,
          field="time")


def test_time_far_from_the_others_is_refused(tmp_path):
    lines = uw_text().splitlines()
    lines[5] = "0.0" + lines[5][lines[5].index(" "):]  # a zero time among unix times
    fails(write(tmp_path, "\n".join(lines) + "\n"), "from the median", line=6, field="time")


def test_absurd_time_in_an_ilc_file(tmp_path):
    rows = ["#\tstartTime:1000"]
    for k in range(4):
        t = 1574149352216 + 2000 * k if k != 2 else 4_500_000_000_000_000_000
        rows.append(f"{t}\tTYPE_WIFI\t\taa:01\t-60\t2437\t{t}")
    fails(write(tmp_path, "\n".join(rows) + "\n"), "plausible", line=4, field="unix_ms")


@pytest.mark.parametrize("text, field", [
    ("time,x,y,aa\n0,0,0,-50\n1,1e300,0,-50\n2,0,0,-50\n", "x"),
    ("time,ap,rssi,x,y\n0,aa,-50,0,0\n1,aa,-50,0,-1e300\n2,aa,-50,0,0\n", "y"),
])
def test_absurd_position_is_refused_naming_line_and_field(tmp_path, text, field):
    fails(write(tmp_path, text, "f.csv"), "plausible range", line=3, field=field)


@pytest.mark.parametrize("rssi", ["5", "0", "-200", "-1e308"])
def test_rssi_outside_the_physical_range_is_refused(tmp_path, rssi):
    lines = uw_text().splitlines()
    lines[2] = lines[2].rsplit(" ", 1)[0] + " " + rssi
    fails(write(tmp_path, "\n".join(lines) + "\n"), "RSSI", line=3, field="rssi")


def test_file_cut_mid_line_drops_that_line_with_a_warning(tmp_path):
    text = uw_text(aps=4).replace(" -63\n", " -93\n")
    path = write(tmp_path, text[:-2])  # "... -93\n" -> "... -9"
    with pytest.warns(UserWarning, match=r"line 24, the last line, does not end") as caught:
        trace = load(path)
    assert str(path) in str(caught[0].message)
    assert np.nanmax(trace.rssi) < -9 and trace.heard.sum() == 23


def test_last_line_without_newline_that_looks_complete_is_read(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        trace = load(write(tmp_path, uw_text().rstrip("\n")))
    assert trace.heard.sum() == 24


@pytest.mark.realdata
def test_real_uw_file_cut_mid_line(shared_data, tmp_path):
    data = (shared_data / "uw_robot_wireless" / "uw-floor.txt").read_bytes()[:284388]
    path = write(tmp_path, data, "uw-cut.txt")
    with pytest.warns(UserWarning, match="line 5503"):
        trace = load(path)
    assert trace.heard.sum() == 5502 and np.nanmin(trace.rssi) == -90


# --------------------------------------------------------------------------- 10: inertial
def _walk_csv(tmp_path, spike=None, name="walk"):
    """A simulated walk as walk.csv + walk.imu.csv; ``spike``: (sensor, value) put into one
    sample in the middle of the walk."""
    trace = simulate(seed=3, laps=1, imu=True, speed=1.0)
    rows = ["time,ap,rssi"]
    for i, t in enumerate(trace.times):
        for j in np.flatnonzero(trace.heard[i]):
            rows.append(f"{float(t)!r},{trace.ap_ids[j]},{float(trace.rssi[i, j])!r}")
    (tmp_path / f"{name}.csv").write_text("\n".join(rows) + "\n")
    streams = trace.inertial[0]
    imu = ["time,sensor,x,y,z,w"]
    for sensor in ("accel", "gyro", "orientation"):
        s = getattr(streams, sensor)
        for k, (t, v) in enumerate(zip(s.times, s.values)):
            if sensor == "orientation":  # stored w, x, y, z; the CSV has x, y, z, w
                v = (*v[1:], v[0])
            if spike is not None and spike[0] == sensor and k == len(s) // 2:
                v = (v[0], spike[1], *v[2:])
            imu.append(f"{float(t)!r},{sensor}," + ",".join(repr(float(x)) for x in v)
                       + ("" if sensor == "orientation" else ","))
    (tmp_path / f"{name}.imu.csv").write_text("\n".join(imu) + "\n")
    return tmp_path / f"{name}.csv"


@pytest.mark.parametrize("spike", [("accel", 1e20), ("accel", 1e160), ("accel", 1e308),
                                   ("accel", float("nan")), ("gyro", 1e20),
                                   ("orientation", 3.0)])
def test_one_impossible_sample_is_dropped_and_pdr_is_unchanged(tmp_path, spike):
    (tmp_path / "clean").mkdir()
    clean = load(_walk_csv(tmp_path / "clean"))
    path = _walk_csv(tmp_path, spike)
    with pytest.warns(UserWarning, match="dropped 1 inertial sample") as caught:
        trace = load(path)
    assert sum("inertial sample" in str(w.message) for w in caught) == 1
    assert "walk.imu.csv" in str(caught[0].message)
    walked, truth = pdr(trace.inertial[0]).distance, pdr(clean.inertial[0]).distance
    assert truth > 50 and abs(walked / truth - 1) < 0.03


def test_many_impossible_samples_refuse_the_file(tmp_path):
    path = _walk_csv(tmp_path)
    imu = (tmp_path / "walk.imu.csv").read_text().splitlines()
    for k in range(1, len(imu), 5):  # every 5th row: 20 % of each stream
        f = imu[k].split(",")
        f[2] = "1e20" if f[1] != "orientation" else "2.0"
        imu[k] = ",".join(f)
    (tmp_path / "walk.imu.csv").write_text("\n".join(imu) + "\n")
    with pytest.raises(DataFormatError, match="outliers, more than 10%") as info:
        load(path)
    assert info.value.path.endswith("walk.imu.csv") and info.value.line == 2


@pytest.mark.realdata
def test_real_ilc_walk_with_one_spike(shared_data, tmp_path):
    src = shared_data / "ilc2_site2_F4" / "imu_wifi" / "5dd3a32544333f00067aa5ab.txt.gz"
    if not src.is_file():
        pytest.skip(f"{src} not available")
    lines = gzip.decompress(src.read_bytes()).decode().split("\n")
    accel = [k for k, line in enumerate(lines) if "\tTYPE_ACCELEROMETER\t" in line]
    f = lines[accel[len(accel) // 2]].split("\t")
    f[3] = "1e20"
    lines[accel[len(accel) // 2]] = "\t".join(f)
    path = write(tmp_path, "\n".join(lines), "spiked.txt")
    with pytest.warns(UserWarning, match="dropped 1 inertial sample"):
        trace = load(path)
    walked, truth = pdr(trace.inertial[0]).distance, pdr(load(src).inertial[0]).distance
    assert abs(walked / truth - 1) < 0.03


# --------------------------------------------------------------------------- 16: pipes
def _fifo(tmp_path, data: bytes, name="fifo"):
    """A FIFO that a thread fills with ``data`` (once, when a reader opens it)."""
    path = tmp_path / name
    os.mkfifo(path)

    def feed():
        try:
            with open(path, "wb") as fh:
                fh.write(data)
        except BrokenPipeError:  # the reader stopped early
            pass
        # a reader that opens the FIFO a second time gets an end of file, not a hang
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            try:
                os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:  # no reader now
                time.sleep(0.05)

    threading.Thread(target=feed, daemon=True).start()
    return path


@pytest.mark.parametrize("data", [
    uw_text().encode(),
    gzip.compress(uw_text().encode(), mtime=0),
    b"time,ap,rssi\n" + b"".join(f"{k},aa:0{a},-{50 + a}\n".encode()
                                 for k in range(5) for a in range(3)),
    b"time,x,y,aa,bb\n" + b"".join(f"{k},{k},0,-50,-100\n".encode() for k in range(5)),
], ids=["uw", "uw-gzip", "csv-long", "slam"])
def test_a_pipe_is_read_once(tmp_path, data):
    trace = load(_fifo(tmp_path, data))
    assert trace.n_scans in (5, 6)


def test_a_pipe_with_a_format_forced(tmp_path):
    assert load(_fifo(tmp_path, uw_text().encode()), format="uw-floor").n_scans == 6


def test_cli_info_of_a_pipe(tmp_path, capsys):
    assert main(["info", str(_fifo(tmp_path, uw_text().encode()))]) == 0
    assert "uw-floor" in capsys.readouterr().out


@pytest.mark.realdata
@pytest.mark.parametrize("rel", ["uw_robot_wireless/uw-floor.txt",
                                 "uw_robot_wireless/TwoLoops.slam",
                                 "ilc2_site2_F4/imu_wifi/5dd3a32544333f00067aa5ab.txt.gz"])
def test_real_files_through_a_pipe(shared_data, tmp_path, rel):
    src = shared_data / rel
    direct = load(src)
    piped = load(_fifo(tmp_path, src.read_bytes()))
    assert piped.n_scans == direct.n_scans and piped.n_aps == direct.n_aps
    np.testing.assert_array_equal(piped.rssi, direct.rssi)
