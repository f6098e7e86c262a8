"""A checkpoint is resumed only with the settings it was made with, old checkpoints included."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.models.fit.records import FitProgress
from wifislam.workflow.outputs import load_checkpoint, save_checkpoint

SETTINGS = {"latent_dim": 2, "num_inducing": 10, "floor_plan": None}


def _saved(tmp_path, settings):
    progress = FitProgress({"mu": np.zeros((4, 2))}, [0.0, 1.0], 1.0)
    save_checkpoint(tmp_path, progress, settings, n_scans=4, method="dglvm")
    return tmp_path


def test_the_same_settings_resume(tmp_path):
    out = _saved(tmp_path, SETTINGS)
    assert load_checkpoint(out, SETTINGS, 4, method="dglvm").objective_history == [0.0, 1.0]


def test_a_floor_plan_not_in_the_checkpoint_is_refused(tmp_path):
    out = _saved(tmp_path, SETTINGS)
    with pytest.raises(WifiSlamError, match="floor_plan"):
        load_checkpoint(out, {**SETTINGS, "floor_plan": "/data/plan.json"}, 4, method="dglvm")


def test_an_older_checkpoint_without_the_floor_plan_key_was_made_without_a_plan(tmp_path):
    out = _saved(tmp_path, SETTINGS)
    meta = json.loads((out / "checkpoint.json").read_text())
    del meta["settings"]["floor_plan"]  # written before plans existed
    (out / "checkpoint.json").write_text(json.dumps(meta))
    assert load_checkpoint(out, SETTINGS, 4, method="dglvm").n_iter == 1
    with pytest.raises(WifiSlamError, match="floor_plan=None"):
        load_checkpoint(out, {**SETTINGS, "floor_plan": "/data/plan.json"}, 4, method="dglvm")
