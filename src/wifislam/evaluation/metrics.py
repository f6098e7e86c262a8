"""Evaluation metrics: localization errors, the nearest-neighbour protocol, similarity alignment.

All functions are pure (no state, no randomness) and work on plain numpy arrays.

Two ways of scoring a latent map against ground truth
-----------------------------------------------------
*Localization error* (:func:`nearest_neighbour_positions`, :func:`nn_localization_errors`).
    The protocol of Ferris, Fox and Lawrence (2007), used in section 5 of the DGLVM paper: a test
    scan is mapped to its latent point, the nearest *training* latent point is found, and that
    training scan's ground-truth position is the estimate. The latent map needs no alignment to
    metric coordinates; only its neighbourhoods matter. (An "embedding" that merely keeps the signal
    neighbourhoods, e.g. the identity on the signals, therefore scores exactly like labelled kNN
    fingerprinting with k = 1.)
*Trajectory error* (:func:`absolute_trajectory_error`).
    The latent trajectory is aligned to the ground truth by the least-squares similarity transform
    (:func:`umeyama`), then the per-point distances are summarised. This is the absolute pose error
    (APE) of the ``evo`` tool with Sim(3) alignment (``evo_ape ... -as``), restricted to positions.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import WifiSlamError
from ..models.neighbours import nearest_points

__all__ = [
    "error_stats",
    "error_cdf",
    "nearest_neighbour_positions",
    "nn_localization_errors",
    "SimilarityTransform",
    "umeyama",
    "align_trajectory",
    "absolute_trajectory_error",
]


def _as_matrix(name: str, a, n_cols: int | None = None) -> np.ndarray:
    """Validate a finite 2-D float array, optionally with ``n_cols`` columns."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2:
        raise WifiSlamError(f"{name} must be a 2-D array, got shape {a.shape}")
    if n_cols is not None and a.shape[1] != n_cols:
        raise WifiSlamError(f"{name} must have {n_cols} columns, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise WifiSlamError(f"{name} contains NaN or infinite values")
    return a


def error_stats(errors) -> dict:
    """Summary statistics of localization errors.

    Parameters
    ----------
    errors : (n,) array
        Non-negative, finite errors (metres), n >= 1.

    Returns
    -------
    dict
        ``mean``, ``median``, ``p90`` (90th percentile, numpy's linear interpolation), ``max`` as
        floats and ``n`` (int).
    """
    e = np.asarray(errors, dtype=float).ravel()
    if e.size == 0:
        raise WifiSlamError("error_stats needs at least one error")
    if not np.all(np.isfinite(e)):
        raise WifiSlamError("errors contain NaN or infinite values")
    return {
        "mean": float(e.mean()),
        "median": float(np.median(e)),
        "p90": float(np.percentile(e, 90)),
        "max": float(e.max()),
        "n": int(e.size),
    }


def error_cdf(errors) -> tuple[np.ndarray, np.ndarray]:
    """Empirical cumulative distribution of errors.

    Parameters
    ----------
    errors : (n,) array

    Returns
    -------
    sorted_errors : (n,) array
        The errors in increasing order.
    cumulative_fraction : (n,) array
        ``(1, 2, ..., n) / n``: the fraction of errors ``<=`` each sorted error (ends at 1).
    """
    e = np.asarray(errors, dtype=float).ravel()
    if e.size == 0:
        raise WifiSlamError("error_cdf needs at least one error")
    if not np.all(np.isfinite(e)):
        raise WifiSlamError("errors contain NaN or infinite values")
    return np.sort(e), np.arange(1, e.size + 1) / e.size


def nearest_neighbour_positions(
    train_latent, train_positions, test_latent, metric_weights=None
) -> tuple[np.ndarray, np.ndarray]:
    """Position estimates by the nearest training latent point (Ferris, Fox and Lawrence 2007).

    Distances are ``d(a, b)^2 = sum_k w_k (a_k - b_k)^2``; with ``metric_weights=None`` all
    ``w_k = 1`` (Euclidean). Weights such as ARD relevances (inverse squared length scales) give a
    latent distance scaled as the model sees it. Ties go to the lowest training index.

    Parameters
    ----------
    train_latent : (n, q) array
    train_positions : (n, 2) array
        Ground truth of the training scans (any number of columns is accepted).
    test_latent : (m, q) array
    metric_weights : (q,) array of non-negative floats, optional

    Returns
    -------
    positions : (m, 2) array
        ``train_positions[index]``.
    index : (m,) int array
        Index of the nearest training point for each test point.
    """
    train_latent = _as_matrix("train_latent", train_latent)
    q = train_latent.shape[1]
    test_latent = _as_matrix("test_latent", test_latent, q)
    train_positions = np.asarray(train_positions, dtype=float)
    if train_positions.ndim != 2 or train_positions.shape[0] != train_latent.shape[0]:
        raise WifiSlamError(
            f"train_positions must have shape ({train_latent.shape[0]}, 2), "
            f"got {train_positions.shape}"
        )
    if train_latent.shape[0] == 0:
        raise WifiSlamError("nearest_neighbour_positions needs at least one training point")
    if metric_weights is not None:
        w = np.asarray(metric_weights, dtype=float).ravel()
        if w.shape != (q,):
            raise WifiSlamError(f"metric_weights must have shape ({q},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise WifiSlamError("metric_weights must be finite and non-negative")
    index = nearest_points(train_latent, test_latent,
                           None if metric_weights is None else w)  # the models' one search
    return train_positions[index], index


def nn_localization_errors(
    train_latent, train_positions, test_latent, test_positions, metric_weights=None
) -> np.ndarray:
    """Localization errors of the nearest-neighbour protocol.

    Parameters
    ----------
    train_latent : (n, q) array
    train_positions : (n, 2) array
    test_latent : (m, q) array
    test_positions : (m, 2) array
        Ground truth of the test scans.
    metric_weights : (q,) array, optional
        See :func:`nearest_neighbour_positions`.

    Returns
    -------
    errors : (m,) array
        Euclidean distance (metres) between each estimate and the true test position.
    """
    estimates, _ = nearest_neighbour_positions(
        train_latent, train_positions, test_latent, metric_weights
    )
    test_positions = np.asarray(test_positions, dtype=float)
    if test_positions.shape != estimates.shape:
        raise WifiSlamError(
            f"test_positions must have shape {estimates.shape}, got {test_positions.shape}"
        )
    return np.linalg.norm(estimates - test_positions, axis=1)


@dataclasses.dataclass(frozen=True)
class SimilarityTransform:
    """``x -> scale * rotation @ x + translation``.

    Attributes
    ----------
    rotation : (d, d) array
        Orthogonal; ``det = +1`` unless a reflection was allowed and chosen (then ``det = -1``).
    translation : (d,) array
    scale : float
    """

    rotation: np.ndarray
    translation: np.ndarray
    scale: float

    @property
    def reflected(self) -> bool:
        """True when ``rotation`` is an improper rotation (contains a reflection)."""
        return bool(np.linalg.det(self.rotation) < 0)

    def apply(self, points) -> np.ndarray:
        """Transform points (n, d) -> (n, d) (a single point (d,) -> (d,))."""
        points = np.asarray(points, dtype=float)
        return self.scale * points @ self.rotation.T + self.translation


def umeyama(
    source, target, with_scale: bool = True, allow_reflection: bool = False
) -> SimilarityTransform:
    """Least-squares similarity transform mapping ``source`` onto ``target`` (Umeyama 1991).

    Minimises ``(1/n) sum_i |target_i - (s R source_i + t)|^2`` over rotations ``R``, translations
    ``t`` and (if ``with_scale``) scales ``s > 0``. With means ``mu_x, mu_y``, source variance
    ``sigma_x^2 = (1/n) sum |x_i - mu_x|^2`` and cross-covariance
    ``Sigma = (1/n) sum (y_i - mu_y)(x_i - mu_x)^T = U D V^T`` (SVD), the solution is
    (S. Umeyama, "Least-squares estimation of transformation parameters between two point
    patterns", IEEE TPAMI 13(4):376-380, 1991, eqs. 40-42)::

        R = U S V^T,   s = tr(D S) / sigma_x^2,   t = mu_y - s R mu_x,

    with ``S = diag(1, ..., 1, -1)`` when ``det(U) det(V) < 0`` and ``S = I`` otherwise. That ``S``
    is the *reflection fix*: it keeps ``det R = +1`` (a proper rotation), which the plain SVD
    solution of orthogonal Procrustes does not guarantee.

    ``allow_reflection=True`` drops the fix (``S = I``): ``R`` is then the best *orthogonal* matrix,
    possibly with ``det R = -1``. This is the right choice for latent maps, which have no
    handedness: a GPLVM's latent space is defined only up to rotation *and* mirroring (the bound is
    invariant to ``X -> X Q`` for any orthogonal ``Q``), so a correct map may come out as the mirror
    image of the floor plan. Because ``O(d)`` contains both the proper rotations and the mirrored
    ones, this single solution is the better of "align the map" and "align its mirror image".

    Parameters
    ----------
    source, target : (n, d) arrays
        Corresponding points; ``source`` must not be all one point.
    with_scale : bool
        Estimate ``s``; otherwise ``s = 1`` (rigid / Euclidean alignment).
    allow_reflection : bool
        Allow ``det R = -1`` (see above).

    Returns
    -------
    SimilarityTransform
    """
    x = _as_matrix("source", source)
    y = _as_matrix("target", target)
    if x.shape != y.shape:
        raise WifiSlamError(f"source and target shapes differ: {x.shape} vs {y.shape}")
    n, d = x.shape
    if n == 0:
        raise WifiSlamError("umeyama needs at least one point pair")
    mu_x, mu_y = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mu_x, y - mu_y
    var_x = np.sum(xc**2) / n
    if with_scale and var_x <= 1e-300:
        raise WifiSlamError("umeyama: source points are all identical; the scale is undefined")
    sigma = yc.T @ xc / n  # (d, d)
    u, dvals, vt = np.linalg.svd(sigma)
    signs = np.ones(d)
    if not allow_reflection and np.linalg.det(u) * np.linalg.det(vt) < 0:
        signs[-1] = -1.0
    rotation = (u * signs) @ vt
    scale = float(np.sum(dvals * signs) / var_x) if with_scale else 1.0
    translation = mu_y - scale * rotation @ mu_x
    return SimilarityTransform(rotation=rotation, translation=translation, scale=scale)


def align_trajectory(
    latent_2d, truth, allow_reflection: bool = True, with_scale: bool = True
) -> tuple[np.ndarray, SimilarityTransform, bool]:
    """Align a latent trajectory to ground truth by the least-squares similarity.

    A latent map has no handedness (see :func:`umeyama`), so by default both the map and its mirror
    image are considered and the better fit is kept; ``reflected`` says whether the mirror won.

    Parameters
    ----------
    latent_2d : (n, d) array
        Latent coordinates (usually the two map dimensions, a model's ``map_dims_``).
    truth : (n, d) array
        Ground-truth positions of the same scans.
    allow_reflection : bool
    with_scale : bool

    Returns
    -------
    aligned : (n, d) array
        ``transform.apply(latent_2d)``.
    transform : SimilarityTransform
    reflected : bool
    """
    transform = umeyama(latent_2d, truth, with_scale=with_scale, allow_reflection=allow_reflection)
    aligned = transform.apply(np.asarray(latent_2d, dtype=float))
    return aligned, transform, transform.reflected


def absolute_trajectory_error(
    latent_2d, truth, allow_reflection: bool = True, with_scale: bool = True
) -> dict:
    """Absolute trajectory error after similarity alignment (``evo_ape`` with ``-as``).

    Parameters
    ----------
    latent_2d : (n, d) array
    truth : (n, d) array
    allow_reflection, with_scale : bool
        See :func:`align_trajectory`.

    Returns
    -------
    dict
        ``rmse``, ``mean``, ``median``, ``p90``, ``max`` (metres, floats), ``n``, the per-point
        ``errors`` (n,), the ``aligned`` trajectory (n, d), the ``transform``
        (:class:`SimilarityTransform`) and ``reflected`` (bool).
    """
    aligned, transform, reflected = align_trajectory(
        latent_2d, truth, allow_reflection=allow_reflection, with_scale=with_scale
    )
    errors = np.linalg.norm(aligned - np.asarray(truth, dtype=float), axis=1)
    out = error_stats(errors)
    out["rmse"] = float(np.sqrt(np.mean(errors**2)))
    out.update(errors=errors, aligned=aligned, transform=transform, reflected=reflected)
    return out
