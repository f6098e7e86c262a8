"""Tests of wifislam.evaluation.tum: the TUM trajectory format read by evo."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.evaluation.tum import read_tum, write_tum


def test_round_trip(tmp_path):
    rng = np.random.default_rng(1)
    times = 1.7e9 + 0.5 * np.arange(20)
    xy = rng.normal(0, 10, (20, 2))
    out = write_tum(tmp_path / "est.txt", times, xy)
    assert out == tmp_path / "est.txt"
    t, xyz = read_tum(out)
    np.testing.assert_allclose(t, times, atol=1e-6)
    np.testing.assert_allclose(xyz[:, :2], xy, atol=1e-6)
    np.testing.assert_array_equal(xyz[:, 2], 0.0)


def test_format_eight_columns_identity_quaternion(tmp_path):
    path = write_tum(tmp_path / "t.txt", [0.0, 1.0], [[1.0, 2.0], [3.0, 4.0]], comment="from test")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("#")
    assert lines[1] == "# from test"
    body = [ln for ln in lines if not ln.startswith("#")]
    assert len(body) == 2
    for ln in body:
        cols = ln.split(" ")
        assert len(cols) == 8
        assert [float(c) for c in cols[3:]] == [0.0, 0.0, 0.0, 0.0, 1.0]
    assert [float(c) for c in body[1].split()[:3]] == [1.0, 3.0, 4.0]
    assert not list(tmp_path.glob(".t.txt.*"))


def test_nan_rows_skipped(tmp_path):
    times = np.arange(5, dtype=float)
    times[3] = np.nan
    xy = np.arange(10, dtype=float).reshape(5, 2)
    xy[1, 0] = np.nan
    xy[4, 1] = np.inf
    t, xyz = read_tum(write_tum(tmp_path / "t.txt", times, xy))
    np.testing.assert_array_equal(t, [0.0, 2.0])
    np.testing.assert_array_equal(xyz[:, :2], [[0.0, 1.0], [4.0, 5.0]])


def test_empty_and_bad_shapes(tmp_path):
    t, xyz = read_tum(write_tum(tmp_path / "e.txt", np.array([np.nan]), [[1.0, 2.0]]))
    assert t.shape == (0,) and xyz.shape == (0, 3)
    with pytest.raises(WifiSlamError, match="shape"):
        write_tum(tmp_path / "x.txt", [0.0], [[1.0, 2.0, 3.0]])
    with pytest.raises(WifiSlamError, match="timestamps"):
        write_tum(tmp_path / "x.txt", [0.0, 1.0], [[1.0, 2.0]])


def test_read_rejects_wrong_column_count(tmp_path):
    p = tmp_path / "bad.txt"
    p.write_text("# header\n0 1 2 0 0 0 0 1\n1 2 3\n")
    with pytest.raises(WifiSlamError, match="line 3"):
        read_tum(p)
