"""A phone fit interrupted while it places the walks keeps what the placement did
(``placement.npz``, :mod:`wifislam.workflow.placement_file`) and ``--resume`` goes on from there
to the map an uninterrupted fit makes."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.cli import main
from wifislam.data.export import write_wide_csv
from wifislam.data.simulator import simulate
from wifislam.workflow import placement_file

from phone_files import write_inertial  # simulated walks as a user's files

FAST = ["--inducing", "15", "--max-iter", "20", "--quiet"]


@pytest.fixture(scope="module")
def floor(tmp_path_factory):
    """Six short simulated phone walks over different parts of a floor: the vote does not join
    them, so the placement runs the path-loss model's rounds."""
    folder = tmp_path_factory.mktemp("placement") / "floor"
    folder.mkdir()
    for k, walk in enumerate(simulate(seed=1, laps=0.15, n_traces=6, imu=True, speed=1.0,
                                      concatenate=False)):
        write_wide_csv(walk, folder / f"walk{k}.csv")
        write_inertial(walk.inertial[0], folder / f"walk{k}.imu.csv")
    return folder


def _interrupt_after(monkeypatch, step: str):
    """Ctrl-C right after the placement records ``step`` (and has written it)."""
    write = placement_file.PlacementFile._write

    def writing(self, key, steps):
        write(self, key, steps)
        if step in steps:
            raise KeyboardInterrupt

    monkeypatch.setattr(placement_file.PlacementFile, "_write", writing)


@pytest.mark.parametrize("method,extra,step", [("graphslam", ["--quiet"], "path_loss"),
                                               ("dglvm", FAST, "path_loss"),
                                               ("graphslam", ["--quiet"], "path_loss_again")])
def test_an_interrupted_placement_resumes_to_the_same_map(floor, tmp_path, capsys, monkeypatch,
                                                          method, extra, step):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main(["fit", str(floor), "--method", method, "--out", str(whole), *extra]) == 0
    assert not (whole / "placement.npz").exists()  # the committed run replaces it
    capsys.readouterr()

    with monkeypatch.context() as m:
        _interrupt_after(m, step)
        rc = main(["fit", str(floor), "--method", method, "--out", str(cut), *extra])
    err = capsys.readouterr().err
    assert rc == 130
    assert "of the path-loss model's evaluations saved in" in err and "--resume" in err, err
    with np.load(cut / "placement.npz") as z:
        assert int(z[f"{step}/used"]) > 0 and "placed/X" not in z.files
    assert not (cut / "model.json").exists()

    assert main(["fit", str(floor), "--method", method, "--out", str(cut), "--resume",
                 *extra]) == 0
    assert (cut / "latent.csv").read_bytes() == (whole / "latent.csv").read_bytes()
    assert not (cut / "placement.npz").exists()


def test_a_placement_of_other_walks_is_not_resumed(floor, tmp_path, capsys, monkeypatch):
    """The file is keyed by the placement's inputs: other walks are placed afresh."""
    out = tmp_path / "r"
    with monkeypatch.context() as m:
        _interrupt_after(m, "start")
        assert main(["fit", str(floor), "--method", "graphslam", "--out", str(out),
                     "--quiet"]) == 130
    files = sorted(str(p) for p in floor.glob("walk[0-4].csv"))  # five of the six walks
    seen = []
    keeper = placement_file.PlacementFile.__call__

    def opened(self, key):
        steps = keeper(self, key)
        seen.append(dict(steps.done))
        return steps

    monkeypatch.setattr(placement_file.PlacementFile, "__call__", opened)
    assert main(["fit", *files, "--method", "graphslam", "--out", str(out), "--resume",
                 "--quiet"]) == 0
    assert seen == [{}]


def test_resume_without_a_placement_or_checkpoint_is_refused(floor, tmp_path, capsys):
    out = tmp_path / "empty"
    out.mkdir()
    assert main(["fit", str(floor), "--method", "graphslam", "--out", str(out), "--resume",
                 "--quiet"]) != 0
    assert "cannot resume" in capsys.readouterr().err
