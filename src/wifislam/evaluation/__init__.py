"""Scores of a fitted map: against ground truth, and the label-free diagnosis of its walks.

==================  ===========================================================================
:mod:`.metrics`     localization errors, the nearest-neighbour protocol, Umeyama alignment, ATE
:mod:`.corners`     the corner-angle error of an aligned map
:mod:`.tum`         trajectories in the TUM format (for ``evo``)
:mod:`.scoring`     a fitted model's scores: training map ATE, held-out scans' errors, the frame
                    check
:mod:`.overlap`     which scans of a trace are the model's training scans
:mod:`.run_scores`  the score blocks of one run of the paper's experiment
:mod:`.map_scores`  the scores of a joint map of several walks (phone walks)
:mod:`.comparison`  two methods compared by their errors over the same seeds
:mod:`.diagnosis`   which walks a fit joined into one map (no ground truth)
==================  ===========================================================================

Functions of arrays and fitted models; nothing here reads or writes a run folder or draws.
"""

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
