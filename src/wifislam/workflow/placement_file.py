"""``placement.npz``: the steps of a phone fit's placement, kept in its run folder as they are
done, so that a fit interrupted while it places the walks resumes there (``--resume``).

The placement of a dense floor's walks takes minutes before the fit's first iteration (the
path-loss model's rounds; :mod:`wifislam.walks.steps`). :class:`PlacementFile` is the keeper the
fit hands to :func:`wifislam.walks.steps.keeping_steps`: after every step it writes what was done
(atomically, listed in the run folder's manifest, so the committed run replaces it); with
``resume`` it gives the placement of the same inputs what an interrupted one recorded. The
resumed placement is the one an uninterrupted fit would have made.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

import numpy as np

from ..errors import WifiSlamError
from ..io import atomic_open
from ..walks.steps import Steps

__all__ = ["PLACEMENT_FILE", "PlacementFile"]

#: the file's name in the run folder
PLACEMENT_FILE = "placement.npz"
_KEY = "__key__"

#: what each step is called in messages
_STEP_WORDS = {"start": "the walk-pair start", "placed": "the placed walks"}


class PlacementFile:
    """The keeper of the placement steps of the run folder ``out`` (a callable ``key ->
    Steps``); ``resume``: give a placement of the same key the steps saved there."""

    def __init__(self, out, resume: bool = False):
        self.path = Path(out) / PLACEMENT_FILE
        self.resume = bool(resume)
        self.done: dict = {}

    def __call__(self, key: str) -> Steps:
        done = self._read(key) if self.resume else {}
        self.done = done

        def save(steps: dict) -> None:
            self.done = steps
            self._write(key, steps)

        return Steps(done=done, save=save)

    def describe(self) -> str:
        """What was saved, for the user: "the walk-pair start and 50 of the path-loss model's
        evaluations"; "" when nothing was."""
        parts = [_STEP_WORDS[name] for name in ("placed", "start") if name in self.done][:1]
        if "path_loss" in self.done and "placed" not in self.done:  # its solves, both
            used = sum(int(self.done[step]["used"]) for step in ("path_loss", "path_loss_again")
                       if step in self.done)
            parts.append(f"{used} of the path-loss model's evaluations")
        return " and ".join(parts)

    def _read(self, key: str) -> dict:
        """The steps saved for ``key``; {} when there is no file or it is of other inputs."""
        if not self.path.exists():
            return {}
        try:
            with np.load(self.path, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise WifiSlamError(f"{self.path}: unreadable placement checkpoint ({exc}); delete "
                                "it to place the walks again") from None
        if str(arrays.pop(_KEY, "")) != key:
            return {}  # another trace's, or other settings': placed again (and overwritten)
        done: dict = {}
        for name, value in arrays.items():
            step, _, field = name.partition("/")
            done.setdefault(step, {})[field] = value
        return done

    def _write(self, key: str, steps: dict) -> None:
        from .run_folder import record_written

        buf = io.BytesIO()
        flat = {f"{step}/{field}": v for step, fields in steps.items()
                for field, v in fields.items()}
        np.savez(buf, **flat, **{_KEY: np.asarray(key)})
        with atomic_open(self.path, "wb") as fh:
            fh.write(buf.getvalue())
        record_written(self.path.parent, [self.path])
