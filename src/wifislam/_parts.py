"""Elementwise work split over two threads, with the same result whatever the machine's cores.

numpy's elementwise operations and scipy's ``cdist`` release the GIL, so two threads working on
two stretches of rows run on two cores. Each row's values are computed alone, from the same
inputs in the same order, so the result is bit for bit that of one thread (and of one core).
"""

from __future__ import annotations

import contextlib
import contextvars
from concurrent.futures import ThreadPoolExecutor

import numpy as np

__all__ = ["PARTS", "in_parts", "one_thread"]

#: threads (stretches of rows): the 2-core machines the package's timings are measured on
PARTS = 2
_SPLIT = contextvars.ContextVar("wifislam_parts_split", default=True)


@contextlib.contextmanager
def one_thread():
    """Inside it :func:`in_parts` works in the calling thread (``wifislam fit-many``: W workers
    use W cores); the results are the same."""
    token = _SPLIT.set(False)
    try:
        yield
    finally:
        _SPLIT.reset(token)


def in_parts(rows, m: int, split: bool = True) -> None:
    """Call ``rows(r)`` for :data:`PARTS` consecutive slices ``r`` that cover ``range(m)``, in as
    many threads (one call ``rows(slice(0, m))`` here when not ``split``: work too small to be
    worth a thread, ~0.1 ms). ``rows`` writes its slice's results into arrays of the caller; an
    exception in one is raised here."""
    if not split or not _SPLIT.get() or m < PARTS:
        rows(slice(0, m))
        return
    bounds = np.linspace(0, m, PARTS + 1).astype(np.int64)
    parts = [slice(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
    with ThreadPoolExecutor(PARTS) as pool:
        list(pool.map(rows, parts))
