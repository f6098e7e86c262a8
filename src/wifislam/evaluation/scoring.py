"""Scores of a fitted model against ground truth: the training map's ATE, the held-out scans'
errors (:func:`held_out_scores`), and the guard that the truth is in the training data's frame.

Every error is in metres; every error block is a small dictionary (``{"rmse", "mean", "median",
"p90", ...}``, the keys of :func:`~wifislam.evaluation.metrics.absolute_trajectory_error` and
:func:`~wifislam.evaluation.metrics.error_stats`), as the JSON records hold it. A model here is a
fitted estimator of :mod:`wifislam.models` (``latent_map``, ``train_positions_``, ``map_dims_``,
``allows_mirror``, ``map_in_metres``); a localization is its
:class:`~wifislam.models.base.Localization` of a trace.
"""

from __future__ import annotations

import numpy as np

from .metrics import absolute_trajectory_error, error_stats, umeyama

__all__ = ["held_out_scores", "map_position_error", "training_ate", "training_ate_in_metres",
           "check_frame", "error_summary"]


def _ate(latent_2d, truth, allow_reflection=True, with_scale=True):
    """The ATE block of ``latent_2d`` against ``truth``, or None where it is undefined: fewer than
    3 scans with both, or, for an alignment with scale, a map whose points all coincide
    (collapsed: no scale exists; the model's ``degenerate_`` says why)."""
    ok = np.isfinite(latent_2d).all(1) & np.isfinite(truth).all(1)
    if ok.sum() < 3 or (with_scale and not np.ptp(latent_2d[ok], axis=0).any()):
        return None
    ate = absolute_trajectory_error(latent_2d[ok], truth[ok], allow_reflection=allow_reflection,
                                    with_scale=with_scale)
    return {k: float(ate[k]) for k in ("rmse", "mean", "median", "p90")} | {
        "reflected": bool(ate.get("reflected", False))
    }


def training_ate(model, metric: bool = False) -> dict | None:
    """ATE of the training latent map (the two map dimensions) against the training truth.

    metric=False: the latent coordinates themselves (a similarity transform of the latent
    trajectory); metric=True: the map in the kernel's metric (each dimension / lengthscale).
    The mirror image is considered only for a latent map, never for a map in metres.
    """
    if model.train_positions_ is None:
        return None
    return _ate(model.latent_map(metric=metric), model.train_positions_,
                allow_reflection=model.allows_mirror)


def training_ate_in_metres(model) -> dict:
    """For a map in metres (``model.map_in_metres``: ``odometry=True``, graphslam): the training
    map's ATE after the best rigid transform (rotation and translation: no scale, no mirror
    image), ``{"rigid": ...}``, and, when anchors or a floor plan put it in the building's
    frame, with no alignment at all, ``{"absolute": ...}`` (its ``frame``: what placed it). Empty without ground truth or for a latent map."""
    if model.train_positions_ is None or not getattr(model, "map_in_metres", False):
        return {}
    X, T = np.asarray(model.latent_mean_, float), np.asarray(model.train_positions_, float)
    out = {"rigid": _ate(X, T, allow_reflection=False, with_scale=False)}
    if model.anchored_:  # in the building's frame (anchors, a floor plan)
        ok = np.isfinite(T).all(1)
        err = np.linalg.norm(X[ok] - T[ok], axis=1)
        out["absolute"] = {"rmse": float(np.sqrt(np.mean(err**2))), **error_stats(err),
                           "frame": model.frame_source_}
    return out


def check_frame(model, positions) -> str | None:
    """A warning text when ``positions`` (a new trace's ground truth) look like another frame.

    The nearest-neighbour error compares a new trace's ground truth with the training scans'
    ground truth, so both must be in one coordinate frame. Two data sets of one building often
    share APs but not the frame (e.g. the UW ``uw-floor.txt`` in local metres and the ``.slam``
    files in a projected frame with offsets of 10^5 m). Returns None when the frames plausibly
    agree (or nothing can be said), else the reason; the caller decides whether to warn.
    """
    train = model.train_positions_
    if train is None or positions is None:
        return None
    train = np.asarray(train, float)
    test = np.asarray(positions, float)
    train = train[np.isfinite(train).all(1)]
    test = test[np.isfinite(test).all(1)]
    if len(train) < 2 or len(test) < 1:
        return None
    lo, hi = train.min(0), train.max(0)
    diag = float(np.linalg.norm(hi - lo))
    pad = max(diag, 1.0)  # generous: a new walk may go beyond the training walk
    outside = np.any((test < lo - pad) | (test > hi + pad), axis=1)
    if outside.mean() <= 0.5:
        return None
    centre_dist = float(np.linalg.norm(np.median(test, 0) - (lo + hi) / 2))
    return (f"the ground truth of this trace lies {centre_dist:.4g} m from the model's training "
            f"area ({diag:.3g} m across): probably another coordinate frame, so the "
            "nearest-scan errors (nn_error_m) are meaningless; ate_m (after alignment) still holds")


def error_summary(localization, exclude=None) -> dict | None:
    """``{"mean", "median", "p90", "n"}`` of the finite errors of the placed scans (less those
    where ``exclude`` is True), or None."""
    if localization.errors is None:
        return None
    keep = localization.placed if exclude is None else localization.placed & ~np.asarray(exclude)
    e = localization.errors[keep]
    e = e[np.isfinite(e)]
    if e.size == 0:
        return None
    stats = error_stats(e)
    return {k: stats[k] for k in ("mean", "median", "p90", "n")}


def map_position_error(model, localization, truth) -> tuple[dict | None, str]:
    """For a map in metres: the error of the localized scans' map positions against ``truth``
    (n, 2) metres, in the map's own frame, and how that frame meets the truth's.

    With anchors the map is in the building's frame: no alignment. Otherwise the map is put
    in the truth's frame by the one rigid transform (rotation and translation, no scale, no
    mirror) that best aligns the *training* map onto the training truth, never by aligning the
    new scans themselves. Returns ``({"rmse", "mean", "median", "p90", "n"} or None, frame)``.
    """
    xy = model.latent_map(localization.latent_mean)
    if model.anchored_:
        frame = f"the building's frame ({model.frame_source_}): no alignment"
    else:
        X = model.latent_map()
        T = np.asarray(model.train_positions_, float) if model.train_positions_ is not None \
            else np.full_like(X, np.nan)
        ok = np.isfinite(X).all(1) & np.isfinite(T).all(1)
        if ok.sum() < 3:
            return None, "no training truth to put the map in the truth's frame"
        xy = umeyama(X[ok], T[ok], with_scale=False, allow_reflection=False).apply(xy)
        frame = "the training map's rigid alignment onto its truth (no scale, no mirror)"
    truth = np.asarray(truth, float)
    keep = localization.placed & np.isfinite(xy).all(1) & np.isfinite(truth).all(1)
    if not keep.any():
        return None, frame
    err = np.linalg.norm(xy[keep] - truth[keep], axis=1)
    stats = error_stats(err)
    return ({"rmse": float(np.sqrt(np.mean(err ** 2))),
             **{k: float(stats[k]) for k in ("mean", "median", "p90")}, "n": int(err.size)},
            frame)


def held_out_scores(model, trace, localization) -> dict:
    """The scores of ``localization`` (``model``'s localization of ``trace``, a trace of held-out
    scans with ground truth ``trace.positions`` (n, 2) metres), keyed as the fields of
    :class:`~wifislam.workflow.records.Evaluation`:

    * ``nn_error_m``: the paper's protocol (nearest training latent point's ground truth) over
      the placed scans with ground truth, ``{"mean", "median", "p90"}``; None when the training
      data had no ground truth;
    * ``ate_m``: absolute trajectory error of the trace's inferred 2-D latent trajectory (the two
      map dimensions) after the best similarity transform (Umeyama; the mirror image allowed
      where ``model.allows_mirror``) onto its ground truth;
    * ``ate_metric_m``: the same for the map in the kernel's metric (dimension / lengthscale);
    * ``train_ate_m``, ``train_ate_metric_m``: the same for the training trajectory;
    * for a map in metres, ``map_error_m`` and ``map_frame`` (:func:`map_position_error`): the
      localized scans' error in the map's own frame, the headline; the kernel-metric ATEs are
      None there;
    * ``map_dims`` (the two latent dimensions drawn as the map) and ``map_note`` (in words).

    The caller leaves the training scans out of ``trace`` first
    (:func:`~wifislam.evaluation.overlap.training_overlap`): they would be scored against
    themselves.
    """
    if model.train_positions_ is None:
        nn = None
    else:
        nn = error_summary(localization)
        if nn is not None:
            nn.pop("n")
    i, j = model.map_dims_
    metres = bool(getattr(model, "map_in_metres", False))
    map_error, map_frame = map_position_error(model, localization, trace.positions) if metres \
        else (None, None)
    return {
        "nn_error_m": nn,
        "ate_m": _ate(model.latent_map(localization.latent_mean), trace.positions,
                      allow_reflection=model.allows_mirror),
        "ate_metric_m": None if metres else _ate(model.latent_map(localization.latent_mean,
                                                                  metric=True), trace.positions),
        "train_ate_m": training_ate(model),
        "train_ate_metric_m": None if metres else training_ate(model, metric=True),
        "map_error_m": map_error,
        "map_frame": map_frame,
        "map_dims": [int(i), int(j)],
        "map_note": ("a map in metres (x, y)" if metres else
                     f"2-D map = latent dimensions {i + 1} and {j + 1} (the two of "
                     f"{model.latent_dim_} that spread the scans most in the kernel's metric)"
                     if model.latent_dim_ > 2 else "2-D latent space"),
    }
