"""Bad input: every problem is a DataFormatError naming the file (and line and field)."""

import gzip
import re
import warnings

import numpy as np
import pytest

from wifislam.data import load
from wifislam.data.formats import FORMATS, detect_format, read_trace
from wifislam.errors import DataFormatError, WifiSlamError

ILC_HEAD = "#\tstartTime:1000\n"


def wifi(t, bssid, rssi, last_seen=None, ssid=""):
    return f"{t}\tTYPE_WIFI\t{ssid}\t{bssid}\t{rssi}\t2437\t{t if last_seen is None else last_seen}\n"


def write(tmp_path, text, name="f.txt"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def fails(path, match, line=None, field=None, **kw):
    with pytest.raises(DataFormatError, match=match) as info:
        load(path, **kw)
    err = info.value
    assert err.path == str(path) and str(path) in str(err)
    if line is not None:
        assert err.line == line, str(err)
        assert f"line {line}" in str(err)
    if field is not None:
        assert err.field == field, str(err)
        assert f"field '{field}'" in str(err)
    return err


# --------------------------------------------------------------------------- empty / unknown
@pytest.mark.parametrize("content", ["", "\n\n  \n", "\ufeff", gzip.compress(b"", mtime=0)],
                         ids=["empty", "blank lines", "byte-order mark", "gzip of nothing"])
def test_empty_file(tmp_path, content):
    fails(write(tmp_path, content), "empty")


@pytest.mark.parametrize("fmt", list(FORMATS) + ["csv-long", "csv-wide"])
def test_empty_file_with_forced_format(tmp_path, fmt):
    fails(write(tmp_path, ""), "empty", format=fmt)


def test_unknown_format_lists_supported(tmp_path):
    err = fails(write(tmp_path, "hello world\nthis is not a scan file\n"), "unknown file format")
    for name in FORMATS:
        assert name in str(err)


def test_unknown_format_name(tmp_path):
    fails(write(tmp_path, "1 a 0 0 -50\n"), "unknown format name 'xml'", format="xml")


def test_unknown_option(tmp_path):
    fails(write(tmp_path, "1 a 0 0 -50\n"), "no option max_age_s", format="uw-floor", max_age_s=1)


def test_missing_file_and_folder(tmp_path):
    fails(tmp_path / "nope.txt", "no such file")
    (tmp_path / "empty_dir").mkdir()
    with pytest.raises(DataFormatError, match="no scan file"):
        load(tmp_path / "empty_dir")


def test_not_utf8(tmp_path):
    fails(write(tmp_path, b"1 a 0 0 -50\n2 a 0 0 -5\xff0\n"), "not UTF-8", line=2)


def test_corrupt_gzip(tmp_path):
    data = gzip.compress(("1 a 0 0 -50\n" * 200).encode())
    fails(write(tmp_path, data[: len(data) // 2]), "corrupt gzip")


# --------------------------------------------------------------------------- malformed lines
@pytest.mark.parametrize("text, line, match", [
    ("1 a 0 0 -50\n2 a 0 0\n", 2, "expected 5 fields"),
    ("1 a 0 0 -50\n2 a 0 0 -50 7\n", 2, "expected 5 fields"),
])
def test_uw_wrong_field_count(tmp_path, text, line, match):
    fails(write(tmp_path, text), match, line=line)


def test_wide_wrong_field_count(tmp_path):
    fails(write(tmp_path, "time,x,y,a\n0,0,0,-50\n1,0,0\n", "w.csv"), "expected 4 fields", line=3)
    fails(write(tmp_path, "time,x,y,a\n0,0,0,-100\n1,0,0,-50,-60\n", "w.slam"), "found 5", line=3)


def test_long_csv_wrong_field_count(tmp_path):
    fails(write(tmp_path, "time,ap,rssi\n0,a,-50\n1,a\n", "l.csv"), "expected 3 fields", line=3)


def test_ilc_malformed_lines(tmp_path):
    fails(write(tmp_path, ILC_HEAD + "1000\tTYPE_WIFI\ta\t-50\t2437\n"), "7 fields", line=2)
    fails(write(tmp_path, ILC_HEAD + wifi(1000, "a", -50) + "garbage line\n"), "malformed", line=3)
    fails(write(tmp_path, ILC_HEAD + "1000\tTYPE_WAYPOINT\t1.0\n"), "4 fields", line=2)


def test_csv_unbalanced_quote(tmp_path):
    fails(write(tmp_path, 'time,a\n0,-50\n1,"-51\n', "w.csv"), "malformed CSV", line=3)


# --------------------------------------------------------------------------- bad values
@pytest.mark.parametrize("text, name, line, field", [
    ("1 a 0 0 -50\n2 a 0 0 strong\n", "u.txt", 2, "rssi"),
    ("time,x,y,ap1\n0,0,0,-50\n1,0,0,loud\n", "w.csv", 3, "ap1"),
    ("time,ap,rssi\n0,a,-50\n1,a,?\n", "l.csv", 3, "rssi"),
    (ILC_HEAD + wifi(1000, "a", "-5O"), "i.txt", 2, "rssi"),
    ("1 a 0 0 -50\nnoon a 0 0 -50\n", "u.txt", 2, "time"),
    (ILC_HEAD + wifi(1000, "a", -50, last_seen="yesterday"), "i.txt", 2, "last_seen"),
])
def test_non_numeric(tmp_path, text, name, line, field):
    fails(write(tmp_path, text, name), "not a number", line=line, field=field)


@pytest.mark.parametrize("text, name, line, field", [
    ("1 a 0 0 -50\n2 a 0 0 12\n", "u.txt", 2, "rssi"),
    ("time,x,y,ap1\n0,0,0,-50\n1,0,0,0\n", "w.csv", 3, "ap1"),
    ("time,ap,rssi\n0,a,-50\n1,a,3.5\n", "l.csv", 3, "rssi"),
    ("time,x,y,m\n0,0,0,-100\n1,0,0,40\n", "w.slam", 3, "m"),
    (ILC_HEAD + wifi(1000, "a", 7), "i.txt", 2, "rssi"),
])
def test_positive_rssi(tmp_path, text, name, line, field):
    fails(write(tmp_path, text, name), "negative", line=line, field=field)


@pytest.mark.parametrize("text, name, line, field", [
    ("1 a 0 0 -50\n2 a nan 0 -50\n", "u.txt", 2, "x"),
    ("1 a 0 0 -50\n2 a 0 inf -50\n", "u.txt", 2, "y"),
    ("time,x,y,ap1\n0,0,0,-50\n1,,0,-50\n", "w.csv", 3, "x"),
    ("time,ap,rssi,x,y\n0,a,-50,0,0\n1,a,-50,0,-inf\n", "l.csv", 3, "y"),
    (ILC_HEAD + "1000\tTYPE_WAYPOINT\tnan\t1\n", "i.txt", 2, "x"),
])
def test_non_finite_position(tmp_path, text, name, line, field):
    fails(write(tmp_path, text, name), "finite|not a number", line=line, field=field)


def test_non_finite_time_and_rssi(tmp_path):
    fails(write(tmp_path, "1 a 0 0 -50\ninf a 0 0 -50\n"), "time must be finite", line=2, field="time")
    fails(write(tmp_path, "1 a 0 0 -50\n2 a 0 0 -inf\n"), "RSSI must be finite", line=2)


# RSSI values that are numbers but not readings: below the physical floor, NaN, infinite.
@pytest.mark.parametrize("rssi", ["-300", "-127", "-120.5", "-1e308"])
@pytest.mark.parametrize("template, name, line, field", [
    ("1 a 0 0 -50\n2 a 0 0 {}\n3 a 0 0 -50\n", "u.txt", 2, "rssi"),
    ("time,ap,rssi\n0,a,-50\n1,a,{}\n2,a,-50\n", "l.csv", 3, "rssi"),
    ("time,x,y,ap1\n0,0,0,-50\n1,0,0,{}\n2,0,0,-50\n", "w.csv", 3, "ap1"),
    ("time,x,y,m\n0,0,0,-100\n1,0,0,{}\n2,0,0,-50\n", "w.slam", 3, "m"),
    (ILC_HEAD + wifi(1000, "a", -50) + wifi(3000, "a", "{}") + wifi(5000, "a", -50), "i.txt", 3,
     "rssi"),
])
def test_rssi_below_physical_floor(tmp_path, template, name, line, field, rssi):
    err = fails(write(tmp_path, template.replace("{}", rssi), name), "below the physical floor",
                line=line, field=field)
    assert "-120 dBm" in str(err)


@pytest.mark.parametrize("template, name", [
    ("1 a 0 0 -50\n2 a 0 0 {}\n3 a 0 0 -50\n", "u.txt"),
    ("time,ap,rssi\n0,a,-50\n1,a,{}\n2,a,-50\n", "l.csv"),
    (ILC_HEAD + wifi(1000, "a", -50) + wifi(3000, "a", "{}") + wifi(5000, "a", -50), "i.txt"),
])
def test_weak_real_readings_are_kept(tmp_path, template, name):
    # the floor itself and the weakest readings of the real data (-98 dBm, IPIN 2023) are readings
    for rssi in ("-120", "-98"):
        trace = load(write(tmp_path, template.replace("{}", rssi), name))
        assert np.nanmin(trace.rssi) == float(rssi)


@pytest.mark.parametrize("text, name, line, field", [
    ("time,ap,rssi\n0,a,-50\n1,a,NaN\n2,a,-50\n", "l.csv", 3, "rssi"),
    ("time,ap,rssi\n0,a,-50\n1,a,nan\n2,a,-50\n", "l.csv", 3, "rssi"),
    ("time,ap,rssi\n0,a,-50\n1,a,-inf\n2,a,-50\n", "l.csv", 3, "rssi"),
    ("1 a 0 0 -50\n2 a 0 0 nan\n3 a 0 0 -50\n", "u.txt", 2, "rssi"),
    (ILC_HEAD + wifi(1000, "a", -50) + wifi(3000, "a", "NaN") + wifi(5000, "a", -50), "i.txt", 3,
     "rssi"),
    ("time,a\n0,-50\n1,-inf\n2,-50\n", "w.csv", 3, "a"),
])
def test_non_finite_rssi_is_an_error(tmp_path, text, name, line, field):
    # in the long layouts a line is a reading, so NaN is not "not heard" (an empty cell is)
    fails(write(tmp_path, text, name), "RSSI must be finite", line=line, field=field)


def test_wide_nan_and_empty_cells_still_mean_not_heard(tmp_path):
    trace = load(write(tmp_path, "time,a,b\n0,-50,NaN\n1,,-60\n2,nan,-61\n", "w.csv"))
    assert trace.heard.tolist() == [[True, False], [False, True], [False, True]]


def test_missing_option_is_refused_for_a_long_csv(tmp_path):
    fails(write(tmp_path, "time,ap,rssi\n0,a,-50\n1,a,-100\n2,a,-50\n", "l.csv"),
          "wide layout only", missing=-100)


# --------------------------------------------------------------------------- malformed headers
@pytest.mark.parametrize("header, field, match", [
    ("time,ap,x,y", "rssi", r"'rssi' is missing; the header has 4 columns: time, ap, x, y"),
    ("time,ap", "rssi", r"'rssi' is missing; the header has 2 columns: time, ap"),
    ("ap,rssi,x,y", "time", r"'time' is missing; the header has 4 columns: ap, rssi, x, y"),
    ("time,rssi,x,y", "ap", r"'ap' is missing"),
    ("time,ap,rssi,rssi", "rssi", r"column 'rssi' appears 2 times \(columns 3, 4\)"),
    ("time,AP,ap,rssi", "ap", r"column 'ap' appears 2 times"),
    ("time,ap,rssi,x", "y", r"column 'x' without 'y'"),
    ("time,ap,rssi,y", "x", r"column 'y' without 'x'"),
])
def test_malformed_long_header(tmp_path, header, field, match):
    rows = "".join(f"{t},aa,-50,1,2\n" for t in range(3))
    err = fails(write(tmp_path, header + "\n" + rows, "l.csv"), match, line=1, field=field)
    assert "not a number" not in str(err)


@pytest.mark.parametrize("header, field, match", [
    ("time,x,a,b", "y", r"column 'x' without 'y'.*the header has 4 columns: time, x, a, b"),
    ("time,a,y,b", "x", r"column 'y' without 'x'"),
    ("time,a,x,y", "x", r"'x' and 'y' must be the 2nd and 3rd columns"),
    ("time,a,time", "time", r"column 'time' appears again in column 3"),
    ("time,x,y,x", "x", r"column 'x' appears again in column 4"),
])
def test_malformed_wide_header(tmp_path, header, field, match):
    width = header.count(",") + 1
    rows = "".join(f"{t}" + ",-50" * (width - 1) + "\n" for t in range(3))
    fails(write(tmp_path, header + "\n" + rows, "w.csv"), match, line=1, field=field)


def test_forced_wide_layout_without_time_column(tmp_path):
    fails(write(tmp_path, "a,b\n-50,-60\n-51,-61\n-52,-62\n", "w.csv"),
          r"must start with a 'time' column; the header has 2 columns: a, b", line=1,
          field="time", format="csv-wide")


def test_long_header_errors_show_at_most_eight_columns(tmp_path):
    header = "time,ap," + ",".join(f"c{k}" for k in range(20))
    err = fails(write(tmp_path, header + "\n", "l.csv"), "22 columns: time, ap, c0", line=1)
    assert "c5, ..." in str(err) and "c6" not in str(err)


def test_conflicting_position_in_one_scan(tmp_path):
    fails(write(tmp_path, "1 a 0 0 -50\n1 b 0 5 -60\n"), "differs", line=2, field="x")


# --------------------------------------------------------------------------- unusable traces
@pytest.mark.parametrize("text, name", [
    ("1 a 0 0 -50\n2 a 0 0 -50\n", "u.txt"),
    ("time,x,y,a\n0,0,0,-50\n1,0,0,-51\n", "w.csv"),
    ("time,ap,rssi\n0,a,-50\n", "l.csv"),
    (ILC_HEAD + wifi(1000, "a", -50) + wifi(3000, "a", -50), "i.txt"),
    ("time,x,y,a\n", "w.csv"),
])
def test_too_few_scans(tmp_path, text, name):
    fails(write(tmp_path, text, name), "at least 3")


def test_no_access_point(tmp_path):
    fails(write(tmp_path, "time,x,y,a,b\n0,0,0,,\n1,0,0,,\n2,0,0,NaN,\n", "w.csv"), "no access point")
    fails(write(tmp_path, "time,x,y\n0,0,0\n1,0,0\n2,0,0\n", "w.csv"), "no access point")
    fails(write(tmp_path, "time,ap,rssi\n0,a,\n1,a,\n2,b,\n", "l.csv"), "no access point")


def test_ilc_max_age_can_leave_too_few_scans(tmp_path):
    text = ILC_HEAD + "".join(wifi(1000 + 2000 * k, "a", -50, last_seen=0) for k in range(4))
    path = write(tmp_path, text)
    assert load(path).n_scans == 4
    fails(path, r"1 scan\(s\)", max_age_s=1.0)


def test_errors_are_wifislam_errors(tmp_path):
    with pytest.raises(WifiSlamError):
        load(write(tmp_path, "1 a 0 0 -50\n"))


# --------------------------------------------------------------------------- order and repeats
def test_wide_rows_out_of_order_are_sorted_with_warning(tmp_path):
    path = write(tmp_path, "time,a\n2,-52\n0,-50\n1,-51\n", "w.csv")
    with pytest.warns(UserWarning, match=re.escape(str(path)) + ".*not in time order"):
        trace = load(path)
    np.testing.assert_array_equal(trace.times, [0, 1, 2])
    np.testing.assert_array_equal(trace.rssi[:, 0], [-50, -51, -52])


def test_slam_rows_out_of_order(tmp_path):
    path = write(tmp_path, "time,x,y,a\n1,1,0,-51\n0,0,0,-50\n2,2,0,-100\n", "w.slam")
    with pytest.warns(UserWarning, match="sorted"):
        trace = load(path)
    np.testing.assert_array_equal(trace.positions[:, 0], [0, 1, 2])


def test_wide_equal_times_are_an_error(tmp_path):
    fails(write(tmp_path, "time,a\n0,-50\n1,-51\n1,-52\n", "w.csv"), "same time.*line 3",
          line=4, field="time")


@pytest.mark.parametrize("text, name", [
    ("2 a 0 0 -52\n1 a 0 0 -51\n3 a 0 0 -53\n1 b 0 0 -61\n", "u.txt"),
    ("time,ap,rssi\n2,a,-52\n1,a,-51\n3,a,-53\n1,b,-61\n", "l.csv"),
    (ILC_HEAD + wifi(2000, "a", -52) + wifi(1000, "a", -51) + wifi(3000, "a", -53)
     + wifi(1000, "b", -61), "i.txt"),
])
def test_long_lines_out_of_order_grouped_with_warning(tmp_path, text, name):
    path = write(tmp_path, text, name)
    with pytest.warns(UserWarning, match="not in time order"):
        trace = load(path)
    assert trace.n_scans == 3
    assert np.all(np.diff(trace.times) > 0)
    np.testing.assert_array_equal(trace.rssi[0], [-51, -61])


def test_long_file_in_order_does_not_warn(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load(write(tmp_path, "1 a 0 0 -50\n1 b 0 0 -60\n2 a 0 0 -51\n3 a 0 0 -52\n"))


@pytest.mark.parametrize("text, name", [
    ("1 a 0 0 -70\n1 a 0 0 -50\n2 a 0 0 -51\n2 a 0 0 -80\n3 a 0 0 -52\n", "u.txt"),
    ("time,ap,rssi\n1,a,-70\n1,a,-50\n2,a,-51\n2,a,-80\n3,a,-52\n", "l.csv"),
    (ILC_HEAD + wifi(1000, "a", -70) + wifi(1000, "a", -50, ssid="x") + wifi(2000, "a", -51)
     + wifi(2000, "a", -80) + wifi(3000, "a", -52), "i.txt"),
])
def test_repeated_ap_keeps_strongest_and_warns_once(tmp_path, text, name):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        trace = load(write(tmp_path, text, name))
    messages = [str(w.message) for w in caught if "repeated" in str(w.message)]
    assert len(messages) == 1 and "2 repeated" in messages[0]
    np.testing.assert_array_equal(trace.rssi[:, 0], [-50, -51, -52])


def test_repeated_wide_column_keeps_strongest(tmp_path):
    path = write(tmp_path, "time,a,b,a\n0,-70,-60,-50\n1,,-61,-55\n2,-52,-62,\n", "w.csv")
    with pytest.warns(UserWarning, match="repeated"):
        trace = load(path)
    assert trace.ap_ids == ("a", "b")
    np.testing.assert_array_equal(trace.rssi[:, 0], [-50, -55, -52])


# --------------------------------------------------------------------------- encodings
@pytest.mark.parametrize("text, name", [
    ("1 a 0 0 -50\n2 a 0 0 -51\n3 a 0 0 -52\n", "u.txt"),
    ("time,x,y,a\n0,0,0,-50\n1,0,0,-100\n2,0,0,-51\n", "w.slam"),
    ("time,ap,rssi\n0,a,-50\n1,a,-51\n2,a,-52\n", "l.csv"),
    (ILC_HEAD + wifi(1000, "a", -50) + wifi(3000, "a", -51) + wifi(5000, "a", -52), "i.txt"),
])
def test_bom_and_windows_line_endings(tmp_path, text, name):
    plain = load(write(tmp_path, text, name))
    path = write(tmp_path, b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode(), "crlf-" + name)
    assert detect_format(path) == detect_format(tmp_path / name)
    trace = load(path)
    np.testing.assert_array_equal(trace.rssi, plain.rssi)
    assert trace.ap_ids == plain.ap_ids


def test_error_line_numbers_count_blank_lines(tmp_path):
    fails(write(tmp_path, "1 a 0 0 -50\n\n\n2 a 0 0 x\n"), "not a number", line=4)


def test_read_trace_with_forced_wrong_format(tmp_path):
    path = write(tmp_path, "1 a 0 0 -50\n2 a 0 0 -51\n3 a 0 0 -52\n")
    with pytest.raises(DataFormatError):
        read_trace(path, format="ilc2")
    with pytest.raises(DataFormatError):
        read_trace(path, format="csv")


def test_a_csv_without_a_time_column_names_it(tmp_path):
    """A CSV header without 'time' (every generic layout has it) is named as such, not as an
    unknown format."""
    from wifislam.errors import DataFormatError
    from wifislam.data.formats import detect_format

    path = tmp_path / "notime.csv"
    path.write_text("x,y,aa:01,aa:02\n1,2,-50,-60\n")
    with pytest.raises(DataFormatError, match="needs a 'time' column") as e:
        detect_format(path)
    assert e.value.line == 1 and e.value.field == "time"
