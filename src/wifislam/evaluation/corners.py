"""Corner-angle metric: does an aligned latent map show the right-angled turns of the walk?

The absolute trajectory error (see :mod:`.metrics`) is one distance summary; a map can score a
fair ATE while bending the corridors and rounding every turn into a wide arc. This metric looks at
the shape instead. The corners of the ground-truth path are found by :func:`detect_corners` (peaks
of the turn angle over a fixed arc-length window); at each one, :func:`corner_angles` fits a
straight line (principal axis) to the scans just before and just after the corner, in the
ground truth and in the map, and compares the angles between those lines (a detected corner whose
true lines turn by less than the detection threshold is a kink, not a corner, and is not scored).
Angles are invariant to rotation, translation, scaling and reflection, so the metric could be
computed on the unaligned map; we use the aligned one so that every metric is reported on the same
coordinates.
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError

__all__ = ["corner_angles", "detect_corners"]


def _as_path(name: str, a) -> np.ndarray:
    """Validate a finite (n, 2) float path with n >= 3."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] != 2:
        raise WifiSlamError(f"{name} must be an (n, 2) array, got shape {a.shape}")
    if a.shape[0] < 3:
        raise WifiSlamError(f"{name} needs at least 3 points, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise WifiSlamError(f"{name} contains NaN or infinite values")
    return a


def _check_positive(name: str, value: float, allow_zero: bool = False) -> float:
    value = float(value)
    if not np.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
        raise WifiSlamError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {value}")
    return value


def _arc_length(path: np.ndarray) -> np.ndarray:
    """Cumulative distance along the path, starting at 0 (non-decreasing)."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angle (0..180 degrees) between the rows of ``a`` and ``b``."""
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = np.sum(a * b, axis=-1)
    return np.degrees(np.arctan2(np.abs(cross), dot))


#: default smallest turn (degrees) that counts as a corner
_MIN_ANGLE_DEG = 50.0


def detect_corners(truth, window_m: float = 3.0,
                   min_angle_deg: float = _MIN_ANGLE_DEG) -> np.ndarray:
    """Scan indices of the corners of a ground-truth path.

    At scan k with arc length s_k, the incoming direction is ``truth[k] - truth[i]`` and the
    outgoing one ``truth[j] - truth[k]``, where i and j are the scans nearest in arc length to
    s_k - window_m and s_k + window_m (scans whose window runs off either end are skipped). The
    turn angle is the unsigned angle between them. Corners are the scans whose turn angle exceeds
    ``min_angle_deg``, kept greedily from the largest angle down so that two corners are at least
    ``2 * window_m`` apart in arc length.

    Parameters
    ----------
    truth : (n, 2) array
        Ground-truth positions (metres), n >= 3, in walking order. Stops are harmless.
    window_m : float
        Arc-length half window (metres), > 0.
    min_angle_deg : float
        Smallest turn angle counted as a corner, in [0, 180].

    Returns
    -------
    (m,) int array
        Sorted corner indices, possibly empty.
    """
    truth = _as_path("truth", truth)
    window_m = _check_positive("window_m", window_m)
    min_angle_deg = float(min_angle_deg)
    if not 0.0 <= min_angle_deg <= 180.0:
        raise WifiSlamError(f"min_angle_deg must lie in [0, 180], got {min_angle_deg}")
    s = _arc_length(truth)

    def nearest(target: np.ndarray) -> np.ndarray:
        hi = np.clip(np.searchsorted(s, target), 1, len(s) - 1)
        return np.where(np.abs(s[hi - 1] - target) <= np.abs(s[hi] - target), hi - 1, hi)

    k = np.flatnonzero((s - window_m >= 0.0) & (s + window_m <= s[-1]))
    if k.size == 0:
        return np.zeros(0, dtype=int)
    a = truth[k] - truth[nearest(s[k] - window_m)]
    b = truth[nearest(s[k] + window_m)] - truth[k]
    ok = (np.linalg.norm(a, axis=1) > 0) & (np.linalg.norm(b, axis=1) > 0)
    angle = np.where(ok, _angle_deg(a, b), -np.inf)
    kept: list[int] = []
    for m in np.argsort(-angle, kind="stable"):
        if angle[m] <= min_angle_deg:
            break
        if all(abs(s[k[m]] - s[c]) >= 2.0 * window_m for c in kept):
            kept.append(int(k[m]))
    return np.array(sorted(kept), dtype=int)


def _direction(points: np.ndarray) -> np.ndarray:
    """Principal axis of the points, oriented from the first point towards the last."""
    _, _, vt = np.linalg.svd(points - points.mean(axis=0), full_matrices=False)
    d = vt[0]
    return -d if np.dot(d, points[-1] - points[0]) < 0 else d


def corner_angles(
    aligned, truth, corners=None, window_m: float = 3.0, gap_m: float = 0.5,
    min_true_deg: float | None = None, **detect_kw
) -> dict:
    """Corner angles of the ground truth and of the aligned map, and their differences.

    For each corner c, the "before" run is the scans whose ground-truth arc length lies in
    [s_c - gap_m - 2 window_m, s_c - gap_m] and the "after" run those in
    [s_c + gap_m, s_c + gap_m + 2 window_m]. Each run's direction is its principal axis (SVD of
    the centred points), oriented from its first to its last point; the corner angle is the
    unsigned angle between the before and after directions. Corners whose runs have fewer than 3
    scans are skipped, and so are corners whose ground-truth angle, measured this way, is below
    ``min_true_deg``: a kink (an S-bend, a side step) can turn by more than ``min_angle_deg`` over
    the detection window and yet by only ~10 degrees between the runs, and it is not a corner of
    the floor plan.

    Parameters
    ----------
    aligned : (n, 2) array
        The map, aligned onto ``truth`` (see :func:`.metrics.align_trajectory`).
    truth : (n, 2) array
        Ground-truth positions (metres) of the same scans, n >= 3.
    corners : (m,) int array or None
        Corner indices; None detects them with :func:`detect_corners` (``window_m`` and
        ``detect_kw``, e.g. ``min_angle_deg``, are passed on).
    window_m : float
        Half length of a run (metres), > 0.
    gap_m : float
        Arc length left out on either side of the corner (metres), >= 0.
    min_true_deg : float or None
        Smallest ground-truth corner angle between the runs, in [0, 180]; None = the detection
        threshold (``min_angle_deg``, default 50) when the corners are detected here, 0 (keep
        every corner) when ``corners`` is given.

    Returns
    -------
    dict
        ``corners`` (int array of corners used), ``true_deg``, ``estimated_deg``,
        ``abs_error_deg`` (arrays), ``mean_abs_error_deg`` (float, nan when no corner),
        ``n_corners`` and ``n_within_20deg`` (ints).
    """
    aligned = _as_path("aligned", aligned)
    truth = _as_path("truth", truth)
    if aligned.shape != truth.shape:
        raise WifiSlamError(f"aligned {aligned.shape} and truth {truth.shape} differ in length")
    window_m = _check_positive("window_m", window_m)
    gap_m = _check_positive("gap_m", gap_m, allow_zero=True)
    if min_true_deg is None:
        min_true_deg = (float(detect_kw.get("min_angle_deg", _MIN_ANGLE_DEG)) if corners is None
                        else 0.0)
    min_true_deg = float(min_true_deg)
    if not 0.0 <= min_true_deg <= 180.0:
        raise WifiSlamError(f"min_true_deg must lie in [0, 180], got {min_true_deg}")
    if corners is None:
        corners = detect_corners(truth, window_m=window_m, **detect_kw)
    corners = np.asarray(corners)
    if corners.ndim != 1 or (corners.size and not np.issubdtype(corners.dtype, np.integer)):
        raise WifiSlamError(f"corners must be a 1-D integer array, got {corners!r}")
    if corners.size and (corners.min() < 0 or corners.max() >= len(truth)):
        raise WifiSlamError(f"corners must be indices in [0, {len(truth)}), got {corners}")
    s = _arc_length(truth)
    used, true_deg, est_deg = [], [], []
    for c in corners:
        lo, hi = s[c] - gap_m, s[c] + gap_m
        before = np.flatnonzero((s >= lo - 2.0 * window_m) & (s <= lo))
        after = np.flatnonzero((s >= hi) & (s <= hi + 2.0 * window_m))
        if before.size < 3 or after.size < 3:
            continue
        true_c, est_c = (float(_angle_deg(_direction(path[before]), _direction(path[after])))
                         for path in (truth, aligned))
        if true_c < min_true_deg:
            continue
        used.append(int(c))
        true_deg.append(true_c)
        est_deg.append(est_c)
    true_arr, est_arr = np.array(true_deg, dtype=float), np.array(est_deg, dtype=float)
    err = np.abs(est_arr - true_arr)
    return {
        "corners": np.array(used, dtype=int),
        "true_deg": true_arr,
        "estimated_deg": est_arr,
        "abs_error_deg": err,
        "mean_abs_error_deg": float(err.mean()) if err.size else float("nan"),
        "n_corners": len(used),
        "n_within_20deg": int(np.sum(err <= 20.0)),
    }
