"""The fit settings' one table (wifislam.workflow.settings): the command line, the manifests and
the model constructors all read it, so they cannot drift apart."""

from __future__ import annotations

import dataclasses

import pytest

from wifislam.models.registry import METHODS, accepts
from wifislam.workflow import settings
from wifislam.workflow.fit_many import SETTING_COLUMNS, _setting_columns
from wifislam.workflow.fit_one import FitOptions, fit_settings


def test_every_fit_option_is_declared_once():
    fields = [f.name for f in dataclasses.fields(FitOptions) if f.name != "paths"]
    names = [s.name for s in settings.FIT_SETTINGS]
    assert sorted(fields) == sorted(names) and len(set(names)) == len(names)
    flags = [s.flag for s in settings.FIT_SETTINGS]
    assert len(set(flags)) == len(flags)
    # FitOptions' defaults are the command's
    defaults = {f.name: f.default for f in dataclasses.fields(FitOptions)}
    for s in settings.FIT_SETTINGS:
        if s.default is not None:
            assert defaults[s.name] == s.default, s.name


def test_every_model_setting_is_a_constructor_setting_of_some_method():
    for s in settings.FIT_SETTINGS:
        if s.model_key is not None:
            assert any(accepts(m, s.model_key) for m in METHODS), s.model_key


def test_the_command_line_and_the_manifest_parse_alike(capsys):
    from wifislam.cli import main

    parsers = _setting_columns()
    assert tuple(parsers) == SETTING_COLUMNS
    with pytest.raises(ValueError, match="at least 1"):
        parsers["inducing"]("0")
    assert main(["fit", "x.csv", "--out", "r", "--inducing", "0"]) == 2
    assert "must be at least 1, got 0" in capsys.readouterr().err
    assert parsers["no_dynamics"]("yes") is True and parsers["all_scans"]("") is False
    assert "run" not in SETTING_COLUMNS and "out" not in SETTING_COLUMNS


def test_model_values_come_from_the_table():
    opts = FitOptions(paths=("x",), out="r", inducing=20, no_dynamics=True, seed=3)
    values = settings.model_values(opts)
    assert values["num_inducing"] == 20 and values["dynamics"] is False and values["seed"] == 3
    assert values["latent_dim"] is None  # the preset's
    assert settings.model_values(FitOptions(paths=("x",), out="r"))["dynamics"] is None
    assert set(values) == {k for _, k in settings.MODEL_FLAGS}


def test_a_flag_that_does_not_apply_to_the_method_is_refused():
    from wifislam.data.simulator import simulate
    from wifislam.errors import WifiSlamError

    trace = simulate(seed=0, laps=1)
    with pytest.raises(WifiSlamError, match="--diversity does not apply to --method isomap"):
        fit_settings(FitOptions(paths=("x",), out="r", method="isomap", diversity=0.1), trace)
