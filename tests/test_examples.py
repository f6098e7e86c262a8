"""The files in ``examples/`` are what their scripts write from the public data."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wifislam.data.anchors import read_anchors

ROOT = Path(__file__).resolve().parents[1]
ANCHORS = ROOT / "examples" / "ipin-route02-anchors.csv"
WALK = "ipin2023_track3/logfiles/IPIN2023_T3_TrainingTrial02_repetition01.txt.gz"


def test_the_example_anchors_file_reads():
    anchors = read_anchors(ANCHORS)
    assert len(anchors) == 3
    assert set(anchors.traces) == {"IPIN2023_T3_TrainingTrial02_repetition01"}


@pytest.mark.realdata
def test_make_anchors_regenerates_the_example_and_it_matches_the_walk(shared_data, tmp_path):
    out = tmp_path / "anchors.csv"
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "make_anchors.py"),
                        str(shared_data / WALK), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == ANCHORS.read_bytes()

    import wifislam

    trace = wifislam.load(shared_data / WALK)
    index, xy = read_anchors(ANCHORS).match(trace, max_gap_s=2.0)
    # each anchor is where the walk's ground truth puts its scan (within a few metres of walking;
    # the first landmark's scan comes just before it, where the walk has no ground truth yet)
    gap = np.abs(trace.positions[index] - xy).max(axis=1)
    known = np.isfinite(gap)
    assert known.sum() >= 2 and (gap[known] < 3.0).all()
