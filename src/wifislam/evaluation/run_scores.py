"""The score blocks of one run of the paper's experiment (section 5: fit on one lap, localize the
other), as the JSON of ``results.json`` holds them.

Every block is a small dictionary of plain floats and ints (metres, or degrees for the corners):

* :func:`nn_error_block`: the localization errors' ``{"mean", "median", "p90"}``;
* :func:`ate_block`: a 2-D map's absolute trajectory error after the best similarity transform,
  ``{"rmse", "mean", "median", "p90"}``;
* :func:`corner_block`: the corner-angle error of the aligned map
  (:func:`~wifislam.evaluation.corners.corner_angles`), or None where the truth has no corner.
"""

from __future__ import annotations

import numpy as np

from .corners import corner_angles
from .metrics import absolute_trajectory_error, align_trajectory, error_stats

__all__ = ["nn_error_block", "ate_block", "corner_block"]


def nn_error_block(errors) -> dict:
    """``{"mean", "median", "p90"}`` (metres) of the (n,) finite localization errors ``errors``
    (:func:`~.metrics.error_stats`, which raises on an empty or non-finite one)."""
    s = error_stats(errors)
    return {k: float(s[k]) for k in ("mean", "median", "p90")}


def ate_block(latent, truth, allow_reflection=True) -> dict:
    """``{"rmse", "mean", "median", "p90"}`` (metres): the ATE of the map ``latent`` (n, 2)
    against ``truth`` (n, 2) metres over the rows where both are finite, after the best
    similarity transform (the mirror image allowed with ``allow_reflection``)."""
    ok = np.isfinite(latent).all(1) & np.isfinite(truth).all(1)
    a = absolute_trajectory_error(latent[ok], truth[ok], allow_reflection=allow_reflection)
    return {k: float(a[k]) for k in ("rmse", "mean", "median", "p90")}


def corner_block(latent, truth) -> dict | None:
    """The corner-angle error of the map ``latent`` (n, 2) after its similarity alignment onto
    ``truth`` (n, 2) metres, over the rows where both are finite: ``{"mean_abs_error_deg",
    "n_corners", "n_within_20deg", "true_deg", "estimated_deg"}`` (the angles per corner, in
    degrees to 0.1), or None where the truth has no corner."""
    ok = np.isfinite(latent).all(1) & np.isfinite(truth).all(1)
    aligned = align_trajectory(latent[ok], truth[ok])[0]
    c = corner_angles(aligned, truth[ok])
    if c["n_corners"] == 0:
        return None
    return {"mean_abs_error_deg": float(c["mean_abs_error_deg"]), "n_corners": int(c["n_corners"]),
            "n_within_20deg": int(c["n_within_20deg"]),
            "true_deg": c["true_deg"].round(1).tolist(),
            "estimated_deg": c["estimated_deg"].round(1).tolist()}
