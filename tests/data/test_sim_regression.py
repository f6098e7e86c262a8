"""Pinned outputs of the simulator: the same seeds must keep giving the same traces.

The values were recorded from the simulator before it was split into the ``floor``, ``radio``,
``walk``, ``simulation`` and ``calibration`` modules (the split changed no output bit). A change
here means every simulated experiment changes: update the pins only on purpose.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from wifislam.data.simulator import make_floor, simulate, simulate_readings

nan = float("nan")


def _rssi_hash(rssi: np.ndarray) -> str:
    """Hash of the (integer, quantised) readings, NaN as 0."""
    return hashlib.sha256(np.where(np.isnan(rssi), 0, rssi).astype(np.int16).tobytes()).hexdigest()[:16]


@pytest.mark.parametrize("case, n, splits, labels, rssi_hash, pos_sum, time_sum", [
    ("default", 408, {"train": 213, "test": 195}, {"train": "lap 1", "test": "lap 2"},
     "123eb0c7c8436108", 11692.074595760876, 124599.23414113758),
    ("two_loops", 1062, {"train": 532, "test": 530}, {"train": "walk 1", "test": "the other walks"},
     "c30e15dfe757418e", 30095.703734426046, 422106.35949598363),
])
def test_pinned_traces(case, n, splits, labels, rssi_hash, pos_sum, time_sum):
    if case == "default":
        tr = simulate(seed=0)
    else:
        tr = simulate(make_floor("two_loops", seed=3), seed=3, n_traces=2, concatenate=True)
    assert tr.n_scans == n
    assert {k: len(v) for k, v in tr.splits.items()} == splits
    assert tr.split_labels == labels
    assert _rssi_hash(tr.rssi) == rssi_hash
    assert tr.positions.sum() == pytest.approx(pos_sum, rel=1e-12)
    assert tr.times.sum() == pytest.approx(time_sum, rel=1e-12)


def test_pinned_readings():
    r = simulate_readings(None, [(1.0, 0.5), (10.0, 37.0)], repeats=2, seed=4)
    expected_first = [nan, nan, nan, -77, -70, -65, nan, -79, nan, -72, nan, -82, -82, nan, nan, -83,
                      -86, nan, -72, -82, -77, nan, nan, nan, nan, -74, -82, nan, nan, -45]
    assert r.shape == (2, 2, 30)
    np.testing.assert_array_equal(r[0, 0], expected_first)
    assert _rssi_hash(r) == "bc52ffed36b55ffd"
