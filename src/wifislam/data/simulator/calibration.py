"""Calibration of the simulator to the University of Washington robot data.

The calibration targets (measured on ``uw-floor.txt``) are in :data:`UW_CALIBRATION`;
:func:`calibration_report` measures the same statistics on any trace. The simulator's defaults
(:mod:`.radio`, :mod:`.walk`) were chosen by a sweep over AP power, exponent, wall loss and the
other-storey fraction; on the default simulation (seeds 0-5) they give 14.8-14.9 APs heard per scan,
11-13 at least (UW 14.0, 11), per-AP std 7.5-8.3 dB (UW 7.7), missing fraction 0.50-0.51 (UW 0.53),
strongest reading -33..-43 dBm (UW -34), 380-408 scans (UW 394). Two noise draws at the same points
give 2.3 dB (2.4 less the floor cut).
"""

from __future__ import annotations

import numpy as np

from ..trace import ScanTrace

__all__ = ["UW_CALIBRATION", "calibration_report"]

_CHUNK = 256  # scans per block in the search for scan pairs at the same place

#: Statistics of the UW robot trace (``uw-floor.txt``, 394 scans x 30 APs) as
#: :func:`calibration_report` measures them; the simulator's defaults are tuned to match them.
#: ``noise_std_db`` is the GP fit's value quoted in the project notes; the report's own estimate from
#: scan pairs closer than 0.1 m (the robot stands still at times) is ``noise_std_pairs_db``.
UW_CALIBRATION = {
    "scans": 394,
    "aps": 30,
    "mean_aps_per_scan": 13.97,
    "min_aps_per_scan": 11,
    "max_aps_per_scan": 15,
    "missing_fraction": 0.534,
    "per_ap_std_db": 7.73,
    "rssi_min_dbm": -90.0,
    "rssi_max_dbm": -34.0,
    "rssi_mean_dbm": -77.1,
    "scan_interval_s": 1.503,
    "speed_m_per_s": 0.314,
    "noise_std_db": 2.4,
    "noise_std_pairs_db": 2.73,
    "shadowing_length_m": 3.5,
}


def calibration_report(trace: ScanTrace, repeat_radius: float = 0.1) -> dict:
    """Statistics of a trace to compare with :data:`UW_CALIBRATION`.

    Keys: ``scans``, ``aps``, ``mean/min/max_aps_per_scan`` (APs heard per scan),
    ``missing_fraction`` (of the scans x APs cells), ``per_ap_std_db`` (std of the heard RSSI of each
    AP over the trace, averaged over APs heard at least twice), ``rssi_min/max/mean_dbm``,
    ``scan_interval_s``, ``duration_s`` and, with ground truth, ``path_length_m``,
    ``speed_m_per_s`` (path length / duration) and ``noise_std_db``: the std of the difference of
    two readings of one AP at scans less than ``repeat_radius`` metres apart, over sqrt(2) (NaN when
    no such pair exists), with ``noise_pairs`` the number of readings pairs used.
    """
    heard = trace.heard
    vals = trace.rssi[heard]
    per_scan = heard.sum(axis=1)
    counts = heard.sum(axis=0)
    cols = trace.rssi[:, counts >= 2]
    report = {
        "scans": trace.n_scans,
        "aps": trace.n_aps,
        "mean_aps_per_scan": float(per_scan.mean()),
        "min_aps_per_scan": int(per_scan.min()),
        "max_aps_per_scan": int(per_scan.max()),
        "missing_fraction": float(1.0 - heard.mean()),
        "per_ap_std_db": float(np.nanstd(cols, axis=0).mean()) if cols.shape[1] else float("nan"),
        "rssi_min_dbm": float(vals.min()) if vals.size else float("nan"),
        "rssi_max_dbm": float(vals.max()) if vals.size else float("nan"),
        "rssi_mean_dbm": float(vals.mean()) if vals.size else float("nan"),
        "scan_interval_s": trace.scan_interval,
        "duration_s": trace.duration,
    }
    if trace.positions is not None and trace.has_ground_truth:
        pos = trace.positions
        same = trace.segment[1:] == trace.segment[:-1]
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)[same]
        length = float(np.nansum(steps))
        report["path_length_m"] = length
        report["speed_m_per_s"] = length / report["duration_s"] if report["duration_s"] > 0 else float("nan")
        diffs = []
        for i0 in range(0, trace.n_scans, _CHUNK):  # pairs (i, j > i) closer than repeat_radius
            block = np.linalg.norm(pos[i0:i0 + _CHUNK, None, :] - pos[None], axis=2)
            ii, jj = np.nonzero(block < repeat_radius)
            ii = ii + i0
            keep = jj > ii
            if keep.any():
                d = trace.rssi[ii[keep]] - trace.rssi[jj[keep]]
                diffs.append(d[np.isfinite(d)])
        diffs = np.concatenate(diffs) if diffs else np.array([])
        report["noise_std_db"] = float(np.std(diffs) / np.sqrt(2)) if diffs.size >= 2 else float("nan")
        report["noise_pairs"] = int(diffs.size)
    return report
