"""End-to-end tests of the ``wifislam`` command line (in-process through ``cli.main``).

Fits are small (q = 2, 15 inducing points, 40 iterations) and run folders are shared through
module-scoped fixtures, so the whole file stays well under a minute and a half.
"""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wifislam import cli
from wifislam.cli import main

FAST = ["--latent-dim", "2", "--inducing", "15", "--max-iter", "40", "--quiet"]
SUBCOMMANDS = ["fit", "localize", "evaluate", "map", "demo", "report", "info", "simulate", "pdr", "data",
               "reproduce"]


# ---------------------------------------------------------------------------- helpers
def run(capsys, *argv):
    """``main(argv)`` -> (exit code, stdout, stderr)."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def read_csv(path):
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    return rows[0], rows[1:]


def assert_usage_error(rc, err, command=None):
    """Exit 2, the reason on the last stderr line, no traceback."""
    assert rc == 2, err
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert lines, "no message on stderr"
    last = lines[-1]
    assert last.startswith("wifislam"), last
    assert "error" in last, last
    if command:
        assert last.startswith(f"wifislam {command}"), last


def warnings_of(err):
    return [ln for ln in err.splitlines() if ln.startswith("warning:")]


# ---------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("cli")


@pytest.fixture(scope="module")
def sim2_csv(work):
    """Two laps of a simulated floor in one file (no split: a generic CSV defines none)."""
    path = work / "sim.csv"
    assert main(["simulate", "--out", str(path), "--laps", "2", "--quiet"]) == 0
    return path


def _write_rows(path, hdr, rows):
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerows([hdr] + rows)
    return path


@pytest.fixture(scope="module")
def sim_csv(work, sim2_csv):
    """Lap 1 of the simulated walk (the first half of its scans): what the run is fitted on."""
    hdr, rows = read_csv(sim2_csv)
    return _write_rows(work / "lap1.csv", hdr, rows[: len(rows) // 2])


@pytest.fixture(scope="module")
def lap2_csv(work, sim2_csv):
    """Lap 2 of the same walk: new scans of the same floor, to localize and evaluate."""
    hdr, rows = read_csv(sim2_csv)
    return _write_rows(work / "lap2.csv", hdr, rows[len(rows) // 2:])


@pytest.fixture(scope="module")
def run_dir(work, sim_csv):
    out = work / "run"
    assert main(["fit", str(sim_csv), "--method", "dglvm", *FAST, "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def odd_csvs(work, sim_csv):
    """Small traces written by hand: an unknown AP and one scan sharing no AP with the model
    (``odd.csv``), only unknown APs (``alien.csv``), and no ground truth (``nogt.csv``)."""
    hdr, rows = read_csv(sim_csv)
    rows = rows[:6]
    new_ap = "aa:bb:cc:dd:ee:ff"
    odd = [hdr + [new_ap]]
    for i, r in enumerate(rows):
        if i == 2:  # this scan hears only the new AP
            r = r[:3] + [""] * (len(hdr) - 3)
        odd.append(r + ["-60"])
    alien = [hdr[:3] + [new_ap]] + [r[:3] + ["-50"] for r in rows]
    nogt = [["time"] + hdr[3:]] + [[r[0]] + r[3:] for r in rows]
    paths = {}
    for name, table in (("odd", odd), ("alien", alien), ("nogt", nogt)):
        p = work / f"{name}.csv"
        with open(p, "w", newline="") as fh:
            csv.writer(fh).writerows(table)
        paths[name] = p
    return paths


def copy_run(run_dir, dest):
    shutil.copytree(run_dir, dest)
    return dest


# ---------------------------------------------------------------------------- help / usage
@pytest.mark.parametrize("command", SUBCOMMANDS + ["data fetch"])
def test_help_teaches_by_example(capsys, command):
    rc, out, err = run(capsys, *command.split(), "--help")
    assert rc == 0, err
    assert "example" in out.lower()
    assert "wifislam " + command.split()[0] in out


def test_top_level_help_and_version(capsys):
    rc, out, _ = run(capsys, "--help")
    assert rc == 0
    for c in SUBCOMMANDS:
        assert c in out
    rc, out, _ = run(capsys, "--version")
    assert rc == 0 and out.startswith("wifislam ")
    rc, _, err = run(capsys)  # no command: usage, exit 2
    assert rc == 2 and "usage" in err


def test_console_script_and_python_m(tmp_path):
    """The only subprocess test: ``python -m wifislam --help`` and the console script."""
    r = subprocess.run([sys.executable, "-m", "wifislam", "--help"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "typical session" in r.stdout
    script = Path(sys.executable).with_name("wifislam")
    if not script.exists():
        pytest.skip("console script not installed next to the interpreter")
    r = subprocess.run([str(script), "info", str(tmp_path / "missing.csv")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()]  # one line
    assert "missing.csv" in r.stderr


# ---------------------------------------------------------------------------- simulate / info
def test_simulate_reads_back(sim2_csv, capsys, tmp_path):
    from wifislam.data import load

    trace = load(sim2_csv)
    assert trace.n_scans > 300 and trace.n_aps == 30
    assert trace.positions is not None
    assert trace.splits == {}  # a generic CSV defines no split: nothing is held out silently
    rc, out, _ = run(capsys, "simulate", "--out", tmp_path / "walks/", "--traces", "2",
                     "--laps", "0.5")
    assert rc == 0
    files = sorted((tmp_path / "walks").glob("*.csv"))
    assert len(files) == 2 and all(load(f).n_scans > 10 for f in files)
    assert "wrote" in out


def test_info(sim_csv, capsys):
    rc, out, err = run(capsys, "info", sim_csv)
    assert rc == 0, err
    assert "scans:" in out and "access points:" in out and "ground truth:       yes" in out


# ---------------------------------------------------------------------------- fit outputs
def test_fit_writes_the_run_folder(run_dir, sim_csv):
    for name in ("model.npz", "model.json", "latent.csv", "fit.json", "trajectory.png", "elbo.png"):
        assert (run_dir / name).is_file(), name
    assert not (run_dir / "checkpoint.npz").exists()
    assert not list(run_dir.glob(".*.tmp")), "temporary files left behind"

    meta = json.loads((run_dir / "model.json").read_text())
    from wifislam import __version__
    from wifislam.models.persistence import SCHEMA_VERSION

    assert meta["method"] == "dglvm"
    assert meta["schema_version"] == SCHEMA_VERSION
    assert meta["wifislam_version"] == __version__
    assert meta["settings"]["latent_dim"] == 2 and meta["settings"]["num_inducing"] == 15
    assert len(meta["ap_ids"]) == 30
    assert meta["preprocessing"]

    hdr, rows = read_csv(run_dir / "latent.csv")
    assert hdr == ["trace", "scan", "time", "z1", "z2", "v1", "v2", "x_true", "y_true"]
    from wifislam.data import load

    train = load(sim_csv)  # no split in the file: every scan is fitted
    assert len(rows) == train.n_scans
    assert [int(r[1]) for r in rows[:3]] == [0, 1, 2]
    vals = np.array([[float(v) for v in r[2:]] for r in rows])
    assert np.isfinite(vals).all()
    assert (vals[:, 3:5] > 0).all()  # columns: time, z1, z2, v1, v2, x_true, y_true
    assert np.allclose(vals[:, 5:7], train.positions, atol=1e-4)

    fit = json.loads((run_dir / "fit.json").read_text())
    for key in ("elbo_history", "iterations", "wall_time_s", "converged"):
        assert key in fit
    assert len(fit["elbo_history"]) >= 2 and fit["iterations"] >= 1
    assert np.isfinite(fit["elbo_history"]).all()


def test_latent_dims_ordered_by_relevance(run_dir):
    from wifislam.models.persistence import load_model

    model = load_model(run_dir)
    _, rows = read_csv(run_dir / "latent.csv")
    z = np.array([[float(v) for v in r[3:5]] for r in rows])
    order = np.argsort(-model.relevance_)
    assert np.allclose(z, model.latent_mean_[:, order], rtol=1e-5, atol=1e-5)


def test_fit_messages_and_quiet(sim_csv, tmp_path, capsys):
    rc, out, err = run(capsys, "fit", sim_csv, "--latent-dim", "2", "--inducing", "15",
                       "--max-iter", "5", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "fitting dglvm" in out and "wrote" in out
    assert "\r" not in err  # no progress bar when stderr is not a terminal
    rc, out, err = run(capsys, "fit", sim_csv, "--latent-dim", "2", "--inducing", "15",
                       "--max-iter", "5", "--quiet", "--force", "--out", tmp_path / "r")
    assert rc == 0 and out == ""


def test_a_stochastic_fit_speaks_of_epochs(sim_csv, tmp_path, capsys):
    """--solver svi: the messages, fit.json and elbo.png count epochs of a minibatch estimate,
    not L-BFGS iterations (no convergence advice measured on L-BFGS fits)."""
    rc, out, err = run(capsys, "fit", sim_csv, "--latent-dim", "2", "--inducing", "15",
                       "--solver", "svi", "--max-iter", "3", "--out", tmp_path / "r")
    assert rc == 0, err
    assert "3 epochs in" in out and "minibatch estimate" in out and "Longer fits" not in out
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert fit["solver"] == "svi" and fit["iterations"] == 3
    assert (tmp_path / "r" / "elbo.png").exists()
    rc, out, err = run(capsys, "fit", sim_csv, "--latent-dim", "2", "--inducing", "15",
                       "--max-iter", "5", "--out", tmp_path / "l")
    assert rc == 0 and "5 iterations in" in out
    assert json.loads((tmp_path / "l" / "fit.json").read_text())["solver"] == "lbfgs"


def test_max_iter_is_an_upper_bound(run_dir):
    fit = json.loads((run_dir / "fit.json").read_text())
    assert fit["iterations"] <= 40


def test_time_budget(sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", sim_csv, "--latent-dim", "2", "--inducing", "15",
                     "--max-iter", "100000", "--time-budget", "0.5", "--quiet",
                     "--out", tmp_path / "r")
    assert rc == 0, err
    fit = json.loads((tmp_path / "r" / "fit.json").read_text())
    assert fit["iterations"] < 100000 and not fit["converged"]
    assert "time budget" in fit["message"]
    assert fit["wall_time_s"] < 30


def test_progress_bar_on_a_terminal(sim_csv, tmp_path, capsys, monkeypatch):
    capsys.readouterr()
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    rc = main(["fit", str(sim_csv), "--latent-dim", "2", "--inducing", "15", "--max-iter", "5",
               "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "dglvm" in err and "it" in err and "ELBO" in err  # tqdm's line
    rc = main(["fit", str(sim_csv), "--latent-dim", "2", "--inducing", "15", "--max-iter", "5",
               "--quiet", "--force", "--out", str(tmp_path / "r")])
    assert rc == 0 and capsys.readouterr().err == ""


def test_progress_counts_across_stages(monkeypatch):
    p = cli._common.Progress(10, False, "x")
    for it in (1, 2, 1, 2):  # a two-stage fit restarts its own count
        p(it, -1.0)
    assert p.count == 4
    p.close()


# ---------------------------------------------------------------------------- localize
def test_localize(run_dir, lap2_csv, tmp_path, capsys):
    out = tmp_path / "loc.csv"
    tum = tmp_path / "est.tum"
    rc, stdout, err = run(capsys, "localize", run_dir, lap2_csv, "--out", out, "--tum", tum)
    assert rc == 0, err
    assert warnings_of(err) == []
    hdr, rows = read_csv(out)
    assert hdr == ["trace", "scan", "time", "z1", "z2", "nearest_scan", "x", "y", "x_true", "y_true"]
    from wifislam.data import load

    test = load(lap2_csv)
    assert len(rows) == test.n_scans
    vals = np.array([[float(v) for v in r[2:]] for r in rows])
    assert np.isfinite(vals).all()
    ntrain = len(read_csv(run_dir / "latent.csv")[1])
    assert ((vals[:, 3] >= 0) & (vals[:, 3] < ntrain)).all()
    err_m = np.linalg.norm(vals[:, 4:6] - vals[:, 6:8], axis=1)
    assert np.median(err_m) < 5.0  # the simulated floor is 20 x 37 m
    lines = tum.read_text().splitlines()
    assert lines[0].startswith("#") and len(lines) == test.n_scans + 1
    assert "placed" in stdout and "mean error" in stdout and "training scans" not in stdout


def test_localize_the_training_scans_reports_no_error(run_dir, sim_csv, tmp_path, capsys):
    """The fitted file itself: every scan is placed, but no error is claimed for scans that are
    matched to themselves (they would score 0 m)."""
    from wifislam.data import load

    n_all = load(sim_csv).n_scans
    rc, stdout, err = run(capsys, "localize", run_dir, sim_csv, "--out", tmp_path / "all.csv")
    assert rc == 0, err
    assert len(read_csv(tmp_path / "all.csv")[1]) == n_all
    assert "mean error" not in stdout and "training scans" in stdout
    rc, _, err = run(capsys, "evaluate", run_dir, sim_csv, "--json", tmp_path / "e.json")
    assert_usage_error(rc, err, "evaluate")
    assert "training scans" in err and "held out" in err


def test_split_must_exist(run_dir, sim_csv, tmp_path, capsys):
    """--split NAME on a file without that split is an error, not the whole file."""
    for command in (["localize", run_dir, sim_csv], ["evaluate", run_dir, sim_csv],
                    ["fit", sim_csv, *FAST, "--out", tmp_path / "r"]):
        rc, _, err = run(capsys, *command, "--split", "test")
        assert_usage_error(rc, err, command[0])
        assert "no split 'test'" in err and "lap1.csv" in err


def test_localize_default_output(run_dir, lap2_csv, tmp_path, capsys):
    run_copy = copy_run(run_dir, tmp_path / "run")
    rc, _, err = run(capsys, "localize", run_copy, lap2_csv, "--quiet")
    assert rc == 0, err
    assert len(list(run_copy.glob("localized-*.csv"))) == 1


def test_localize_unknown_ap_and_unshared_scan(run_dir, odd_csvs, tmp_path, capsys):
    out = tmp_path / "odd.csv"
    rc, _, err = run(capsys, "localize", run_dir, odd_csvs["odd"], "--out", out)
    assert rc == 0, err
    assert "Traceback" not in err
    w = warnings_of(err)
    assert any("1 of 31 APs" in ln and "unknown" in ln for ln in w), err
    assert any("1 scans" in ln and "share no AP" in ln for ln in w), err
    hdr, rows = read_csv(out)
    assert len(rows) == 6
    q = hdr.index("x_true")
    empty = [r for r in rows if r[3] == ""]
    assert len(empty) == 1 and rows[2] is empty[0]
    assert all(v == "" for v in rows[2][3:q]) and rows[2][q] != ""  # truth still there
    assert all(r[3] != "" for i, r in enumerate(rows) if i != 2)


def test_localize_no_shared_ap_at_all(run_dir, odd_csvs, tmp_path, capsys):
    """Placing no scan is a failure (exit 2, nothing written), not a success."""
    out = tmp_path / "alien.csv"
    rc, stdout, err = run(capsys, "localize", run_dir, odd_csvs["alien"], "--out", out)
    assert_usage_error(rc, err, "localize")
    assert "RuntimeWarning" not in err and "none of the 6 scans" in err
    assert not out.exists()


def test_localize_trace_without_ground_truth(run_dir, odd_csvs, tmp_path, capsys):
    out = tmp_path / "nogt.csv"
    rc, _, err = run(capsys, "localize", run_dir, odd_csvs["nogt"], "--out", out)
    assert rc == 0, err
    hdr, rows = read_csv(out)
    assert hdr == ["trace", "scan", "time", "z1", "z2", "nearest_scan", "x", "y"]
    assert all(r[6] != "" for r in rows)


# ---------------------------------------------------------------------------- evaluate
def test_evaluate(run_dir, lap2_csv, tmp_path, capsys):
    path = tmp_path / "metrics.json"
    rc, out, err = run(capsys, "evaluate", copy_run(run_dir, tmp_path / "run"), lap2_csv,
                       "--json", path)
    assert rc == 0, err
    written = json.loads(path.read_text())
    # a short table on stdout, the JSON in the file
    assert "NN error" in out and f"{written['nn_error_m']['mean']:.2f} m" in out
    assert f"{written['ate_metric_m']['rmse']:.2f} m" in out and "{" not in out
    rc, out, err = run(capsys, "evaluate", run_dir, lap2_csv, "--json", "-")
    assert rc == 0 and json.loads(out) == written
    for key in ("nn_error_m", "ate_m"):
        assert set(written[key]) >= {"mean", "median", "p90"}
        assert all(np.isfinite(written[key][k]) for k in ("mean", "median", "p90"))
    from wifislam.data import load

    assert written["n_scans"] == load(lap2_csv).n_scans
    assert written["nn_error_m"]["mean"] < 5.0
    assert "warning" not in written


def test_evaluate_default_json(run_dir, lap2_csv, tmp_path, capsys):
    run_copy = copy_run(run_dir, tmp_path / "run")
    rc, _, err = run(capsys, "evaluate", run_copy, lap2_csv)
    assert rc == 0, err
    assert json.loads((run_copy / "evaluation.json").read_text())["n_scans"] > 0
    assert (run_copy / "localization.png").is_file()


def test_evaluate_bad_traces(run_dir, odd_csvs, capsys):
    rc, _, err = run(capsys, "evaluate", run_dir, odd_csvs["nogt"])
    assert_usage_error(rc, err, "evaluate")
    assert "ground truth" in err
    rc, _, err = run(capsys, "evaluate", run_dir, odd_csvs["alien"])
    assert_usage_error(rc, err, "evaluate")
    assert "shares an AP" in err


# ---------------------------------------------------------------------------- map / report
def test_map(run_dir, tmp_path, capsys, monkeypatch):
    run_copy = copy_run(run_dir, tmp_path / "run")
    rc, out, err = run(capsys, "map", run_copy, "--resolution", "12")
    assert rc == 0, err
    assert len(list((run_copy / "maps").glob("map_*.png"))) == 1
    meta = json.loads((run_copy / "model.json").read_text())
    ap = meta["ap_ids"][3]
    rc, _, err = run(capsys, "map", run_copy, "--ap", ap, "--out", tmp_path / "one",
                     "--resolution", "12")
    assert rc == 0, err
    assert [p.name for p in (tmp_path / "one").glob("*.png")] == [
        "map_" + "".join(c if c.isalnum() else "-" for c in ap) + ".png"]
    # --all: every AP of the model (drawing 30 maps takes ~15 s, so only the call is checked)
    import wifislam.workflow.outputs as workflow

    calls = []
    monkeypatch.setattr(workflow, "draw_signal_maps",
                        lambda model, aps, out, resolution=60: calls.append(list(aps)) or [])
    rc, _, err = run(capsys, "map", run_copy, "--all", "--out", tmp_path / "all")
    assert rc == 0, err
    assert calls == [meta["ap_ids"]]
    monkeypatch.undo()
    rc, _, err = run(capsys, "map", run_copy, "--ap", "no:such:ap")
    assert_usage_error(rc, err, "map")


def test_report(run_dir, lap2_csv, tmp_path, capsys):
    run_copy = copy_run(run_dir, tmp_path / "run")
    assert run(capsys, "evaluate", run_copy, lap2_csv)[0] == 0
    rc, out, err = run(capsys, "report", run_copy)
    assert rc == 0, err
    html = (run_copy / "report.html").read_text()
    assert html.lstrip().lower().startswith("<!doctype html") or "<html" in html[:500].lower()
    assert "data:image/png;base64" in html
    assert "http://" not in html.replace("http://www.w3.org", "")  # self-contained


# ---------------------------------------------------------------------------- bad input
def test_bad_inputs_exit_2(run_dir, sim_csv, tmp_path, capsys):
    rc, _, err = run(capsys, "fit", tmp_path / "missing.csv", "--out", tmp_path / "r")
    assert_usage_error(rc, err, "fit")
    assert "missing.csv" in err

    garbage = tmp_path / "garbage.txt"
    garbage.write_text("hello world\nthis is not a scan file\n")
    rc, _, err = run(capsys, "fit", garbage, "--out", tmp_path / "r")
    assert_usage_error(rc, err, "fit")
    assert "format" in err

    rc, _, err = run(capsys, "fit", sim_csv, "--method", "nope", "--out", tmp_path / "r")
    assert_usage_error(rc, err, "fit")
    assert "--method" in err

    rc, _, err = run(capsys, "fit", sim_csv, "--latent-dim", "0", "--out", tmp_path / "r")
    assert_usage_error(rc, err, "fit")

    rc, _, err = run(capsys, "fit", sim_csv, "--out", tmp_path / "r", "--resume")
    assert_usage_error(rc, err, "fit")
    assert "checkpoint" in err

    rc, _, err = run(capsys, "fit", sim_csv, "--method", "gplvm", "--diversity", "0.1",
                     "--out", tmp_path / "r")
    assert_usage_error(rc, err, "fit")

    rc, _, err = run(capsys, "localize", tmp_path / "no-run", sim_csv)
    assert_usage_error(rc, err, "localize")
    assert "model.json" in err

    rc, _, err = run(capsys, "localize", run_dir, sim_csv, "--split", "nope")
    assert_usage_error(rc, err, "localize")

    rc, _, err = run(capsys, "report", tmp_path / "no-run")
    assert_usage_error(rc, err, "report")

    rc, _, err = run(capsys, "simulate", "--out", tmp_path / "x.csv", "--laps", "-1")
    assert_usage_error(rc, err, "simulate")
    assert not list(tmp_path.glob("fit*")) and not (tmp_path / "r" / "model.json").exists()


def test_write_into_a_file_where_a_folder_goes(sim_csv, tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc, _, err = run(capsys, "simulate", "--out", blocker / "sim.csv")
    assert_usage_error(rc, err, "simulate")
    assert ".tmp" not in err  # names the file asked for, not the temporary one
    rc, _, err = run(capsys, "fit", sim_csv, "--out", blocker, "--quiet")
    assert_usage_error(rc, err, "fit")


def test_corrupt_and_foreign_model_files(run_dir, sim_csv, tmp_path, capsys):
    corrupt = copy_run(run_dir, tmp_path / "corrupt")
    (corrupt / "model.json").write_text('{"format": "wifislam-model", "schema_vers')
    rc, _, err = run(capsys, "localize", corrupt, sim_csv)
    assert_usage_error(rc, err, "localize")
    assert "model.json" in err

    other = copy_run(run_dir, tmp_path / "other")
    meta = json.loads((other / "model.json").read_text())
    meta["schema_version"] = 999
    (other / "model.json").write_text(json.dumps(meta))
    for command in ("localize", "evaluate"):
        rc, _, err = run(capsys, command, other, sim_csv)
        assert_usage_error(rc, err, command)
        assert "999" in err and "version" in err
    rc, _, err = run(capsys, "map", other)
    assert_usage_error(rc, err, "map")

    npz = copy_run(run_dir, tmp_path / "npz")
    (npz / "model.npz").write_bytes(b"PK\x03\x04 not really a zip")
    rc, _, err = run(capsys, "evaluate", npz, sim_csv)
    assert_usage_error(rc, err, "evaluate")
    assert "model.npz" in err


def test_fetch_bad_url(tmp_path, capsys):
    rc, _, err = run(capsys, "data", "fetch", "uw-floor", "--url", "http://127.0.0.1:9/x",
                     "--cache", tmp_path)
    assert_usage_error(rc, err, "data fetch")
    assert "127.0.0.1:9" in err
    assert not list(tmp_path.iterdir())  # nothing half-downloaded left in the cache


def test_debug_shows_the_traceback(odd_csvs, run_dir, capsys):
    from wifislam.errors import WifiSlamError

    with pytest.raises(WifiSlamError, match="ground truth"):
        main(["evaluate", str(run_dir), str(odd_csvs["nogt"]), "--debug"])
    with pytest.raises(WifiSlamError, match="ground truth"):
        main(["--debug", "evaluate", str(run_dir), str(odd_csvs["nogt"])])
    with pytest.raises(WifiSlamError, match="no such file"):
        main(["--debug", "info", "/no/such/file.csv"])


def test_unexpected_error_is_one_line(monkeypatch, sim_csv, capsys):
    def boom(args):
        raise RuntimeError("something broke\nsecond line")

    monkeypatch.setattr(cli.data_commands, "cmd_info", boom)
    rc, _, err = run(capsys, "info", sim_csv)
    assert rc == 1 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and "--debug" in err


# ---------------------------------------------------------------------------- Ctrl-C / resume
def test_interrupt_then_resume(sim_csv, sim2_csv, tmp_path, monkeypatch, capsys):
    out = tmp_path / "r"
    original = cli._common.Progress.__call__

    def interrupting(self, iteration, objective):
        original(self, iteration, objective)
        if self.count >= 5:
            raise KeyboardInterrupt

    monkeypatch.setattr(cli._common.Progress, "__call__", interrupting)
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out)
    assert rc == 130
    assert (out / "checkpoint.npz").is_file() and (out / "checkpoint.json").is_file()
    assert "--resume" in err and "Traceback" not in err
    assert not (out / "model.json").exists()
    monkeypatch.setattr(cli._common.Progress, "__call__", original)

    # another data set or other settings: refused, the checkpoint kept
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--latent-dim", "3", "--out", out, "--resume")
    assert_usage_error(rc, err, "fit")
    assert "latent_dim" in err
    rc, _, err = run(capsys, "fit", sim2_csv, *FAST, "--out", out, "--resume")
    assert_usage_error(rc, err, "fit")
    assert "scans" in err
    assert (out / "checkpoint.npz").is_file()

    saved = json.loads((out / "checkpoint.json").read_text())
    assert saved["iterations"] == 5
    rc, stdout, err = run(capsys, "fit", sim_csv, *FAST, "--out", out, "--resume")
    assert rc == 0, err
    assert (out / "model.json").is_file() and (out / "latent.csv").is_file()
    assert not (out / "checkpoint.npz").exists() and not (out / "checkpoint.json").exists()
    # one continuous fit: the same total as an uninterrupted one, one history from iteration 0
    fit = json.loads((out / "fit.json").read_text())
    budget = int(FAST[FAST.index("--max-iter") + 1])
    assert fit["iterations"] == budget and len(fit["elbo_history"]) == budget + 1
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", tmp_path / "whole")
    whole = json.loads((tmp_path / "whole" / "fit.json").read_text())
    np.testing.assert_allclose(fit["elbo_history"][:6], whole["elbo_history"][:6], rtol=1e-9)


def test_corrupt_checkpoint(sim_csv, tmp_path, capsys):
    out = tmp_path / "r"
    out.mkdir()
    (out / "checkpoint.npz").write_bytes(b"garbage")
    (out / "checkpoint.json").write_text("{}")
    rc, _, err = run(capsys, "fit", sim_csv, *FAST, "--out", out, "--resume")
    assert_usage_error(rc, err, "fit")
    assert "checkpoint" in err


# ---------------------------------------------------------------------------- other methods
@pytest.fixture(scope="module")
def other_runs(work, sim_csv):
    runs = {}
    for method, extra in (("isomap", ["--latent-dim", "2"]),
                          ("gplvm", ["--latent-dim", "2", "--max-iter", "20"])):
        out = work / f"run-{method}"
        assert main(["fit", str(sim_csv), "--method", method, *extra, "--quiet",
                     "--out", str(out)]) == 0
        runs[method] = out
    return runs


@pytest.mark.parametrize("method", ["isomap", "gplvm"])
def test_fit_other_methods(other_runs, method):
    out = other_runs[method]
    for name in ("model.npz", "model.json", "latent.csv", "fit.json", "trajectory.png"):
        assert (out / name).is_file(), name
    assert json.loads((out / "model.json").read_text())["method"] == method
    hdr, rows = read_csv(out / "latent.csv")
    assert hdr == ["trace", "scan", "time", "z1", "z2", "v1", "v2", "x_true", "y_true"]
    assert rows and all(r[3] != "" for r in rows)


def _persists(method):
    from wifislam.models.base import LatentModel
    from wifislam.models.registry import model_class

    cls = model_class(method)
    return cls._load_state.__func__ is not LatentModel._load_state.__func__


@pytest.mark.parametrize("method", ["isomap", "gplvm"])
def test_localize_evaluate_other_methods(other_runs, lap2_csv, tmp_path, capsys, method):
    assert _persists(method)
    rc, _, err = run(capsys, "localize", other_runs[method], lap2_csv, "--out", tmp_path / "l.csv")
    assert rc == 0, err
    rc, out, err = run(capsys, "evaluate", other_runs[method], lap2_csv, "--json", "-")
    assert rc == 0, err
    assert json.loads(out)["nn_error_m"]["mean"] < 10


def test_isomap_cannot_resume_or_map(other_runs, sim_csv, capsys):
    rc, _, err = run(capsys, "fit", sim_csv, "--method", "isomap", "--out", other_runs["isomap"],
                     "--resume")
    assert_usage_error(rc, err, "fit")
    assert "resume" in err
    rc, _, err = run(capsys, "map", other_runs["isomap"])
    assert_usage_error(rc, err, "map")


# ---------------------------------------------------------------------------- demo
def test_demo(tmp_path, capsys):
    out = tmp_path / "demo"
    rc, stdout, err = run(capsys, "demo", "--out", out, "--max-iter", "40")
    assert rc == 0, err
    for name in ("model.npz", "model.json", "latent.csv", "fit.json", "trajectory.png",
                 "evaluation.json", "report.html", "localized-lap2.csv"):
        assert (out / name).is_file(), name
    assert list((out / "maps").glob("*.png"))
    ev = json.loads((out / "evaluation.json").read_text())
    assert np.isfinite(ev["nn_error_m"]["mean"])
    assert "report" in stdout


# ---------------------------------------------------------------------------- real data
@pytest.fixture(scope="module")
def uw(shared_data):
    d = shared_data / "uw_robot_wireless"
    if not (d / "uw-floor.txt").exists():
        pytest.skip("uw-floor.txt not in the shared data")
    return d


@pytest.fixture(scope="module")
def uw_run(uw, work):
    out = work / "uw"
    assert main(["fit", str(uw / "uw-floor.txt"), *FAST, "--out", str(out)]) == 0
    return out


def test_uw_floor_fit_localize_evaluate(uw, uw_run, tmp_path, capsys):
    _, rows = read_csv(uw_run / "latent.csv")
    assert len(rows) == 215  # the classic training lap
    fit = json.loads((uw_run / "fit.json").read_text())
    assert fit["fit_scans"].startswith("lap 1 of uw-floor: 215 of 394 scans")
    rc, _, err = run(capsys, "localize", uw_run, uw / "uw-floor.txt", "--out", tmp_path / "l.csv")
    assert rc == 0, err
    assert warnings_of(err) == []
    _, rows = read_csv(tmp_path / "l.csv")
    assert len(rows) == 179 and all(r[3] != "" for r in rows)  # the test lap by default
    rc, out, err = run(capsys, "evaluate", uw_run, uw / "uw-floor.txt", "--json", "-")
    assert rc == 0, err
    result = json.loads(out)
    assert result["n_scans"] == 179
    assert result["nn_error_m"]["mean"] < 6.0  # a 40-iteration fit; the paper reaches ~2 m


def test_uw_model_on_another_dataset(uw, uw_run, tmp_path, capsys):
    """Trace-3rdFloor shares 26 of its 40 APs with uw-floor but its ground truth is in a
    projected frame (x ~ 389360): exit 0, a warning about the frame, not a crash."""
    path = uw / "Trace-3rdFloor-01.uwar.slam"
    if not path.exists():
        pytest.skip("Trace-3rdFloor-01.uwar.slam not in the shared data")
    rc, _, err = run(capsys, "localize", uw_run, path, "--out", tmp_path / "l.csv")
    assert rc == 0, err
    w = warnings_of(err)
    assert any("unknown to the model" in ln for ln in w)
    assert any("coordinate frame" in ln for ln in w)
    hdr, rows = read_csv(tmp_path / "l.csv")
    assert len(rows) == 269 and "x_true" in hdr  # another file: every scan
    rc, out, err = run(capsys, "evaluate", uw_run, path, "--json", tmp_path / "e.json")
    assert rc == 0, err
    assert "coordinate frame" in json.loads((tmp_path / "e.json").read_text())["warning"]
    assert any("coordinate frame" in ln for ln in warnings_of(err))
