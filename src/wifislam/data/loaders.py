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

import os
import re
import warnings
from collections import Counter
from pathlib import Path
from typing import Iterable

from ..errors import DataFormatError, ShortWalkError
from .formats import FORMATS, inertial_csv, read_trace
from .formats._text import read_head
from .trace import ScanTrace

__all__ = ["load", "load_many", "scan_files"]


def load(path, format: str | None = None, *, skipped: list | None = None,
         **options) -> ScanTrace | list[ScanTrace]:
    """Read the scan file at ``path`` (or every scan file of a folder, as a list).

    Parameters
    ----------
    path : path-like
        A file in any supported format, plain or gzip, or a folder of such files.
    format : str, optional
        Force a format (``"uw-floor"``, ``"slam"``, ``"ilc2"``, ``"ipin"``, ``"csv"``,
        ``"csv-long"``, ``"csv-wide"``) instead of detecting it.
    skipped : list, optional
        A folder's walks with too few WiFi scans to be a trace are skipped (with one warning
        for the folder); given a list, they are appended to it
        (:class:`~wifislam.errors.ShortWalkError`, with their inertial streams).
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
        return _load_folder(path, format, skipped, **options)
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


def _load_folder(folder: Path, format: str | None, skipped: list | None = None,
                 **options) -> list[ScanTrace]:
    """Every walk of ``folder``; walks too short to be a trace are skipped (appended to
    ``skipped`` when given), and each kind of warning is said once for the folder."""
    files = scan_files(folder, format)
    if not files:
        raise DataFormatError("no scan file of a supported format in this folder", path=folder)
    traces, short, caught_all = [], [], []
    for p in files:
        _read_walk(p, format, options, traces, short, caught_all)
    _folder_warnings(folder, len(files), caught_all)
    if skipped is not None:  # load_many says them, once for all its inputs
        skipped.extend(short)
    else:
        _say_skipped(folder, short, len(files), fail=not traces)
    return traces


def _say_skipped(where: Path, short: list, n_walks: int, fail: bool) -> None:
    """One warning for the walks skipped as too short (or, ``fail``, an error: none is left)."""
    if not short:
        return
    kinds = Counter(exc.kind for exc in short)
    shown = ", ".join(f"{kind} ({k})" for kind, k in kinds.most_common())
    names = ", ".join(Path(exc.path).name for exc in short[:3]) + (" ..." if len(short) > 3 else "")
    if fail:
        raise DataFormatError(f"no walk has enough WiFi scans for a map: {shown} ({names})",
                              path=where)
    warnings.warn(f"{where}: skipped {len(short)} of {n_walks} walks: {shown} ({names})",
                  stacklevel=4)


def _read_walk(path: Path, format, options, traces: list, short: list, caught_all: list) -> None:
    """Read one walk's file into ``traces`` (or, too short, into ``short``), its warnings held
    back into ``caught_all`` as ``(path, warning)`` to be said once per kind."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            traces.append(read_trace(path, format=format, **options))
        except ShortWalkError as exc:
            short.append(exc)
    caught_all += [(path, w) for w in caught]


def _folder_warnings(folder: Path, n_files: int, caught) -> None:
    """Re-issue the files' warnings: one line per kind for the folder (a kind said by several
    files), the others as they were."""
    repeated, kinds = [], {}
    for path, w in caught:
        text = str(w.message)
        match = _REPEATED.search(text)
        if match:
            repeated.append((path.name, int(match.group(1))))
            continue
        kinds.setdefault(_kind_of(text, path), []).append((path, w))
    if repeated:  # one line for the folder, not one per file
        shown = ", ".join(name for name, _ in repeated[:3]) + (" ..." if len(repeated) > 3 else "")
        warnings.warn(f"{folder}: {sum(k for _, k in repeated)} repeated reading(s) of an AP "
                      f"within one scan in {len(repeated)} of {n_files} files ({shown}); the "
                      "strongest reading of each was kept", stacklevel=4)
    for group in kinds.values():
        path, w = group[0]
        if len(group) == 1:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
            continue
        others = ", ".join(p.name for p, _ in group[1:4]) + (" ..." if len(group) > 4 else "")
        text = str(w.message)
        text = text[len(f"{path}: "):] if text.startswith(f"{path}: ") else text
        warnings.warn(f"{folder}: {len(group)} of {n_files} files: {path.name}: {text} (and "
                      f"the same in {others})", w.category, stacklevel=4)


def _kind_of(text: str, path: Path) -> str:
    """A warning's text with its file and its numbers left out: the same for one kind of
    problem in every file."""
    text = text.replace(str(path), "").replace(path.name, "")
    return re.sub(r"\d+(\.\d+)?", "#", text)


#: the per-file warning of :mod:`.formats._assemble` about an AP read twice in one scan
_REPEATED = re.compile(r"(\d+) repeated reading\(s\) of an AP within one scan")


def _is_scan_file(path: Path) -> bool:
    head = read_head(path)
    return any(module.sniff(head) for module in FORMATS.values())


def load_many(paths: Iterable, format: str | None = None, *, skipped: list | None = None,
              **options) -> list[ScanTrace]:
    """Read several files (and folders) into one flat list of traces, in the order given.

    Several paths, or a folder, are the walks of a floor: a walk with too few WiFi scans is
    skipped and said once (one warning for all of them), and each kind of warning the files
    give is said once too. With ``skipped`` (a list) the skipped walks are appended to it as
    :class:`~wifislam.errors.ShortWalkError` (with their inertial streams), a single given file
    included: dead reckoning needs no scan. A single file that is too short otherwise raises.
    """
    paths = [Path(p) for p in paths]
    if len(paths) == 1 and not paths[0].is_dir():
        try:
            return [read_trace(paths[0], format=format, **options)]
        except ShortWalkError as exc:
            if skipped is None:
                raise
            skipped.append(exc)
            return []
    traces: list[ScanTrace] = []
    short: list = []
    caught_all = []
    for path in paths:
        if path.is_dir():  # a folder says its own warnings, once for the folder
            traces.extend(_load_folder(path, format, short, **options))
            continue
        _read_walk(path, format, options, traces, short, caught_all)
    where = _common_folder(paths)
    _folder_warnings(where, len(traces) + len(short), caught_all)
    if skipped is None:
        _say_skipped(where, short, len(traces) + len(short), fail=not traces)
    else:  # the caller uses them, and says so
        skipped.extend(short)
    return traces


def _common_folder(paths) -> Path:
    try:
        return Path(os.path.commonpath([str(p.resolve()) if p.is_dir() else
                                        str(p.resolve().parent) for p in paths]))
    except ValueError:  # different drives
        return Path(".")
