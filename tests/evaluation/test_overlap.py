"""Which scans of a trace a model was trained on (evaluation.overlap.training_overlap): by content,
and evaluate leaving them out."""

import dataclasses

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.errors import WifiSlamError
from wifislam.evaluation.overlap import training_overlap
from wifislam.models.isomap import IsomapSLAM
from wifislam.models.persistence import load_model
from wifislam.workflow.evaluate import evaluate


def _walk(n=40, p=5, seed=0, name="walk"):
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.c_[10 * np.cos(t), 5 * np.sin(t)]
    rssi = -60 + 10 * np.cos(pos @ rng.normal(scale=0.2, size=(2, p))) + rng.normal(size=(n, p))
    rssi[rng.random((n, p)) < 0.2] = np.nan
    rssi[:, 0] = np.where(np.isnan(rssi[:, 0]), -70.0, rssi[:, 0])  # every scan hears an AP
    return ScanTrace(rssi=rssi, times=1000.0 + 1.5 * np.arange(n),
                     ap_ids=[f"ap{j}" for j in range(p)], positions=pos, name=name)


def _renamed(trace, name="copy"):
    return dataclasses.replace(trace, name=name, source=f"{name}.txt",
                               segment_names=tuple(f"{name}-{s}" for s in trace.segment_names))


@pytest.fixture(scope="module")
def fitted():
    trace = _walk()
    return trace, IsomapSLAM().fit(trace.subset(np.arange(25)))


def test_a_renamed_copy_of_the_training_file_is_recognised_by_content(fitted):
    trace, model = fitted
    overlap = training_overlap(model, _renamed(trace))
    np.testing.assert_array_equal(overlap, np.arange(trace.n_scans) < 25)
    # and the APs in another order, with one the model never saw, change nothing
    order = [3, 1, 4, 0, 2]
    other = ScanTrace(rssi=np.c_[trace.rssi[:, order], np.full(trace.n_scans, -80.0)],
                      times=trace.times, ap_ids=[trace.ap_ids[j] for j in order] + ["new"],
                      positions=trace.positions, name="reordered")
    np.testing.assert_array_equal(training_overlap(model, other), overlap)


def test_a_scan_whose_readings_differ_is_not_a_training_scan(fitted):
    trace, model = fitted
    rssi = trace.rssi.copy()
    rssi[3, 1] = -99.0 if np.isnan(rssi[3, 1]) else rssi[3, 1] + 1.0
    rssi[4, 2] = np.nan if np.isfinite(rssi[4, 2]) else -75.0
    changed = dataclasses.replace(trace, rssi=rssi)
    overlap = training_overlap(model, changed)
    assert not overlap[3] and not overlap[4]
    assert overlap[np.r_[0:3, 5:25]].all() and not overlap[25:].any()
    shifted = dataclasses.replace(trace, times=trace.times + 0.5)  # another time: another scan
    assert not training_overlap(model, shifted).any()


def test_evaluate_on_a_renamed_copy_leaves_the_training_scans_out(fitted):
    trace, model = fitted
    with pytest.warns(UserWarning, match="25 of the 40 scans .* training scans"):
        result = evaluate(model, _renamed(trace))
    assert result.n_training_scans_left_out == 25 and result.n_scans == 15
    with pytest.raises(WifiSlamError, match="all 25 scans .* training scans"):
        evaluate(model, _renamed(trace.subset(np.arange(25))))


def test_the_scan_hashes_survive_save_and_load(fitted, tmp_path):
    trace, model = fitted
    model.save(tmp_path)
    loaded = load_model(tmp_path)
    np.testing.assert_array_equal(loaded.train_scan_hashes_, model.train_scan_hashes_)
    np.testing.assert_array_equal(training_overlap(loaded, _renamed(trace)),
                                  np.arange(trace.n_scans) < 25)


def test_a_model_saved_without_hashes_recognises_its_scans_by_name_and_time(fitted, tmp_path):
    import json

    trace, model = fitted
    model.save(tmp_path)
    with np.load(tmp_path / "model.npz") as z:  # as a run folder of an earlier version
        arrays = {k: z[k] for k in z.files if k != "train_scan_hashes"}
    np.savez(tmp_path / "model.npz", **arrays)
    meta = json.loads((tmp_path / "model.json").read_text())
    meta["arrays"] = sorted(arrays)
    (tmp_path / "model.json").write_text(json.dumps(meta))
    old = load_model(tmp_path)
    assert old.train_scan_hashes_ is None
    np.testing.assert_array_equal(training_overlap(old, trace), np.arange(trace.n_scans) < 25)
    assert not training_overlap(old, _renamed(trace)).any()
