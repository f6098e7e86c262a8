"""The University of Washington robot format (``uw-floor.txt``, Ferris, Fox & Lawrence 2007).

One reading per line, five whitespace-separated fields::

    unix_time_s  mac  x  y  rssi
    1135214648.218000 00:0f:04:02:07:f0 23.40 5.55 -62

All lines of one scan share the timestamp; ``x y`` is the ground-truth position of that scan in
metres (lines of one scan that disagree on it are an error). An AP not heard has no line.

Rules
-----
* Readings are grouped by timestamp, so line order does not matter; a file not in time order is
  read with a warning.
* An AP that appears twice in one scan keeps its strongest reading (one warning per file).
* Columns are the MACs sorted as strings.
* RSSI: finite, negative and not below the physical floor (-120 dBm); anything else is an error.
* Splits: the file of the paper (394 scans over 30 APs) gets the classic split, ``train`` =
  scans 1-215 (labelled "lap 1") and ``test`` = scans 216-394 ("lap 2"), because its walk goes
  twice round one loop. Any other file in this format gets **no split**, unless ``train_scans``
  says where a training part ends.
"""

from __future__ import annotations

import numpy as np

from ..trace import MIN_SCANS
from ._assemble import ScanCollector, build_trace
from ._fields import Where, parse_coord, parse_rssi, parse_time
from ._text import display_name, iter_lines

__all__ = ["NAME", "sniff", "read", "CLASSIC_SCANS", "CLASSIC_APS", "CLASSIC_TRAIN_SCANS"]

NAME = "uw-floor"
DESCRIPTION = "UW robot long format: 'unix_time_s mac x y rssi' per line"

#: Scan and AP counts of the original ``uw-floor.txt`` and the length of its classic training
#: part (its first lap).
CLASSIC_SCANS = 394
CLASSIC_APS = 30
CLASSIC_TRAIN_SCANS = 215

_FIELDS = ("time", "mac", "x", "y", "rssi")


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def sniff(head_text: str) -> bool:
    """True when the first non-empty line has the five UW fields with numeric time, x, y, rssi."""
    for line in head_text.split("\n"):
        if not line.strip():
            continue
        parts = line.split()
        return len(parts) == 5 and all(_is_float(parts[k]) for k in (0, 2, 3, 4)) \
            and not _is_float(parts[1])
    return False


def read(path, train_scans: int | None = None):
    """Read a UW long-format file into a :class:`~wifislam.data.trace.ScanTrace`.

    Parameters
    ----------
    path : path-like
        The file (plain or gzip).
    train_scans : int, optional
        Number of leading scans in the ``train`` split (the rest is ``test``). Default: 215 (lap
        1) for the 394-scan file of the paper, no split for any other file.

    Raises
    ------
    ValueError
        When ``train_scans`` leaves fewer than 3 scans in the train or the test part.
    """
    collector = ScanCollector(path)
    for number, line in iter_lines(path):
        parts = line.split()
        where = Where(path, number)
        if len(parts) != 5:
            raise where.error(f"expected 5 fields ({' '.join(_FIELDS)}), found {len(parts)}")
        t = parse_time(parts[0], where)
        x = parse_coord(parts[2], where, "x")
        y = parse_coord(parts[3], where, "y")
        rssi = parse_rssi(parts[4], where)
        collector.add(t, parts[1], rssi, number, position=(x, y))
    table = collector.finish(with_positions=True)
    n = len(table.times)
    splits = labels = None
    if train_scans is not None:
        train_scans = int(train_scans)
        if not MIN_SCANS <= train_scans <= n - MIN_SCANS:
            raise ValueError(f"train_scans must leave at least {MIN_SCANS} scans in each part "
                             f"of the {n} scans, got {train_scans}")
        splits = _split(train_scans, n)
        labels = {"train": f"scans 1-{train_scans}", "test": f"scans {train_scans + 1}-{n}"}
    elif (n, len(table.ap_ids)) == (CLASSIC_SCANS, CLASSIC_APS):
        splits = _split(CLASSIC_TRAIN_SCANS, n)
        labels = {"train": "lap 1", "test": "lap 2"}
    return build_trace(path, NAME, display_name(path), table.rssi, table.times, table.ap_ids,
                       positions=table.positions, splits=splits, split_labels=labels,
                       lines=table.lines)


def _split(train_scans: int, n: int) -> dict:
    return {"train": np.arange(train_scans), "test": np.arange(train_scans, n)}
