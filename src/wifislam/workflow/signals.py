"""Signals around the steps that must not be cut short: handlers swapped in for a ``with``
block, and signals held back until a block ends (:func:`deferred_signals`).

Python delivers signals to the main thread only, so in any other thread both do nothing.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable, Iterator

__all__ = ["handled_signals", "deferred_signals", "STOP_SIGNALS"]

#: the signals that ask a process to stop and that a fit answers by saving its state
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))


@contextlib.contextmanager
def handled_signals(handler: Callable, signals) -> Iterator[None]:
    """``handler(signum, frame)`` for each of ``signals`` inside the ``with`` block; the previous
    handlers afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.getsignal(s) for s in signals}
    for s in signals:
        signal.signal(s, handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


@contextlib.contextmanager
def deferred_signals(on_signal=None) -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP wait until the ``with`` block ends, then act as they would
    have (each once, in the order they came); ``on_signal(signum)``, if given, is called when
    one arrives."""
    caught: list[int] = []

    def record(num, frame):
        caught.append(num)
        if on_signal is not None:
            on_signal(num)

    try:
        with handled_signals(record, STOP_SIGNALS):
            yield
    finally:
        for s in dict.fromkeys(caught):
            signal.raise_signal(s)
