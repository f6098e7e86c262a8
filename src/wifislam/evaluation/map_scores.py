"""Scores of one joint map of several walks against their ground truth (:func:`score_map`).

A joint map puts every scan of several walks in one frame: latent units (a WiFi-only map) or
metres (a map fused with the walks' odometry). Every number is in metres unless named otherwise:

* ``ate_sim_m``: RMS error of the joint map after the best similarity transform (Umeyama;
  mirroring allowed for a map in latent units only); ``ate_rigid_m``: after the best rigid
  transform (maps in metres only, NaN otherwise);
* ``nil_m``: the no-information level, RMS distance of the truth from its centroid; ``ratio``
  = ``ate_sim_m / nil_m`` (1 = no better than putting every scan at the centre);
* ``walk_shape_m``: median over walks of each walk's part of the map rigidly aligned to its
  own truth (how much the method bent the walks; a map in latent units is first scaled by the
  joint similarity);
* ``joined``: share of walks **joined** to the main map, one definition for every method: a
  walk is joined when its RMS error under the joint similarity alignment is at most
  :data:`JOIN_FACTOR` x its own shape error + :data:`JOIN_SLACK_M`;
* ``corner_deg``: mean absolute corner-angle error (degrees) of the aligned map, corners
  detected on each walk's truth (:func:`wifislam.evaluation.corners.corner_angles`).
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError
from .corners import corner_angles
from .metrics import absolute_trajectory_error

__all__ = ["score_map", "JOIN_FACTOR", "JOIN_SLACK_M"]

#: a walk is joined to the main map when its RMS error under the joint similarity alignment is at
#: most JOIN_FACTOR x its own shape error + JOIN_SLACK_M (metres)
JOIN_FACTOR, JOIN_SLACK_M = 2.0, 3.0


def _rms(e) -> float:
    e = np.asarray(e, float)
    return float(np.sqrt(np.mean(e**2))) if e.size else float("nan")


def _rigid_errors(X, T) -> np.ndarray:
    if len(X) == 0:
        return np.zeros(0)
    return absolute_trajectory_error(X, T, allow_reflection=False, with_scale=False)["errors"]


def score_map(X, truth, segment, metric: bool, walk_names=None) -> dict:
    """The metrics of one joint map ``X`` (n, 2) against ``truth`` (n, 2) metres, NaN rows = no
    truth, with walks ``segment`` (n,) (walk indices; ``walk_names[w]`` names walk ``w``, its
    index as text without them); ``metric``: the map is in metres (module docstring).

    Returns a dict of the row's numbers (``ate_sim_m``, ``ate_rigid_m``, ``nil_m``, ``ratio``,
    ``reflected``, ``joined``, ``walk_shape_m``, ``corner_deg``, ``n_corners``, ``n_scored``,
    and ``walks``: per walk ``{"walk", "shape_m", "joint_m", "joined"}``) plus ``aligned``
    (n, 2; NaN where no truth), the map after the joint similarity alignment, for the figures.
    NaN where a number is undefined (no walk, no corner). Raises :class:`WifiSlamError` with
    fewer than 3 scans with both a map position and truth.
    """
    X, T = np.asarray(X, float), np.asarray(truth, float)
    seg = np.asarray(segment).reshape(-1)
    ok = np.isfinite(T).all(axis=1) & np.isfinite(X).all(axis=1)
    if ok.sum() < 3:
        raise WifiSlamError(f"only {int(ok.sum())} scans with ground truth; at least 3 are needed")
    Tk = T[ok]
    nil = _rms(np.linalg.norm(Tk - Tk.mean(0), axis=1))
    sim = absolute_trajectory_error(X[ok], Tk, allow_reflection=not metric)
    rigid = (absolute_trajectory_error(X[ok], Tk, allow_reflection=False, with_scale=False)["rmse"]
             if metric else float("nan"))
    aligned = np.full_like(X, np.nan)
    aligned[ok] = sim["aligned"]
    err = np.full(len(X), np.nan)
    err[ok] = sim["errors"]
    # shapes in metres: a metric map as it is, a latent one scaled by the joint similarity
    Xm = X if metric else aligned
    names = list(walk_names) if walk_names is not None else []
    walks, shapes, joint, joined, corner_err, n_corners = [], [], [], [], [], 0
    for w in np.unique(seg):
        k = ok & (seg == w)
        if not k.any():
            continue
        shape = _rms(_rigid_errors(Xm[k], T[k]))
        rms_w = _rms(err[k])
        walks.append(names[w] if w < len(names) else str(int(w)))
        shapes.append(shape)
        joint.append(rms_w)
        joined.append(bool(rms_w <= JOIN_FACTOR * shape + JOIN_SLACK_M))
        if k.sum() >= 3:
            c = corner_angles(aligned[k], T[k])
            corner_err.extend(c["abs_error_deg"].tolist())
            n_corners += c["n_corners"]
    return {
        "ate_sim_m": float(sim["rmse"]), "ate_rigid_m": float(rigid), "nil_m": nil,
        "ratio": float(sim["rmse"]) / nil if nil > 0 else float("nan"),
        "reflected": bool(sim["reflected"]),
        "joined": float(np.mean(joined)) if joined else float("nan"),
        "walk_shape_m": float(np.median(shapes)) if shapes else float("nan"),
        "corner_deg": float(np.mean(corner_err)) if corner_err else float("nan"),
        "n_corners": int(n_corners), "n_scored": int(ok.sum()),
        "walks": [{"walk": n, "shape_m": s, "joint_m": j, "joined": b}
                  for n, s, j, b in zip(walks, shapes, joint, joined)],
        "aligned": aligned,
    }
