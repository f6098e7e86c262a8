"""Named stages of a fit (dead reckoning, loop closures, placement, the optimiser), so that a
progress display can say what runs before the first iteration.

A model wraps each stage in ``with stage("..."):``; whoever wants to hear of them (the command
line) wraps the fit in ``with listening(func):``, and ``func(name)`` is called as each stage
starts. The listener is held in a :class:`contextvars.ContextVar`, so fits in other threads (e.g.
``fit-many``'s workers) have their own, or none; without one a stage costs nothing.
"""

from __future__ import annotations

import contextlib
import contextvars
from typing import Callable, Iterator

__all__ = ["stage", "listening"]

_LISTENER: contextvars.ContextVar = contextvars.ContextVar("wifislam_stage_listener",
                                                           default=None)


@contextlib.contextmanager
def stage(name: str) -> Iterator[None]:
    """The ``with`` block is the stage ``name`` of a fit (told to the listener as it starts)."""
    listener = _LISTENER.get()
    if listener is not None:
        listener(name)
    yield


@contextlib.contextmanager
def listening(func: Callable[[str], None]) -> Iterator[None]:
    """``func(name)`` is called as each stage of a fit in the ``with`` block starts."""
    token = _LISTENER.set(func)
    try:
        yield
    finally:
        _LISTENER.reset(token)
