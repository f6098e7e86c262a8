"""A run folder as a unit: what its writers own, and replacing a run without mixing two.

``wifislam fit --out DIR`` writes a whole run (model, latent.csv, fit.json, figures). Later
commands add to it (``evaluate`` -> ``evaluation.json`` and ``localization.png``, ``map`` ->
``maps/``, ``report`` -> ``report.html``). A new fit into the same folder must not leave the old
run's evaluation or maps beside the new model: ``report`` would pair them. So:

* :func:`check_run_folder` refuses a non-empty folder unless the user says ``--force`` (or
  ``--resume``, which continues the run that is there);
* :func:`staged_run` writes the new run into a hidden staging folder beside ``DIR`` and, once
  everything is written, removes every entry of the old run (:func:`owned_entries`) and moves the
  new ones in. Files the user put in ``DIR`` that no wifislam command writes are kept. An
  interrupted or failed fit leaves ``DIR`` as it was.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from ..errors import WifiSlamError

__all__ = ["RUN_FILES", "owned_entries", "check_run_folder", "staged_run"]

#: Files of a run folder written by wifislam commands (a new fit replaces all of them).
RUN_FILES = ("model.npz", "model.json", "latent.csv", "fit.json", "trajectory.png", "elbo.png",
             "checkpoint.npz", "checkpoint.json", "report.html", "report.png")
#: Name patterns of the other files wifislam commands write into a run folder.
RUN_PATTERNS = ("evaluation*.json", "localized-*.csv", "localization*.png")
#: Sub-folders wifislam commands write into a run folder.
RUN_FOLDERS = ("maps",)


def owned_entries(folder) -> list[Path]:
    """The entries of ``folder`` that wifislam commands wrote (or would write), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = {folder / n for n in RUN_FILES + RUN_FOLDERS if (folder / n).exists()}
    for pattern in RUN_PATTERNS:
        found.update(folder.glob(pattern))
    return sorted(found)


def check_run_folder(out, force: bool = False, resume: bool = False) -> Path:
    """Check that ``out`` can take a new run; returns it as a Path.

    Raises :class:`~wifislam.errors.WifiSlamError` when ``out`` is a file, or a non-empty folder
    and neither ``force`` (replace the run that is there) nor ``resume`` is given.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WifiSlamError(f"--out {out}: exists and is not a folder")
    if resume or force or not out.is_dir():
        return out
    entries = sorted(p.name for p in out.iterdir())
    if entries:
        shown = ", ".join(entries[:5]) + (f", ... ({len(entries)} entries)" if len(entries) > 5 else "")
        what = "a run" if (out / "model.json").exists() else "files"
        raise WifiSlamError(f"--out {out}: the folder already holds {what} ({shown}); add --force "
                            "to replace the run (other files are kept), or choose another --out")
    return out


@contextlib.contextmanager
def staged_run(out) -> Iterator[Path]:
    """Yield a fresh staging folder; on success the run written there replaces ``out``'s.

    Every entry of :func:`owned_entries` of ``out`` is removed (the old run) and each entry of
    the staging folder is moved in with ``os.replace`` (atomic per entry). On an exception the
    staging folder is deleted and ``out`` is untouched.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".staging", dir=out.parent))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    out.mkdir(parents=True, exist_ok=True)
    trash = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    try:
        for entry in owned_entries(out):
            os.replace(entry, trash / entry.name)
        for entry in sorted(stage.iterdir()):
            os.replace(entry, out / entry.name)
    finally:
        shutil.rmtree(trash, ignore_errors=True)
        shutil.rmtree(stage, ignore_errors=True)
