"""Levenberg-Marquardt for least squares with bundle adjustment's structure (the Schur complement).

The unknowns come in two kinds of small blocks: ``P`` **poses** of ``k`` unknowns each (a walk's
rotation, translation, ...) and ``L`` **landmarks** of ``l`` unknowns each (an access point's
position, power, ...). Every residual row depends on one pose and one landmark (``k + l``
Jacobian entries), or, for a **prior** row, on a single unknown. The normal equations of such a
problem are block-sparse::

    [ U    C ] [dp]   [-g_p]        U: (P k) x (P k) block diagonal, pose by pose
    [ C^T  V ] [dl] = [-g_l]        V: (L l) x (L l) block diagonal, landmark by landmark

and the landmarks are eliminated exactly, block by block: ``S dp = -g_p + C V^-1 g_l`` with the
Schur complement ``S = U - C V^-1 C^T`` ((P k) x (P k), dense: small when the poses are few),
then ``dl = V^-1 (-g_l - C^T dp)`` (B. Triggs, P. McLauchlan, R. Hartley and A. Fitzgibbon,
"Bundle adjustment - a modern synthesis", 2000, section 6.1). A step costs one factorisation of
``S`` and of each landmark's ``l x l`` block, whatever the number of rows.

The loss is scipy's ``soft_l1`` on every row, so that :func:`solve` minimises the same cost as
``scipy.optimize.least_squares(..., loss="soft_l1", f_scale=f_scale)``:
``cost = f_scale^2 sum(sqrt(1 + (r / f_scale)^2) - 1)``, by iteratively reweighted Gauss-Newton
steps (each row weighted by ``rho'``, the loss's derivative at its residual) with Marquardt's
damping ``(H + mu diag(H)) d = -g`` and Nielsen's update of ``mu`` (K. Madsen, H. B. Nielsen and
O. Tingleff, *Methods for non-linear least squares problems*, 2nd ed., 2004, section 3.2).

Deterministic: the sums are ordered reductions (``np.add.reduceat``, ``np.bincount``); the
same inputs give the same iterates.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np
from scipy import linalg, sparse

__all__ = ["BlockStructure", "LMResult", "solve", "soft_l1_cost"]

#: the damping's start, relative to each unknown's curvature (Marquardt's scaling): the first
#: steps are short, then Nielsen's update lowers it while the steps go as predicted. Chosen on
#: the ILC floors' path-loss placements (``docs/decisions.md``): 1e-3 and 1e-2 ended higher
#: (F2 cost 8.28 against 8.04 million, F4 map 0.37 against 0.32 of nil), 1 and 10 alike
MU_START = 1.0
_MU_MAX = 1e16  # damping beyond which no step is taken (the steps are below rounding)
#: a curvature below this times the largest counts as this (an unknown no row constrains yet)
_DIAG_FLOOR = 1e-12
#: bytes of one chunk of the dense (P k) x (chunk l) matrix of the Schur complement's product
_CHUNK_BYTES = 32 * 2**20


@dataclasses.dataclass(frozen=True)
class BlockStructure:
    """Which unknowns of ``z`` form each block and which blocks each row depends on.

    pose_cols : (P, k) int, the columns of ``z`` of each pose; landmark_cols : (L, l) int, of
    each landmark (together every column of ``z`` once); row_pose, row_landmark : (m,) int, the
    pose and the landmark of each residual row; prior_cols : (q,) int, the one column of each
    prior row (a column may have several).
    """

    pose_cols: np.ndarray
    landmark_cols: np.ndarray
    row_pose: np.ndarray
    row_landmark: np.ndarray
    prior_cols: np.ndarray


@dataclasses.dataclass(frozen=True)
class LMResult:
    """x : the unknowns at the end; cost : :func:`soft_l1_cost` there; nfev : residual
    evaluations; converged : the cost or the step stopped moving (``ftol``, ``xtol``)."""

    x: np.ndarray
    cost: float
    nfev: int
    converged: bool


def soft_l1_cost(r: np.ndarray, f_scale: float) -> float:
    """``f_scale^2 sum(sqrt(1 + (r / f_scale)^2) - 1)``, scipy's ``soft_l1`` cost."""
    z = (np.asarray(r) / f_scale) ** 2
    return float(f_scale**2 * np.sum(z / (np.sqrt(1.0 + z) + 1.0)))  # sqrt(1+z)-1, stably


class _Blocks:
    """The block normal equations at one point: gradient ``g`` (n,), pose blocks ``U`` (P, k, k),
    landmark blocks ``V`` (L, l, l) and pose-landmark blocks ``C`` (pairs, k, l) of the pairs
    that share a row."""

    def __init__(self, s: BlockStructure, n: int):
        self.s = s
        self.n = n
        self.P, self.k = s.pose_cols.shape
        self.L, self.l = s.landmark_cols.shape
        pair = s.row_pose.astype(np.int64) * self.L + s.row_landmark
        self.order = None if np.all(pair[1:] >= pair[:-1]) else np.argsort(pair, kind="stable")
        sorted_pair = pair if self.order is None else pair[self.order]
        self.starts = np.flatnonzero(np.r_[True, sorted_pair[1:] != sorted_pair[:-1]]) \
            if pair.size else np.zeros(0, np.int64)
        self.pair_pose = sorted_pair[self.starts] // self.L
        self.pair_landmark = sorted_pair[self.starts] % self.L
        # row chunks that end at pairs' starts, ~_CHUNK_BYTES of outer products each
        width = (self.k + self.l + 1) ** 2 * 8
        bounds = np.r_[self.starts, pair.size]
        pair_of_row = np.cumsum(np.r_[True, sorted_pair[1:] != sorted_pair[:-1]]) - 1 \
            if pair.size else np.zeros(0, np.int64)
        self.chunks, p0 = [], 0
        while p0 < self.starts.size:
            p1 = int(np.searchsorted(bounds, bounds[p0] + max(1, _CHUNK_BYTES // width),
                                     side="right")) - 1
            p1 = min(max(p1, p0 + 1), self.starts.size)
            r0, r1 = bounds[p0], bounds[p1]
            self.chunks.append((p0, p1, r0, r1, _Grouping(pair_of_row[r0:r1] - p0, p1 - p0)))
            p0 = p1
        self.by_pose = _Grouping(self.pair_pose, self.P)
        self.by_landmark = _Grouping(self.pair_landmark, self.L)

    def build(self, r, J_rows, J_prior, weights):
        """At residuals ``r`` (m + q,), row Jacobian entries ``J_rows`` (m, k + l) (pose
        entries first), prior derivatives ``J_prior`` (q,) and IRLS weights (m + q,): the
        gradient ``J^T (weights r)`` and the Gauss-Newton matrix ``J^T diag(weights) J``."""
        s, k, l, m = self.s, self.k, self.l, J_rows.shape[0]
        sw = np.sqrt(weights[:m])
        # the weighted rows with their weighted residual as a last column: the pairs' sums of
        # their outer products hold H's blocks and (last column) the gradient
        B = np.empty((m, k + l + 1))
        np.multiply(J_rows, sw[:, None], out=B[:, :k + l])
        np.multiply(r[:m], sw, out=B[:, -1])
        if self.order is not None:
            B = B[self.order]
        sums = np.empty((self.starts.size, k + l + 1, k + l + 1))
        for p0, p1, r0, r1, rows_of in self.chunks:
            blk = B[r0:r1]
            sums[p0:p1] = rows_of.sum(np.einsum("mi,mj->mij", blk, blk))
        self.C = np.ascontiguousarray(sums[:, :k, k:k + l])
        self.U = self.by_pose.sum(sums[:, :k, :k])
        self.V = self.by_landmark.sum(sums[:, k:k + l, k:k + l])
        g = np.zeros(self.n)
        g[s.pose_cols] = self.by_pose.sum(sums[:, :k, -1])
        g[s.landmark_cols] = self.by_landmark.sum(sums[:, k:k + l, -1])
        # the priors: one column each
        np.add.at(g, s.prior_cols, weights[m:] * r[m:] * J_prior)
        diag = np.zeros(self.n)
        np.add.at(diag, s.prior_cols, weights[m:] * J_prior**2)
        self.U[:, np.arange(k), np.arange(k)] += diag[s.pose_cols]
        self.V[:, np.arange(l), np.arange(l)] += diag[s.landmark_cols]
        self.g = g
        # Marquardt's scaling: H's diagonal (n,), in z's order
        D = np.zeros(self.n)
        D[s.pose_cols] = np.diagonal(self.U, 0, 1, 2)
        D[s.landmark_cols] = np.diagonal(self.V, 0, 1, 2)
        self.D = np.maximum(D, _DIAG_FLOOR * max(float(D.max(initial=0.0)), 1.0))

    def step(self, mu: float) -> np.ndarray | None:
        """The damped step ``d`` (n,) of ``(H + mu diag(H)) d = -g``; None where a block is not
        positive definite (the caller damps more)."""
        s, P, L, k, l = self.s, self.P, self.L, self.k, self.l
        Dp, Dl = self.D[s.pose_cols], self.D[s.landmark_cols]
        U = self.U.copy()
        U[:, np.arange(k), np.arange(k)] += mu * Dp
        V = self.V.copy()
        V[:, np.arange(l), np.arange(l)] += mu * Dl
        try:
            Linv = np.linalg.inv(np.linalg.cholesky(V))  # V = L L^T, V^-1 = Linv^T Linv
        except np.linalg.LinAlgError:
            return None
        Vinv = np.einsum("jba,jbc->jac", Linv, Linv)
        gp, gl = self.g[s.pose_cols], self.g[s.landmark_cols]  # (P, k), (L, l)
        C, pp, pl = self.C, self.pair_pose, self.pair_landmark
        F = np.einsum("pab,pcb->pac", C, Linv[pl])  # C_p L_j^-T: S -= sum_j F_j F_j^T
        S = np.zeros((P * k, P * k))
        for w in range(P):
            S[w * k:(w + 1) * k, w * k:(w + 1) * k] = U[w]
        chunk = max(1, _CHUNK_BYTES // (8 * P * k * l))
        for j0 in range(0, L, chunk):
            sel = np.flatnonzero((pl >= j0) & (pl < j0 + chunk))
            M = np.zeros((P, k, min(chunk, L - j0), l))
            M[pp[sel], :, pl[sel] - j0, :] = F[sel]
            M = M.reshape(P * k, -1)
            S -= M @ M.T
        rhs = -gp + self.by_pose.sum(np.einsum("pab,pb->pa", C,
                                               np.einsum("pbc,pc->pb", Vinv[pl], gl[pl])))
        try:
            dp = linalg.cho_solve(linalg.cho_factor(S, lower=True, check_finite=False),
                                  rhs.ravel(), check_finite=False).reshape(P, k)
        except linalg.LinAlgError:
            return None
        back = self.by_landmark.sum(np.einsum("pab,pa->pb", C, dp[pp]))
        dl = np.einsum("jab,jb->ja", Vinv, -gl - back)
        d = np.empty(self.n)
        d[s.pose_cols] = dp
        d[s.landmark_cols] = dl
        return d


class _Grouping:
    """Sums of arrays (N, ...) over a grouping ``index`` (N,) of their first axis into
    (size, ...): the product with a sparse indicator matrix, whose rows add their entries in
    order (deterministic)."""

    def __init__(self, index: np.ndarray, size: int):
        index = np.asarray(index, dtype=np.int64)
        self.size = size
        self.indicator = sparse.csr_matrix(
            (np.ones(index.size), (index, np.arange(index.size))), shape=(size, index.size))

    def sum(self, x: np.ndarray) -> np.ndarray:
        flat = np.ascontiguousarray(x).reshape(x.shape[0], -1)
        return np.asarray(self.indicator @ flat).reshape((self.size,) + x.shape[1:])


def solve(residuals: Callable[[np.ndarray], np.ndarray],
          jacobian: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], z0: np.ndarray,
          structure: BlockStructure, *, f_scale: float, max_nfev: int, ftol: float = 1e-8,
          xtol: float = 1e-8) -> LMResult:
    """Minimise :func:`soft_l1_cost` of ``residuals(z)`` from ``z0`` (module docstring).

    ``residuals(z)`` -> (m + q,): the m rows of ``structure`` then its q priors;
    ``jacobian(z)`` -> ``(J_rows (m, k + l), J_prior (q,))``, the derivatives of the rows with
    respect to their pose's unknowns (``pose_cols`` order) then their landmark's, and of each
    prior with respect to its column (called at the points ``residuals`` was called at last).
    Stops after ``max_nfev`` evaluations of ``residuals``, or when an accepted step lowers the
    cost by less than ``ftol`` times it (and by at least a quarter of the decrease the
    quadratic model predicted: scipy's test), or when the step is below ``xtol (|z| + xtol)``.
    """
    z = np.array(z0, dtype=np.float64, copy=True)
    r = residuals(z)
    nfev, cost = 1, soft_l1_cost(r, f_scale)
    blocks = _Blocks(structure, z.size)
    mu, nu, converged = MU_START, 2.0, False
    while nfev < max_nfev and not converged:
        J_rows, J_prior = jacobian(z)
        # soft_l1's rho' (the loss's own curvature, rho' + 2 rho'' z as scipy's, was measured
        # and not kept: slower, ILC F4 / F5 cost 1.69 / 2.20 million against 1.15 / 1.78)
        weights = 1.0 / np.sqrt(1.0 + (r / f_scale) ** 2)
        blocks.build(r, J_rows, J_prior, weights)
        while nfev < max_nfev:
            d = blocks.step(mu)
            if d is None or not np.isfinite(d).all():
                mu, nu = mu * nu, nu * 2.0
                converged = mu > _MU_MAX  # no step lowers the cost: a minimum, to rounding
                if converged:
                    break
                continue
            if np.linalg.norm(d) <= xtol * (np.linalg.norm(z) + xtol):
                converged = True
                break
            z_new = z + d
            r_new = residuals(z_new)
            nfev += 1
            cost_new = soft_l1_cost(r_new, f_scale) if np.isfinite(r_new).all() else np.inf
            # the model's predicted decrease: -g.d - d.H d / 2 = (mu d.D d - g.d) / 2
            predicted = 0.5 * float(mu * d @ (blocks.D * d) - blocks.g @ d)
            if cost_new < cost:
                rho = (cost - cost_new) / max(predicted, 1e-300)
                mu *= max(1.0 / 3.0, 1.0 - (2.0 * min(rho, 1.0) - 1.0) ** 3)
                nu = 2.0
                # scipy's ftol test: a small decrease that the model predicted well
                converged = cost - cost_new < ftol * cost and rho > 0.25
                z, r, cost = z_new, r_new, cost_new
                break
            mu, nu = mu * nu, nu * 2.0
            if mu > _MU_MAX:
                converged = True
                break
    return LMResult(z, cost, nfev, converged)
