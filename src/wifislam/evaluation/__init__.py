"""Evaluation against ground truth: localization errors, alignment, trajectory error, corner angles."""

from .corners import corner_angles, detect_corners
from .metrics import (
    SimilarityTransform,
    absolute_trajectory_error,
    align_trajectory,
    error_cdf,
    error_stats,
    nearest_neighbour_positions,
    nn_localization_errors,
    umeyama,
)

__all__ = [
    "error_stats",
    "error_cdf",
    "nearest_neighbour_positions",
    "nn_localization_errors",
    "SimilarityTransform",
    "umeyama",
    "align_trajectory",
    "absolute_trajectory_error",
    "corner_angles",
    "detect_corners",
]
