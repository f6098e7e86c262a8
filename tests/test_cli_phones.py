"""``wifislam fit`` on phone walks: --odometry (PDR fused with WiFi, a map in metres) and
--anchors (a few known positions put it in the building's frame)."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from wifislam.cli import main

from test_cli_product import FAST, run  # the same helpers as the other CLI tests

@pytest.fixture(scope="module")
def route(shared_data):
    files = sorted((shared_data / "ipin2023_track3" / "logfiles").glob(
        "IPIN2023_T3_TrainingTrial05_*.txt.gz"))
    if len(files) < 2:
        pytest.skip("IPIN 2023 route 05 logfiles not available")
    return files[:2]


@pytest.fixture(scope="module")
def sim_csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("phones") / "sim.csv"
    assert main(["simulate", "--out", str(path), "--laps", "1", "--quiet"]) == 0
    return path


def _latent(run_dir):
    with open(run_dir / "latent.csv") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.realdata
def test_phone_walks_get_odometry_by_default_and_a_map_in_metres(route, tmp_path, capsys):
    out = tmp_path / "r"
    rc, text, err = run(capsys, "fit", *route, "--inducing", "15", "--max-iter", "30",
                        "--out", out)
    assert rc == 0, err
    assert "PDR odometry (a map in metres)" in text.splitlines()[0]
    assert "after the best rigid transform" in text
    assert "2 walks placed by WiFi similarity" in text  # how the walks started, and how long
    assert "APs not heard read as censored: a scan missed" in text  # the learned miss rate
    # the stages before the first iteration are said, on a terminal or not
    for what in ("dead reckoning (PDR) of 2 walk(s)", "WiFi loop closures", "placing the walks",
                 "fitting the DGLVM"):
        assert f"] {what}" in err, what
    fit = json.loads((out / "fit.json").read_text())
    assert fit["latent_units"] == "m" and fit["settings"]["odometry"] is True
    assert fit["ate_rigid_m"]["rmse"] > 0 and fit["ate_absolute_m"] is None
    from wifislam.models.persistence import load_model
    from wifislam.workflow.outputs import axis_labels

    assert axis_labels(load_model(out)) == ("z1 (m)", "z2 (m)")  # the figures' axes
    # --odometry none: the WiFi-only latent map
    rc, text, err = run(capsys, "fit", *route, *FAST, "--odometry", "none", "--out",
                        tmp_path / "wifi")
    fit = json.loads((tmp_path / "wifi" / "fit.json").read_text())
    assert rc == 0 and fit["latent_units"] is None and fit["settings"]["odometry"] is False


@pytest.mark.realdata
def test_anchors_put_the_map_in_building_coordinates(route, tmp_path, capsys):
    base = tmp_path / "base"
    assert run(capsys, "fit", *route, *FAST, "--out", base)[0] == 0
    rows = [r for r in _latent(base) if r["x_true"]]  # the scans with ground truth
    # two anchors far apart, at scans of different walks, from the ground truth
    first = next(r for r in rows if r["trace"] == rows[0]["trace"])
    other = [r for r in rows if r["trace"] != first["trace"]]
    far = max(other, key=lambda r: (float(r["x_true"]) - float(first["x_true"])) ** 2
              + (float(r["y_true"]) - float(first["y_true"])) ** 2)
    anchors = tmp_path / "anchors.csv"
    anchors.write_text("trace,time,x,y\n" + "".join(
        f"{r['trace']},{r['time']},{r['x_true']},{r['y_true']}\n" for r in (first, far)))
    out = tmp_path / "anchored"
    rc, text, err = run(capsys, "fit", *route, "--inducing", "15", "--max-iter", "30",
                        "--anchors", anchors, "--out", out)
    assert rc == 0, err
    assert "with no alignment (anchors)" in text
    fit = json.loads((out / "fit.json").read_text())
    assert fit["anchors"]["count"] == 2
    # in the building's frame: no alignment is needed, and it is not far off the best rigid one
    absolute, rigid = fit["ate_absolute_m"]["rmse"], fit["ate_rigid_m"]["rmse"]
    assert absolute < 2.0 * rigid + 1.0
    known = [r for r in _latent(out) if r["x_true"]]
    X = np.array([[float(r["z1"]), float(r["z2"])] for r in known])
    T = np.array([[float(r["x_true"]), float(r["y_true"])] for r in known])
    assert np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))) == pytest.approx(absolute, rel=1e-4)  # latent.csv has 6 decimals


@pytest.mark.realdata
def test_graphslam_takes_anchors(route, tmp_path, capsys):
    """--method graphslam --anchors: the pose graph's map in the building's frame (~2 s)."""
    base = tmp_path / "base"
    rc, _, err = run(capsys, "fit", *route, "--method", "graphslam", "--quiet", "--out", base)
    assert rc == 0, err
    fit = json.loads((base / "fit.json").read_text())
    assert fit["latent_units"] == "m" and fit["ate_absolute_m"] is None
    rows = [r for r in _latent(base) if r["x_true"]]
    first = rows[0]
    far = max((r for r in rows if r["trace"] != first["trace"]),
              key=lambda r: (float(r["x_true"]) - float(first["x_true"])) ** 2
              + (float(r["y_true"]) - float(first["y_true"])) ** 2)
    anchors = tmp_path / "anchors.csv"
    anchors.write_text("trace,time,x,y\n" + "".join(
        f"{r['trace']},{r['time']},{r['x_true']},{r['y_true']}\n" for r in (first, far)))
    out = tmp_path / "anchored"
    rc, text, err = run(capsys, "fit", *route, "--method", "graphslam", "--anchors", anchors,
                        "--out", out)
    assert rc == 0, err
    assert "with no alignment (anchors)" in text
    fit = json.loads((out / "fit.json").read_text())
    assert fit["anchors"]["count"] == 2 and fit["method"] == "graphslam"
    absolute = fit["ate_absolute_m"]["rmse"]
    assert absolute < 2.0 * fit["ate_rigid_m"]["rmse"] + 1.0
    known = [r for r in _latent(out) if r["x_true"]]
    X = np.array([[float(r["z1"]), float(r["z2"])] for r in known])
    T = np.array([[float(r["x_true"]), float(r["y_true"])] for r in known])
    assert np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))) == pytest.approx(absolute, rel=1e-4)
    # localize on the anchored map: positions are the map's coordinates (the building's frame),
    # for every placed scan, not the nearest training scan's truth (NaN where it has none)
    loc = tmp_path / "loc.csv"
    rc, text, err = run(capsys, "localize", out, route[0], "--out", loc)
    assert rc == 0, err
    with open(loc) as fh:
        placed = [r for r in csv.DictReader(fh) if r["nearest_scan"]]
    assert placed and all(r["x"] and r["y"] for r in placed)
    assert all(float(r["x"]) == pytest.approx(float(r["z1"]), abs=1e-5) for r in placed)
    # an anchor that matches no scan: its line, before the fit
    bad = tmp_path / "bad.csv"
    bad.write_text("trace,time,x,y\nnowhere,1,0,0\n")
    rc, _, err = run(capsys, "fit", *route, "--method", "graphslam", "--anchors", bad,
                     "--out", tmp_path / "bad")
    assert rc == 2 and "bad.csv, line 2" in err and "no walk named 'nowhere'" in err


@pytest.mark.realdata
def test_bad_anchors_name_their_line(route, tmp_path, capsys):
    anchors = tmp_path / "a.csv"
    anchors.write_text("trace,time,x,y\nnowhere,1,0,0\n")
    rc, _, err = run(capsys, "fit", *route, *FAST, "--anchors", anchors, "--out", tmp_path / "r")
    assert rc == 2 and "a.csv, line 2" in err and "no walk named 'nowhere'" in err
    assert not (tmp_path / "r" / "model.json").exists()


def test_odometry_needs_inertial_streams(sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--odometry", "pdr", "--out", tmp_path / "a")
    assert rc == 2 and "no inertial streams" in err and "--odometry none" in err
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--odometry", "pdr",
                     "--out", tmp_path / "b")
    assert rc == 2 and "applies to --method bgplvm or dglvm" in err
    anchors = tmp_path / "a.csv"
    anchors.write_text("trace,time,x,y\nsim,1,0,0\n")
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--anchors", anchors, "--out", tmp_path / "c")
    assert rc == 2 and "--anchors needs the odometry model" in err
    # auto on WiFi-only data: the WiFi model, as before
    rc, text, err = run(capsys, "fit", sim_csv, *FAST, "--out", tmp_path / "d")
    fit = json.loads((tmp_path / "d" / "fit.json").read_text())
    assert rc == 0 and fit["settings"]["odometry"] is False and fit["latent_units"] is None


@pytest.mark.realdata
def test_odometry_off_for_a_mix_says_why(route, sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", route[0], sim_csv, "--max-iter", "3", "--inducing", "10",
                     "--quiet", "--out", tmp_path / "mix")
    assert rc == 0, err
    assert "odometry off: 1 of 2 walks have no inertial streams" in err
    assert "share no access point" in err  # a simulated floor and a museum


@pytest.mark.realdata
@pytest.mark.parametrize("method", ["graphslam", "dglvm"])
def test_the_fit_says_which_walks_it_joined(method, route, tmp_path, capsys):
    """Self-diagnosis with no ground truth: fit.json, walks.csv and the output line agree."""
    out = tmp_path / method
    extra = ["--inducing", "10", "--max-iter", "10"] if method == "dglvm" else []
    rc, text, err = run(capsys, "fit", *route, "--method", method, *extra, "--out", out)
    assert rc == 0, err
    fit = json.loads((out / "fit.json").read_text())
    with open(out / "walks.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == fit["walks"] == 2
    joined = [r["walk"] for r in rows if r["joined"] == "1"]
    assert fit["walks_joined"] == len(joined) >= 1
    assert sorted(fit["walks_not_joined"]) == sorted(r["walk"] for r in rows if r["joined"] == "0")
    assert fit["walks_not_placed"] == [r["walk"] for r in rows if r["placed"] == "0"] == []
    assert fit["walks_placed_alone"] == [r["walk"] for r in rows if r["joined"] == r["tied"] == "0"]
    assert all(r["tied"] == "1" for r in rows if r["joined"] == "1")
    assert f"{len(joined)} of 2 walks joined into one map" in text
    assert all(float(r["shape_ate_m"]) < 10 for r in rows)  # each walk's own shape


@pytest.mark.realdata
def test_the_pose_graph_fit_loads_no_jax(route, tmp_path):
    """Memory: the pose graph needs no JAX, and its fit does not import it (~120 MB)."""
    import subprocess
    import sys

    code = ("import sys; from wifislam.cli import main; "
            f"rc = main(['fit', {str(route[0])!r}, {str(route[1])!r}, '--method', 'graphslam', "
            f"'--quiet', '--out', {str(tmp_path / 'g')!r}]); "
            "print(rc, 'jax' in sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.stdout.split() == ["0", "False"], res.stderr


def test_an_interrupt_before_the_first_iteration_names_the_stage(sim_csv, tmp_path, capsys,
                                                                 monkeypatch):
    """Ctrl-C before the optimiser's first iteration (the placement of a floor's walks takes
    minutes): the message says which stage ran and that nothing is fitted yet."""
    import wifislam.models.dglvm_fitting as dglvm_fitting

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dglvm_fitting, "restarts", interrupted)
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", tmp_path / "r")
    assert rc == 130
    assert "at the stage 'fitting the DGLVM" in err and "nothing is fitted yet" in err


@pytest.mark.realdata
def test_an_interrupt_during_the_placement_names_it(route, tmp_path, capsys, monkeypatch):
    import wifislam.models.dglvm_odometry as dglvm_odometry

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(dglvm_odometry, "prepare_walks", interrupted)
    rc, _, err = run(capsys, "fit", *route, *FAST, "--out", tmp_path / "r")
    assert rc == 130
    assert "at the stage 'placing the walks" in err and "nothing is fitted yet" in err


def test_floor_plan_errors_come_before_the_fit(sim_csv, tmp_path, capsys):
    missing = tmp_path / "nothere.json"
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "graphslam", "--floor-plan", missing,
                     "--out", tmp_path / "a")
    assert rc != 0 and "nothere.json" in err and "Traceback" not in err
    bad = tmp_path / "plan.json"
    bad.write_text("{not json")
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "graphslam", "--floor-plan", bad,
                     "--out", tmp_path / "b")
    assert rc != 0 and "plan.json" in err and "Traceback" not in err
    rc, _, err = run(capsys, "fit", sim_csv, "--floor-plan", bad, "--out", tmp_path / "c")
    assert rc != 0 and "plan.json" in err and "Traceback" not in err  # the DGLVM's too
    rc, _, err = run(capsys, "fit", sim_csv, "--floor-plan", bad, "--method", "isomap",
                     "--out", tmp_path / "d")
    assert rc != 0 and "--floor-plan does not apply to --method isomap" in err
    assert not (tmp_path / "a").exists() or not any((tmp_path / "a").iterdir())
