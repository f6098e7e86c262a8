"""Scoring a fitted model on a trace with ground truth: NN error and map ATE (:func:`evaluate`),
and which scans of a trace the model was trained on (:func:`training_overlap`).

>>> import wifislam
>>> trace = wifislam.load("uw-floor.txt")                           # doctest: +SKIP
>>> model = wifislam.DGLVM(latent_dim=2).fit(trace.train)           # doctest: +SKIP
>>> loc = model.localize(trace.test)                                # doctest: +SKIP
>>> wifislam.evaluate(model, trace.test).nn_error_m                 # doctest: +SKIP
"""

from __future__ import annotations

import warnings

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..evaluation.metrics import absolute_trajectory_error, error_stats
from .records import Evaluation

__all__ = ["evaluate", "map_position_error", "training_ate", "training_ate_in_metres",
           "check_frame", "error_summary", "training_overlap"]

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
    image), ``{"rigid": ...}``, and, when anchors put it in the building's frame, with no
    alignment at all, ``{"absolute": ...}``. Empty without ground truth or for a latent map."""
    if model.train_positions_ is None or not getattr(model, "map_in_metres", False):
        return {}
    X, T = np.asarray(model.latent_mean_, float), np.asarray(model.train_positions_, float)
    out = {"rigid": _ate(X, T, allow_reflection=False, with_scale=False)}
    odo = getattr(model, "odometry_", None)
    if odo is not None and odo.n_anchors:
        ok = np.isfinite(T).all(1)
        err = np.linalg.norm(X[ok] - T[ok], axis=1)
        out["absolute"] = {"rmse": float(np.sqrt(np.mean(err**2))), **error_stats(err)}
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


def training_overlap(model, trace: ScanTrace) -> np.ndarray:
    """(n,) bool: the scans of ``trace`` that are among ``model``'s training scans.

    A scan is identified by its content: its time and its readings of the model's APs (the hash
    of :func:`wifislam.models.base.scan_hashes`, kept in ``train_scan_hashes_`` at fit time), so
    a renamed copy of the training file, or its scans in another AP order, are recognised. A
    model saved without the hashes identifies a scan by its walk's name and its time (to the
    microsecond). Localizing a training scan finds itself (error 0 m by construction), so such
    scans must not be scored as held-out data.
    """
    hashes = getattr(model, "train_scan_hashes_", None)
    if hashes is not None:
        from ..models.base import scan_hashes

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
    from ..evaluation.metrics import umeyama

    xy = model.latent_map(localization.latent_mean)
    if model.anchored_:
        frame = "the building's frame (anchors): no alignment"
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


def evaluate(model, trace: ScanTrace, localization=None) -> Evaluation:
    """Metrics of ``model`` on a trace with ground truth, as an :class:`~.records.Evaluation`.

    * ``nn_error_m``: the paper's protocol (nearest training latent point's ground truth) over
      the placed scans with ground truth; None when the training data had no ground truth;
    * ``ate_m``: absolute trajectory error of the test trace's inferred 2-D latent trajectory
      (the two map dimensions) after the best similarity transform (Umeyama, mirror
      allowed) onto its ground truth;
    * ``ate_metric_m``: the same for the map in the kernel's metric (dimension / lengthscale);
    * ``train_ate_m``, ``train_ate_metric_m``: the same for the training trajectory;
    * for a map in metres, ``map_error_m`` (:func:`map_position_error`): the localized scans'
      error in the map's own frame, the headline; the kernel-metric ATEs are None there.

    Scans that are among the model's training scans (:func:`training_overlap`) are left out of
    every test metric: they would be scored against themselves.

    Raises :class:`~wifislam.errors.WifiSlamError` when the trace has no ground truth, when every
    scan is a training scan, or when no scan could be placed (none shares an AP with the model).
    Warns (``UserWarning``) when some scans are training scans, and when the trace's ground truth
    seems to be in another frame than the training data's.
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
    if model.train_positions_ is None:
        nn = None
    else:
        nn = error_summary(loc)
        if nn is not None:
            nn.pop("n")
    i, j = model.map_dims_
    metres = bool(getattr(model, "map_in_metres", False))
    map_error, map_frame = map_position_error(model, loc, trace.positions) if metres \
        else (None, None)
    return Evaluation(
        trace=trace.name,
        method=model.method,
        n_scans=int(trace.n_scans),
        n_placed=int(placed.sum()),
        n_training_scans_left_out=int(overlap.sum()),
        nn_error_m=nn,
        ate_m=_ate(model.latent_map(loc.latent_mean), trace.positions,
                   allow_reflection=model.allows_mirror),
        ate_metric_m=None if metres else _ate(model.latent_map(loc.latent_mean, metric=True),
                                              trace.positions),
        train_ate_m=training_ate(model),
        train_ate_metric_m=None if metres else training_ate(model, metric=True),
        map_error_m=map_error,
        map_frame=map_frame,
        map_dims=[int(i), int(j)],
        map_note=("a map in metres (x, y)" if metres else
                  f"2-D map = latent dimensions {i + 1} and {j + 1} (the two of "
                  f"{model.latent_dim_} that spread the scans most in the kernel's metric)"
                  if model.latent_dim_ > 2 else "2-D latent space"),
        warning=reason,
    )
