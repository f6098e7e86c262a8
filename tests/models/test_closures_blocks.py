"""The global WiFi closures computed row block by row block (memory O(block x n)) are the mutual
top pairs of the whole similarity matrix, ties included."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.walks import closures
from wifislam.walks.similarity import levelled_dbm, signal_similarity


def _whole_matrix(rssi, seg, t, gap, k, min_common, quantile):
    L, _ = levelled_dbm(rssi, seg)
    H = np.isfinite(L)
    S = signal_similarity(L, L)
    common = H.astype(float) @ H.T.astype(float)
    S = np.where(common >= min_common, S, -1.0)
    allowed = seg[:, None] != seg[None, :]
    if gap is not None:
        allowed |= np.abs(t[:, None] - t[None, :]) >= gap
    r, c = closures._mutual_top(np.where(allowed, S, -1.0), k)
    return closures._strongest(np.c_[r, c], S, quantile)


@pytest.mark.parametrize("gap,k,quantile", [(None, 2, 0.0), (30.0, 2, 0.0), (None, 3, 0.4)])
def test_blocks_give_the_pairs_of_the_whole_matrix(monkeypatch, gap, k, quantile):
    rng = np.random.default_rng(0)
    n, p = 240, 30
    rssi = np.where(rng.random((n, p)) < 0.4, np.round(-40 - 50 * rng.random((n, p))), np.nan)
    seg = np.sort(rng.integers(0, 6, n))
    t = 2.0 * np.arange(n)
    want = _whole_matrix(rssi, seg, t, gap, k, 3, quantile)
    monkeypatch.setattr(closures, "_BLOCK_ENTRIES", 37 * n)  # blocks of 37 rows, a ragged last
    got = closures.wifi_closures(rssi, seg, t, neighbors=k, within_walk_gap_s=gap,
                                 quantile=quantile)
    assert len(want[0]) > 10
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
