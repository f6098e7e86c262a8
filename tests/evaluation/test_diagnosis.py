"""The fit's self-diagnosis without ground truth: which walks share the radio with the map
(:func:`wifislam.evaluation.diagnosis.radio_groups`) and which are placed."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from wifislam.evaluation.diagnosis import SHARED_APS, STRONG_DBM, WalkDiagnosis, radio_groups
from wifislam.walks.radio_links import main_radio_group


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


def test_the_main_group_is_the_one_of_the_walks_asked_about_unless_it_is_small():
    rssi, seg = three_walks(SHARED_APS - 1)
    assert main_radio_group(rssi, seg).tolist() == [True, True, False]
    # the group holding the most scans of the joined walks, not of every walk
    assert main_radio_group(rssi, seg, among=[False, False, True]).tolist() == [True, True, True]
    rssi[18:] += 0.0
    seg2 = np.r_[seg[:18], np.full(12, 2)]
    seg2[10:18] = 1
    # walk 2 alone holds 12 of 30 scans: below half, so the groups say nothing
    assert main_radio_group(rssi, seg2, among=[False, False, True]).all()
    # every walk apart from every other (a phone that reads everything weakly): all linked
    weak = np.minimum(rssi, STRONG_DBM - 1.0)
    assert radio_groups(weak, seg).tolist() == [1, 2, 0]
    assert main_radio_group(weak, seg).all()


def test_walk_diagnosis_names_the_walks_not_placed():
    d = WalkDiagnosis(("a", "b", "c"), np.array([10, 8, 12]), np.array([0, 1, 2]),
                      np.array([True, True, False]))
    assert d.not_joined == ["b", "c"] and d.not_placed == ["c"]
    assert WalkDiagnosis(("a",), np.array([10]), np.array([0])).not_placed == []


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


def test_a_walk_tied_to_another_walk_is_not_placed_alone():
    """Walks 0-1 joined, 2-3 tied to each other by an accepted closure but not to the map, 4
    with only a rejected closure: placed by the radio model alone."""
    from wifislam.evaluation.diagnosis import tied_walks

    seg = np.repeat(np.arange(5), 3)
    pairs = np.array([[0, 3], [6, 9], [12, 1], [1, 2]])  # walk pairs 0-1, 2-3, 4-0, 0-0
    accepted = np.array([True, True, False, True])
    tied = tied_walks(pairs, accepted, seg, 5)
    assert tied.tolist() == [True, True, True, True, False]
    assert not tied_walks(np.array([[1, 2]]), np.array([True]), seg, 5).any()  # within a walk
    assert not tied_walks(None, None, seg, 5).any()
    d = WalkDiagnosis(tuple("abcde"), np.full(5, 3), np.array([0, 0, 1, 1, 2]), None, tied)
    assert d.placed_alone == ["e"] and d.not_joined == ["c", "d", "e"]
    # not given: only the joined walks count as tied
    assert WalkDiagnosis(tuple("ab"), np.array([3, 3]), np.array([0, 1])).placed_alone == ["b"]
