"""Reading anchors files (wifislam.data.anchors) and tying anchors to scans."""

import numpy as np
import pytest

from wifislam.data.anchors import read_anchors
from wifislam.data.simulator import simulate
from wifislam.errors import DataFormatError


@pytest.fixture(scope="module")
def walks():
    return simulate(seed=1, laps=1, n_traces=2, concatenate=True)


def _write(tmp_path, text, name="a.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_read_and_match(tmp_path, walks):
    name = walks.segment_names[1]
    i = int(np.flatnonzero(walks.segment == 1)[10])
    p = _write(tmp_path, f"# landmarks\ntrace,time,x,y\n{name},{walks.times[i] + 0.2},1.5,-2\n")
    a = read_anchors(p)
    assert len(a) == 1 and a.lines == (3,)
    index, xy = a.match(walks)
    assert index.tolist() == [i] and xy.tolist() == [[1.5, -2.0]]


@pytest.mark.parametrize("text, match", [
    ("trace,time,x\nw,1,2\n", "lacks the column.*y"),
    ("trace,time,x,y\nw,1,2\n", "line 2.*3 fields"),
    ("trace,time,x,y\nw,soon,2,3\n", "line 2.*time.*not a number"),
    ("trace,time,x,y\nw,1,2,inf\n", "line 2.*y.*finite"),
    ("trace,time,x,y\n", "no anchor rows"),
    ("", "empty anchors file"),
])
def test_bad_files_name_line_and_field(tmp_path, text, match):
    with pytest.raises(DataFormatError, match=match):
        read_anchors(_write(tmp_path, text))


def test_unknown_walk_or_time_far_from_any_scan(tmp_path, walks):
    name = walks.segment_names[0]
    a = read_anchors(_write(tmp_path, "trace,time,x,y\nnobody,1,0,0\n"))
    with pytest.raises(DataFormatError, match="line 2.*trace.*no walk named 'nobody'"):
        a.match(walks)
    late = walks.times[walks.segment == 0].max() + 60
    a = read_anchors(_write(tmp_path, f"trace,time,x,y\n{name},{late},0,0\n"))
    with pytest.raises(DataFormatError, match="line 2.*time.*within 5 s"):
        a.match(walks)


def test_two_anchors_on_one_scan_are_refused(tmp_path, walks):
    from wifislam.errors import WifiSlamError

    name = walks.segment_names[0]
    t = walks.times[walks.segment == 0][3]
    a = read_anchors(_write(tmp_path, f"trace,time,x,y\n{name},{t},0,0\n{name},{t + 0.01},1,1\n"))
    with pytest.raises(WifiSlamError, match="two anchors fall on the same scan"):
        a.match(walks)
