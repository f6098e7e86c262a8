"""The steps of a placement done so far, kept so that an interrupted placement resumes.

Placing the walks of a dense floor takes minutes (most of it the path-loss model's rounds,
:func:`.path_loss.place_by_path_loss`). Each long step records what it has done in a
:class:`Steps` (name -> arrays) as it goes: the walk-pair start (``"start"``), the path-loss
solver's state after each round (``"path_loss"``) and the placed map (``"placed"``). Resumed from
those records, a placement gives the same map, bit for bit, as one that was never interrupted
(each path-loss round restarts its solver from the recorded unknowns anyway).

Who keeps the records (a file in the run folder, written after every step) is the caller's
business: it opens a :class:`Steps` for the placement's inputs, identified by
:func:`placement_key`, through :func:`keeping_steps`; without one, nothing is kept and a step
costs nothing.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import hashlib
from typing import Callable, Iterator

import numpy as np

__all__ = ["Steps", "keeping_steps", "open_steps", "placement_key"]

_OPENER: contextvars.ContextVar = contextvars.ContextVar("wifislam_placement_steps",
                                                         default=None)


@dataclasses.dataclass
class Steps:
    """The steps done so far (``done``: step name -> {array name: array}); ``save(done)`` is
    called after each :meth:`record` (e.g. to write them to a file)."""

    done: dict = dataclasses.field(default_factory=dict)
    save: Callable[[dict], None] | None = None

    def get(self, name: str) -> dict | None:
        """The arrays step ``name`` recorded, or None where it has not been done."""
        return self.done.get(name)

    def record(self, name: str, **arrays) -> None:
        """Step ``name`` is done (again, for a step of rounds) with these results."""
        self.done[name] = {k: np.asarray(v) for k, v in arrays.items()}
        if self.save is not None:
            self.save(self.done)


def placement_key(*arrays, **settings) -> str:
    """sha256 of a placement's inputs (arrays, NaN-safe, and settings): records of other
    inputs are never resumed from."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(np.asarray(a, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr(sorted(settings.items())).encode())
    return h.hexdigest()


@contextlib.contextmanager
def keeping_steps(opener: Callable[[str], Steps]) -> Iterator[None]:
    """Inside the ``with`` block, a placement of inputs with key ``k`` keeps its steps in
    ``opener(k)`` (which holds what an earlier, interrupted placement recorded, or nothing)."""
    token = _OPENER.set(opener)
    try:
        yield
    finally:
        _OPENER.reset(token)


def open_steps(key: str) -> Steps:
    """The :class:`Steps` of the placement ``key``: the keeper's (:func:`keeping_steps`), or a
    fresh one that is kept nowhere."""
    opener = _OPENER.get()
    return Steps() if opener is None else opener(key)
