"""The ``.slam`` format of the GPmat WiFi-SLAM data (``TwoLoops.slam``, ``Trace-3rdFloor-01...``).

A wide CSV, one scan per row, with header ``time,x,y,<mac_1>,...``: ``time`` in seconds, ``x y``
the ground truth of the row and one RSSI column per AP, where **-100 means not heard** (the
``missing`` option; empty cells are not heard too).

Rules: rows are sorted by time (with a warning when they were not), two rows with the same time
are an error, a repeated AP column keeps the strongest reading (with a warning); a reading below
the physical floor (-120 dBm, other than the -100 sentinel) is an error.

Splits: only the two files of GPmat's classic experiments get one, ``train``/``test`` = first and
second half of the scans (labelled "first half" / "second half"). They are recognised by the
**file name stem** (the name without ``.gz`` and ``.slam``), see :data:`CLASSIC_SPLITS`: a copy
renamed to something else gets no split, and any other ``.slam`` file has none either.

Detection tells a ``.slam`` file from a generic wide CSV by its content: the header starts with
``time,x,y,`` and the data rows use the ``-100`` sentinel.
"""

from __future__ import annotations

from ..trace import MIN_SCANS, ScanTrace
from ._text import display_name, iter_lines
from ._wide import read_wide

__all__ = ["NAME", "sniff", "read", "NOT_HEARD_DBM", "CLASSIC_SPLITS"]

NAME = "slam"
DESCRIPTION = "GPmat .slam wide CSV: 'time,x,y,<mac>...', -100 = not heard"

#: The value that means "not heard" in ``.slam`` files.
NOT_HEARD_DBM = -100.0

#: The ``.slam`` files whose classic use defines a train/test split, by file name stem
#: (``Trace-3rdFloor-01.uwar.slam`` -> ``Trace-3rdFloor-01.uwar``), and the rule of that split.
#: ``"halves"``: ``train`` = the first half of the scans, ``test`` = the second half.
CLASSIC_SPLITS: dict[str, str] = {
    "Trace-3rdFloor-01.uwar": "halves",
    "TwoLoops": "halves",
}


def sniff(head_text: str) -> bool:
    """True for a header ``time,x,y,...`` followed by rows that contain the -100 sentinel."""
    lines = [line for line in head_text.split("\n") if line.strip()]
    if not lines or not lines[0].replace(" ", "").lower().startswith("time,x,y,"):
        return False
    for line in lines[1:-1] or lines[1:]:
        cells = [c.strip() for c in line.split(",")[3:]]
        if any(_is_sentinel(c) for c in cells):
            return True
    return False


def _is_sentinel(cell: str) -> bool:
    try:
        return float(cell) == NOT_HEARD_DBM
    except ValueError:
        return False


def read(path, missing: float | None = NOT_HEARD_DBM):
    """Read a ``.slam`` file. ``missing``: the RSSI value that means "not heard" (None: none).

    The classic files of :data:`CLASSIC_SPLITS` get their ``train``/``test`` split.
    """
    trace = read_wide(path, iter_lines(path), NAME, display_name(path), missing=missing)
    return _with_classic_split(trace)


def _with_classic_split(trace: ScanTrace) -> ScanTrace:
    rule = CLASSIC_SPLITS.get(trace.name)
    if rule == "halves" and trace.n_scans >= 2 * MIN_SCANS:
        return trace.with_halves()
    return trace
