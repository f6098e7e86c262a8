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

    # the row's settings changed: the floor is refitted, replacing its run, saying what differs
    (data / "floors.csv").write_text("name,paths,max_iter,inducing,latent_dim\n"
                                     "good,good.csv,21,10,2\n")
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", out_dir, "--workers", "1")
    assert rc == 0, err
    assert "fitting 1 on a LocalCluster" in out
    assert "good: its settings changed (max_iter 20 -> 21): refitting it, replacing its run" in out
    assert "] good: done in " in out
    assert (out_dir / "good" / "model.npz").stat().st_mtime_ns != stamp


def test_a_bad_manifest_is_one_line_naming_line_and_field(capsys, data):
    (data / "floors.csv").write_text("name,paths,max_iter\ngood,good.csv,many\n")
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", data / "out")
    assert rc == 2
    assert err.strip() == (f"wifislam fit-many: error: {data / 'floors.csv'}, line 2, field "
                           "'max_iter': expected a whole number, got 'many'")
    assert not (data / "out").exists()


# ----------------------------------------------------------------------------- --scheduler
@pytest.mark.parametrize("address, words", [
    ("garbage", "host:port"),
    ("http://10.0.0.5:8786", "tcp:// or tls://"),
    ("tcp://[::1", "bracket"),
    ("tcp://::1:8786", "bracket"),
    ("tcp://[::g]:8786", "IPv6"),
    ("tcp://10.0.0.5:99999", "port"),
    ("tcp://10.0.0.5:0", "port"),
    ("tcp://10.0.0.5:http", "port"),
    ("tcp://10.0.0.5", "host:port"),
    ("tcp://10.0.0.5:8786/path", "host:port"),
    ("tcp://bad_host!:8786", "host"),
])
def test_a_malformed_scheduler_address_is_bad_usage(capsys, data, address, words):
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", data / "out",
                       "--scheduler", address)
    assert rc == 2, err
    line = err.strip()
    assert line.startswith(f"wifislam fit-many: error: --scheduler {address}: "), line
    assert words in line and "internal error" not in line and "\n" not in line
    assert not (data / "out").exists()


@pytest.fixture()
def junk_server():
    """The address of a TCP server on localhost that answers every connection with junk (an
    HTTP reply, as a web server would), and how many connections it took."""
    import socket
    import threading

    sock = socket.create_server(("127.0.0.1", 0))
    sock.settimeout(0.2)
    accepted, stop = [], threading.Event()

    def serve():
        while not stop.is_set():
            try:
                conn, _ = sock.accept()
            except OSError:
                continue
            accepted.append(conn)
            with conn:
                conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    yield f"tcp://127.0.0.1:{sock.getsockname()[1]}", accepted
    stop.set()
    thread.join(5)
    sock.close()


def test_a_scheduler_address_that_is_not_dask_is_a_clear_error_fast(capsys, data, junk_server):
    import time

    address, accepted = junk_server
    start = time.perf_counter()
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", data / "out",
                       "--scheduler", address)
    assert time.perf_counter() - start < 15
    assert rc == 2, err
    line = err.strip()
    assert line.startswith(f"wifislam fit-many: error: --scheduler {address}: "), line
    assert "not a Dask scheduler" in line and "\n" not in line
    assert accepted
    assert not (data / "out" / "good").exists()


@pytest.mark.parametrize("flags, words", [
    (["--tls-cert", "{missing}"], "--tls-cert"),
    (["--tls-key", "{key}"], "--tls-key needs --tls-cert"),
    (["--tls-ca-file", "{key}"], "tls://"),
])
def test_bad_tls_flags_are_bad_usage(capsys, data, flags, words):
    (data / "key.pem").write_text("not a key\n")
    flags = [f.format(missing=data / "missing.pem", key=data / "key.pem") for f in flags]
    address = "tcp://127.0.0.1:8786" if "--tls-ca-file" in flags else "tls://127.0.0.1:8786"
    rc, out, err = run(capsys, "fit-many", data / "floors.csv", "--out", data / "out",
                       "--scheduler", address, *flags)
    assert rc == 2, err
    assert err.startswith("wifislam fit-many: error: ") and words in err, err
    assert not (data / "out").exists()


def test_tls_flags_connect_to_a_tls_scheduler(capsys, data):
    """A TLS cluster (self-signed credentials written to files): without the flags fit-many
    cannot connect (exit 2, saying why); with them it runs (the broken floor fails: exit 3)."""
    from distributed import LocalCluster
    from distributed.security import Security

    security = Security.temporary()
    files = {}
    for flag, pem in (("--tls-ca-file", security.tls_ca_file),
                      ("--tls-cert", security.tls_client_cert),
                      ("--tls-key", security.tls_client_key)):
        files[flag] = data / f"{flag[2:]}.pem"
        files[flag].write_text(pem)
    (data / "broken.csv").write_text("name,paths\nbad,bad.csv\n")
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None,
                      security=security) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://")
        rc, out, err = run(capsys, "fit-many", data / "broken.csv", "--out", data / "out",
                           "--scheduler", address)
        assert rc == 2 and f"--scheduler {address}: " in err and "--tls-" in err, err
        rc, out, err = run(capsys, "fit-many", data / "broken.csv", "--out", data / "out",
                           "--scheduler", address,
                           *[str(a) for kv in files.items() for a in kv])
        assert rc == 3, err
        assert "] bad: failed: " in err and "line 3" in err


def test_help_documents_the_tls_flags(capsys):
    rc, out, err = run(capsys, "fit-many", "--help")
    assert rc == 0
    for text in ("--tls-ca-file", "--tls-cert", "--tls-key", "TLS"):
        assert text in out
