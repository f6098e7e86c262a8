"""Downloading public data sets into a local cache, verified by checksum.

The data of the project cannot be redistributed with it, so :func:`fetch` downloads a file from
its public URL on request. The download goes to a temporary file in the cache folder, its SHA-256
is checked, and only then is it renamed (atomically) to its final name: a failed or corrupted
download leaves nothing behind. A file already in the cache with the right checksum is returned
without downloading; one with a wrong checksum is downloaded again.

The cache folder is ``$WIFISLAM_CACHE`` if set, else ``$XDG_CACHE_HOME/wifislam``, else
``~/.cache/wifislam``.

**Without internet**, download the file on another machine and install it from disk: ``url`` may
be a ``file:///path/to/uw-floor.txt`` URL or a plain path (``/path/to/uw-floor.txt``,
``~/Downloads/uw-floor.txt``, ``uw-floor.txt``); the file is copied into the cache with the same
checksum check (``wifislam data fetch uw-floor --url /path/to/uw-floor.txt``). The error of a
failed download says so.
"""

from __future__ import annotations

import contextlib
import hashlib
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Mapping

from ..errors import FetchError
from ..io import atomic_open
from ..paths import cache_dir

__all__ = ["DATASETS", "cache_dir", "fetch", "sha256_of"]

#: Known data sets: name -> {"url", "sha256", "filename"}.
DATASETS: dict[str, dict[str, str]] = {
    "uw-floor": {
        "url": "https://github.com/lawrennd/datasets_mirror/raw/main/robot_wireless/uw-floor.txt",
        "sha256": "8daa925f365d9101c75ee89ccf51519159e6d105b19827bb60a30f1042a41ad6",
        "filename": "uw-floor.txt",
    },
}

_CHUNK = 1 << 16


def sha256_of(path) -> str:
    """The hex SHA-256 digest of a file."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(chunk)
    return digest.hexdigest()


def _spec_for(name: str, spec: Mapping[str, str] | None) -> Mapping[str, str]:
    if spec is None:
        if name not in DATASETS:
            raise FetchError(f"unknown data set {name!r} (known: {', '.join(sorted(DATASETS))})")
        spec = DATASETS[name]
    missing = [k for k in ("url", "sha256", "filename") if not spec.get(k)]
    if missing:
        raise FetchError(f"data set {name!r}: the spec lacks {', '.join(missing)}")
    return spec


def fetch(name: str, cache=None, url: str | None = None, force: bool = False,
          timeout: float = 60, spec: Mapping[str, str] | None = None) -> Path:
    """Download data set ``name`` into the cache (if needed) and return the path of the file.

    Parameters
    ----------
    name : str
        A key of :data:`DATASETS` (or any name when ``spec`` is given).
    cache : path-like, optional
        Cache folder (default :func:`cache_dir`).
    url : str, optional
        Download from this URL instead of the data set's own (e.g. a mirror), or copy a local
        file: a ``file://`` URL or a plain path. The checksum is the same.
    force : bool
        Download even if a verified copy is cached.
    timeout : float
        Seconds to wait for the server.
    spec : mapping, optional
        ``{"url", "sha256", "filename"}`` describing a data set not in :data:`DATASETS`.

    Raises
    ------
    wifislam.errors.FetchError
        On an HTTP or network error, a missing local file or a checksum mismatch; nothing is left
        in the cache then. The message of a failed download says how to install the file from
        disk.
    """
    spec = _spec_for(name, spec)
    expected = spec["sha256"].lower()
    source = url or spec["url"]
    local = _local_path(source)
    folder = Path(cache) if cache is not None else cache_dir()
    target = folder / spec["filename"]
    if not force and target.is_file() and sha256_of(target) == expected:
        return target
    if local is not None and not local.is_file():
        what = "is a folder, not a file" if local.is_dir() else "no such file"
        raise FetchError(f"cannot install {name!r} from {local}: {what}")
    with download_errors(name, source, _offline_hint(name, spec)):
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_open(target, "wb") as out:
            got = _copy_local(local, out) if local is not None else _download(source, out, timeout)
            if got != expected:
                raise FetchError(f"checksum mismatch for {name!r} from {source}: expected sha256 "
                                 f"{expected}, got {got}; the download was discarded")
    return target


@contextlib.contextmanager
def download_errors(name: str, source: str, hint: str = ""):
    """Turn what downloading ``source`` may raise (HTTP errors, no network, timeouts, resets, disk
    errors, malformed URLs) into one :class:`~wifislam.errors.FetchError` naming the data set
    ``name`` and the URL, followed by ``hint``."""
    try:
        yield
    except urllib.error.HTTPError as exc:
        raise FetchError(f"cannot download {name!r}: HTTP {exc.code} {exc.reason} for {source}"
                         f"{hint}") from None
    except urllib.error.URLError as exc:
        raise FetchError(f"cannot download {name!r} from {source}: {exc.reason}{hint}") from None
    except (OSError, ValueError, EOFError) as exc:
        raise FetchError(f"cannot download {name!r} from {source}: {exc}{hint}") from None


def _local_path(source: str) -> Path | None:
    """The local file that ``source`` names when it is a plain path (not a URL), else None.

    A one-letter "scheme" is a Windows drive (``C:\\data\\uw-floor.txt``), so a path too.
    ``file://`` URLs are left to :mod:`urllib`, which reads them like any other URL.
    """
    scheme = urllib.parse.urlsplit(source).scheme
    if scheme and len(scheme) > 1:
        return None
    return Path(source).expanduser()


def _offline_hint(name: str, spec: Mapping[str, str]) -> str:
    """How to install the file without internet, appended to download errors."""
    filename = spec["filename"]
    return (f". Without internet, download {spec['url']} on another machine and install it from "
            f"disk: wifislam data fetch {name} --url /path/to/{filename} (or --url "
            f"file:///path/to/{filename}); the sha256 check still applies")


def _copy_local(path: Path, out) -> str:
    """Copy the local file ``path`` into the open binary file ``out``; return its hex SHA-256."""
    with open(path, "rb") as fh:
        return _copy(fh, out)


def _download(url: str, out, timeout: float) -> str:
    """Copy the body at ``url`` into the open binary file ``out``; return its hex SHA-256."""
    with urllib.request.urlopen(url, timeout=timeout) as response:
        return _copy(response, out)


def _copy(stream, out) -> str:
    """Copy the binary ``stream`` into ``out`` in chunks; return the hex SHA-256 of the bytes."""
    digest = hashlib.sha256()
    for chunk in iter(lambda: stream.read(_CHUNK), b""):
        digest.update(chunk)
        out.write(chunk)
    return digest.hexdigest()
