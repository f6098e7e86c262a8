"""A trace's signals as a model reads them (:class:`PreparedData`), the check that they differ
between scans, and the scans' content hashes (:func:`scan_hashes`)."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from ..data.preprocess import Preprocessing
from ..data.trace import ScanTrace
from ..errors import WifiSlamError

__all__ = ["PreparedData", "check_signals_differ", "scan_hashes"]


@dataclasses.dataclass
class PreparedData:
    """Signals of a trace in a model's AP order and preprocessing."""

    Y: np.ndarray  # (n, p) signals, NaN where missing (only with NaN-aware preprocessing)
    heard: np.ndarray  # (n, p) bool, heard in the raw scan
    times: np.ndarray
    segment: np.ndarray
    n_unknown_aps: int  # APs of the trace the model never saw
    no_overlap: np.ndarray  # (n,) bool: scans sharing no AP with the model


def _rows_all_equal(Y, chunk: int = 4096) -> bool:
    """Whether every row of Y (n, p) equals the first, NaN equal to NaN (in chunks of rows: it
    stops at the first chunk that differs)."""
    first = Y[0]
    nan_first = np.isnan(first)
    for start in range(0, Y.shape[0], chunk):
        block = Y[start:start + chunk]
        if not ((block == first) | (np.isnan(block) & nan_first)).all():
            return False
    return True


def check_signals_differ(trace: ScanTrace, Y, preprocessing: Preprocessing) -> None:
    """Raise :class:`~wifislam.errors.WifiSlamError` when the model signals ``Y`` of the scans of
    ``trace`` (two or more) are the same in every scan: every scan is then the same point, and
    there is no map to learn. The message names why: every reading one value, the preprocessing
    erasing what differs (e.g. a reading of the "not heard" fill, or all at or below the
    ``nan-floor``), or each AP reading one value in every scan."""
    if trace.n_scans < 2 or trace.n_aps == 0 or not _rows_all_equal(Y):
        return
    heard = trace.heard
    levels = np.unique(trace.rssi[heard])
    k = trace.n_aps
    aps = f"{k:,} AP" + ("s" if k != 1 else "")
    if preprocessing.method == "nan-floor" and np.isnan(Y).all():
        what = (f"every reading is at or below the sensitivity floor ({preprocessing.floor_dbm:g} "
                "dBm), which preprocessing 'nan-floor' reads as not heard")
    elif len(levels) == 1:
        what = f"every reading is the same value ({levels[0]:g} dBm, {trace.n_scans:,} scans x {aps})"
        if not _rows_all_equal(heard):
            what += (f", and under preprocessing '{preprocessing.method}' the APs a scan did not "
                     "hear make no difference")
    else:
        what = f"every scan has the same readings (each of its {aps} reads one value in every scan)"
    raise WifiSlamError(f"'{trace.name}': {what}: there is nothing to map; a map needs scans "
                        "whose readings differ")


_NOT_HEARD = np.iinfo(np.int64).min


def scan_hashes(rssi, times) -> np.ndarray:
    """(n,) int64: one content hash per scan, of its time (to the microsecond) and its readings
    ``rssi`` (n, p) (to the thousandth of a dB, NaN = not heard), the columns in a fixed AP order
    (a model's ``ap_ids_``). Two scans get the same hash when (and, up to 64-bit collisions, only
    when) they have the same time and the same readings; the trace's and walk's names play no
    part."""
    rssi = np.asarray(rssi, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    out = np.empty(len(times), dtype=np.int64)
    for start in range(0, len(times), 4096):  # in chunks of rows: no (n, p) temporaries
        block = rssi[start:start + 4096]
        cells = np.where(np.isnan(block), _NOT_HEARD,
                         np.round(np.nan_to_num(block) * 1000.0)).astype(np.int64)
        stamps = np.round(times[start:start + 4096] * 1e6).astype(np.int64)
        for i, (stamp, row) in enumerate(zip(stamps, cells)):
            h = hashlib.blake2b(stamp.tobytes(), digest_size=8)
            h.update(row.tobytes())
            out[start + i] = np.frombuffer(h.digest(), dtype=np.int64)[0]
    return out
