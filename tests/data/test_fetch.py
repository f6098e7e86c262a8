"""Downloads from a local HTTP server: caching, checksum, errors that leave nothing behind."""

import functools
import hashlib
import http.server
import shutil
import threading
from pathlib import Path

import pytest

from wifislam.data import load
from wifislam.data.fetch import DATASETS, cache_dir, fetch
from wifislam.errors import FetchError

PAYLOAD = b"1 a 0 0 -50\n2 a 1 0 -51\n3 a 2 0 -52\n"


class _Handler(http.server.SimpleHTTPRequestHandler):
    requests: list = []

    def do_GET(self):  # noqa: N802  (http.server naming)
        type(self).requests.append(self.path)
        super().do_GET()

    def log_message(self, *args):
        pass


@pytest.fixture
def server(tmp_path, monkeypatch):
    """(base URL, served folder, request log) of an HTTP server on 127.0.0.1."""
    monkeypatch.setenv("no_proxy", "*")
    monkeypatch.setenv("NO_PROXY", "*")
    served = tmp_path / "served"
    served.mkdir()
    handler = type("Handler", (_Handler,), {"requests": []})
    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(handler, directory=str(served)))
    thread = threading.Thread(target=httpd.serve_forever, args=(0.02,), daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}", served, handler.requests
    finally:
        httpd.shutdown()
        httpd.server_close()


def spec_for(base, data=PAYLOAD, filename="tiny.txt"):
    return {"url": f"{base}/{filename}", "sha256": hashlib.sha256(data).hexdigest(),
            "filename": filename}


def files_in(folder: Path):
    return sorted(p.name for p in folder.iterdir()) if folder.exists() else []


def test_fetch_downloads_verifies_and_caches(server, tmp_path):
    base, served, requests = server
    (served / "tiny.txt").write_bytes(PAYLOAD)
    cache = tmp_path / "cache"
    path = fetch("tiny", cache=cache, spec=spec_for(base))
    assert path == cache / "tiny.txt" and path.read_bytes() == PAYLOAD
    assert files_in(cache) == ["tiny.txt"]
    assert fetch("tiny", cache=cache, spec=spec_for(base)) == path
    assert len(requests) == 1  # the second call used the cache
    fetch("tiny", cache=cache, spec=spec_for(base), force=True)
    assert len(requests) == 2
    assert load(path).n_scans == 3


def test_corrupted_download_leaves_nothing(server, tmp_path):
    base, served, _ = server
    (served / "tiny.txt").write_bytes(PAYLOAD[:-5] + b"XXXXX")
    cache = tmp_path / "cache"
    with pytest.raises(FetchError, match="checksum mismatch.*expected sha256"):
        fetch("tiny", cache=cache, spec=spec_for(base))
    assert files_in(cache) == []


def test_http_404(server, tmp_path):
    base, _, _ = server
    cache = tmp_path / "cache"
    with pytest.raises(FetchError, match="HTTP 404"):
        fetch("tiny", cache=cache, spec=spec_for(base, filename="missing.txt"))
    assert files_in(cache) == []


def test_connection_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("no_proxy", "*")
    import socket
    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(FetchError, match="cannot download"):
        fetch("tiny", cache=tmp_path / "c", spec=spec_for(f"http://127.0.0.1:{port}"), timeout=5)
    assert files_in(tmp_path / "c") == []


def test_bad_cached_copy_is_replaced(server, tmp_path):
    base, served, requests = server
    (served / "tiny.txt").write_bytes(PAYLOAD)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "tiny.txt").write_bytes(b"stale")
    assert fetch("tiny", cache=cache, spec=spec_for(base)).read_bytes() == PAYLOAD
    assert len(requests) == 1


def test_unknown_data_set():
    with pytest.raises(FetchError, match="unknown data set 'nope'.*uw-floor"):
        fetch("nope")


def test_cache_dir_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("WIFISLAM_CACHE", str(tmp_path / "w"))
    assert cache_dir() == tmp_path / "w"
    monkeypatch.delenv("WIFISLAM_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "wifislam"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "home" / ".cache" / "wifislam"


def test_default_cache_used(server, tmp_path, monkeypatch):
    base, served, _ = server
    (served / "tiny.txt").write_bytes(PAYLOAD)
    monkeypatch.setenv("WIFISLAM_CACHE", str(tmp_path / "env-cache"))
    assert fetch("tiny", spec=spec_for(base)) == tmp_path / "env-cache" / "tiny.txt"


@pytest.mark.realdata
def test_fetch_uw_floor_from_local_mirror(server, tmp_path, shared_data):
    base, served, _ = server
    shutil.copy(shared_data / "uw_robot_wireless" / "uw-floor.txt", served / "uw-floor.txt")
    cache = tmp_path / "cache"
    path = fetch("uw-floor", cache=cache, url=f"{base}/uw-floor.txt")
    assert path.name == DATASETS["uw-floor"]["filename"]
    trace = load(path)
    assert (trace.n_scans, trace.n_aps) == (394, 30)


@pytest.mark.realdata
def test_fetch_uw_floor_corrupted_mirror(server, tmp_path, shared_data):
    base, served, _ = server
    data = (shared_data / "uw_robot_wireless" / "uw-floor.txt").read_bytes()
    (served / "uw-floor.txt").write_bytes(data.replace(b"-62", b"-63", 1))
    cache = tmp_path / "cache"
    with pytest.raises(FetchError, match="checksum mismatch"):
        fetch("uw-floor", cache=cache, url=f"{base}/uw-floor.txt")
    assert files_in(cache) == []


# --------------------------------------------------------------------------- offline install
def test_failed_download_says_how_to_install_offline(tmp_path, monkeypatch):
    monkeypatch.setenv("no_proxy", "*")
    import socket
    with socket.socket() as s:  # a port that nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = spec_for(f"http://127.0.0.1:{port}", filename="uw-floor.txt")
    with pytest.raises(FetchError) as info:
        fetch("uw-floor", cache=tmp_path / "c", spec=spec, timeout=5)
    message = str(info.value)
    assert "--url /path/to/uw-floor.txt" in message
    assert "--url file:///path/to/uw-floor.txt" in message
    assert "sha256" in message and spec["url"] in message


def test_http_error_says_how_to_install_offline(server, tmp_path):
    base, _, _ = server
    with pytest.raises(FetchError, match="HTTP 404.*--url /path/to/missing.txt"):
        fetch("tiny", cache=tmp_path / "cache", spec=spec_for(base, filename="missing.txt"))


@pytest.mark.parametrize("how", ["plain", "relative", "file-url"])
def test_install_from_a_local_file(tmp_path, monkeypatch, how):
    source = tmp_path / "downloads" / "tiny.txt"
    source.parent.mkdir()
    source.write_bytes(PAYLOAD)
    monkeypatch.chdir(tmp_path)
    url = {"plain": str(source), "relative": "downloads/tiny.txt", "file-url": source.as_uri()}[how]
    cache = tmp_path / "cache"
    spec = spec_for("https://example.invalid")  # never contacted
    path = fetch("tiny", cache=cache, url=url, spec=spec)
    assert path == cache / "tiny.txt" and path.read_bytes() == PAYLOAD
    assert files_in(cache) == ["tiny.txt"]
    assert load(path).n_scans == 3


def test_install_from_home_relative_path(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    (tmp_path / "tiny.txt").write_bytes(PAYLOAD)
    path = fetch("tiny", cache=tmp_path / "cache", url="~/tiny.txt",
                 spec=spec_for("https://example.invalid"))
    assert path.read_bytes() == PAYLOAD


@pytest.mark.parametrize("how", ["plain", "file-url"])
def test_local_file_with_wrong_checksum_leaves_nothing(tmp_path, how):
    source = tmp_path / "tiny.txt"
    source.write_bytes(PAYLOAD + b"4 a 3 0 -53\n")
    cache = tmp_path / "cache"
    url = str(source) if how == "plain" else source.as_uri()
    with pytest.raises(FetchError, match="checksum mismatch.*expected sha256"):
        fetch("tiny", cache=cache, url=url, spec=spec_for("https://example.invalid"))
    assert files_in(cache) == []


def test_missing_local_file(tmp_path):
    cache = tmp_path / "cache"
    with pytest.raises(FetchError, match="cannot install 'tiny' from .*nope.txt: no such file"):
        fetch("tiny", cache=cache, url=str(tmp_path / "nope.txt"),
              spec=spec_for("https://example.invalid"))
    with pytest.raises(FetchError, match="is a folder"):
        fetch("tiny", cache=cache, url=str(tmp_path), spec=spec_for("https://example.invalid"))
    assert files_in(cache) == []


@pytest.mark.realdata
def test_install_uw_floor_from_a_plain_path(tmp_path, shared_data):
    source = shared_data / "uw_robot_wireless" / "uw-floor.txt"
    path = fetch("uw-floor", cache=tmp_path / "cache", url=str(source))
    assert load(path).n_scans == 394
