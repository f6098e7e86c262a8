"""Downloading public data sets into a local cache, verified by checksum.

The data of the project cannot be redistributed with it, so :func:`fetch` downloads a file from
its public URL on request. The download goes to a temporary file in the cache folder, its SHA-256
is checked, and only then is it renamed (atomically) to its final name: a failed or corrupted
download leaves nothing behind. A file already in the cache with the right checksum is returned
without downloading; one with a wrong checksum is downloaded again.

The cache folder is ``$WIFISLAM_CACHE`` if set, else ``$XDG_CACHE_HOME/wifislam``, else
``~/.cache/wifislam``.
"""

from __future__ import annotations

import hashlib
import os
import urllib.error
import urllib.request
from pathlib import Path
from typing import Mapping

from ..errors import FetchError
from ..io import atomic_open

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


def cache_dir() -> Path:
    """The folder where downloads are kept (see the module docstring); not created here."""
    env = os.environ.get("WIFISLAM_CACHE")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "wifislam"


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
        Download from this URL instead of the data set's own (e.g. a mirror); the checksum is the
        same.
    force : bool
        Download even if a verified copy is cached.
    timeout : float
        Seconds to wait for the server.
    spec : mapping, optional
        ``{"url", "sha256", "filename"}`` describing a data set not in :data:`DATASETS`.

    Raises
    ------
    wifislam.errors.FetchError
        On an HTTP or network error or a checksum mismatch; nothing is left in the cache then.
    """
    spec = _spec_for(name, spec)
    expected = spec["sha256"].lower()
    source = url or spec["url"]
    folder = Path(cache) if cache is not None else cache_dir()
    target = folder / spec["filename"]
    if not force and target.is_file() and sha256_of(target) == expected:
        return target
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with atomic_open(target, "wb") as out:
            got = _download(source, out, timeout)
            if got != expected:
                raise FetchError(f"checksum mismatch for {name!r} from {source}: expected sha256 "
                                 f"{expected}, got {got}; the download was discarded")
    except urllib.error.HTTPError as exc:
        raise FetchError(f"cannot download {name!r}: HTTP {exc.code} {exc.reason} for {source}") \
            from None
    except urllib.error.URLError as exc:
        raise FetchError(f"cannot download {name!r} from {source}: {exc.reason}") from None
    except (OSError, ValueError) as exc:  # timeouts, resets, disk errors, malformed URLs
        raise FetchError(f"cannot download {name!r} from {source}: {exc}") from None
    return target


def _download(url: str, out, timeout: float) -> str:
    """Copy the body at ``url`` into the open binary file ``out``; return its hex SHA-256."""
    digest = hashlib.sha256()
    with urllib.request.urlopen(url, timeout=timeout) as response:
        for chunk in iter(lambda: response.read(_CHUNK), b""):
            digest.update(chunk)
            out.write(chunk)
    return digest.hexdigest()
