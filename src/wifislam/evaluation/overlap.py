"""Which scans of a trace a model was trained on: those must not be scored as held-out data.

Localizing a training scan finds itself (error 0 m by construction), so every held-out score
(:func:`~wifislam.evaluation.scoring.held_out_scores`) is taken over the other scans.
"""

from __future__ import annotations

import numpy as np

from ..data.trace import ScanTrace

__all__ = ["training_overlap"]


def training_overlap(model, trace: ScanTrace) -> np.ndarray:
    """(n,) bool: the scans of ``trace`` that are among ``model``'s training scans.

    A scan is identified by its content: its time and its readings of the model's APs (the hash
    of :func:`wifislam.models.base.scan_hashes`, kept in ``train_scan_hashes_`` at fit time), so
    a renamed copy of the training file, or its scans in another AP order, are recognised. A
    model saved without the hashes identifies a scan by its walk's name and its time (to the
    microsecond).
    """
    hashes = getattr(model, "train_scan_hashes_", None)
    if hashes is not None:
        from ..models.prepared import scan_hashes

        aligned = trace.select_aps(model.ap_ids_)
        return np.isin(scan_hashes(aligned.rssi, aligned.times), np.asarray(hashes))
    names = list(getattr(model, "train_segment_names_", []) or [])
    times = getattr(model, "train_times_", None)
    seg = getattr(model, "train_segment_", None)
    if times is None or seg is None or not names:
        return np.zeros(trace.n_scans, dtype=bool)
    known = {(names[int(s)], round(float(t), 6)) for s, t in zip(seg, times)}
    return np.array([(trace.segment_names[int(s)], round(float(t), 6)) in known
                     for s, t in zip(trace.segment, trace.times)], dtype=bool)
