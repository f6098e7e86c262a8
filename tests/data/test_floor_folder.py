"""A folder is a floor: every walk used, or skipped with its reason in one line; one warning
per kind for the folder; dead reckoning takes every walk with inertial streams."""

from __future__ import annotations

import warnings

import pytest

from wifislam.cli import main
from wifislam.data import load, load_many
from wifislam.errors import DataFormatError, ShortWalkError


def _walk(path, n_scans, shuffled=False):
    rows = ["time,ap,rssi"]
    for i in range(n_scans):
        rows += [f"{2.0 * i:.1f},aa:bb:cc:dd:ee:0{j},{-50 - 3 * abs(i - 2 * j)}" for j in range(4)]
    if shuffled:  # lines out of time order: a warning of its own kind
        rows = rows[:1] + rows[5:] + rows[1:5]
    path.write_text("\n".join(rows) + "\n")
    return path


@pytest.fixture
def floor(tmp_path):
    d = tmp_path / "floor"
    d.mkdir()
    for k in range(3):
        _walk(d / f"walk{k}.csv", 8, shuffled=k < 2)
    _walk(d / "short.csv", 2)
    return d


def test_a_short_walk_is_skipped_with_one_line_for_the_folder(floor):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traces = load(floor)
    assert [t.name for t in traces] == ["walk0", "walk1", "walk2"]
    texts = [str(w.message) for w in caught]
    skipped = [t for t in texts if ": skipped " in t]
    assert skipped == [f"{floor}: skipped 1 of 4 walks: fewer than 3 scans (1) (short.csv)"]
    order = [t for t in texts if "not in time order" in t]
    assert order == [f"{floor}: 2 of 4 files: walk0.csv: lines are not in time order; readings "
                     "were grouped by timestamp and the scans sorted by time (and the same in "
                     "walk1.csv)"]


def test_the_same_for_files_given_one_by_one(floor):
    files = sorted(floor.iterdir())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traces = load_many(files)
    assert len(traces) == 3
    assert sum("skipped 1 of 4 walks" in str(w.message) for w in caught) == 1
    assert sum("not in time order" in str(w.message) for w in caught) == 1


def test_a_single_short_file_is_an_error_unless_the_caller_takes_it(floor):
    with pytest.raises(ShortWalkError, match="2 scan"):
        load_many([floor / "short.csv"])
    skipped = []
    assert load_many([floor / "short.csv"], skipped=skipped) == []
    assert len(skipped) == 1 and skipped[0].n_scans == 2 and skipped[0].kind.startswith("fewer")


def test_a_folder_of_short_walks_only_is_an_error(tmp_path):
    d = tmp_path / "f"
    d.mkdir()
    _walk(d / "a.csv", 2)
    _walk(d / "b.csv", 1)
    with pytest.raises(DataFormatError, match="no walk has enough WiFi scans"):
        load(d)


@pytest.mark.realdata
def test_a_dense_floor_loads_whole(shared_data, capsys):
    folder = shared_data / "ilc1_site1_F1" / "imu_wifi"
    if not folder.is_dir():
        pytest.skip("ILC site 1 F1 not available")
    assert main(["info", str(folder)]) == 0
    out, err = capsys.readouterr()
    assert "skipped 2 of 106 walks: fewer than 3 scans (2)" in err
    assert "walks:              104" in out
    assert err.count("\n") <= 3  # one line per kind of warning, not one per walk


@pytest.mark.realdata
def test_pdr_takes_every_walk_with_inertial_streams(shared_data, tmp_path, capsys):
    folder = shared_data / "ilc2_site2_F5" / "imu_wifi"
    if not folder.is_dir():
        pytest.skip("ILC site 2 F5 not available")
    assert main(["pdr", str(folder), "--out", str(tmp_path / "t.csv")]) == 0
    out, _ = capsys.readouterr()
    assert "43 walk(s)" in out and "1 walk(s) with too few WiFi scans" in out
