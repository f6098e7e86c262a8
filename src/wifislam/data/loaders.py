"""Loading scan files: the public entry points :func:`load` and :func:`load_many`.

``load`` recognises the format of a file from its content (see :mod:`wifislam.data.formats`) and
returns one :class:`~wifislam.data.trace.ScanTrace`. Given a **folder** it returns a *list*: one
trace per file of the folder (sorted by name, hidden files skipped), which is how a floor of
Indoor Location Competition trajectories is read. In a folder, files that are not scan files of
any known format (``.json`` floor plans, READMEs) are skipped when no ``format`` is forced, and
inertial CSVs (``walk.imu.csv``, :mod:`wifislam.data.formats.inertial_csv`) always are: they are
read with the WiFi file of their walk.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Iterable

from ..errors import DataFormatError
from .formats import FORMATS, inertial_csv, read_trace
from .formats._text import read_head
from .trace import ScanTrace

__all__ = ["load", "load_many", "scan_files"]


def load(path, format: str | None = None, **options) -> ScanTrace | list[ScanTrace]:
    """Read the scan file at ``path`` (or every scan file of a folder, as a list).

    Parameters
    ----------
    path : path-like
        A file in any supported format, plain or gzip, or a folder of such files.
    format : str, optional
        Force a format (``"uw-floor"``, ``"slam"``, ``"ilc2"``, ``"ipin"``, ``"csv"``,
        ``"csv-long"``, ``"csv-wide"``) instead of detecting it.
    **options
        Passed to the format's reader, e.g. ``max_age_s=2.0`` for ILC files, ``origin=(lat, lon)``
        for IPIN logfiles or ``missing=-100`` for a wide CSV. ``inertial=False`` (any format)
        skips the inertial streams.

    Raises
    ------
    wifislam.errors.DataFormatError
        For every problem with the file(s), naming file, line and field where known.
    """
    path = Path(path)
    if path.is_dir():
        return _load_folder(path, format, **options)
    return read_trace(path, format=format, **options)


def scan_files(folder, format: str | None = None) -> list[Path]:
    """The files of ``folder`` that :func:`load` reads, in name order: hidden files and inertial
    sidecar CSVs left out, and, unless a ``format`` is forced, files of no scan format too."""
    folder = Path(folder)
    files = sorted(p for p in folder.iterdir() if p.is_file() and not p.name.startswith("."))
    files = [p for p in files if not inertial_csv.sniff(read_head(p, 4096))]
    if format is None:
        files = [p for p in files if _is_scan_file(p)]
    return files


def _load_folder(folder: Path, format: str | None, **options) -> list[ScanTrace]:
    files = scan_files(folder, format)
    if not files:
        raise DataFormatError("no scan file of a supported format in this folder", path=folder)
    traces, repeated = [], []
    for p in files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            traces.append(read_trace(p, format=format, **options))
        for w in caught:
            match = _REPEATED.search(str(w.message))
            if match:
                repeated.append((p.name, int(match.group(1))))
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if repeated:  # one line for the folder, not one per file
        shown = ", ".join(name for name, _ in repeated[:3]) + (" ..." if len(repeated) > 3 else "")
        warnings.warn(f"{folder}: {sum(k for _, k in repeated)} repeated reading(s) of an AP "
                      f"within one scan in {len(repeated)} of {len(files)} files ({shown}); the "
                      "strongest reading of each was kept", stacklevel=3)
    return traces


#: the per-file warning of :mod:`.formats._assemble` about an AP read twice in one scan
_REPEATED = re.compile(r"(\d+) repeated reading\(s\) of an AP within one scan")


def _is_scan_file(path: Path) -> bool:
    head = read_head(path)
    return any(module.sniff(head) for module in FORMATS.values())


def load_many(paths: Iterable, format: str | None = None, **options) -> list[ScanTrace]:
    """Read several files (and folders) into one flat list of traces, in the order given."""
    traces: list[ScanTrace] = []
    for path in paths:
        result = load(path, format=format, **options)
        traces.extend(result if isinstance(result, list) else [result])
    return traces
