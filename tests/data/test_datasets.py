"""``wifislam data fetch`` for the phone data sets, offline: a small fake data set served from
``file://`` URLs and local folders (nothing here touches the network)."""

import gzip
import hashlib
import json
import subprocess
import sys
import urllib.error
from pathlib import Path

import pytest

from wifislam.cli import main
from wifislam.data import load
from wifislam.data import datasets as ds_mod
from wifislam.data.datasets import datasets, fetch_dataset
from wifislam.errors import FetchError

ROOT = Path(__file__).resolve().parents[2]


def _ilc_walk(t0: int, ap: str) -> bytes:
    """A tiny ILC 2.0 file: header, waypoints, 3 WiFi scans, and lines the filter drops."""
    lines = ["#\tSiteID:fake\tFloorId:F1", "#\tstartTime:%d" % t0,
             f"{t0}\tTYPE_WAYPOINT\t1.0\t2.0",
             f"{t0 + 5}\tTYPE_ACCELEROMETER\t0.1\t9.8\t0.2\t3",
             f"{t0 + 5}\tTYPE_ACCELEROMETER_UNCALIBRATED\t0.1\t9.8\t0.2\t0.0\t0.0\t0.0\t3",
             f"{t0 + 6}\tTYPE_BEACON\tabc\t1\t2\t-70\t-60\t1.0\tmac\t{t0}"]
    for k in range(3):
        t = t0 + 2000 * k + 100
        lines += [f"{t}\tTYPE_WIFI\tnet\t{ap}:0{j}\t{-50 - 3 * j - k}\t2412\t{t}" for j in range(3)]
    lines.append(f"{t0 + 6000}\tTYPE_WAYPOINT\t5.0\t2.0")
    return ("\r\n".join(lines) + "\r\n").encode()


def _kept(raw: bytes) -> bytes:
    return b"".join(ds_mod.filter_lines(raw.splitlines(keepends=True), "ilc2"))


@pytest.fixture
def fake(tmp_path, monkeypatch):
    """An upstream repository in a folder, and a registry of one data set ``tinyfloor`` in it."""
    upstream = tmp_path / "upstream"
    walks = upstream / "data" / "siteX" / "F1" / "path_data_files"
    walks.mkdir(parents=True)
    raws = {"walk_a": _ilc_walk(1_600_000_000_000, "aa:bb:cc:00:00"),
            "walk_b": _ilc_walk(1_600_000_100_000, "aa:bb:cc:00:01")}
    files = []
    for stem, raw in raws.items():
        (walks / f"{stem}.txt").write_bytes(raw)
        kept = _kept(raw)
        files.append({"path": f"imu_wifi/{stem}.txt.gz",
                      "source": f"data/siteX/F1/path_data_files/{stem}.txt",
                      "sha256": hashlib.sha256(kept).hexdigest(), "size": len(kept),
                      "filter": "ilc2"})
    info = b'{"map_info": {"height": 10.0, "width": 20.0}}\n'
    (upstream / "data" / "siteX" / "F1" / "floor info.json").write_bytes(info)
    files.append({"path": "floor_info.json", "source": "data/siteX/F1/floor info.json",
                  "sha256": hashlib.sha256(info).hexdigest(), "size": len(info), "filter": None})
    registry = tmp_path / "registry.json"
    registry.write_text(json.dumps({"datasets": [{
        "name": "tinyfloor", "title": "a fake floor", "homepage": "https://example.org/tiny",
        "base_url": upstream.as_uri(), "licence": "none", "citation": "nobody",
        "files": files}]}))
    monkeypatch.setattr(ds_mod, "REGISTRY", registry)

    def no_network(url, timeout):  # only file:// URLs in these tests
        assert url.startswith("file:"), url
        return ds_mod.urllib.request.urlopen(url, timeout=timeout)

    monkeypatch.setattr(ds_mod, "_open_url", no_network)
    return {"upstream": upstream, "registry": registry, "raws": raws, "files": files}


def _leftovers(folder: Path):
    return sorted(p.name for p in folder.rglob(".*.part"))


def test_download_filters_checks_and_skips_complete_files(fake, tmp_path):
    dest = tmp_path / "dest"
    seen = []
    report = fetch_dataset("tinyfloor", dest=dest, progress=seen.append)
    folder = dest / "tinyfloor"
    assert report.folder == folder and len(report.installed) == 3 and not report.present
    assert len(seen) == 3 and "file:" in seen[0]
    got = gzip.decompress((folder / "imu_wifi" / "walk_a.txt.gz").read_bytes())
    assert got == _kept(fake["raws"]["walk_a"])
    assert b"TYPE_BEACON" not in got and b"UNCALIBRATED" not in got and b"\r" not in got
    assert b"TYPE_ACCELEROMETER\t" in got
    walks = load(folder / "imu_wifi")  # a folder: one trace per walk
    assert [w.n_scans for w in walks] == [3, 3]
    # a rerun downloads nothing; after a file is lost, only that one
    again = fetch_dataset("tinyfloor", dest=dest)
    assert not again.installed and len(again.present) == 3
    (folder / "imu_wifi" / "walk_b.txt.gz").unlink()
    third = fetch_dataset("tinyfloor", dest=dest)
    assert third.installed == ("imu_wifi/walk_b.txt.gz",) and len(third.present) == 2
    assert _leftovers(dest) == []


def test_a_corrupted_file_is_discarded_and_names_the_file(fake, tmp_path):
    walk = fake["upstream"] / "data" / "siteX" / "F1" / "path_data_files" / "walk_b.txt"
    walk.write_bytes(walk.read_bytes().replace(b"-50", b"-51"))
    dest = tmp_path / "dest"
    with pytest.raises(FetchError, match=r"imu_wifi/walk_b\.txt\.gz from file:.*sha256.*"
                                         r"discarded"):
        fetch_dataset("tinyfloor", dest=dest)
    assert (dest / "tinyfloor" / "imu_wifi" / "walk_a.txt.gz").is_file()  # done before: kept
    assert not (dest / "tinyfloor" / "imu_wifi" / "walk_b.txt.gz").exists()
    assert _leftovers(dest) == []


def test_a_file_of_yours_is_never_overwritten_without_force(fake, tmp_path):
    dest = tmp_path / "dest"
    mine = dest / "tinyfloor" / "floor_info.json"
    mine.parent.mkdir(parents=True)
    mine.write_text("my notes\n")
    with pytest.raises(FetchError, match=r"floor_info\.json exists.*left alone.*--force"):
        fetch_dataset("tinyfloor", dest=dest)
    assert mine.read_text() == "my notes\n"
    fetch_dataset("tinyfloor", dest=dest, force=True)
    assert mine.read_bytes().startswith(b'{"map_info"')


def test_from_a_mirror_or_an_upstream_clone(fake, tmp_path):
    # the upstream layout (a clone of the repository): filtered like a download
    first = fetch_dataset("tinyfloor", dest=tmp_path / "a", source=fake["upstream"])
    assert len(first.installed) == 3
    # the fetch layout (as ../shared/data): copied as it is
    second = fetch_dataset("tinyfloor", dest=tmp_path / "b", source=tmp_path / "a")
    assert len(second.installed) == 3
    for f in fake["files"]:
        assert (tmp_path / "a" / "tinyfloor" / f["path"]).read_bytes() == \
            (tmp_path / "b" / "tinyfloor" / f["path"]).read_bytes()
    # a copy that lacks files: an error before anything is copied
    (tmp_path / "a" / "tinyfloor" / "imu_wifi" / "walk_a.txt.gz").unlink()
    with pytest.raises(FetchError, match=r"1 of 3 files missing, e\.g\. .*walk_a\.txt\.gz"):
        fetch_dataset("tinyfloor", dest=tmp_path / "c", source=tmp_path / "a")
    assert not (tmp_path / "c").exists()
    with pytest.raises(FetchError, match="no such folder"):
        fetch_dataset("tinyfloor", dest=tmp_path / "c", source=tmp_path / "nowhere")


def test_offline_is_a_clear_error_not_a_traceback(fake, tmp_path, monkeypatch, capsys):
    def offline(url, timeout):
        raise urllib.error.URLError(OSError(-3, "Temporary failure in name resolution"))

    monkeypatch.setattr(ds_mod, "_open_url", offline)
    dest = tmp_path / "dest"
    rc = main(["data", "fetch", "tinyfloor", "--dest", str(dest), "--url",
               "https://mirror.example.org/repo"])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    last = err.strip().splitlines()[-1]
    assert last.startswith("wifislam data fetch: error: cannot download 'tinyfloor' from "
                           "https://mirror.example.org/repo/data/siteX/F1/path_data_files/"
                           "walk_a.txt")
    assert "name resolution" in last and "--from DIR" in last
    assert not dest.exists()  # no empty folders left behind either


def test_cli_list_fetch_and_unknown_names(fake, tmp_path, capsys):
    assert main(["data", "fetch", "--list"]) == 0
    out = capsys.readouterr().out
    assert "uw-floor" in out and "tinyfloor" in out and "2 walks + 1 files" in out
    assert "licence: none" in out and "cite: nobody" in out
    assert main(["data", "fetch", "tinyfloor", "--dest", str(tmp_path), "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out.strip() == (f"tinyfloor: 3 files in {tmp_path / 'tinyfloor'} "
                                    "(3 installed, 0 already there)")
    assert captured.err == ""
    assert main(["data", "fetch", "nosuch"]) == 2
    assert "unknown data set 'nosuch'" in capsys.readouterr().err
    assert main(["data", "fetch"]) == 2
    assert "--list" in capsys.readouterr().err


def test_uw_floor_from_a_local_copy(tmp_path, capsys):
    payload = b"1 a 0 0 -50\n"
    (tmp_path / "mirror" / "uw_robot_wireless").mkdir(parents=True)
    (tmp_path / "mirror" / "uw_robot_wireless" / "uw-floor.txt").write_bytes(payload)
    rc = main(["data", "fetch", "uw-floor", "--from", str(tmp_path / "mirror"),
               "--dest", str(tmp_path / "dest")])
    err = capsys.readouterr().err
    assert rc == 2 and "checksum mismatch" in err  # the real checksum applies
    assert not (tmp_path / "dest" / "uw-floor.txt").exists()
    rc = main(["data", "fetch", "uw-floor", "--from", str(tmp_path / "nowhere")])
    assert rc == 2 and "no uw-floor.txt in" in capsys.readouterr().err


# ---------------------------------------------------------------- the real registry and data
def test_the_registry_lists_the_phone_sets():
    known = datasets(ds_mod.Path(ds_mod.__file__).with_name("datasets.json"))
    assert set(known) == {"ilc2_site2_F4", "ilc2_site2_F5", "ilc1_site1_F1", "ilc1_site1_F2",
                          "ipin2023_track3"}
    f4 = known["ilc2_site2_F4"]
    assert sum(f.filter == "ilc2" for f in f4.files) == 26
    assert f4.base_url.startswith("https://raw.githubusercontent.com/location-competition/")
    assert all(len(f.sha256) == 64 and f.size > 0 for d in known.values() for f in d.files)


@pytest.mark.realdata
def test_registry_is_current_and_installs_from_the_shared_copy(shared_data, tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "docs" / "make_dataset_registry.py"),
                        "--check", "--data", str(shared_data)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    registry = ds_mod.Path(ds_mod.__file__).with_name("datasets.json")
    report = fetch_dataset("ipin2023_track3", dest=tmp_path, source=shared_data,
                           registry=registry)
    assert len(report.installed) == 29
