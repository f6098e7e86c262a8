"""The fit's self-diagnosis without ground truth: which walks share the radio with the map
(:func:`wifislam.evaluation.diagnosis.radio_groups`) and which are placed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from wifislam.evaluation.diagnosis import SHARED_APS, STRONG_DBM, WalkDiagnosis, _placed, radio_groups


def three_walks(loud_shared: int):
    """Walks 0 and 1 (10 and 8 scans) hear APs a-d loud; walk 2 (12 scans) hears ``loud_shared``
    of them loud, the others only weakly, and its own APs e-h loud."""
    rssi = np.full((30, 8), np.nan)
    rssi[:18, :4] = -60.0
    rssi[18:, 4:] = -55.0
    rssi[18:, :4] = STRONG_DBM - 10.0  # heard, but weakly
    rssi[18:, :loud_shared] = STRONG_DBM  # at the threshold counts as loud
    seg = np.r_[np.zeros(10, int), np.ones(8, int), np.full(12, 2)]
    return rssi, seg


def test_walks_sharing_too_few_loud_aps_are_a_group_apart():
    rssi, seg = three_walks(SHARED_APS - 1)
    group = radio_groups(rssi, seg)
    assert group.tolist() == [0, 0, 1]  # 0 the group with the most scans (18 against 12)
    rssi, seg = three_walks(SHARED_APS)
    assert radio_groups(rssi, seg).tolist() == [0, 0, 0]
    # a walk heard by nobody else at all, and one scan of silence, are their own groups
    rssi, seg = three_walks(0)
    rssi[18:, :4] = np.nan
    assert radio_groups(rssi, seg).tolist() == [0, 0, 1]
    assert radio_groups(rssi, seg, strong_dbm=-100.0, shared=1).tolist() == [0, 0, 1]


def test_a_walk_is_placed_when_joined_or_linked_to_the_joined_walks():
    scans = np.array([10, 8, 12])
    radio = np.array([0, 0, 1])
    assert _placed(np.array([0, 1, 2]), radio, scans).tolist() == [True, True, False]
    # joined walks are placed even outside every radio link; the linked group is the joined
    # walks' own, not the one with most scans
    assert _placed(np.array([1, 2, 0]), radio, scans).tolist() == [False, False, True]
    assert _placed(np.array([0, 0, 0]), radio, scans).tolist() == [True, True, True]
    d = WalkDiagnosis(("a", "b", "c"), scans, np.array([0, 1, 2]), np.array([True, True, False]))
    assert d.not_joined == ["b", "c"] and d.not_placed == ["c"]
    assert WalkDiagnosis(("a",), scans[:1], np.array([0])).not_placed == []


@pytest.mark.realdata
@pytest.mark.parametrize("floor, apart", [
    ("ilc1_site1_F1", []),
    # F2's first session (four walks, 3.8 h before the rest) and one 4-scan walk
    ("ilc1_site1_F2", ["5dda04049191710006b5712e", "5dda0405c5b77e0006b17428",
                       "5dda04079191710006b57130", "5dda040c9191710006b57132",
                       "5ddb99de9191710006b5768a"]),
])
def test_the_dense_floors_walks_outside_the_radio_group(shared_data, floor, apart):
    from wifislam.data.loaders import load_many
    from wifislam.data.trace import concatenate

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = concatenate(load_many([shared_data / floor / "imu_wifi"], skipped=[]))
    group = radio_groups(trace.rssi, trace.segment)
    assert [trace.segment_names[w] for w in np.flatnonzero(group != 0)] == apart
