"""The public phone data sets (ILC 2.0 floors, IPIN 2023 Track 3): a registry and a fetcher.

``wifislam data fetch NAME [--dest DIR]`` puts data set ``NAME`` into ``DIR/NAME/`` (default
the cache folder, :func:`wifislam.paths.cache_dir`) in the layout the README and the tests use:

==================  ==============================================================
``ilc2_site2_F4``   ``imu_wifi/<walk>.txt.gz`` (26 walks), ``floor_info.json``, ``geojson_map.json``
``ilc2_site2_F5``   the same layout, 43 walks
``ilc1_site1_F1``   the same layout, site 1 floor F1 (106 walks; the name is the project's)
``ilc1_site1_F2``   the same layout, site 1 floor F2 (102 walks)
``ipin2023_track3`` ``logfiles/IPIN2023_T3_TrainingTrialRR_repetitionKK.txt.gz`` (28 walks),
                    ``floormap_references.csv``
==================  ==============================================================

Each walk file holds the lines of the upstream file that wifislam reads, unchanged and in order
(ILC: the ``#`` header, ``TYPE_WAYPOINT``, ``TYPE_WIFI``, ``TYPE_ACCELEROMETER``,
``TYPE_GYROSCOPE``, ``TYPE_ROTATION_VECTOR``, ``TYPE_MAGNETIC_FIELD``; IPIN: the ``%`` header,
``WIFI``, ``POSI``, ``ACCE``, ``GYRO``, ``AHRS``), gzip-compressed: the other sensors would
triple the size and are not used.

**Checks.** The upstream repositories publish no checksums. The registry
(``datasets.json``, written by ``docs/make_dataset_registry.py`` from a reference copy) records
for every file its size and a SHA-256: of the file itself for files kept byte for byte (the
floor's JSON files, the IPIN reference points), and of the kept lines (the file's content,
uncompressed) for the walks. A file that fails the check is discarded, never installed.

**Sources.** By default each file is downloaded from its upstream URL (``urllib``). ``source``
(``--from DIR``) installs from a local copy instead, with the same checks: either a mirror in
this layout (``DIR/NAME/imu_wifi/...``, e.g. the project's ``../shared/data``), or a clone of
the upstream repository (``DIR/data/site2/F4/path_data_files/...``), whose files are filtered
as a download is. ``base_url`` (``--url``) downloads from a mirror of the upstream repository.

**Nothing half-written, nothing of yours lost.** Each file is written to a temporary file in
its destination folder and renamed into place once checked, so an interrupted fetch leaves
only complete files; run it again and it skips the files already there and complete (it
resumes at the first missing one). A file already there that does *not* match is left alone
with an error naming it (``force=True``, ``--force``, replaces it).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import gzip
import hashlib
import json
import os
import shutil
import tempfile
import urllib.parse
import urllib.request
from pathlib import Path
from typing import Callable, Iterator

from ..errors import FetchError
from ..paths import cache_dir
from .fetch import download_errors

__all__ = ["DataFile", "Dataset", "FetchReport", "REGISTRY", "datasets", "fetch_dataset",
           "filter_lines", "content_sha256"]

#: the registry file, beside this module
REGISTRY = Path(__file__).with_name("datasets.json")

_CHUNK = 1 << 16

#: filter name -> (comment prefix, separator, index of the type field, line types kept)
FILTERS: dict[str, tuple[bytes, bytes, int, frozenset[bytes]]] = {
    "ilc2": (b"#", b"\t", 1, frozenset({
        b"TYPE_WAYPOINT", b"TYPE_WIFI", b"TYPE_ACCELEROMETER", b"TYPE_GYROSCOPE",
        b"TYPE_ROTATION_VECTOR", b"TYPE_MAGNETIC_FIELD"})),
    "ipin": (b"%", b";", 0, frozenset({b"WIFI", b"POSI", b"ACCE", b"GYRO", b"AHRS"})),
}


@dataclasses.dataclass(frozen=True)
class DataFile:
    """One file of a data set: ``path`` in the data set's folder, ``source`` in the upstream
    repository, ``filter`` (a key of :data:`FILTERS`, or None for a byte copy), the expected
    ``size`` and ``sha256`` (of the bytes for a copy, of the kept lines for a filtered file)."""

    path: str
    source: str
    sha256: str
    size: int
    filter: str | None = None

    @property
    def compressed(self) -> bool:
        return self.path.endswith(".gz")


@dataclasses.dataclass(frozen=True)
class Dataset:
    name: str
    title: str
    homepage: str
    base_url: str
    licence: str
    citation: str
    files: tuple[DataFile, ...]

    @property
    def size(self) -> int:
        """Bytes of content in all (uncompressed)."""
        return sum(f.size for f in self.files)


@dataclasses.dataclass(frozen=True)
class FetchReport:
    """What :func:`fetch_dataset` did: the data set's ``folder``, the files it installed and the
    files that were already there and complete."""

    folder: Path
    installed: tuple[str, ...]
    present: tuple[str, ...]

    def summary(self, name: str) -> str:
        n = len(self.installed) + len(self.present)
        return (f"{name}: {n} files in {self.folder} ({len(self.installed)} installed, "
                f"{len(self.present)} already there)")


@functools.cache
def _load_registry(path: str) -> dict[str, Dataset]:
    with open(path, encoding="utf-8") as fh:
        raw = json.load(fh)
    out = {}
    for entry in raw["datasets"]:
        files = tuple(DataFile(**f) for f in entry.pop("files"))
        out[entry["name"]] = Dataset(files=files, **entry)
    return out


def datasets(registry=None) -> dict[str, Dataset]:
    """The known phone data sets, by name (from :data:`REGISTRY`, or the JSON file given)."""
    return _load_registry(str(registry or REGISTRY))


# ------------------------------------------------------------------------------ contents
def filter_lines(lines, kind: str | None) -> Iterator[bytes]:
    """The lines of ``lines`` (bytes, with their endings) that data set filter ``kind`` keeps,
    with ``\\r\\n`` as ``\\n``; all lines when ``kind`` is None."""
    if kind is None:
        yield from lines
        return
    comment, sep, index, keep = FILTERS[kind]
    for line in lines:
        if line.endswith(b"\r\n"):
            line = line[:-2] + b"\n"
        if line.startswith(comment):
            yield line
            continue
        fields = line.split(sep, index + 1)
        if len(fields) > index and fields[index].strip() in keep:
            yield line


def content_sha256(path: Path, compressed: bool) -> tuple[str, int]:
    """(hex SHA-256, bytes) of a file's content (uncompressed when ``compressed``)."""
    digest = hashlib.sha256()
    size = 0
    with (gzip.open if compressed else open)(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(_CHUNK), b""):
            digest.update(chunk)
            size += len(chunk)
    return digest.hexdigest(), size


@contextlib.contextmanager
def _staged(target: Path) -> Iterator[Path]:
    """A temporary file beside ``target``, renamed to it when the block succeeds, else removed."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".part", dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _write_filtered(stream, tmp: Path, item: DataFile) -> None:
    """Write the lines of ``stream`` that ``item``'s filter keeps into ``tmp`` (gzip when the
    file is ``.gz``; no time stamp or name in the gzip header, so the bytes are reproducible)."""
    with open(tmp, "wb") as raw:
        out = gzip.GzipFile(filename="", fileobj=raw, mode="wb", mtime=0) if item.compressed \
            else raw
        try:
            if item.filter is None:
                shutil.copyfileobj(stream, out, _CHUNK)
            else:
                for line in filter_lines(iter(stream.readline, b""), item.filter):
                    out.write(line)
        finally:
            if out is not raw:
                out.close()


def _check(tmp: Path, item: DataFile, name: str, origin: str) -> None:
    got, size = content_sha256(tmp, item.compressed)
    if got != item.sha256:
        what = "the kept lines'" if item.filter else "its"
        raise FetchError(f"{name}: {item.path} from {origin} does not match the registry: "
                         f"{what} sha256 is {got} ({size} bytes), expected {item.sha256} "
                         f"({item.size} bytes); the file was discarded")


# ------------------------------------------------------------------------------ fetching
def _url(base: str, source: str) -> str:
    return base.rstrip("/") + "/" + urllib.parse.quote(source)


def _open_url(url: str, timeout: float):
    return urllib.request.urlopen(url, timeout=timeout)


def _local_file(source: Path, ds: Dataset, item: DataFile) -> tuple[Path, bool] | None:
    """(path, filter it?) of ``item`` in the local copy ``source``: a mirror in this layout
    (``source/NAME/path`` or ``source/path``), or the upstream layout (``source/<upstream path>``);
    None when it has none."""
    for mirror in (source / ds.name / item.path, source / item.path):
        if mirror.is_file():
            return mirror, False
    upstream = source / item.source
    if upstream.is_file():
        return upstream, True
    return None


def fetch_dataset(name: str, dest=None, source=None, base_url: str | None = None,
                  force: bool = False, timeout: float = 60,
                  progress: Callable[[str], None] | None = None,
                  registry=None) -> FetchReport:
    """Install data set ``name`` into ``dest/name/`` (default the cache folder); see the module
    docstring.

    Parameters
    ----------
    name : str
        A key of :func:`datasets`.
    dest : path-like, optional
        The folder that gets ``name/`` (default :func:`wifislam.paths.cache_dir`).
    source : path-like, optional
        A local copy to install from (a mirror in this layout, or an upstream clone); no network.
    base_url : str, optional
        Download from this mirror of the upstream repository instead of the registry's URL
        (``file://`` URLs work too).
    force : bool
        Replace files already there, even complete ones.
    progress : callable, optional
        Called with a line of text per file installed.

    Raises
    ------
    wifislam.errors.FetchError
        An unknown name, a local copy that lacks files, a download that fails (the message
        names the URL and says how to install without internet), or a file that fails its
        check. Files installed before the error stay (complete and checked).
    """
    known = datasets(registry)
    if name not in known:
        raise FetchError(f"unknown data set {name!r} (known: {', '.join(sorted(known))}, "
                         "uw-floor; wifislam data fetch --list)")
    ds = known[name]
    folder = (Path(dest).expanduser() if dest is not None else cache_dir()) / name
    local = None
    if source is not None:
        local = Path(source).expanduser()
        if not local.is_dir():
            raise FetchError(f"cannot install {name!r} from {local}: "
                             f"{'not a folder' if local.exists() else 'no such folder'}")
        found = {f.path: _local_file(local, ds, f) for f in ds.files}
        missing = [p for p, hit in found.items() if hit is None]
        if missing:
            first = ds.files[[f.path for f in ds.files].index(missing[0])]
            raise FetchError(
                f"cannot install {name!r} from {local}: {len(missing)} of {len(ds.files)} files "
                f"missing, e.g. {local / name / first.path} (a mirror in the fetch layout) or "
                f"{local / first.source} (the upstream layout)")
    folders = {folder.parent, folder, *((folder / f.path).parent for f in ds.files)}
    created = sorted((d for d in folders if not d.exists()), key=lambda d: -len(d.parts))
    installed: list[str] = []
    present: list[str] = []
    try:
        _install(ds, folder, local, found if local is not None else {}, base_url, force,
                 timeout, progress, installed, present)
    except BaseException:
        for d in created:  # the folders this call made, if it left them empty
            with contextlib.suppress(OSError):
                d.rmdir()
        raise
    return FetchReport(folder, tuple(installed), tuple(present))


def _install(ds: Dataset, folder: Path, local, found, base_url, force, timeout, progress,
             installed: list, present: list) -> None:
    name = ds.name
    for n, item in enumerate(ds.files, 1):
        target = folder / item.path
        if target.exists() and not force:
            if target.is_file() and content_sha256(target, item.compressed)[0] == item.sha256:
                present.append(item.path)
                continue
            raise FetchError(f"{target} exists and is not {name}'s {item.path} (it fails the "
                             "registry's sha256): it was left alone; move it away, or --force "
                             "to replace it")
        if local is not None:
            path, filtered = found[item.path]
            origin = str(path)
            with _staged(target) as tmp:
                if filtered:
                    with open(path, "rb") as fh:
                        _write_filtered(fh, tmp, item)
                else:
                    shutil.copyfile(path, tmp)
                _check(tmp, item, name, origin)
        else:
            origin = _url(base_url or ds.base_url, item.source)
            with download_errors(name, origin, _offline_hint(ds)):
                with _staged(target) as tmp:
                    with _open_url(origin, timeout) as response:
                        _write_filtered(response, tmp, item)
                    _check(tmp, item, name, origin)
        installed.append(item.path)
        if progress is not None:
            progress(f"[{n}/{len(ds.files)}] {item.path} <- {origin}")


def _offline_hint(ds: Dataset) -> str:
    return (f". Files installed so far are kept; run the command again to resume. Without "
            f"internet, get {ds.homepage} on another machine (git clone, or a copy of a "
            f"folder that has {ds.name}/) and install from it: wifislam data fetch {ds.name} "
            "--from DIR")
