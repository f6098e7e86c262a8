"""A run folder as a unit: what wifislam owns in it, one writer at a time, and a commit that a
fault at any instant leaves as the complete old run or the complete new one.

``wifislam fit --out DIR`` writes a whole run (model, latent.csv, fit.json, figures). Later
commands add to it (``evaluate`` -> ``evaluation.json`` and ``localization.png``, ``map`` ->
``maps/``, ``localize`` -> ``localized-*.csv``, ``report`` -> ``report.html``). The contract:

* **Ownership.** ``DIR/.wifislam-run.json`` (the *manifest*) lists every entry of ``DIR`` that a
  wifislam command wrote (:func:`record_written`). Only those are ever replaced or removed; any
  other file is the user's and stays, and a wifislam command refuses to overwrite it
  (:func:`check_may_write`). A run folder written before manifests existed (``model.json`` and no
  manifest, or only a checkpoint) owns the names wifislam writes (:data:`RUN_FILES`, :data:`RUN_PATTERNS`,
  :data:`RUN_FOLDERS`).
* **One writer.** A fit holds ``DIR/.wifislam.lock`` (an advisory ``flock``, released by the
  kernel when the process dies, even by SIGKILL) from the check of the folder to the commit; a
  second fit into the same folder fails at once with a clear error (:func:`writer_lock`).
* **Atomic commit.** The new run is written into ``DIR/.wifislam-staging-*`` (inside ``DIR``, so
  on ``DIR``'s own filesystem: ``--out`` may be a mount point or a symlink to another device).
  :func:`staged_run` then writes a journal, ``DIR/.wifislam-commit.json`` (atomically: write,
  fsync, rename), naming the old entries to move aside and the new ones to move in; the journal's
  rename is the commit point. The moves are replayed idempotently by :func:`recover`, which every
  command that reads or writes a run folder calls first: a fault before the journal leaves the
  old run (the staging folder is deleted later), a fault after it is rolled forward to the new
  run. SIGINT and SIGTERM are deferred while the journal is written and replayed.
* **Clean-up.** :func:`recover` also removes staging and old-run folders left by a killed
  process (and those of earlier wifislam versions, ``.DIR.*.staging``/``.old`` beside ``DIR``).

Locks use ``fcntl.flock`` (POSIX); where it is missing (Windows) they are not taken.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
import time
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import WifiSlamError
from ..io import write_json
from .signals import deferred_signals

try:  # POSIX advisory locks
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["RUN_FILES", "MANIFEST", "owned_entries", "check_run_folder", "check_may_write",
           "record_written", "recover", "staged_run", "writer_lock"]

#: Files of a run folder written by wifislam commands (legacy ownership, before manifests).
RUN_FILES = ("model.npz", "model.json", "latent.csv", "fit.json", "walks.csv", "trajectory.png",
             "elbo.png", "checkpoint.npz", "checkpoint.json", "placement.npz", "report.html",
             "report.png")
#: Name patterns of the other files wifislam commands write into a run folder.
RUN_PATTERNS = ("evaluation*.json", "localized-*.csv", "localization*.png")
#: Sub-folders wifislam commands write into a run folder.
RUN_FOLDERS = ("maps",)

#: the manifest: the entries of the folder that wifislam wrote
MANIFEST = ".wifislam-run.json"
#: held by the one process writing a run into the folder (a fit)
LOCK = ".wifislam.lock"
#: held for the short sections that change the folder (commit, recovery, manifest updates)
_JOURNAL_LOCK = ".wifislam-journal.lock"
#: the commit journal (present only between the commit point and the end of the commit)
JOURNAL = ".wifislam-commit.json"
_STAGE = ".wifislam-staging-"
_TRASH = ".wifislam-old-"
#: entries of the folder that are wifislam's own bookkeeping, never a run's content
_CONTROL = re.compile(r"^\.wifislam(-run\.json|\.lock|-journal\.lock|-commit\.json(\..*)?"
                      r"|-staging-.*|-old-.*)$")


# ----------------------------------------------------------------------------- ownership
def _manifest(folder: Path) -> set[str] | None:
    """The names the manifest lists, or None when the folder has none."""
    path = folder / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise WifiSlamError(f"{path}: unreadable run manifest ({exc}); delete it to treat the "
                            "folder as holding no run") from None
    files = data.get("files") if isinstance(data, dict) else None
    if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
        raise WifiSlamError(f"{path}: not a wifislam run manifest")
    return {f for f in files if _plain_name(f)}


def _plain_name(name: str) -> bool:
    """A single entry name (no path separator, not '.'/'..'): all a manifest may list."""
    return bool(name) and name not in (".", "..") and "/" not in name and "\\" not in name


def _legacy_owned(folder: Path) -> set[str]:
    """What a run folder without a manifest owns: wifislam's names, if it holds a run (or the
    checkpoint of one)."""
    if not ((folder / "model.json").exists() or (folder / "checkpoint.json").exists()):
        return set()
    found = {n for n in RUN_FILES + RUN_FOLDERS if (folder / n).exists()}
    for pattern in RUN_PATTERNS:
        found.update(p.name for p in folder.glob(pattern))
    return found


def _owned_names(folder: Path) -> set[str]:
    listed = _manifest(folder)
    return _legacy_owned(folder) if listed is None else listed


def owned_entries(folder) -> list[Path]:
    """The entries of ``folder`` that wifislam commands wrote (per its manifest), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(folder / n for n in _owned_names(folder) if os.path.lexists(folder / n))


def check_may_write(folder, *names: str) -> None:
    """Raise :class:`WifiSlamError` when any ``folder/name`` exists and is not wifislam's (a file
    of the user's that writing it would replace); the message names all of them."""
    folder = Path(folder)
    if not folder.is_dir():
        return
    owned = _owned_names(folder)
    theirs = [n for n in names if os.path.lexists(folder / n) and n not in owned]
    if theirs:
        shown = ", ".join(str(folder / n) for n in theirs[:5])
        raise WifiSlamError(f"{shown}: exist(s) and were not written by wifislam; move them "
                            "away (wifislam never replaces a file of yours), or choose another "
                            "--out")


def record_written(folder, paths: Iterable) -> None:
    """Add ``paths`` (entries directly inside ``folder``; others are ignored) to its manifest."""
    folder = Path(folder)
    names = set()
    for p in paths:
        p = Path(p)
        if p.parent.resolve() == folder.resolve() and _plain_name(p.name):
            names.add(p.name)
    if not names:
        return
    with _journal_lock(folder):
        listed = _owned_names(folder)
        if names <= listed and (folder / MANIFEST).exists():
            return
        _write_manifest(folder, listed | names)


def _write_manifest(folder: Path, names: set[str]) -> None:
    write_json(folder / MANIFEST, {"format": 1, "written_by": "wifislam",
                                   "files": sorted(names)})


# ----------------------------------------------------------------------------- checks
def _content(folder: Path) -> list[str]:
    """The folder's entries, less wifislam's bookkeeping."""
    return sorted(p.name for p in folder.iterdir() if not _CONTROL.match(p.name))


def check_run_folder(out, force: bool = False, resume: bool = False) -> Path:
    """Check that ``out`` can take a new run; returns it as a Path.

    Raises :class:`~wifislam.errors.WifiSlamError` when ``out`` is a file, a path under a file,
    or a non-empty folder and neither ``force`` (replace the run that is there; files of the
    user's stay) nor ``resume`` is given.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WifiSlamError(f"--out {out}: exists and is not a folder")
    for parent in out.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise WifiSlamError(f"--out {out}: {parent} is a file, not a folder")
            break
    if resume or force or not out.is_dir():
        return out
    entries = _content(out)
    if entries:
        shown = ", ".join(entries[:5]) + (f", ... ({len(entries)} entries)" if len(entries) > 5 else "")
        what = "a run" if (out / "model.json").exists() else "files"
        raise WifiSlamError(f"--out {out}: the folder already holds {what} ({shown}); add --force "
                            "to replace the run (other files are kept), or choose another --out")
    return out


# ----------------------------------------------------------------------------- locks
@contextlib.contextmanager
def _flock(path: Path, blocking: bool) -> Iterator[bool]:
    """Hold an exclusive ``flock`` on ``path`` (created); yields False when ``blocking`` is False
    and another process holds it."""
    if fcntl is None:  # pragma: no cover - no advisory locks on this platform
        yield True
        return
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _journal_lock(folder: Path):
    folder.mkdir(parents=True, exist_ok=True)
    return _flock(folder / _JOURNAL_LOCK, blocking=True)


@contextlib.contextmanager
def writer_lock(out) -> Iterator[Path]:
    """Be the one process writing a run into ``out`` (created if new) for the ``with`` block.

    Raises :class:`WifiSlamError` at once when another process holds it. A folder this call
    created is removed again if it is left holding nothing but wifislam's bookkeeping.
    """
    out = Path(out)
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    lock = out / LOCK
    with _flock(lock, blocking=False) as mine:
        if not mine:
            raise WifiSlamError(f"--out {out}: another wifislam command is writing a run into this "
                                f"folder ({_holder(lock)}); wait for it to finish, or choose "
                                "another --out")
        with contextlib.suppress(OSError):
            lock.write_text(f"pid {os.getpid()}, since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        try:
            recover(out, _locked=True)
            yield out
        finally:
            if created:
                with contextlib.suppress(OSError):
                    if not _content(out) and not (out / MANIFEST).exists():
                        shutil.rmtree(out)


def _holder(lock: Path) -> str:
    try:
        return lock.read_text(encoding="utf-8").strip() or "pid unknown"
    except OSError:
        return "pid unknown"


# ----------------------------------------------------------------------------- the commit
def _new_dir(out: Path, prefix: str) -> Path:
    path = out / f"{prefix}{secrets.token_hex(4)}"
    path.mkdir()
    return path


@contextlib.contextmanager
def staged_run(out) -> Iterator[Path]:
    """Yield a fresh staging folder inside ``out``; on success the run written there replaces
    ``out``'s run in one commit (see the module docstring).

    Every entry wifislam owns in ``out`` goes; the staging folder's entries come in, and the
    manifest then lists exactly them. A staged name that is a file of the user's in ``out``
    raises :class:`WifiSlamError` before anything moves. On an exception inside the block the
    staging folder is deleted and ``out`` is untouched.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    recover(out)
    stage = _new_dir(out, _STAGE)
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    try:
        _commit(out, stage)
    finally:
        if stage.exists() and not (out / JOURNAL).exists():
            shutil.rmtree(stage, ignore_errors=True)


def _commit(out: Path, stage: Path) -> None:
    with _journal_lock(out):
        old = sorted(n for n in _owned_names(out) if os.path.lexists(out / n))
        new = sorted(p.name for p in stage.iterdir())
        check_may_write(out, *new)
        _write_manifest(stage, set(new))
        trash = _new_dir(out, _TRASH)
        journal = {"format": 1, "stage": stage.name, "trash": trash.name,
                   "remove": old + ([MANIFEST] if (out / MANIFEST).exists() else []),
                   "add": new + [MANIFEST]}
        with deferred_signals():
            write_json(out / JOURNAL, journal)  # the commit point
            _roll_forward(out, journal)


def _roll_forward(out: Path, journal: dict) -> None:
    """Replay a commit's moves (idempotent: each move is done at most once, whatever was done)."""
    stage, trash = out / journal["stage"], out / journal["trash"]
    trash.mkdir(exist_ok=True)
    for name in journal["remove"]:  # the old run aside ...
        if os.path.lexists(out / name) and not os.path.lexists(trash / name):
            os.replace(out / name, trash / name)
    for name in journal["add"]:  # ... and the new one in
        if os.path.lexists(stage / name):
            os.replace(stage / name, out / name)
    _fsync_dir(out)
    os.unlink(out / JOURNAL)
    shutil.rmtree(trash, ignore_errors=True)
    shutil.rmtree(stage, ignore_errors=True)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError, AttributeError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _read_journal(out: Path) -> dict:
    path = out / JOURNAL
    try:
        journal = json.loads(path.read_text(encoding="utf-8"))
        names = journal["remove"] + journal["add"] + [journal["stage"], journal["trash"]]
        if not all(isinstance(n, str) and _plain_name(n) for n in names):
            raise ValueError("bad entry names")
        if not (journal["stage"].startswith(_STAGE) and journal["trash"].startswith(_TRASH)):
            raise ValueError("bad folder names")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise WifiSlamError(f"{path}: unreadable commit journal ({exc}); the run folder may hold "
                            "parts of two runs: check it, then delete the journal") from None
    return journal


_LEGACY = re.compile(r"^\.(?P<name>.+)\.[A-Za-z0-9_]{8}\.(staging|old)$")


def recover(out, _locked: bool = False) -> None:
    """Finish or undo what a killed command left in the run folder ``out``.

    An interrupted commit (its journal present) is rolled forward to the new run. Staging and
    old-run folders no commit refers to are deleted, unless another process is writing a run
    into ``out`` (it holds :func:`writer_lock`) and may still be using them. Does nothing where
    ``out`` is not a folder.
    """
    out = Path(out)
    if not out.is_dir():
        return
    stale = [p for p in out.iterdir()
             if p.name.startswith((_STAGE, _TRASH)) or p.name == JOURNAL]
    legacy = [p for p in out.parent.iterdir() if p.is_dir()
              and (m := _LEGACY.match(p.name)) and m.group("name") == out.name] \
        if out.parent.is_dir() else []
    if not stale and not legacy:
        return
    with _journal_lock(out):
        if (out / JOURNAL).exists():
            _roll_forward(out, _read_journal(out))
        with (contextlib.nullcontext(True) if _locked
              else _flock(out / LOCK, blocking=False)) as free:
            if not free:  # a fit is running here: its staging folder is in use
                return
            for p in out.iterdir():
                if p.name.startswith((_STAGE, _TRASH)):
                    shutil.rmtree(p, ignore_errors=True)
            for p in legacy:
                shutil.rmtree(p, ignore_errors=True)
