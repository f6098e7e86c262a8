"""Flexible walks: the pose graph with one pose per scan (the second stage of :mod:`.graph`).

The first stage of the pose-graph baseline moves every walk's PDR track as a whole (a rotation,
a translation, a step factor and a slow heading drift). What it cannot undo is the PDR's error
*within* a walk: a heading error that comes and goes, a stretch of short steps. Huang et al.
(ICRA 2011) give every pose its own position and tie consecutive poses by **odometry edges**;
:func:`relax_walks` is that graph, started from the first stage's map:

* unknowns: every scan's position ``x_i`` (n, 2);
* **odometry edge** of scan ``i`` and the previous scan ``p(i)`` of its walk:
  ``(x_i - x_p(i) - c_i) / sigma_i``, with ``c_i`` the walk's fitted step (the first stage's
  ``s_w R(theta_w + omega_w tau_i) d_i``, i.e. its map's ``X0_i - X0_p(i)``) and
  ``sigma_i^2 = noise * var_i`` the PDR's own variance of that displacement
  (:func:`wifislam.walks.pdr.displacements_at`: step-length and heading errors, chosen on ILC F4)
  times ``noise``, at least :data:`~.odometry.VARIANCE_FLOOR`;
* **closures**: as in the first stage, the robust 2-vector residual
  ``(x_i - x_j) / sd * sqrt(rho(q) / q)``, ``q = |x_i - x_j|^2 / sd^2`` (a robust
  :class:`.factors.Between`; the robust losses are those of both stages);
* **anchors**: ``(x_a - a) / ANCHOR_SD``, plain squares (as in the first stage);
* every walk's first scan: ``(x_first - X0_first) / START_SD`` (broad, it only keeps a walk
  without closures where the first stage put it); the reference walk's at :data:`GAUGE_SD`
  instead when there are no anchors (the map's translation; its rotation is fixed by the steps'
  directions, which are no longer free).

With the odometry edges linear and the closures' robust weights the only non-linearity, the
problem is sparse (4 non-zeros per odometry row pair, 8 per closure's): :func:`relaxation_factors`
writes it as :mod:`.factors`, :class:`FactorGraph` stacks their sparse Jacobians, and
:func:`scipy.optimize.least_squares` solves it (trust-region reflective, LSMR). Memory and time per iteration O(n + m) (m closures): no n x n matrix.
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError
from .factors import Between, Prior, stack
from .odometry import ANCHOR_SD, START_SD, VARIANCE_FLOOR, previous_scan

__all__ = ["relax_walks", "relaxation_factors", "FactorGraph", "GAUGE_SD"]

#: sd of the gauge prior (the reference walk's rotation, rad, and first position, m)
GAUGE_SD = 0.01
def relaxation_factors(X0, segment, variances, pairs, *, noise: float, closure_sd: float,
                       loss: str, reference: int, anchor_index, anchor_xy,
                       walkable=None) -> list:
    """The factors of :func:`relax_walks`' graph (module docstring), on the scans' positions:
    odometry edges, first scans, anchors, closures, in that order; then ``walkable`` (a
    :class:`.factors.Walkable`: a floor plan, which fixes the frame instead of the gauge)."""
    seg = np.asarray(segment).reshape(-1)
    prev = previous_scan(seg)
    step = np.flatnonzero(prev >= 0)
    first = np.flatnonzero(prev < 0)
    sig = np.sqrt(np.maximum(float(noise) * np.asarray(variances, float)[step], VARIANCE_FLOOR))
    anchor_index = np.asarray(anchor_index, np.int64).reshape(-1)
    gauge = (seg[first] == reference) & (anchor_index.size == 0) & (walkable is None)
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    return [Between(step, prev[step], sig, measured=X0[step] - X0[prev[step]]),
            Prior(first, X0[first], np.where(gauge, GAUGE_SD, START_SD)),
            Prior(anchor_index, np.asarray(anchor_xy, float).reshape(-1, 2), ANCHOR_SD),
            Between(pairs[:, 0], pairs[:, 1], float(closure_sd), loss=loss)] + (
                [] if walkable is None else [walkable])


class FactorGraph:
    """Factors on the scans' positions, as :func:`scipy.optimize.least_squares` wants them: the
    unknown vector ``vec(X)`` (2n,), ``residuals`` and the sparse ``jacobian`` (CSR)."""

    def __init__(self, factors, n: int):
        self.factors = list(factors)
        self.n = int(n)

    def residuals(self, z):
        X = np.asarray(z, float).reshape(self.n, 2)
        return np.concatenate([f.linearize(X).r for f in self.factors])

    def jacobian(self, z):
        X = np.asarray(z, float).reshape(self.n, 2)
        return stack([f.linearize(X) for f in self.factors], 2 * self.n)[1]


def relax_walks(X0, segment, variances, pairs, *, noise: float = 1.0, closure_sd: float = 2.0,
                loss: str = "cauchy", reference: int = 0, anchor_index=(), anchor_xy=None,
                max_iter: int = 100, tol: float = 1e-6, walkable=None):
    """Every scan's own position, from the rigid walks' map ``X0`` (module docstring).

    X0 : (n, 2) the first stage's map (each walk's fitted track); segment : (n,) walk of each
    scan; variances : (n,) the PDR's per-coordinate variance of each scan's displacement from the
    previous scan of its walk (:class:`.odometry.Odometry`'s ``variances``); pairs : (m, 2) the
    closures; ``noise`` scales the variances; ``reference``: the walk whose first scan carries the
    gauge prior (without anchors); ``anchor_index`` (k,) scans with known positions
    ``anchor_xy`` (k, 2); ``walkable``: a floor plan's :class:`.factors.Walkable` factor.

    Returns ``(X (n, 2), result)``, ``result`` the :func:`scipy.optimize.least_squares` result.
    """
    from scipy.optimize import least_squares

    X0 = np.asarray(X0, float)
    n = X0.shape[0]
    if X0.shape != (n, 2) or not np.isfinite(X0).all():
        raise WifiSlamError(f"relax_walks: expected a finite (n, 2) starting map, got {X0.shape}")
    if not float(noise) > 0:
        raise WifiSlamError(f"relax_walks: noise must be positive, got {noise}")
    for name, a in (("segment", segment), ("variances", variances)):
        if np.shape(a) != (n,):
            raise WifiSlamError(f"relax_walks: {name} must have shape ({n},), got {np.shape(a)}")
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise WifiSlamError(f"relax_walks: closure indices must be in [0, {n})")
    anchor_xy = np.zeros((0, 2)) if anchor_xy is None else anchor_xy
    problem = FactorGraph(relaxation_factors(
        X0, segment, variances, pairs, noise=noise, closure_sd=closure_sd, loss=loss,
        reference=int(reference), anchor_index=anchor_index, anchor_xy=anchor_xy,
        walkable=walkable), n)
    res = least_squares(problem.residuals, X0.reshape(-1), jac=problem.jacobian, method="trf",
                        tr_solver="lsmr", max_nfev=int(max_iter), x_scale="jac", ftol=tol,
                        xtol=tol, gtol=tol)
    return res.x.reshape(n, 2), res
