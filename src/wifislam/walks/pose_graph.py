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
  ``(x_i - x_j) / sd * sqrt(rho(q) / q)``, ``q = |x_i - x_j|^2 / sd^2`` (:func:`robust_factor`;
  the robust losses, :func:`robust_loss`, are those of both stages);
* **anchors**: ``(x_a - a) / ANCHOR_SD``, plain squares (as in the first stage);
* every walk's first scan: ``(x_first - X0_first) / START_SD`` (broad, it only keeps a walk
  without closures where the first stage put it); the reference walk's at :data:`GAUGE_SD`
  instead when there are no anchors (the map's translation; its rotation is fixed by the steps'
  directions, which are no longer free).

With the odometry edges linear and the closures' robust weights the only non-linearity, the
problem is sparse (4 non-zeros per odometry row pair, 8 per closure's); it is solved by
:func:`scipy.optimize.least_squares` (trust-region reflective, LSMR on the sparse Jacobian, given
in closed form). Memory and time per iteration O(n + m) (m closures): no n x n matrix.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sparse

from ..errors import WifiSlamError
from .odometry import ANCHOR_SD, START_SD, VARIANCE_FLOOR, previous_scan

__all__ = ["relax_walks", "closure_terms", "robust_loss", "robust_factor", "GAUGE_SD", "LOSSES"]

#: sd of the gauge prior (the reference walk's rotation, rad, and first position, m)
GAUGE_SD = 0.01
#: the robust losses of scipy.optimize.least_squares
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")

#: rho''(0) of each loss (the series of f = sqrt(rho(q) / q) near q = 0)
_CURVATURE = {"linear": 0.0, "soft_l1": -0.5, "huber": 0.0, "cauchy": -1.0, "arctan": 0.0}


def robust_loss(q, loss: str):
    """(rho(q), rho'(q)): the losses of :func:`scipy.optimize.least_squares` (same formulas,
    ``f_scale`` 1), of a squared standardised residual ``q >= 0``."""
    q = np.asarray(q, float)
    if loss == "linear":
        return q, np.ones_like(q)
    if loss == "soft_l1":
        s = np.sqrt(1.0 + q)
        return 2.0 * q / (s + 1.0), 1.0 / s  # = 2 (s - 1), without the cancellation
    if loss == "huber":
        big = q > 1.0
        sq = np.sqrt(np.maximum(q, 1.0))
        return np.where(big, 2.0 * sq - 1.0, q), np.where(big, 1.0 / sq, 1.0)
    if loss == "cauchy":
        return np.log1p(q), 1.0 / (1.0 + q)
    if loss == "arctan":
        return np.arctan(q), 1.0 / (1.0 + q**2)
    raise WifiSlamError(f"unknown loss '{loss}'; choose one of {', '.join(LOSSES)}")


def robust_factor(q, loss: str):
    """(f, f'): ``f(q) = sqrt(rho(q) / q)`` (1 at q = 0) and its derivative, so that a residual
    vector ``v`` with ``|v|^2 = q`` scaled by ``f(q)`` has the squared length ``rho(q)``."""
    q = np.asarray(q, float)
    rho, drho = robust_loss(q, loss)
    small = q < 1e-8
    qs = np.where(small, 1.0, q)
    f = np.where(small, 1.0, np.sqrt(np.maximum(rho, 0.0) / qs))
    fs = np.where(small, 1.0, f)
    df = np.where(small, 0.25 * _CURVATURE[loss], (drho * qs - rho) / (2.0 * qs**2 * fs))
    return f, df


def closure_terms(X, pairs, sd: float, loss: str):
    """(residuals (m, 2), G (m, 2, 2)) of the closures ``pairs`` (m, 2) between the points ``X``:
    the robust 2-vector residuals ``delta / sd * f(q)`` (``delta = x_i - x_j``,
    ``q = |delta|^2 / sd^2``, ``f`` of :func:`robust_factor`), whose squared length is
    ``rho(q)``, and their derivative ``G = d r / d x_i = -d r / d x_j
    = (f I + 2 f'(q) delta delta' / sd^2) / sd``. Both stages of the pose graph use them."""
    i, j = pairs[:, 0], pairs[:, 1]
    delta = X[i] - X[j]
    q = np.sum(delta**2, axis=1) / sd**2
    f, df = robust_factor(q, loss)
    G = (f[:, None, None] * np.eye(2)[None]
         + (2.0 * df / sd**2)[:, None, None] * delta[:, :, None] * delta[:, None, :]) / sd
    return delta / sd * f[:, None], G


class _Relaxation:
    """The residuals and sparse Jacobian of :func:`relax_walks`' problem."""

    def __init__(self, X0, segment, variances, pairs, noise, sd, loss, reference,
                 anchor_index, anchor_xy):
        self.n = X0.shape[0]
        seg = np.asarray(segment).reshape(-1)
        prev = previous_scan(seg)
        self.step = np.flatnonzero(prev >= 0)
        self.prev = prev[self.step]
        self.c = X0[self.step] - X0[self.prev]
        v = np.maximum(float(noise) * np.asarray(variances, float)[self.step], VARIANCE_FLOOR)
        self.sig = np.sqrt(v)
        self.first = np.flatnonzero(prev < 0)
        self.first_xy = X0[self.first]
        gauge = (seg[self.first] == reference) & (len(anchor_index) == 0)
        self.first_sd = np.where(gauge, GAUGE_SD, START_SD)
        self.pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        self.sd = float(sd)
        self.loss = loss
        self.anchor_index = np.asarray(anchor_index, np.int64).reshape(-1)
        self.anchor_xy = np.asarray(anchor_xy, float).reshape(-1, 2)

    def residuals(self, z):
        """Odometry edges (2 per step), first scans (2 per walk), anchors, closures."""
        X = z.reshape(self.n, 2)
        odo = (X[self.step] - X[self.prev] - self.c) / self.sig[:, None]
        first = (X[self.first] - self.first_xy) / self.first_sd[:, None]
        anchors = (X[self.anchor_index] - self.anchor_xy) / ANCHOR_SD
        close = closure_terms(X, self.pairs, self.sd, self.loss)[0]
        return np.concatenate([odo.ravel(), first.ravel(), anchors.ravel(), close.ravel()])

    def jacobian(self, z):
        """The residuals' Jacobian, sparse (CSR), in closed form."""
        X = z.reshape(self.n, 2)
        rows, cols, vals = [], [], []

        def block(row0, count, index, value, a, b):
            """Entries d r[row0 + 2 k + a] / d x[index_k, b] = value_k."""
            rows.append(row0 + 2 * np.arange(count) + a)
            cols.append(2 * index + b)
            vals.append(np.broadcast_to(value, (count,)))

        k = self.step.size
        for a in range(2):
            block(0, k, self.step, 1.0 / self.sig, a, a)
            block(0, k, self.prev, -1.0 / self.sig, a, a)
        row = 2 * k
        for a in range(2):
            block(row, self.first.size, self.first, 1.0 / self.first_sd, a, a)
        row += 2 * self.first.size
        for a in range(2):
            block(row, self.anchor_index.size, self.anchor_index, 1.0 / ANCHOR_SD, a, a)
        row += 2 * self.anchor_index.size
        m = self.pairs.shape[0]
        if m:
            G = closure_terms(X, self.pairs, self.sd, self.loss)[1]
            for a in range(2):
                for b in range(2):
                    block(row, m, self.pairs[:, 0], G[:, a, b], a, b)
                    block(row, m, self.pairs[:, 1], -G[:, a, b], a, b)
            row += 2 * m
        return sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows),
                                                         np.concatenate(cols))),
                                 shape=(row, 2 * self.n))


def relax_walks(X0, segment, variances, pairs, *, noise: float = 1.0, closure_sd: float = 2.0,
                loss: str = "cauchy", reference: int = 0, anchor_index=(), anchor_xy=None,
                max_iter: int = 100, tol: float = 1e-6):
    """Every scan's own position, from the rigid walks' map ``X0`` (module docstring).

    X0 : (n, 2) the first stage's map (each walk's fitted track); segment : (n,) walk of each
    scan; variances : (n,) the PDR's per-coordinate variance of each scan's displacement from the
    previous scan of its walk (:class:`.odometry.Odometry`'s ``variances``); pairs : (m, 2) the
    closures; ``noise`` scales the variances; ``reference``: the walk whose first scan carries the
    gauge prior (without anchors); ``anchor_index`` (k,) scans with known positions
    ``anchor_xy`` (k, 2).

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
    problem = _Relaxation(X0, segment, variances, pairs, noise, closure_sd, loss, int(reference),
                          anchor_index, anchor_xy)
    res = least_squares(problem.residuals, X0.reshape(-1), jac=problem.jacobian, method="trf",
                        tr_solver="lsmr", max_nfev=int(max_iter), x_scale="jac", ftol=tol,
                        xtol=tol, gtol=tol)
    return res.x.reshape(n, 2), res
