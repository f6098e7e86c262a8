"""The phone experiment (``wifislam reproduce --data FOLDER`` on phone walks): simulated walks
written as WiFi CSVs with their inertial CSVs, and one IPIN 2023 route through the CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from wifislam.cli import main
from wifislam.data.export import write_wide_csv
from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.map_scores import score_map
from wifislam.workflow.experiment import (PHONE_METHODS, is_phone_data, run_phone_experiment,
                                          run_phone_groups)
from wifislam.workflow.experiment.phones import load_phone_groups

from phone_files import write_inertial  # simulated walks as a user's files

#: the methods of the simulated run: one WiFi-only GP model, the no-fit shape limit, the pose
#: graph and the fused model (wifi-bgplvm is the same code path as wifi-dglvm; left out for time)
SIM_METHODS = ["wifi-dglvm", "pdr-walk", "graphslam", "dglvm-odometry"]


def _walks():
    return simulate(laps=0.6, n_traces=3, seed=0, imu=True, speed=1.0, concatenate=False)


@pytest.fixture(scope="module")
def sim_folder(tmp_path_factory):
    """A folder of 3 simulated phone walks: walk.csv (WiFi, truth) + walk.imu.csv each."""
    folder = tmp_path_factory.mktemp("phones") / "simfloor"
    folder.mkdir()
    for k, walk in enumerate(_walks()):
        write_wide_csv(walk, folder / f"walk{k}.csv")
        write_inertial(walk.inertial[0], folder / f"walk{k}.imu.csv")
    return folder


@pytest.fixture(scope="module")
def sim_run(sim_folder, tmp_path_factory):
    out = tmp_path_factory.mktemp("phones-out")
    res = run_phone_experiment([sim_folder], out, methods=SIM_METHODS, quick=True, verbose=False)
    return out, res


def _row(res, method):
    return next(r for r in res["rows"] if r["method"] == method)


def test_writes_results_and_one_figure_per_group(sim_run):
    out, res = sim_run
    assert (out / "results.json").is_file() and (out / "results.md").is_file()
    assert (out / "fig_simfloor_maps.png").stat().st_size > 10_000
    saved = json.loads((out / "results.json").read_text())
    assert list(saved["summary"]) == ["simfloor"]
    assert [r["method"] for r in saved["rows"]] == SIM_METHODS
    assert saved["data"]["simfloor"]["walks"] == 3
    md = (out / "results.md").read_text()
    assert "## simfloor" in md and "## Summary" in md
    assert "2 x its own shape error + 3 m" in md
    # the summary states what it scores, not a project's targets
    assert "target" not in md and "targets" not in saved["settings"]
    for key in SIM_METHODS:
        assert f"| {key} |" in md


def test_metrics_are_sane(sim_run):
    _, res = sim_run
    rows = {r["method"]: r for r in res["rows"]}
    nil = rows["pdr-walk"]["nil_m"]
    assert all(r["nil_m"] == nil for r in rows.values())
    # each PDR walk aligned to its own truth: small; undeformed walks keep their shape
    assert rows["pdr-walk"]["ate_sim_m"] < 2.0 and rows["pdr-walk"]["joined"] == 1.0
    assert rows["pdr-walk"]["walk_shape_m"] < 3.0
    # odometry beats WiFi alone; the metric maps have a rigid ATE, the latent one has none
    assert rows["dglvm-odometry"]["ate_sim_m"] < rows["wifi-dglvm"]["ate_sim_m"]
    assert rows["dglvm-odometry"]["ratio"] < 0.5
    assert rows["wifi-dglvm"]["ate_rigid_m"] is None
    assert rows["graphslam"]["ate_rigid_m"] >= rows["graphslam"]["ate_sim_m"] - 1e-9
    assert 0.0 <= rows["graphslam"]["joined_graph"] <= 1.0
    for r in rows.values():
        assert r["ratio"] == pytest.approx(r["ate_sim_m"] / nil)
        assert len(r["walks"]) == 3 and r["n_scored"] > 0
        assert r["fit_s"] >= 0
    assert rows["pdr-walk"]["seed"] is None and rows["wifi-dglvm"]["seed"] == 0


def test_score_map_of_the_truth_is_perfect_and_counts_walks_joined():
    walks = _walks()
    T = np.vstack([w.positions for w in walks])
    seg = np.concatenate([np.full(w.n_scans, k) for k, w in enumerate(walks)])
    s = score_map(T, T, seg, metric=True)
    assert s["ate_sim_m"] == pytest.approx(0, abs=1e-9) and s["joined"] == 1.0
    # five walks of 40 scans round a 20 m square and one short walk of 8 scans put 25 m off:
    # the joint alignment (fixed by the majority) leaves it off the main map, its shape intact
    u = np.linspace(0, 1, 40, endpoint=False)
    square = np.column_stack([np.interp(u, [0, .25, .5, .75, 1], [0, 20, 20, 0, 0]),
                              np.interp(u, [0, .25, .5, .75, 1], [0, 0, 20, 20, 0])])
    T = np.vstack([np.roll(square, 8 * k, axis=0) for k in range(5)] + [square[:8]])
    seg = np.repeat(np.arange(6), [40] * 5 + [8])
    X = T.copy()
    X[seg == 5] += [25.0, 0.0]
    s = score_map(X, T, seg, metric=True)
    assert s["joined"] == pytest.approx(5 / 6) and s["walk_shape_m"] == pytest.approx(0, abs=1e-9)
    assert [w["joined"] for w in s["walks"]] == [True] * 5 + [False]
    # scans without truth are not scored
    T2 = T.copy()
    T2[:5] = np.nan
    assert score_map(X, T2, seg, metric=True)["n_scored"] == len(T) - 5


def test_walks_without_inertial_streams_are_a_clear_error(tmp_path):
    walk = simulate(laps=0.3, seed=1, speed=1.0)
    path = tmp_path / "noimu.csv"
    write_wide_csv(walk, path)
    with pytest.raises(WifiSlamError, match=r"inertial streams.*noimu\.csv"):
        load_phone_groups([tmp_path])
    assert not is_phone_data([path])
    assert is_phone_data([tmp_path])
    w = dataclasses.replace(walk, inertial=None)
    with pytest.raises(WifiSlamError, match="inertial"):
        run_phone_groups({"x": w}, tmp_path / "out", verbose=False)


def test_unknown_methods_list_the_valid_ones(tmp_path):
    with pytest.raises(WifiSlamError, match="dglvm-odometry"):
        run_phone_groups({}, tmp_path, methods=["dglvm-q2"])
    assert list(PHONE_METHODS) == ["wifi-dglvm", "wifi-bgplvm", "pdr-walk", "graphslam",
                                   "dglvm-odometry"]


@pytest.mark.realdata
def test_reproduce_on_one_ipin_route_through_the_cli(shared_data, tmp_path, capsys):
    files = sorted((shared_data / "ipin2023_track3" / "logfiles").glob(
        "IPIN2023_T3_TrainingTrial02_*.txt.gz"))
    if len(files) < 2:
        pytest.skip("IPIN 2023 route 02 logfiles not available")
    out = tmp_path / "ipin"
    rc = main(["reproduce", "--data", *map(str, files), "--out", str(out), "--quick",
               "--methods", "pdr-walk", "graphslam"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "IPIN02 graphslam seed 0: ATE" in text
    res = json.loads((out / "results.json").read_text())
    assert list(res["summary"]) == ["IPIN02"] and res["data"]["IPIN02"]["walks"] == len(files)
    # IPIN has no truth before the first landmark: those scans are not scored
    d = res["data"]["IPIN02"]
    assert 0 < d["scans_with_truth"] < d["scans"]
    assert all(r["n_scored"] == d["scans_with_truth"] for r in res["rows"])
    md = (out / "results.md").read_text()
    assert "IPIN: median over 1 route(s)" in md and (out / "fig_IPIN02_maps.png").is_file()
    # a bad method name for phone data: a clear error listing the valid ones
    rc = main(["reproduce", "--data", *map(str, files), "--out", str(tmp_path / "x"),
               "--methods", "dglvm-q2"])
    assert rc != 0
    assert "wifi-dglvm" in capsys.readouterr().err


def test_cli_routes_a_phone_folder_to_the_phone_experiment(sim_folder, tmp_path, capsys):
    out = tmp_path / "cli"
    rc = main(["reproduce", "--data", str(sim_folder), "--out", str(out), "--quick",
               "--methods", "pdr-walk", "graphslam"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "simfloor: 3 walk(s)" in text and "simfloor pdr-walk seed 0: ATE" in text
    res = json.loads((out / "results.json").read_text())
    assert res["settings"]["runs"] == 1 and [r["method"] for r in res["rows"]] == [
        "pdr-walk", "graphslam"]
    # a folder of walks without inertial streams: a clear error naming the file
    plain = tmp_path / "plain"
    plain.mkdir()
    write_wide_csv(simulate(laps=0.3, seed=1, speed=1.0), plain / "walk.csv")
    rc = main(["reproduce", "--data", str(plain), "--out", str(tmp_path / "y")])
    assert rc != 0 and "walk.csv" in capsys.readouterr().err


def test_short_walks_of_a_folder_are_skipped_in_one_line(sim_folder, tmp_path, capsys):
    import shutil

    folder = tmp_path / "floor"
    shutil.copytree(sim_folder, folder)
    for k in range(4):  # walks of 2 scans: not a trace, left out with their reason
        (folder / f"short{k}.csv").write_text("time,x,y,aa:bb\n0,0,0,-60\n1,0,0,-61\n")
    rc = main(["reproduce", "--data", str(folder), "--out", str(tmp_path / "out"), "--quick",
               "--methods", "pdr-walk"])
    text = capsys.readouterr().out
    assert rc == 0
    lines = [line for line in text.splitlines() if line.startswith("skipped")]
    assert len(lines) == 1 and lines[0].startswith("skipped 4 walk(s): ")
    assert "short0.csv" in lines[0] and "1 more (results.md)" in lines[0]
