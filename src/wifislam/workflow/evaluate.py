"""Evaluating a fitted model on a trace with ground truth: :func:`evaluate`, the
:class:`~.records.Evaluation` record that ``wifislam evaluate`` writes as ``evaluation.json``.

The scores themselves are :func:`wifislam.evaluation.scoring.held_out_scores`; this module
leaves the training scans out, localizes, warns and raises.

>>> import wifislam
>>> trace = wifislam.load("uw-floor.txt")                           # doctest: +SKIP
>>> model = wifislam.DGLVM(latent_dim=2).fit(trace.train)           # doctest: +SKIP
>>> wifislam.evaluate(model, trace.test).nn_error_m                 # doctest: +SKIP
"""

from __future__ import annotations

import warnings

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..evaluation.overlap import training_overlap
from ..evaluation.scoring import check_frame, held_out_scores
from .records import Evaluation

__all__ = ["evaluate"]


def evaluate(model, trace: ScanTrace, localization=None) -> Evaluation:
    """Metrics of ``model`` on a trace with ground truth, as an :class:`~.records.Evaluation`
    (the scores: :func:`~wifislam.evaluation.scoring.held_out_scores`; ``localization``: the
    model's localization of ``trace``, computed here when None).

    Scans that are among the model's training scans
    (:func:`~wifislam.evaluation.overlap.training_overlap`) are left out of every test metric:
    they would be scored against themselves.

    Raises :class:`~wifislam.errors.WifiSlamError` when the trace has no ground truth, when every
    scan is a training scan, or when no scan could be placed (none shares an AP with the model).
    Warns (``UserWarning``) when some scans are training scans, and when the trace's ground truth
    seems to be in another frame than the training data's
    (:func:`~wifislam.evaluation.scoring.check_frame`).
    """
    if trace.positions is None or not trace.has_ground_truth:
        raise WifiSlamError(f"trace '{trace.name}' has no ground truth; evaluate needs it")
    overlap = training_overlap(model, trace)
    if overlap.all():
        raise WifiSlamError(
            f"all {trace.n_scans} scans of '{trace.name}' are the model's training scans: nothing "
            "is held out, and each would be scored against itself (0 m). Evaluate another walk, "
            "or fit on part of the data (a file's 'train' split, or some of the walks)")
    if overlap.any():
        warnings.warn(f"{int(overlap.sum())} of the {trace.n_scans} scans of '{trace.name}' are "
                      "the model's training scans; they are left out of the evaluation",
                      stacklevel=2)
        trace = trace.subset(~overlap)
        if localization is not None:
            localization = localization.subset(~overlap)
    loc = localization if localization is not None else model.localize(trace)
    placed = loc.placed
    if not placed.any():
        raise WifiSlamError(f"none of the {trace.n_scans} scans of '{trace.name}' shares an AP "
                            "with the model; nothing to evaluate")
    reason = check_frame(model, trace.positions)
    if reason:
        warnings.warn(reason, stacklevel=2)
    return Evaluation(
        trace=trace.name,
        method=model.method,
        n_scans=int(trace.n_scans),
        n_placed=int(placed.sum()),
        n_training_scans_left_out=int(overlap.sum()),
        **held_out_scores(model, trace, loc),
        warning=reason,
    )
