"""``wifislam.workflow.fit_many``: manifests, and many fits on a Dask LocalCluster.

One LocalCluster of 2 worker processes and one first run over 3 small simulated floors plus a
broken file are shared by the module (tiny fits: 20 iterations, 10 inducing points).
"""

from __future__ import annotations

import csv
import os

import numpy as np
import pytest

from wifislam.workflow.fit_many import (ERROR_FILE, ManifestError, fit_many, open_client,
                                        read_manifest, run_complete)
from wifislam.workflow.fit_one import FitOptions, fit_run

TINY = "max_iter,inducing,latent_dim"
TINY_VALUES = "20,10,2"
FLOORS = ("floor-a", "floor-b", "floor-c")


def write_floors(folder, n_scans=80):
    """Three simulated floors (different buildings and walks, the same number of scans so that
    the workers compile once), a file with a bad number on line 3, and a manifest of all four."""
    from wifislam.data.export import write_wide_csv
    from wifislam.data.simulator import make_floor, simulate

    folder.mkdir(parents=True, exist_ok=True)
    for k, name in enumerate(FLOORS):
        trace = simulate(make_floor("loop", width=10, height=15, n_aps=12, seed=k), laps=1.2,
                         seed=k)
        write_wide_csv(trace.subset(np.arange(n_scans)), folder / f"{name}.csv")
    (folder / "broken.csv").write_text("time,x,y,ap1\n0.0,1,2,-50\n1.5,abc,2,-60\n")
    rows = [f"name,paths,seed,{TINY}"] + [f"{n},{n}.csv,{k},{TINY_VALUES}"
                                           for k, n in enumerate(FLOORS)]
    rows.insert(2, f"broken,broken.csv,0,{TINY_VALUES}")
    (folder / "manifest.csv").write_text("\n".join(rows) + "\n")
    return folder / "manifest.csv"


@pytest.fixture(scope="module")
def client():
    with open_client(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    return write_floors(tmp_path_factory.mktemp("fit_many") / "data")


@pytest.fixture(scope="module")
def first_run(manifest, client):
    out = manifest.parent.parent / "out"
    seen = []
    results = fit_many(read_manifest(manifest), out, client=client,
                       on_result=lambda k, n, r: seen.append((k, n, r.name, r.status)))
    return out, results, seen


def test_a_broken_floor_is_reported_and_the_others_are_done(first_run, manifest):
    out, results, seen = first_run
    assert [r.name for r in results] == ["floor-a", "broken", "floor-b", "floor-c"]
    by = {r.name: r for r in results}
    assert by["broken"].status == "failed"
    reason = by["broken"].error
    assert "broken.csv" in reason and "line 3" in reason and "'x'" in reason, reason
    assert (out / "broken" / ERROR_FILE).read_text().startswith(reason)
    assert not run_complete(out / "broken")
    for name in FLOORS:
        r = by[name]
        assert r.status == "done", r.error
        assert (r.scans, r.iterations) == (80, 20)
        assert r.map_ate_m is not None and r.map_ate_m > 0  # the simulation has ground truth
        assert run_complete(out / name)
        for f in ("latent.csv", "trajectory.png", "report.html"):
            assert (out / name / f).is_file(), f
        assert not (out / name / ERROR_FILE).exists()
    assert sorted(k for k, *_ in seen) == [1, 2, 3, 4] and {n for _, n, *_ in seen} == {4}

    with open(out / "summary.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["name"] for r in rows] == [r.name for r in results]
    assert {r["name"]: r["status"] for r in rows}["broken"] == "failed"
    assert "line 3" in rows[1]["error"] and rows[0]["scans"] == "80"
    md = (out / "summary.md").read_text()
    assert "3 done, 1 failed" in md and md.count("\n| ") == 5
    index = (out / "index.html").read_text()
    for name in FLOORS:
        assert f'href="{name}/report.html"' in index and f'src="{name}/trajectory.png"' in index
    assert 'href="broken/report.html"' not in index and "line 3" in index


def test_the_same_seed_gives_the_same_model_as_fitting_alone(first_run, manifest, tmp_path):
    out, _, _ = first_run
    name = "floor-b"  # seed 1
    options = FitOptions(paths=(str(manifest.parent / f"{name}.csv"),), out=str(tmp_path / "alone"),
                         seed=1, max_iter=20, inducing=10, latent_dim=2)
    fit_run(options)
    alone = np.genfromtxt(tmp_path / "alone" / "latent.csv", delimiter=",", skip_header=1,
                          usecols=range(2, 9))
    there = np.genfromtxt(out / name / "latent.csv", delimiter=",", skip_header=1,
                          usecols=range(2, 9))
    assert alone.shape == there.shape == (80, 7)
    np.testing.assert_allclose(there, alone, rtol=0, atol=1e-8)
    with np.load(tmp_path / "alone" / "model.npz") as a, np.load(out / name / "model.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            if a[k].dtype.kind == "f":
                np.testing.assert_allclose(b[k], a[k], rtol=0, atol=1e-8, err_msg=k)


def test_a_rerun_skips_the_floors_done_and_retries_the_failed_one(first_run, manifest, client):
    out, _, _ = first_run
    stamps = {n: os.stat(out / n / "model.npz").st_mtime_ns for n in FLOORS}
    results = fit_many(read_manifest(manifest), out, client=client)
    by = {r.name: r for r in results}
    assert {n: by[n].status for n in FLOORS} == dict.fromkeys(FLOORS, "skipped")
    assert by["broken"].status == "failed"  # a failed floor is tried again
    assert {n: os.stat(out / n / "model.npz").st_mtime_ns for n in FLOORS} == stamps
    assert by["floor-a"].iterations == 20 and by["floor-a"].map_ate_m is not None
    assert "3 skipped, 1 failed" in (out / "summary.md").read_text()

    # the broken file mended: the next run fits that floor only
    (manifest.parent / "broken.csv").write_text((manifest.parent / "floor-a.csv").read_text())
    results = fit_many(read_manifest(manifest), out, client=client)
    assert [r.status for r in results] == ["skipped", "done", "skipped", "skipped"]
    assert run_complete(out / "broken") and not (out / "broken" / ERROR_FILE).exists()
    assert {n: os.stat(out / n / "model.npz").st_mtime_ns for n in FLOORS} == stamps


# ----------------------------------------------------------------------------- manifests
def _manifest(tmp_path, text):
    path = tmp_path / "m.csv"
    path.write_text(text)
    return path


def test_manifest_rows_become_fit_options(tmp_path):
    path = _manifest(tmp_path, "# floors of building 1\nName,Paths,max-iter,all_scans,method\n"
                               "f1,a.csv; sub/b.csv,50,yes,\n\nf2,/abs/c,,,bgplvm\n")
    floors = read_manifest(path)
    assert [(f.name, f.line) for f in floors] == [("f1", 3), ("f2", 5)]
    assert floors[0].options.paths == (str(tmp_path / "a.csv"), str(tmp_path / "sub" / "b.csv"))
    assert floors[0].options.max_iter == 50 and floors[0].options.all_scans is True
    assert floors[0].options.method == "dglvm"  # an empty cell: fit's default
    assert floors[1].options.paths == ("/abs/c",) and floors[1].options.method == "bgplvm"
    assert floors[1].options.max_iter is None


@pytest.mark.parametrize("text, line, field, words", [
    ("name,paths,speed\nf1,a.csv,3\n", 1, "speed", "unknown column"),
    ("name,seed\nf1,3\n", 1, None, "no 'paths' column"),
    ("name,paths\nf1,a.csv\n,b.csv\n", 3, "name", "no name"),
    ("name,paths\nf1,a.csv\nf2,b.csv\nF1,c.csv\n", 4, "name", "line 2"),
    ("name,paths\n../up,a.csv\n", 2, "name", "safe folder name"),
    ("name,paths\nSummary.csv,a.csv\n", 2, "name", "a file fit-many writes"),
    ("name,paths,\nf1,a.csv,\n", 1, None, "column 3 has no name"),
    ("name,paths,max_iter\nf1,a.csv,10\nf2,b.csv,ten\n", 3, "max_iter", "whole number"),
    ("name,paths,inducing\nf1,a.csv,0\n", 2, "inducing", "at least 1"),
    ("name,paths,time_budget\nf1,a.csv,nan\n", 2, "time_budget", "more than 0"),
    ("name,paths,method\nf1,a.csv,knn\n", 2, "method", "expected one of"),
    ("name,paths,method,inducing\nf1,a.csv,isomap,20\n", 2, "inducing", "does not apply"),
    ("name,paths,all_scans,split\nf1,a.csv,true,test\n", 2, "split", "give one"),
    ("name,paths\nf1,\n", 2, "paths", "no paths"),
    ("name,paths\nf1,a.csv,extra\n", 2, None, "3 fields"),
    ("name,paths\n", 1, None, "no floors"),
    ("", None, None, "empty"),
])
def test_manifest_errors_name_the_file_line_and_field(tmp_path, text, line, field, words):
    path = _manifest(tmp_path, text)
    with pytest.raises(ManifestError) as info:
        read_manifest(path)
    exc = info.value
    assert (exc.line, exc.field) == (line, field)
    assert str(exc).startswith(str(path)) and words in str(exc), str(exc)
    if line is not None:
        assert f"line {line}" in str(exc)


def test_every_fit_option_is_a_manifest_column_with_a_parser():
    """A flag added to ``wifislam fit`` (a FitOptions field) must get a manifest parser too."""
    from wifislam.workflow.fit_many import SETTING_COLUMNS, _setting_columns

    assert set(SETTING_COLUMNS) <= set(_setting_columns())


# ----------------------------------------------------------------------------- the local cluster
def _listening_ports(pids):
    """The TCP ports on which the processes ``pids`` listen."""
    import psutil

    ports = set()
    for pid in pids:
        for conn in psutil.Process(pid).net_connections(kind="tcp"):
            if conn.status == psutil.CONN_LISTEN:
                ports.add(conn.laddr.port)
    return ports


def _answers_http(port) -> bool:
    """True when a plain HTTP request to 127.0.0.1:``port`` gets an HTTP answer."""
    import socket

    try:
        with socket.create_connection(("127.0.0.1", port), timeout=5) as sock:
            sock.sendall(b"GET / HTTP/1.0\r\nHost: localhost\r\n\r\n")
            sock.settimeout(5)
            return sock.recv(5) == b"HTTP/"
    except OSError:
        return False


def test_the_local_cluster_speaks_tls_and_serves_no_http(client):
    """No dashboard, no HTTP routes: none of the ports the scheduler, nannies and workers listen
    on answers HTTP, and every comm address is tls://."""
    import os

    pids = [os.getpid()] + list(client.run(os.getpid).values())
    ports = _listening_ports(pids)
    assert ports, "the cluster listens somewhere"
    assert not [p for p in ports if _answers_http(p)]
    assert not client.cluster.scheduler.services  # no dashboard service
    assert client.scheduler.address.startswith("tls://")
    workers = client.scheduler_info()["workers"]
    assert workers and all(a.startswith("tls://") for a in workers)


def test_an_outsider_cannot_connect_to_the_local_cluster(client):
    """A client without the cluster's credentials (plain TCP, or TLS with a certificate of its
    own) is refused, so it cannot run code on the workers."""
    from distributed import Client
    from distributed.security import Security

    host_port = client.scheduler.address.split("://", 1)[1]
    for address, security in ((f"tcp://{host_port}", None),
                              (f"tls://{host_port}", Security.temporary())):
        with pytest.raises((OSError, TimeoutError)):
            Client(address, security=security, timeout="3s")


# ----------------------------------------------------------------------------- summary.md
def test_summary_md_escapes_html_and_markdown_from_names_and_data(tmp_path):
    """Text from file names or data (a floor's error names its file) cannot inject HTML or
    Markdown (links, code, emphasis, table cells) into summary.md."""
    from wifislam.workflow.fit_many import FloorResult, write_summary

    evil = ("/data/<img src=x onerror=alert(1)>.csv, line 3: |cell| [click](javascript:x) "
            "`code` *em* __strong__ ~~del~~ a\\b & c")
    write_summary(tmp_path, [FloorResult("floor_a", "failed", error=evil),
                             FloorResult("b", "done", scans=80)])
    md = (tmp_path / "summary.md").read_text()
    row = next(line for line in md.splitlines() if line.startswith("| floor\\_a "))
    for raw in ("<img", "<", ">", "[click](", "`code`", "*em*", "__strong__", "~~del~~"):
        assert raw not in row, raw
    assert "&lt;img src=x onerror=alert(1)&gt;" in row and "&amp; c" in row
    assert "\\|cell\\|" in row and "\\[click\\]" in row and "\\`code\\`" in row
    assert "\\*em\\*" in row and "\\_\\_strong\\_\\_" in row and "a\\\\b" in row
    assert row.count(" | ") == md.splitlines()[2].count(" | ")  # no extra table cells


def test_summary_counts_the_walks_joined_and_not_placed(tmp_path):
    """A floor of phone walks: summary.csv says how many walks its map joined, how many it
    placed by the radio model alone and how many the fit could not place (fit.json's
    walks_joined, walks_placed_alone, walks_not_placed); other floors leave it empty."""
    from wifislam.workflow.fit_many import FloorResult, write_summary
    from wifislam.workflow.records import FitSummary

    phone = FloorResult.from_summary("mall", "done", FitSummary(
        walks=96, walks_joined=14, walks_not_joined=["a", "b", "c"], walks_not_placed=["b"],
        walks_placed_alone=["a", "c"]))
    assert (phone.walks_joined, phone.walks_placed_alone, phone.walks_not_placed) == (14, 2, 1)
    write_summary(tmp_path, [phone, FloorResult.from_summary("uw", "done", FitSummary(walks=1))])
    with open(tmp_path / "summary.csv", newline="") as fh:
        rows = {r["name"]: r for r in csv.DictReader(fh)}
    mall = rows["mall"]
    assert (mall["walks_joined"], mall["walks_placed_alone"], mall["walks_not_placed"]) == (
        "14", "2", "1")
    assert rows["uw"]["walks_joined"] == rows["uw"]["walks_not_placed"] == ""
    assert rows["uw"]["walks_placed_alone"] == ""
    assert "| joined | placed alone | not placed |" in (tmp_path / "summary.md").read_text()


# ----------------------------------------------------------------------------- changed settings
def _copy_floor(out, name, dest):
    import shutil

    shutil.copytree(out / name, dest / name)
    return dest


def _with_row(manifest, name, **changes):
    """A copy of ``manifest`` (same folder) of its row ``name`` only, with ``changes``."""
    with open(manifest, newline="") as fh:
        rows = list(csv.DictReader(fh))
    row = next(r for r in rows if r["name"] == name)
    row.update({k: str(v) for k, v in changes.items()})
    path = manifest.parent / f"only-{name}-{abs(hash(str(changes)))}.csv"
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(row))
        writer.writeheader()
        writer.writerow(row)
    return path


def test_a_rerun_refits_a_floor_whose_settings_changed(first_run, manifest, client, tmp_path):
    from wifislam.workflow.fit_many import floors_to_fit

    out, _, _ = first_run
    dest = _copy_floor(out, "floor-b", tmp_path)
    same = read_manifest(_with_row(manifest, "floor-b"))
    assert floors_to_fit(same, dest) == {}  # the same settings: nothing to fit
    changed = read_manifest(_with_row(manifest, "floor-b", max_iter=21, seed=5))
    reasons = floors_to_fit(changed, dest)
    assert list(reasons) == ["floor-b"]
    assert "max_iter 20 -> 21" in reasons["floor-b"] and "seed 1 -> 5" in reasons["floor-b"]
    assert "latent_dim" not in reasons["floor-b"]  # only what differs
    results = fit_many(changed, dest, client=client)
    assert [(r.status, r.iterations) for r in results] == [("done", 21)]
    assert floors_to_fit(changed, dest) == {}  # now done with these settings
    assert list(floors_to_fit(same, dest)) == ["floor-b"]
    assert floors_to_fit(same, dest, force=True) == floors_to_fit(changed, dest, force=True) \
        == {"floor-b": "--force"}


@pytest.mark.parametrize("change, words", [
    ({"method": "bgplvm"}, "method dglvm -> bgplvm"),
    ({"preset": "other"}, "preset "),
    ({"inducing": ""}, "inducing 10 -> default"),
    ({"paths": "floor-a.csv"}, "paths "),
])
def test_any_setting_or_input_that_differs_is_named(first_run, manifest, tmp_path, change,
                                                     words):
    from wifislam.defaults import DEFAULT_PRESET
    from wifislam.models.registry import PRESETS
    from wifislam.workflow.fit_many import floors_to_fit

    if change.get("preset") == "other":
        change = {"preset": next(p for p in PRESETS if p != DEFAULT_PRESET)}
    out, _, _ = first_run
    dest = _copy_floor(out, "floor-c", tmp_path)
    reasons = floors_to_fit(read_manifest(_with_row(manifest, "floor-c", **change)), dest)
    assert words in reasons["floor-c"], reasons


def test_a_run_replaced_or_without_a_record_is_refitted(first_run, manifest, tmp_path):
    """A complete run that fit-many did not fit (no record of its settings) or that another fit
    replaced since (the record is of another fit.json) is not taken as done."""
    from wifislam.workflow.fit_many import SETTINGS_FILE, floors_to_fit

    out, _, _ = first_run
    dest = _copy_floor(out, "floor-a", tmp_path)
    floors = read_manifest(_with_row(manifest, "floor-a"))
    assert floors_to_fit(floors, dest) == {}
    fit_json = dest / "floor-a" / "fit.json"
    fit_json.write_text(fit_json.read_text().replace("{", "{\n", 1))
    assert "replaced" in floors_to_fit(floors, dest)["floor-a"]
    (dest / "floor-a" / SETTINGS_FILE).unlink()
    assert "no record" in floors_to_fit(floors, dest)["floor-a"]
    assert run_complete(dest / "floor-a")
