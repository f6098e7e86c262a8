"""Factors of the walk graph, each a residual with its noise model (in the style of GTSAM's
``Pose2SLAMExample``: a graph is a list of factors, solved by non-linear least squares).

A factor ties some unknowns to a measurement and says how sure the measurement is (its
standard deviation ``sd``) and how much it may be wrong (a robust ``loss``). It returns its
standardised residuals and their Jacobian as sparse ``(rows, cols, values)`` entries, so that a
graph of thousands of scans never forms a dense matrix. Factors on **scan positions** ``X``
(n, 2), the unknown vector ``vec(X) = [x_0, y_0, x_1, y_1, ...]``:

* :class:`Prior` ``(x_i - mean_i) / sd_i``: the anchors (a known position) and the broad prior
  that keeps a walk's first scan near its start;
* :class:`Between` ``(x_i - x_j - measured_ij) / sd_ij``: the odometry edges (a PDR step,
  ``loss="linear"``) and the WiFi loop closures (``measured = 0``: the two scans were at the same
  place, robust: a look-alike place makes a wrong closure);
* :class:`Walkable` ``sqrt(weight) d_i / sqrt(d_i^2 + cap^2)``: a scan is on the floor plan's
  walkable space (``d_i`` its distance from it; a user's plan, :mod:`.floor_plan`).

Factors on **walk parameters** ``z`` (a flat vector; :mod:`.graph` keeps five per walk):

* :class:`ParameterPrior` ``(z_c - mean - z_ref) / sd``: a Gaussian prior on some entries,
  optionally relative to another entry (the walks' rotations about the reference walk's).

Robust losses are those of :func:`scipy.optimize.least_squares` applied to the whole 2-vector of a
:class:`Between` factor (its squared length ``q``), not to each coordinate: the residual is
scaled by ``f(q) = sqrt(rho(q) / q)`` (:func:`robust_factor`), so that its squared
length is ``rho(q)``.

:func:`stack` concatenates the factors' residuals and assembles their Jacobians into one
:class:`scipy.sparse.csr_matrix`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sparse

from ..errors import WifiSlamError

__all__ = ["Linearized", "Prior", "Between", "Walkable", "ParameterPrior", "stack", "robust_loss",
           "robust_factor", "LOSSES"]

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


@dataclasses.dataclass(frozen=True)
class Linearized:
    """A factor's standardised residuals ``r`` (k,) and the Jacobian ``d r / d unknowns`` as
    sparse entries (``rows`` into ``r``, ``cols`` into the unknown vector, ``values``)."""

    r: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    values: np.ndarray


def _entries(index, value, coordinate_in: int, coordinate_out: int):
    """Entries ``d r[2 k + coordinate_out] / d vec(X)[2 index_k + coordinate_in] = value_k``."""
    index = np.asarray(index, np.int64)
    k = index.size
    return (2 * np.arange(k) + coordinate_out, 2 * index + coordinate_in,
            np.broadcast_to(np.asarray(value, float), (k,)))


def _join(r, parts) -> Linearized:
    if not parts:
        empty = np.zeros(0)
        return Linearized(r, empty.astype(np.int64), empty.astype(np.int64), empty)
    rows, cols, vals = zip(*parts)
    return Linearized(r, np.concatenate(rows), np.concatenate(cols), np.concatenate(vals))


@dataclasses.dataclass(frozen=True)
class Prior:
    """``(x_index - mean) / sd`` on scan positions: index (k,), mean (k, 2), sd scalar or (k,)
    (metres). A plain square: anchors are few and chosen by the user, there is no redundancy a
    robust loss could use."""

    index: np.ndarray
    mean: np.ndarray
    sd: np.ndarray | float

    def linearize(self, X) -> Linearized:
        index = np.asarray(self.index, np.int64).reshape(-1)
        sd = np.broadcast_to(np.asarray(self.sd, float), index.shape)
        r = (X[index] - np.asarray(self.mean, float).reshape(-1, 2)) / sd[:, None]
        return _join(r.reshape(-1), [_entries(index, 1.0 / sd, a, a) for a in range(2)])


@dataclasses.dataclass(frozen=True)
class Between:
    """``(x_i - x_j - measured) / sd`` on scan positions, robust on the 2-vector's length.

    i, j : (k,) scan indices; measured : (k, 2) metres, or None for 0 (a loop closure: the two
    scans were at one place); sd : scalar or (k,) metres; loss : a :data:`LOSSES`
    name ("linear": a Gaussian edge)."""

    i: np.ndarray
    j: np.ndarray
    sd: np.ndarray | float
    measured: np.ndarray | None = None
    loss: str = "linear"

    def terms(self, X):
        """(residuals (k, 2), G (k, 2, 2)): the robust 2-vector residuals ``delta / sd f(q)``
        (``delta = x_i - x_j - measured``, ``q = |delta|^2 / sd^2``) and their derivative
        ``G = d r / d x_i = -d r / d x_j = (f I + 2 f'(q) delta delta' / sd^2) / sd``."""
        i, j = np.asarray(self.i, np.int64), np.asarray(self.j, np.int64)
        delta = X[i] - X[j]
        if self.measured is not None:
            delta = delta - np.asarray(self.measured, float)
        sd = np.broadcast_to(np.asarray(self.sd, float), i.shape)
        q = np.sum(delta**2, axis=1) / sd**2
        f, df = robust_factor(q, self.loss)
        G = (f[:, None, None] * np.eye(2)[None]
             + (2.0 * df / sd**2)[:, None, None] * delta[:, :, None] * delta[:, None, :])
        return delta / sd[:, None] * f[:, None], G / sd[:, None, None]

    def linearize(self, X) -> Linearized:
        r, G = self.terms(X)
        if self.loss == "linear":  # G = I / sd: the diagonal only
            parts = [p for a in range(2) for p in (_entries(self.i, G[:, a, a], a, a),
                                                   _entries(self.j, -G[:, a, a], a, a))]
            return _join(r.reshape(-1), parts)
        parts = [p for a in range(2) for b in range(2)
                 for p in (_entries(self.i, G[:, a, b], b, a), _entries(self.j, -G[:, a, b], b, a))]
        return _join(r.reshape(-1), parts)


@dataclasses.dataclass(frozen=True)
class Walkable:
    """``sqrt(weight) d(x_i) / sqrt(d(x_i)^2 + cap^2)`` on scan positions: index (k,) scans,
    ``plan`` a :class:`~.floor_plan.FloorPlan` (``d`` the distance to its walkable space,
    metres; :meth:`~.floor_plan.FloorPlan.penalty`), ``cap`` metres. Robust by its form: 0 on
    walkable space, ``d / cap`` near it, at most ``sqrt(weight)`` far off (a plan is coarse, and
    a scan may be where the plan draws a shop)."""

    index: np.ndarray
    plan: object
    cap: float = 3.0
    weight: float = 1.0

    def linearize(self, X) -> Linearized:
        index = np.asarray(self.index, np.int64).reshape(-1)
        r, dr = self.plan.penalty(X[index], float(self.cap))
        a = float(np.sqrt(self.weight))
        rows = np.arange(index.size)
        return _join(a * r, [(rows, 2 * index + b, a * dr[:, b]) for b in range(2)])


@dataclasses.dataclass(frozen=True)
class ParameterPrior:
    """``(z[index] - mean - z[relative_to]) / sd`` on entries of a parameter vector: index (k,),
    mean scalar or (k,), sd scalar (the parameters' units), relative_to an entry or None."""

    index: np.ndarray
    mean: np.ndarray | float
    sd: float
    relative_to: int | None = None

    def linearize(self, z) -> Linearized:
        index = np.asarray(self.index, np.int64).reshape(-1)
        ref = 0.0 if self.relative_to is None else z[self.relative_to]
        r = (z[index] - self.mean - ref) / self.sd
        rows = np.arange(index.size)
        parts = [(rows, index, np.full(index.size, 1.0 / self.sd))]
        if self.relative_to is not None:
            parts.append((rows, np.full(index.size, int(self.relative_to)),
                          np.full(index.size, -1.0 / self.sd)))
        return _join(r, parts)


def stack(linearized, n_unknowns: int):
    """(r, J): the residuals of ``linearized`` (a sequence of :class:`Linearized`) one after
    another, and their Jacobian (CSR, ``len(r)`` x ``n_unknowns``; repeated entries summed)."""
    r = np.concatenate([lin.r for lin in linearized])
    offsets = np.cumsum([0] + [lin.r.size for lin in linearized])
    rows = np.concatenate([lin.rows + o for lin, o in zip(linearized, offsets)])
    cols = np.concatenate([lin.cols for lin in linearized])
    vals = np.concatenate([lin.values for lin in linearized])
    return r, sparse.csr_matrix((vals, (rows, cols)), shape=(r.size, n_unknowns))
