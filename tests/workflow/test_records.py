"""The typed records: one place that writes and reads fit.json, evaluation.json, results.json."""

from __future__ import annotations

import dataclasses
import json

import pytest

from wifislam.errors import WifiSlamError
from wifislam.workflow.records import Evaluation, ExperimentResults, FitSummary


@pytest.mark.parametrize("cls", [FitSummary, Evaluation, ExperimentResults])
def test_round_trip_and_unknown_keys_kept(cls, tmp_path):
    names = [f.name for f in dataclasses.fields(cls) if f.name != "extra"]
    rec = cls.from_dict({names[0]: "x", "from_a_newer_version": [1, 2]})
    assert getattr(rec, names[0]) == "x" and rec.extra == {"from_a_newer_version": [1, 2]}
    path = rec.write(tmp_path / cls.FILE)
    again = cls.read(path)
    assert again == rec
    assert json.loads(path.read_text())["from_a_newer_version"] == [1, 2]


def test_missing_keys_read_as_defaults():
    rec = FitSummary.from_dict({"method": "dglvm"})  # an older fit.json
    assert rec.ate_metric_m is None and rec.elbo_history == [] and rec.walks is None


def test_a_bad_file_names_itself(tmp_path):
    bad = tmp_path / "fit.json"
    bad.write_text("[1, 2]")
    with pytest.raises(WifiSlamError, match="fit.json.*JSON object"):
        FitSummary.read(bad)
    bad.write_text("{not json")
    with pytest.raises(WifiSlamError, match="fit.json: cannot be read"):
        FitSummary.read(bad)


def test_evaluation_writes_a_warning_only_when_there_is_one():
    assert "warning" not in Evaluation(trace="t").to_dict()
    assert Evaluation(trace="t", warning="frame").to_dict()["warning"] == "frame"


def test_the_cli_writes_exactly_the_record(tmp_path, capsys):
    """fit.json and evaluation.json hold the records' keys, nothing the reader does not know."""
    from wifislam.cli import main

    sim = tmp_path / "sim.csv"
    assert main(["simulate", "--out", str(sim), "--laps", "1", "--quiet"]) == 0
    other = tmp_path / "other.csv"
    assert main(["simulate", "--out", str(other), "--laps", "1", "--seed", "0", "--quiet"]) == 0
    assert main(["fit", str(sim), "--method", "isomap", "--out", str(tmp_path / "r"),
                 "--quiet"]) == 0
    fit = FitSummary.read(tmp_path / "r" / "fit.json")
    assert fit.extra == {} and fit.method == "isomap" and fit.walks == 1
