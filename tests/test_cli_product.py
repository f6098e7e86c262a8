"""The command line as a user meets it: whole data by default, run folders that never mix two
runs, honest stop messages, defaults, flags named in errors, one-line warnings.

Each test here failed before the fix it checks.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from wifislam.cli import main

FAST = ["--inducing", "15", "--max-iter", "30", "--quiet"]


def run(capsys, *argv):
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("product")


@pytest.fixture(scope="module")
def walk_csv(work):
    """A short hand-written walk of 7 scans, long layout, with ground truth."""
    path = work / "walk.csv"
    rng = np.random.default_rng(0)
    rows = [["time", "ap", "rssi", "x", "y"]]
    for i in range(7):
        for j in range(4):
            rows.append([f"{1.5 * i:.1f}", f"aa:bb:cc:dd:ee:0{j}",
                         f"{-50 - 5 * abs(i - 2 * j) + rng.normal():.1f}", f"{i:.1f}", "0.0"])
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows(rows)
    return path


@pytest.fixture(scope="module")
def sim_csv(work):
    path = work / "sim.csv"
    assert main(["simulate", "--out", str(path), "--laps", "1", "--quiet"]) == 0
    return path


@pytest.fixture(scope="module")
def walks_dir(work):
    d = work / "walks"
    assert main(["simulate", "--out", str(d) + "/", "--traces", "3", "--laps", "0.4",
                 "--quiet"]) == 0
    return d


# ---------------------------------------------------------------------------- whole data
def test_fit_uses_every_scan_of_a_file_without_a_protocol_split(walk_csv, tmp_path, capsys):
    rc, out, err = run(capsys, "fit", walk_csv, "--method", "isomap", "--out", tmp_path / "r")
    assert rc == 0, err
    assert out.splitlines()[0].startswith("fitting isomap") and "all 7 scans" in out
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert fit["fit_split"] == "all" and fit["data"]["scans"] == 7


def test_fit_of_a_folder_uses_every_walk_in_full(walks_dir, tmp_path, capsys):
    from wifislam.data import load

    n = sum(t.n_scans for t in load(walks_dir))
    rc, out, err = run(capsys, "fit", walks_dir, "--method", "isomap", "--out", tmp_path / "r")
    assert rc == 0, err
    assert f"walks/ (3 walks): all {n} scans" in out
    _, rows = _read(tmp_path / "r" / "latent.csv")
    assert len(rows) == n and len({r[0] for r in rows}) == 3
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert fit["walks"] == 3 and fit["data"]["name"] == "walks"


def _read(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


# ---------------------------------------------------------------------------- run folders
def test_a_fit_refuses_a_non_empty_folder_without_force(sim_csv, tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out)
    assert rc == 2 and "--force" in err and "notes.txt" in err
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_a_new_fit_replaces_the_whole_old_run(sim_csv, tmp_path, capsys):
    """The old evaluation, maps, positions and report go with the old model; the user's stay."""
    out = tmp_path / "r"
    other = tmp_path / "other.csv"
    assert main(["simulate", "--out", str(other), "--laps", "1", "--seed", "3", "--quiet"]) == 0
    assert run(capsys, "fit", sim_csv, *FAST, "--out", out)[0] == 0
    assert run(capsys, "evaluate", out, sim_csv, "--split", "all")[0] == 2  # training scans
    for command in (("evaluate", out, other), ("localize", out, other), ("map", out),
                    ("report", out)):
        rc, _, err = run(capsys, *command)
        assert rc == 0, (command, err)
    written = {p.name for p in out.iterdir()}
    assert {"evaluation.json", "maps", "report.html"} <= written
    assert any(n.startswith("localized-") for n in written)
    (out / "notes.txt").write_text("mine")
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--force", "--out", out)
    assert rc == 0, err
    names = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert "evaluation.json" not in names and "maps" not in names
    assert "report.html" not in names and not any(n.startswith("localized-") for n in names)
    assert "notes.txt" in names
    assert json.loads((out / "model.json").read_text())["method"] == "isomap"
    assert not [p for p in out.iterdir() if "staging" in p.name or "-old-" in p.name]
    assert not list(tmp_path.glob(".r.*")), "staging folders left behind"


def test_force_never_deletes_files_it_did_not_write(sim_csv, tmp_path, capsys, monkeypatch):
    """--force into a folder that is not a run: the user's maps/, report.html, evaluation.json and
    localized-*.csv (names wifislam also writes) all stay."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "floor.png").write_text("plan")
    mine = {"report.html": "mine", "evaluation.json": "{}", "localized-walk.csv": "x,y"}
    for name, text in mine.items():
        (tmp_path / name).write_text(text)
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", ".", "--force")
    assert rc == 0, err
    assert (tmp_path / "maps" / "floor.png").read_text() == "plan"
    assert {n: (tmp_path / n).read_text() for n in mine} == mine
    # and a command that would write over one of them refuses, naming it
    rc, _, err = run(capsys, "report", ".")
    assert rc == 2 and "report.html" in err and "not written by wifislam" in err
    assert (tmp_path / "report.html").read_text() == "mine"
    rc, _, err = run(capsys, "map", ".")
    assert rc == 2 and "maps" in err
    # a second forced fit replaces the first one's files only
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--out", ".", "--force")
    assert rc == 0, err
    assert {n: (tmp_path / n).read_text() for n in mine} == mine
    assert json.loads((tmp_path / "model.json").read_text())["method"] == "isomap"
    # a file of the user's under a name the fit writes: refused before the fit, kept
    (tmp_path / "model.json").unlink()
    (tmp_path / ".wifislam-run.json").unlink()
    (tmp_path / "latent.csv").write_text("mine")
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", ".", "--force")
    assert rc == 2 and "latent.csv" in err and "not written by wifislam" in err
    assert (tmp_path / "latent.csv").read_text() == "mine"


def test_a_failed_fit_leaves_the_old_run_untouched(sim_csv, tmp_path, capsys, monkeypatch):
    out = tmp_path / "r"
    assert run(capsys, "fit", sim_csv, "--method", "isomap", "--out", out)[0] == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    import wifislam.workflow.outputs as workflow

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(workflow, "write_latent_csv", broken)
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--force", "--out", out)
    assert rc == 2 and "No space left" in err
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    # the old run as it was; the finished fit kept as a checkpoint (--resume writes it)
    assert {n: after[n] for n in before if not n.startswith(".")} == \
        {n: b for n, b in before.items() if not n.startswith(".")}
    assert set(after) - set(before) == {"checkpoint.npz", "checkpoint.json"}
    assert "--resume finishes it" in err
    assert not [n for n in after if "staging" in n or "-old-" in n]
    assert not list(tmp_path.glob(".r.*"))
    monkeypatch.undo()
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--force", "--resume", "--out", out)
    assert rc == 0, err
    assert json.loads((out / "model.json").read_text())["method"] == "dglvm"
    assert not (out / "checkpoint.npz").exists()


# ---------------------------------------------------------------------------- stop messages
def test_a_fit_stopped_at_max_iter_says_whether_that_matters(sim_csv, tmp_path, capsys):
    rc, out, err = run(capsys, "fit", sim_csv, "--inducing", "15", "--max-iter", "20",
                       "--out", tmp_path / "r")
    assert rc == 0, err
    # 20 iterations ran: the change is over those 20, and it says so
    assert "stopped at the iteration limit" in out and "over the last 20 iterations" in out
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    change = fit["relative_change_last_50"]
    assert change is not None and change > 0
    assert f"{change:.1e}" in out
    assert ("change little" in out) == (change < 1e-4)
    assert ("--max-iter N runs longer" in out) == (change >= 1e-4)


def test_a_fit_stopped_by_its_time_budget_says_so(sim_csv, tmp_path, capsys):
    rc, out, err = run(capsys, "fit", sim_csv, "--inducing", "15", "--time-budget", "0.5",
                       "--max-iter", "100000", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "stopped at the time budget (--time-budget)" in out
    assert "iteration limit" not in out


def test_fit_and_reproduce_share_the_iteration_default(capsys):
    from wifislam.defaults import DEFAULT_MAX_ITER
    from wifislam.workflow.experiment import REPRODUCE_MAX_ITER
    from wifislam.models.registry import make_model

    assert REPRODUCE_MAX_ITER == DEFAULT_MAX_ITER
    assert make_model("dglvm").max_iter == DEFAULT_MAX_ITER
    for command in ("fit", "reproduce"):
        rc, out, _ = run(capsys, command, "--help")
        assert f"default {DEFAULT_MAX_ITER}" in " ".join(out.split())


# ---------------------------------------------------------------------------- defaults
def test_default_fit_is_the_recommended_preset_and_paper_is_one_flag(sim_csv, tmp_path, capsys):
    rc, out, err = run(capsys, "fit", sim_csv, "--max-iter", "3", "--out", tmp_path / "a")
    assert rc == 0, err
    settings = json.loads((tmp_path / "a" / "model.json").read_text())["settings"]
    assert settings["latent_dim"] == 2 and settings["motion_prior"] == 1.0
    assert "recommended settings" in out
    rc, out, err = run(capsys, "fit", sim_csv, "--preset", "paper", "--max-iter", "3",
                       "--out", tmp_path / "b")
    assert rc == 0, err
    settings = json.loads((tmp_path / "b" / "model.json").read_text())["settings"]
    assert settings["latent_dim"] == 10 and settings["motion_prior"] == 0.0
    assert settings["diversity"] == 0.01 and settings["dynamics"] is True


# ---------------------------------------------------------------------------- flags in errors
def test_inducing_above_the_scans_says_it_was_capped(walk_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", walk_csv, "--inducing", "50", "--max-iter", "3",
                     "--out", tmp_path / "r")
    assert rc == 0, err
    assert "warning: --inducing 50 is more than the 7 scans: capped at 7" in err


def test_errors_name_flags_not_python_arguments(sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--inducing", "20",
                     "--out", tmp_path / "r")
    assert rc == 2 and "--inducing does not apply to --method isomap" in err
    assert "num_inducing" not in err


# ---------------------------------------------------------------------------- axis naming
def test_latent_csv_columns_are_named_in_fit_json(sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", sim_csv, "--preset", "paper", "--latent-dim", "3",
                     *FAST, "--out", tmp_path / "r")
    assert rc == 0, err
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    i, j = fit["map_dims"]
    assert fit["latent_columns"]["z1"] == f"latent dim {i + 1}"
    assert fit["latent_columns"]["z2"] == f"latent dim {j + 1}"
    from wifislam.models.persistence import load_model

    model = load_model(tmp_path / "r")
    _, rows = _read(tmp_path / "r" / "latent.csv")
    z = np.array([[float(v) for v in r[3:5]] for r in rows])
    np.testing.assert_allclose(z, model.latent_map(), rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------------------- many walks
def test_info_on_a_folder_prints_one_summary_then_a_walk_table(walks_dir, capsys):
    rc, out, err = run(capsys, "info", walks_dir)
    assert rc == 0, err
    assert "3 walks" in out or "walks:" in out
    assert out.count("format:") <= 1  # not three full blocks
    for k in range(3):
        assert f"walk{k:02d}" in out


# ---------------------------------------------------------------------------- warnings / pipes
def test_warnings_are_one_line_without_library_paths(tmp_path, capsys, walks_dir):
    """A warning raised while loading (not only while fitting) is one 'warning:' line."""
    import shutil

    mixed = tmp_path / "mixed"
    mixed.mkdir()
    for p in sorted(walks_dir.glob("*.csv"))[:2]:
        shutil.copy(p, mixed / p.name)
    with open(mixed / "walk00.csv") as fh:  # one walk without ground truth
        hdr, *rows = list(csv.reader(fh))
    with open(mixed / "walk00.csv", "w", newline="") as fh:
        csv.writer(fh).writerows([[hdr[0]] + hdr[3:]] + [[r[0]] + r[3:] for r in rows])
    rc, _, err = run(capsys, "fit", mixed, "--method", "isomap", "--out", tmp_path / "r")
    assert rc == 0, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("warning: ") for ln in lines), err
    assert ".py" not in err and "UserWarning" not in err


def test_broken_pipe_is_silent(walks_dir):
    r = subprocess.run(f"{sys.executable} -m wifislam info {walks_dir} {walks_dir} | head -1",
                       shell=True, capture_output=True, text=True, timeout=120)
    assert "Broken pipe" not in r.stderr and "Traceback" not in r.stderr


# ---------------------------------------------------------------------------- real phone data
def test_ilc_walks_are_not_scored_against_themselves(shared_data, tmp_path, capsys):
    """ILC walks of 3-5 scans were once in both the train and the test part and scored 0 m."""
    folder = shared_data / "ilc2_site2_F4" / "wifi_waypoint_only"
    if not folder.is_dir():
        pytest.skip("ILC F4 not in the shared data")
    rc, out, err = run(capsys, "fit", folder, "--method", "isomap", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "walks): all" in out
    rc, out, err = run(capsys, "localize", tmp_path / "r", folder, "--out", tmp_path / "t.csv")
    assert rc == 0, err
    assert "mean error" not in out and "training scans" in out
    rc, _, err = run(capsys, "evaluate", tmp_path / "r", folder)
    assert rc == 2 and "held out" in err


def test_a_phone_log_with_positions_only_between_landmarks_fits(shared_data, tmp_path, capsys):
    """IPIN logs have no position before the first landmark: the map is aligned on the rest."""
    logs = shared_data / "ipin2023_track3" / "logfiles"
    path = logs / "IPIN2023_T3_TrainingTrial23_repetition03.txt.gz"
    if not path.exists():
        pytest.skip("IPIN 2023 logfiles not in the shared data")
    rc, out, err = run(capsys, "fit", path, "--method", "isomap", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "training map ATE" in out and (tmp_path / "r" / "trajectory.png").is_file()


# ---------------------------------------------------------------------------- pdr
def test_pdr_writes_one_row_per_step_and_a_figure(shared_data, tmp_path, capsys):
    files = sorted((shared_data / "ilc2_site2_F4" / "imu_wifi").glob("*.txt.gz"))[:2]
    if not files:
        pytest.skip("ILC F4 imu_wifi not in the shared data")
    out = tmp_path / "track.csv"
    rc, stdout, err = run(capsys, "pdr", *files, "--out", out)
    assert rc == 0, err
    hdr, rows = _read(out)
    assert hdr == ["trace", "time", "x", "y", "heading", "x_true", "y_true"]
    assert len({r[0] for r in rows}) == 2 and len(rows) > 50
    assert (tmp_path / "track.png").is_file() and "steps" in stdout
    xy = np.array([[float(r[2]), float(r[3])] for r in rows])
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    assert 0.3 < np.median(step) < 1.0  # metres per step


def test_pdr_without_inertial_streams_is_an_error(sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "pdr", sim_csv, "--out", tmp_path / "t.csv")
    assert rc == 2 and "inertial" in err and not (tmp_path / "t.csv").exists()


# ---------------------------------------------------------------------------- messages
def test_outputs_and_messages_a_user_meets(sim_csv, tmp_path, capsys):
    """--tum never overwrites, --out under a file fails before the fit, fit-many words a missing
    manifest as every command does, the positional arguments have descriptions."""
    run_dir = tmp_path / "r"
    assert run(capsys, "fit", sim_csv, "--method", "isomap", "--quiet", "--out", run_dir)[0] == 0
    tum = tmp_path / "est.tum"
    tum.write_text("mine")
    rc, _, err = run(capsys, "localize", run_dir, sim_csv, "--tum", tum)
    assert rc == 2 and "exists" in err and tum.read_text() == "mine"
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", blocker / "sub")
    assert rc == 2 and "is a file" in err
    rc, _, err = run(capsys, "fit-many", tmp_path / "missing.csv", "--out", tmp_path / "fm")
    assert rc == 2 and err.strip().endswith("missing.csv: no such file")
    for command in ("evaluate", "map", "report", "localize"):
        rc, text, _ = run(capsys, command, "--help")
        positional = text.split("positional arguments:")[1].split("options:")[0]
        assert all(len(line.split()) > 1 for line in positional.strip().splitlines()), command


def test_the_pdr_help_states_the_default_in_use(capsys):
    from wifislam.walks.pdr import WEINBERG_K

    rc, text, _ = run(capsys, "pdr", "--help")
    assert rc == 0 and f"default {WEINBERG_K:g}" in " ".join(text.split())


def test_walks_that_share_no_ap_are_named(sim_csv, walks_dir, tmp_path, capsys):
    """Unrelated traces fitted together: a warning that their parts of the map are unrelated."""
    other = tmp_path / "elsewhere.csv"
    text = sim_csv.read_text().split("\n", 1)
    other.write_text(text[0].replace("02:00:5e", "06:11:aa") + "\n" + text[1])
    rc, out, err = run(capsys, "fit", sim_csv, other, "--method", "isomap", "--quiet",
                       "--out", tmp_path / "r")
    assert rc == 0, err
    assert "fall into 2 groups that share no access point" in err
    # walks that do share APs: no such warning
    rc, _, err = run(capsys, "fit", walks_dir, "--method", "isomap", "--quiet",
                     "--out", tmp_path / "same")
    assert rc == 0, err
    assert "share no access point" not in err


def _ilc_walk(floor_name: str, t0: int) -> str:
    """An ILC 2.0 file on the floor ``floor_name``: 8 scans of 3 APs, two waypoints."""
    lines = [f"#\tstartTime:{t0}",
             f"#\tSiteID:s\tSiteName:mall\tFloorId:f\tFloorName:{floor_name}",
             f"{t0}\tTYPE_WAYPOINT\t0.0\t0.0", f"{t0 + 16000}\tTYPE_WAYPOINT\t16.0\t4.0"]
    for k in range(8):
        t = t0 + 2000 * k
        for ap, level in (("aa:01", -50 - 3 * k), ("aa:02", -70 + 2 * k), ("aa:03", -60 - k % 3)):
            lines.append(f"{t}\tTYPE_WIFI\t\t{ap}\t{level}\t2437\t{t - 100}")
    return "\n".join(lines) + "\n"


def test_walks_on_several_floors_are_said(tmp_path, capsys):
    """Files of two floors fitted together: one 2-D map lays them over each other, said once
    with each floor's walks; walks of one floor: no such warning."""
    for name, floor, t0 in (("a.txt", "F1", 1_000_000), ("b.txt", "F1", 2_000_000),
                            ("c.txt", "F2", 3_000_000)):
        (tmp_path / name).write_text(_ilc_walk(floor, t0))
    rc, _, err = run(capsys, "fit", tmp_path / "a.txt", tmp_path / "b.txt", tmp_path / "c.txt",
                     "--method", "isomap", "--quiet", "--out", tmp_path / "both")
    assert rc == 0, err
    assert "the scans are on 2 floors (floor 1: 2 walks, floor 2: 1 walk)" in err
    assert err.count("lays them over") == 1
    rc, _, err = run(capsys, "fit", tmp_path / "a.txt", tmp_path / "b.txt", "--method", "isomap",
                     "--quiet", "--out", tmp_path / "one")
    assert rc == 0, err
    assert "floors (" not in err


def test_a_collapsed_map_is_said_and_recorded(tmp_path, capsys):
    """One informative scan among identical ones: the map collapses, and fit says so."""
    path = tmp_path / "flat.csv"
    rows = ["time,ap,rssi"]
    for i in range(30):
        levels = (-50, -60, -80) if i == 10 else (-70, -70, -70)
        rows += [f"{1.5 * i:.1f},aa:bb:cc:dd:ee:0{j},{v}" for j, v in enumerate(levels)]
    path.write_text("\n".join(rows) + "\n")
    rc, out, err = run(capsys, "fit", path, "--method", "gplvm", "--latent-dim", "2",
                       "--max-iter", "20", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "the map collapsed to a point" in err and "degenerate map:" in out
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert fit["degenerate"].startswith("the map collapsed to a point")
