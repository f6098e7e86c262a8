"""A walk's PDR track fitted to positions: rigidly, or robustly with a step factor.

:func:`place_track` places a new walk's track on a fitted map through its scans' WiFi placements
(Cauchy IRLS, each step in closed form), :func:`place_walk_tracks` every walk of a new trace
so; :func:`pdr_at_scans` gives each walk's track at its scans.
"""

from __future__ import annotations

import math

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from .odometry import STEP_SCALE_SD
from .factors import robust_loss

__all__ = ["place_track", "pdr_at_scans", "rigid_fit", "VAR_FLOOR", "MIN_TRACK_SCANS"]

#: smallest variance of a new scan's placement, m^2
VAR_FLOOR = 0.01
#: the fewest WiFi-placed scans of a new walk for its PDR track to be fitted to them
MIN_TRACK_SCANS = 5


def rigid_fit(P, X):
    """(theta, t) of the rotation + translation that best maps points P (k, 2) onto X (k, 2)
    about P's first point: ``X ~ R(theta) (P - P0) + t``."""
    theta, _, t = _weighted_fit(P - P[0], X, np.ones(len(P)))  # equal weights, no scale
    return theta, t


def pdr_at_scans(trace: ScanTrace) -> np.ndarray:
    """(n, 2) each walk's PDR track (:func:`wifislam.walks.pdr.pdr`) at its scans, NaN for the
    scans of a walk without inertial streams, or whose streams give no track."""
    from .pdr import pdr, positions_at

    out = np.full((trace.n_scans, 2), np.nan)
    for w, streams in enumerate(tuple(getattr(trace, "inertial", ()) or ())):
        rows = np.flatnonzero(trace.segment == w)
        if streams is None or rows.size == 0:
            continue
        try:
            track = pdr(streams)
        except WifiSlamError:
            continue  # (too short, a stream missing): this walk is placed by WiFi alone
        out[rows] = positions_at(track, trace.times[rows])
    return out


def _weighted_fit(P, X, u, theta=None, scale=1.0, scale_sd=None):
    """(theta, s, t): the rotation, scale and translation minimising
    ``sum u_i |s R P_i + t - X_i|^2 + ((s - scale) / (scale scale_sd))^2`` in closed form
    (``theta`` given: not fitted; ``scale_sd`` None: ``s = scale``). The best rotation does not
    depend on the scale (the cross-covariance's angle), so each step is exact."""
    mp, mx = (u @ P) / u.sum(), (u @ X) / u.sum()
    A, B = P - mp, X - mx
    if theta is None:
        theta = math.atan2(float(np.sum(u * (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]))),
                           float(np.sum(u[:, None] * A * B)))
    c, s = math.cos(theta), math.sin(theta)
    R = np.array([[c, -s], [s, c]])
    scale = float(scale)
    if scale_sd is not None:
        prec = 1.0 / (scale * float(scale_sd)) ** 2
        cross = float(np.sum(u[:, None] * (A @ R.T) * B))
        scale = max((cross + prec * scale) / (float(np.sum(u[:, None] * A**2)) + prec), 1e-3)
    return theta, scale, mx - scale * R @ mp


def place_track(P, X, var, use=None, *, sd: float = 2.0, loss: str = "cauchy",
                scale: float = 1.0, scale_sd: float | None = STEP_SCALE_SD,
                theta0: float | None = None, max_iter: int = 50):
    """A new walk's PDR track placed on the map: the rotation, translation and step factor of
    ``P`` onto its scans' WiFi placements ``X``, robust and weighted.

    P : (k, 2) the walk's PDR track at its scans; X : (k, 2) the WiFi placements, ``var`` (k, 2)
    their variances; ``use`` (k,) bool: the placements fitted to (default all).

    Minimises ``sum_i rho(|s R(theta) P_i + t - X_i|^2 / sigma_i^2)`` over ``(theta, s, t)``
    plus ``((s - scale) / (scale scale_sd))^2`` (the step factor's prior, as the training walks'
    :data:`~.odometry.STEP_SCALE_SD`, about ``scale``; ``scale_sd=None`` keeps ``s = scale``),
    with ``sigma_i^2 = mean(var_i) + sd^2`` (a WiFi placement is trusted to ``sd`` metres however
    tight its neighbours are) and ``rho`` the robust ``loss`` (:func:`robust_loss`), by
    iteratively reweighted least squares (weights ``rho'(q_i) / sigma_i^2``, each step in closed
    form: :func:`_weighted_fit`). Two starts: the plain weighted fit, and the rotation ``theta0``
    (the training walks' mean heading offset: PDR headings share the magnetic frame) with its
    best scale and translation; the lower cost wins. As the odometry edges of Huang et al. 2011
    keep a walk's shape, the track is moved and scaled but not bent.

    Returns ``(positions (k, 2), variance (k, 2))``: the variance per coordinate is the
    robustly weighted mean squared residual, half of ``sum w_i |r_i|^2 / sum w_i`` (with
    ``w_i = rho'(q_i)``), times ``1 + 1 / k_eff`` for the transform's own uncertainty
    (``k_eff``: the effective number of placements), plus :data:`VAR_FLOOR`.
    """
    P = np.asarray(P, float)
    X = np.asarray(X, float)
    k = P.shape[0]
    use = np.ones(k, bool) if use is None else np.asarray(use, bool)
    if P.shape != (k, 2) or X.shape != (k, 2) or not (np.isfinite(P).all()
                                                        and np.isfinite(X[use]).all()):
        raise WifiSlamError(f"place_track: expected finite (k, 2) track and placements, got "
                            f"{P.shape} and {X.shape}")
    if use.sum() < 2:
        raise WifiSlamError("place_track needs at least 2 WiFi placements")
    if not float(scale) > 0:
        raise WifiSlamError(f"place_track: scale must be positive, got {scale}")
    Pu, Xu = P[use], X[use]
    sig2 = np.mean(np.asarray(var, float)[use], axis=1) + float(sd) ** 2

    def cost(theta, s, t):
        R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
        q = np.sum((s * Pu @ R.T + t - Xu) ** 2, axis=1) / sig2
        rho, drho = robust_loss(q, loss)
        prior = 0.0 if scale_sd is None else ((s - scale) / (scale * scale_sd)) ** 2
        return float(np.sum(rho)) + prior, drho

    def solve(theta_fixed):
        fit = _weighted_fit(Pu, Xu, 1.0 / sig2, theta_fixed, scale, scale_sd)
        for _ in range(int(max_iter)):
            w = cost(*fit)[1]
            new = _weighted_fit(Pu, Xu, w / sig2, None, scale, scale_sd)
            done = (abs(new[0] - fit[0]) < 1e-10 and abs(new[1] - fit[1]) < 1e-10
                    and np.abs(new[2] - fit[2]).max() < 1e-9)
            fit = new
            if done:
                break
        return cost(*fit)[0], fit

    fits = [solve(None)] + ([solve(float(theta0))] if theta0 is not None else [])
    theta, s, t = min(fits, key=lambda f: f[0])[1]
    R = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    placed = s * P @ R.T + t
    r2 = np.sum((placed[use] - Xu) ** 2, axis=1)
    w = robust_loss(r2 / sig2, loss)[1]
    k_eff = float(w.sum() ** 2 / np.sum(w**2))
    v = 0.5 * float(np.sum(w * r2) / w.sum()) * (1.0 + 1.0 / k_eff) + VAR_FLOOR
    return placed, np.full((k, 2), v)


def place_walk_tracks(P, mean, var, placed, segment, *, sd: float, loss: str, scale: float,
                      theta0: float | None):
    """Every walk of a new trace with a finite PDR track ``P`` (n, 2) and at least
    :data:`MIN_TRACK_SCANS` WiFi-placed scans (``placed`` (n,) bool) moved onto its scans'
    WiFi placements ``mean``, ``var`` (n, 2) by :func:`place_track`; the other walks keep the
    WiFi placements. Returns new ``(mean, var)``."""
    mean, var = np.array(mean, float), np.array(var, float)
    seg = np.asarray(segment).reshape(-1)
    for w in np.unique(seg):
        rows = np.flatnonzero(seg == w)
        use = placed[rows] & np.isfinite(P[rows]).all(axis=1)
        if not np.isfinite(P[rows]).all() or use.sum() < MIN_TRACK_SCANS:
            continue  # no track, or too few WiFi placements to fit it to: WiFi alone
        mean[rows], var[rows] = place_track(P[rows], mean[rows], var[rows], use, sd=sd,
                                            loss=loss, scale=scale, theta0=theta0)
    return mean, var
