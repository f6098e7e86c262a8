"""ScanTrace splits: labels, descriptions and the error for a split a trace does not have."""

import dataclasses

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.data.simulator import demo_trace
from wifislam.data.trace import MissingSplitError
from wifislam.errors import TraceValidationError, WifiSlamError


def _trace(n=8, **kw):
    return ScanTrace(rssi=np.full((n, 2), -60.0), times=np.arange(n, dtype=float),
                     ap_ids=("a", "b"), name="walk", **kw)


def test_split_labels_default_empty_and_describe_without_label():
    trace = _trace(splits={"train": np.arange(5)})
    assert trace.split_labels == {}
    assert trace.describe_split("train") == "split 'train' of walk: 5 of 8 scans"


def test_describe_split_with_label():
    trace = _trace(splits={"train": np.arange(5), "test": np.arange(5, 8)},
                   split_labels={"train": "lap 1", "test": "lap 2"})
    assert trace.describe_split("train") == "lap 1 of walk: 5 of 8 scans"
    assert trace.describe_split("test") == "lap 2 of walk: 3 of 8 scans"


def test_split_labels_must_name_splits():
    with pytest.raises(TraceValidationError, match="split_labels name no split"):
        _trace(splits={"train": np.arange(5)}, split_labels={"test": "lap 2"})


def test_trace_stays_frozen():
    trace = _trace()
    with pytest.raises(dataclasses.FrozenInstanceError):
        trace.split_labels = {}


def test_missing_split_error_is_a_key_error_and_a_wifislam_error():
    trace = _trace()
    with pytest.raises(MissingSplitError) as info:
        trace.train
    assert isinstance(info.value, KeyError) and isinstance(info.value, WifiSlamError)
    message = str(info.value)
    assert message.startswith("trace 'walk' has no split 'train' (known: none)")  # no quotes
    with pytest.raises(KeyError, match="no split 'test'"):
        trace.split("test")


def test_with_halves_labels_and_subset_drops_splits():
    halves = _trace(n=7).with_halves()
    assert (len(halves.train), len(halves.test)) == (3, 4)
    assert halves.describe_split("train") == "first half of walk: 3 of 7 scans"
    part = halves.subset(np.arange(4))
    assert part.splits == {} and part.split_labels == {}
    assert halves.select_aps(["a"]).split_labels == halves.split_labels


def test_removed_split_helpers():
    assert not hasattr(ScanTrace, "split_at") and not hasattr(ScanTrace, "split_time")


def test_a_folder_says_once_which_files_repeat_a_reading(tmp_path):
    import warnings

    import wifislam

    rows = "time,ap,rssi\n0,aa,-50\n0,aa,-60\n0,bb,-70\n1,aa,-55\n1,bb,-65\n2,aa,-52\n2,bb,-66\n"
    for name in ("w1.csv", "w2.csv"):
        (tmp_path / name).write_text(rows)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        traces = wifislam.load(tmp_path)
    texts = [str(w.message) for w in caught]
    assert len(traces) == 2 and len(texts) == 1
    assert "2 repeated reading(s) of an AP within one scan in 2 of 2 files (w1.csv, w2.csv)" in texts[0]


def test_select_aps_keeps_the_readings_without_a_copy_when_nothing_changes():
    """A building's readings can be GBs: selecting every AP (or the same order) is no copy."""
    tr = demo_trace(seed=0)
    assert tr.select_aps(min_scans=1).rssi is tr.rssi
    assert tr.select_aps(list(tr.ap_ids)).rssi is tr.rssi
    fewer = tr.select_aps(list(tr.ap_ids)[1:])
    assert fewer.n_aps == tr.n_aps - 1 and not np.shares_memory(fewer.rssi, tr.rssi)
