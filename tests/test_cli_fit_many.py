"""``wifislam fit-many`` end to end (in-process through ``cli.main``): a run on its own
LocalCluster of one worker, a rerun through ``--scheduler``. Fits are tiny: 20 iterations, 10
inducing points."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from wifislam.cli import main


def run(capsys, *argv):
    """``main(argv)`` -> (exit code, stdout, stderr)."""
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture()
def data(tmp_path):
    """A simulated floor, a file with a bad number on line 3, and a manifest of both."""
    from wifislam.data.export import write_wide_csv
    from wifislam.data.simulator import make_floor, simulate

    trace = simulate(make_floor("loop", width=10, height=15, n_aps=12, seed=0), laps=1.2, seed=0)
    write_wide_csv(trace.subset(np.arange(80)), tmp_path / "good.csv")
    (tmp_path / "bad.csv").write_text("time,x,y,ap1\n0.0,1,2,-50\n1.5,abc,2,-60\n")
    (tmp_path / "floors.csv").write_text("name,paths,max_iter,inducing,latent_dim\n"
                                         "good,good.csv,20,10,2\nbad,bad.csv,20,10,2\n")
    return tmp_path


def test_help_teaches_by_example(capsys):
    rc, out, err = run(capsys, "fit-many", "--help")
    assert rc == 0, err
    assert "example" in out.lower() and "wifislam fit-many" in out
    for flag in ("--workers", "--scheduler", "--force", "--quiet", "Exit status"):
        assert flag in out


@pytest.fixture()
def scheduler():
    """The address of a running Dask scheduler (a LocalCluster of one worker process)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_a_failed_floor_is_reported_and_a_rerun_skips_the_finished_one(capsys, data, scheduler):
    out_dir = data / "out"
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", out_dir, "--workers", "1")
    assert rc == 3, err  # a floor failed; everything else written
    assert "2 floors in" in out and "LocalCluster of 1 worker" in out
    assert "] good: done in " in out and "map ATE" in out
    assert "] bad: failed: " in err and "line 3" in err and "field 'x'" in err
    assert err.strip().splitlines()[-1] == "wifislam fit-many: 1 of 2 floors failed: bad"
    assert "Traceback" not in err
    for f in ("summary.csv", "summary.md", "index.html", "good/report.html", "bad/error.txt"):
        assert (out_dir / f).is_file(), f

    # a rerun leaves the finished floor alone and tries the failed one again
    stamp = (out_dir / "good" / "model.npz").stat().st_mtime_ns
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", out_dir, "--quiet",
                       "--scheduler", scheduler)
    assert rc == 3 and out == "", err  # --quiet: failures only
    assert "] bad: failed: " in err and "good" not in err.replace("floors failed: bad", "")
    assert (out_dir / "good" / "model.npz").stat().st_mtime_ns == stamp
    with open(out_dir / "summary.csv", newline="") as fh:
        assert {r["name"]: r["status"] for r in csv.DictReader(fh)} == {"good": "skipped",
                                                                        "bad": "failed"}


def test_a_bad_manifest_is_one_line_naming_line_and_field(capsys, data):
    (data / "floors.csv").write_text("name,paths,max_iter\ngood,good.csv,many\n")
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", data / "out")
    assert rc == 2
    assert err.strip() == (f"wifislam fit-many: error: {data / 'floors.csv'}, line 2, field "
                           "'max_iter': expected a whole number, got 'many'")
    assert not (data / "out").exists()
