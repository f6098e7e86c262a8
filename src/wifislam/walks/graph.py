"""The walk graph: every walk's PDR track, up to a pose, joined to the others by WiFi loop closures.

The model (Huang et al., "Efficient, generalized indoor WiFi GraphSLAM", ICRA 2011, in the
simple form of the ``graphslam`` baseline, :mod:`wifislam.models.graphslam`): walk ``w``'s scans
are placed at::

    x_i = t_w + s_w sum_{k <= i, k in w} R(theta_w + omega_w tau_k) d_k

with ``theta_w`` its rotation, ``t_w`` its translation (its first scan), ``s_w`` its step factor
(``log s_w = r_w - mean_v r_v``, prior ``r_w ~ N(0, STEP_SCALE_SD^2)``: the map has the PDR's
scale, anchors or not) and ``omega_w`` a heading drift (rad/s, prior ``N(0,
HEADING_DRIFT_SD^2)``, ``tau_k`` seconds from the walk's midpoint). Factors, each a residual with
its noise model:

* **closure** ``(i, j)``: ``(x_i - x_j) / closure_sd``, robustified on the distance
  (a robust :class:`.factors.Between`: the 2-vector whose square is ``rho(q)``);
* **anchor** ``(i, a)``: ``(x_i - a) / ANCHOR_SD``, a plain square (anchors are few and chosen by
  the user: there is no redundancy a robust loss could use);
* **priors**: ``(theta_w - theta_ref) / HEADING_OFFSET_SD``, ``(t_w - t_w^0) / PLACED_SD``
  (``t_w^0`` where the start put the walk: the placement is a measurement too; with anchors
  ``START_SD``, broad: they place the walks),
  ``r_w / STEP_SCALE_SD``, ``omega_w / HEADING_DRIFT_SD``;
* **gauge**: the reference walk's rotation and translation about their start, sd
  :data:`~.pose_graph.GAUGE_SD` (dropped where one anchor fixes the translation, two the rotation).

:class:`WalkGraph` writes these as :mod:`.factors` (:meth:`WalkGraph.position_factors`,
:meth:`WalkGraph.parameter_factors`), their Jacobians sparse and in closed form, chained through
``d X / d z`` (each scan moves with its own walk's five parameters). :func:`solve_walk_graph`
solves it by trust-region least squares, then (``odometry_noise``) gives every scan its own pose (:func:`.pose_graph.relax_walks`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sparse

from .closures import CLOSURE_SD
from .odometry import (ANCHOR_SD, HEADING_DRIFT_SD, HEADING_OFFSET_SD, START_SD, STEP_SCALE_SD,
                       Odometry, previous_scan)
from .factors import Between, ParameterPrior, Prior, Walkable, stack
from .pose_graph import GAUGE_SD, relax_walks

__all__ = ["WalkGraph", "WalkGraphSolution", "solve_walk_graph", "refine_placement",
           "reference_walk", "start_table", "start_from_positions", "onto_plan", "solve_on_plan",
           "track_points", "ODOMETRY_NOISE", "PLACED_SD",
           "FTOL", "PLAN_MAX_ROTATION_DEG"]

#: prior sd (metres) of a walk's first scan about where the start put it (``t_w^0``): the start
#: (the WiFi vote, the path-loss model) places each walk to about this, and the closures alone,
#: many of them false between walks the start keeps apart, should not move it much further
#: (chosen on ILC F1, F2, F4, F5 among 5, 10, 20 and 100 m: docs/decisions.md, "Pose graph").
#: With anchors the broad ``START_SD`` instead: the start is moved onto them by one transform,
#: and they place each walk (with 10 m, two anchors on a simulated floor gave 1.98 m against 1.39)
PLACED_SD = 10.0
#: the default ``odometry_noise``: the flexible walks' odometry edges have the PDR's own
#: displacement variances (:func:`wifislam.walks.pdr.displacements_at`, chosen on ILC F4), unscaled
ODOMETRY_NOISE = 1.0
#: relative tolerances of the solver (the cost's last digits creep on for hundreds of
#: evaluations with distance residuals, with no visible change in the map)
FTOL = 1e-6
#: the most unknowns (walks x free pose parameters) for which the Jacobian is returned dense
#: and the trust-region subproblem solved exactly; above, sparse with LSMR (memory O(m W))
DENSE_MAX_UNKNOWNS = 4000
#: a floor plan's rotation is searched within this many degrees of the map's own frame (the
#: magnetic one of the PDR headings; the plan's is geographic: -38 to +7 degrees apart on the
#: ILC floors; a free search half-turned poor maps there, benchmarks/floor_plan.py)
PLAN_MAX_ROTATION_DEG = 90.0
#: the walk-pose parameters, in their column order (per walk)
_PARAMS = ("theta", "tx", "ty", "log_scale", "drift")


class WalkGraph:
    """Scan positions from walk poses, and the residuals of the pose graph."""

    def __init__(self, odo: Odometry, pairs, anchor, start, closure_sd, step_scale, drift,
                 loss="cauchy", walkable=None):
        """``anchor``: the reference walk (the gauge prior's); the anchors (known positions) are
        ``odo``'s (:meth:`.odometry.Odometry.with_anchors`); ``walkable``: a
        :class:`.factors.Walkable` (a floor plan: it fixes the frame, so there is no gauge)."""
        self.walkable = walkable
        self.loss = loss
        self.seg = np.asarray(odo.segment)
        self.n = self.seg.shape[0]
        self.W = int(self.seg.max()) + 1
        self.first = previous_scan(self.seg) < 0
        self.d = np.where(self.first[:, None], 0.0, np.asarray(odo.displacements, float))
        t = np.asarray(odo.times, float)
        tau = np.zeros(self.n)
        for s in np.unique(self.seg):
            rows = self.seg == s
            tau[rows] = t[rows] - 0.5 * (t[rows].min() + t[rows].max())
        self.tau = tau
        self.order = np.lexsort((np.arange(self.n), self.seg))  # walk by walk, array order within
        self.pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
        self.anchor = int(anchor)
        self.start = np.asarray(start, float)  # (W, 5) starting values
        self.sd = float(closure_sd)
        free = [True, True, True, bool(step_scale), bool(drift)]
        self.free = np.array(free)
        self.walks_present = np.isin(np.arange(self.W), self.seg)
        k = odo.n_anchors
        self.anchor_index = (np.zeros(0, np.int64) if not k else np.asarray(odo.anchor_index))
        self.anchor_xy = np.zeros((0, 2)) if not k else np.asarray(odo.anchor_xy, float)
        # the gauge prior on the reference walk's (rotation, tx, ty): one anchor fixes the
        # translation, two the rotation too
        self.gauge = np.array([k < 2, k < 1, k < 1]) & (walkable is None)
        # the step factors' geometric mean is 1 (the map has the PDR's scale), with anchors too:
        # left free, the closures (whose scans are in truth a metre or two apart) shrink the
        # walks (docs/decisions.md, "Pose graph (graphslam)")
        self.centre = bool(step_scale)

    # parameter vector <-> (W, 5) table
    def pack(self, table):
        return np.asarray(table, float)[:, self.free].reshape(-1)

    def unpack(self, z):
        table = self.start.copy()
        table[:, self.free] = np.asarray(z, float).reshape(self.W, int(self.free.sum()))
        return table

    def _walk_sums(self, values):
        """(n, ...) cumulative sums of ``values`` over each walk's scans up to each scan."""
        o = self.order
        v = values[o]
        cum = np.cumsum(v, axis=0)
        ws = self.seg[o]
        starts = np.flatnonzero(np.r_[True, ws[1:] != ws[:-1]])
        base = np.repeat(cum[starts] - v[starts], np.diff(np.r_[starts, len(o)]), axis=0)
        out = np.empty_like(v)
        out[o] = cum - base
        return out

    def log_scales(self, table):
        """(W,) each walk's log step factor: the raw ``log_scale`` column, centred over the walks
        (geometric mean 1) when ``centre``."""
        ls = np.asarray(table, float)[:, 3]
        if not self.centre:
            return ls
        return ls - ls[self.walks_present].mean()

    def _tracks(self, table):
        """(X (n, 2), C (n, 2), D (n, 2)): the placed scans; each walk's rotated, unscaled
        cumulative steps ``C_i = sum_k R(phi_k) d_k``; and ``D_i = sum_k tau_k R(phi_k) d_k``."""
        th, tx, ty, _, om = (table[:, k] for k in range(5))
        ls = self.log_scales(table)
        w = self.seg
        phi = th[w] + om[w] * self.tau
        c, s = np.cos(phi), np.sin(phi)
        rot = np.c_[c * self.d[:, 0] - s * self.d[:, 1], s * self.d[:, 0] + c * self.d[:, 1]]
        C = self._walk_sums(rot)
        D = self._walk_sums(self.tau[:, None] * rot) if self.free[4] else np.zeros_like(C)
        X = np.exp(ls[w])[:, None] * C + np.c_[tx, ty][w]
        return X, C, D

    def positions(self, table):
        return self._tracks(table)[0]

    def closure_distances(self, X):
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        return np.linalg.norm(X[i] - X[j], axis=1)

    # ------------------------------------------------------------------ the factors
    def position_factors(self) -> list:
        """The factors on the scans' positions: the closures (robust), the anchors, then the
        floor plan's walkable space (where there is one)."""
        return [Between(self.pairs[:, 0], self.pairs[:, 1], self.sd, loss=self.loss),
                Prior(self.anchor_index, self.anchor_xy, ANCHOR_SD)] + (
                    [] if self.walkable is None else [self.walkable])

    def parameter_factors(self) -> list:
        """The priors on the walk poses (one factor per free parameter, in :data:`_PARAMS`
        order: rotations relative to the reference walk's, translations about their start, log
        step factors and drifts about 0), then the gauge on the reference walk."""
        k = int(self.free.sum())
        cols = {p: c for c, p in enumerate(np.flatnonzero(self.free))}  # parameter -> column
        walks, a = np.arange(self.W), self.anchor
        placed = START_SD if self.anchor_index.size else PLACED_SD
        sds = (HEADING_OFFSET_SD, placed, placed, STEP_SCALE_SD, HEADING_DRIFT_SD)
        factors = []
        for p, c in cols.items():
            mean = self.start[:, p] if p in (1, 2) else 0.0
            factors.append(ParameterPrior(walks * k + c, mean, sds[p],
                                          relative_to=a * k if p == 0 else None))
        gauge = np.flatnonzero(self.gauge)  # theta, tx, ty: columns 0-2
        factors.append(ParameterPrior(a * k + gauge, self.start[a, gauge], GAUGE_SD))
        return factors

    def _position_jacobian(self, table):
        """d vec(X) / d z (2n x W k, sparse) through each scan's own walk's pose (the raw log
        step factor's column; :meth:`jacobian` adds the centring)."""
        X, C, D = self._tracks(table)
        w = self.seg
        scale = np.exp(self.log_scales(table))[w][:, None]
        perp = lambda v: np.c_[-v[:, 1], v[:, 0]]  # noqa: E731  d R(phi) / d phi = R' = perp R
        dX = np.zeros((self.n, 5, 2))  # dX_i / d(theta, tx, ty, log s, omega) of its own walk
        dX[:, 0] = scale * perp(C)
        dX[:, 1, 0] = 1.0
        dX[:, 2, 1] = 1.0
        dX[:, 3] = scale * C
        dX[:, 4] = scale * perp(D)
        free = np.flatnonzero(self.free)
        k = free.size
        rows = np.tile(2 * np.arange(self.n)[:, None, None] + np.arange(2)[None, None, :],
                       (1, k, 1))  # (n, k, 2)
        cols = np.broadcast_to((w * k)[:, None, None] + np.arange(k)[None, :, None], rows.shape)
        return sparse.csr_matrix((dX[:, free].ravel(), (rows.ravel(), cols.ravel())),
                                 shape=(2 * self.n, self.W * k))

    def _linearize(self, z):
        table = self.unpack(z)
        X = self.positions(table)
        z = np.asarray(z, float)
        return ([f.linearize(X) for f in self.position_factors()],
                [f.linearize(z) for f in self.parameter_factors()], table)

    def residuals(self, z):
        """Closures (2 m), anchors (2 k), priors and gauge, in that order."""
        on_x, on_z, _ = self._linearize(z)
        return np.concatenate([f.r for f in on_x + on_z])

    def cost_terms(self, z) -> dict:
        """The cost (half the sum of squares) split into closures, anchors and priors."""
        on_x, on_z, _ = self._linearize(z)
        half = lambda fs: 0.5 * float(sum(f.r @ f.r for f in fs))  # noqa: E731
        return {"closures": half(on_x[:1]), "anchors": half(on_x[1:2]), "plan": half(on_x[2:]),
                "priors": half(on_z)}

    def jacobian(self, z):
        """The residuals' Jacobian: the position factors' (sparse) times ``d vec(X) / d z``,
        above the parameter factors'. Dense up to :data:`DENSE_MAX_UNKNOWNS` unknowns (the
        trust region is then solved exactly), else sparse (CSR; solved by LSMR)."""
        on_x, on_z, table = self._linearize(z)
        n_z = np.asarray(z).size
        J_x = stack(on_x, 2 * self.n)[1] @ self._position_jacobian(table)
        centring = None
        if self.centre:  # the centred log factor of walk v moves with every raw one: -1/W each
            k = int(self.free.sum())
            c = int(np.flatnonzero(np.flatnonzero(self.free) == 3)[0])
            present = np.flatnonzero(self.walks_present)
            own = np.asarray(J_x[:, c::k].sum(axis=1)).ravel() / present.size  # (rows,)
            centring = (own, present * k + c)
        J = sparse.vstack([J_x, stack(on_z, n_z)[1]], format="csr")
        if n_z <= DENSE_MAX_UNKNOWNS:
            J = J.toarray()
            if centring is not None:
                J[:own.size, centring[1]] -= centring[0][:, None]
            return J
        if centring is not None:
            own, cols = centring
            rows = np.repeat(np.arange(own.size), cols.size)
            J = J - sparse.csr_matrix((np.repeat(own, cols.size), (rows, np.tile(cols, own.size))),
                                      shape=J.shape)
        return J


@dataclasses.dataclass(frozen=True)
class WalkGraphSolution:
    """What :func:`solve_walk_graph` found."""

    positions: np.ndarray  # (n, 2) the scans' positions
    table: np.ndarray  # (W, 5) each walk's pose: theta, tx, ty, log scale (raw), drift
    graph: "WalkGraph"  # the first stage's graph (its closure distances, anchors)
    history: list  # the negative cost: at the start, after each stage
    n_evaluations: int
    converged: bool
    message: str


def reference_walk(segment) -> int:
    """The walk with the most scans: the pose graph's reference (its gauge prior)."""
    walks, counts = np.unique(np.asarray(segment), return_counts=True)
    return int(walks[np.argmax(counts)])


def start_table(X, angles: dict, segment) -> np.ndarray:
    """(W, 5) walk poses from a placed map ``X`` (n, 2) of rigid PDR tracks and each walk's
    rotation ``angles`` ({walk: rad}): ``theta`` and the walk's first scan as its translation
    (a PDR track is 0 at its first scan), step factor and drift 0."""
    seg = np.asarray(segment)
    start = np.zeros((int(seg.max()) + 1, 5))
    for w in np.unique(seg):
        start[w, 0] = angles[int(w)]
        start[w, 1:3] = X[np.flatnonzero(seg == w)[0]]
    return start


def start_from_positions(odo: Odometry, X0, anchor: int) -> np.ndarray:
    """(W, 5) walk poses from starting positions ``X0`` (n, 2): each walk's PDR track rigidly
    fitted to them (:func:`.tracks.rigid_fit`), then, where ``odo`` has anchors, the whole map
    moved onto them (:func:`.vote.align_to_anchors`, Umeyama 1991)."""
    from .tracks import rigid_fit
    from .vote import align_to_anchors

    seg = np.asarray(odo.segment)
    P = odo.positions()
    start = np.zeros((odo.n_walks, 5))
    walks = np.unique(seg)
    for w in walks:
        rows = np.flatnonzero(seg == w)
        start[w, 0], start[w, 1:3] = rigid_fit(P[rows], X0[rows])
    if odo.n_anchors:
        placed = WalkGraph(odo, np.zeros((0, 2), np.int64), anchor, start, 1.0, False, False)
        X, start[:, 0] = align_to_anchors(placed.positions(start), start[:, 0], odo)
        for w in walks:
            start[w, 1:3] = X[np.flatnonzero(seg == w)[0]]
    return start


def refine_placement(odo: Odometry, X, angles: dict):
    """The pose graph of ``odo``'s walks and WiFi closures (``odo.closures``;
    :func:`solve_walk_graph` with its defaults: rigid walks with a step factor and a heading drift, then every scan its
    own pose), started at a placed map ``X`` (n, 2) with its rotations ``angles``: ``(X, angles,
    phrase)``. The DGLVM's default placement (``odometry_placement="pose_graph"``,
    :func:`.placement.place_walks_for_fit`'s ``refine``). Anchors are left out here (the
    caller moves the start onto them afterwards, as it does the vote's)."""
    free = dataclasses.replace(odo, anchor_index=None, anchor_xy=None)
    sol = solve_walk_graph(free, odo.closures, reference_walk(odo.segment),
                           start_table(X, angles, odo.segment))
    return (sol.positions, {w: float(sol.table[w, 0]) for w in angles},
            f"the pose graph of its {len(odo.closures):,} closures "
            f"({sol.n_evaluations} evaluations)")


def solve_walk_graph(odo: Odometry, pairs, anchor: int, start, *, closure_sd: float = CLOSURE_SD,
                     step_scale: bool = True, heading_drift: bool = True, loss: str = "cauchy",
                     odometry_noise: float | None = ODOMETRY_NOISE,
                     max_iter: int = 100, walkable=None) -> WalkGraphSolution:
    """The pose graph (module docstring) of the walks of ``odo`` joined by the closures
    ``pairs`` (m, 2), started at the walk poses ``start`` (W, 5) (``theta, tx, ty`` of each
    walk's first scan; 0, 0 for its step factor and drift), with ``anchor`` the reference walk:
    the walks' poses by robust least squares, then (``odometry_noise`` not None) every scan its
    own pose (:func:`.pose_graph.relax_walks`). ``walkable``: a :class:`.factors.Walkable` of
    a floor plan in both stages (``start`` then in the plan's frame)."""
    from scipy.optimize import least_squares

    graph = WalkGraph(odo, pairs, anchor, start, float(closure_sd), step_scale, heading_drift, loss,
                      walkable)
    z0 = graph.pack(start)
    cost0 = 0.5 * float(np.sum(graph.residuals(z0) ** 2))
    res = least_squares(graph.residuals, z0, jac=graph.jacobian, method="trf",
                        max_nfev=int(max_iter), x_scale="jac", ftol=FTOL, xtol=FTOL, gtol=FTOL)
    table = graph.unpack(res.x)
    X = graph.positions(table)
    n_eval, converged, message = int(res.nfev), bool(res.status > 0), str(res.message)
    history = [-cost0, -float(res.cost)]
    if odometry_noise is not None:  # the second stage: every scan its own pose
        X, res2 = relax_walks(X, graph.seg, odo.variances, pairs, noise=float(odometry_noise),
                              closure_sd=float(closure_sd), loss=loss, reference=anchor,
                              anchor_index=graph.anchor_index, anchor_xy=graph.anchor_xy,
                              max_iter=int(max_iter), tol=FTOL, walkable=walkable)
        history.append(-float(res2.cost))
        n_eval += int(res2.nfev)
        converged = converged and bool(res2.status > 0)
        message = f"{message}; flexible walks: {res2.message}"
    return WalkGraphSolution(X, table, graph, history, n_eval, converged, message)


def track_points(X, segment) -> np.ndarray:
    """(m, 2) the scans of a map ``X`` (n, 2) and the midpoints between consecutive scans of
    each walk (``segment`` (n,); array order): what a floor plan registers."""
    seg = np.asarray(segment).reshape(-1)
    out = []
    for w in np.unique(seg):
        P = X[seg == w]
        out += [P, 0.5 * (P[1:] + P[:-1])]
    return np.concatenate(out)


def onto_plan(odo: Odometry, positions, table, plan, *,
              max_rotation_deg: float = PLAN_MAX_ROTATION_DEG):
    """A map put onto a floor plan (a :class:`~.floor_plan.FloorPlan` or its file, the
    user's): ``positions`` (n, 2) of the walks of ``odo`` with their poses ``table`` (W, 5)
    registered to the plan's walkable space (:func:`~.plan_registration.register_to_plan`: a
    rotation within ``max_rotation_deg`` of the map's own (magnetic) frame, a translation and a
    scale, no mirror).

    Returns ``(odometry, table, walkable, registration)``: the odometry scaled by the
    registration's scale, the poses in the plan's frame, the :class:`.factors.Walkable` factor
    of every scan (weight :data:`~.floor_plan.WALKABLE_WEIGHT`, cap
    :data:`~.floor_plan.WALKABLE_CAP_M`) and the
    :class:`~.plan_registration.PlanRegistration`.
    """
    from .floor_plan import WALKABLE_CAP_M, WALKABLE_WEIGHT, as_floor_plan
    from .plan_registration import register_to_plan

    plan = as_floor_plan(plan)
    reg = register_to_plan(track_points(positions, odo.segment), plan,
                           max_rotation_deg=max_rotation_deg)
    odo = dataclasses.replace(odo, displacements=np.asarray(odo.displacements) * reg.scale,
                              variances=np.asarray(odo.variances) * reg.scale**2)
    table = np.array(table, dtype=float)
    table[:, 0] += reg.angle
    table[:, 1:3] = reg.apply(table[:, 1:3])
    walkable = Walkable(np.arange(odo.n_scans), plan, WALKABLE_CAP_M, WALKABLE_WEIGHT)
    return odo, table, walkable, reg


def solve_on_plan(odo: Odometry, pairs, anchor: int, solution: WalkGraphSolution, plan, *,
                  max_rotation_deg: float = PLAN_MAX_ROTATION_DEG, **solver):
    """A solved walk graph put onto a floor plan (:func:`onto_plan`), then solved again from
    there with the plan's :class:`.factors.Walkable` factor on every scan in place of the
    gauge. ``solver``: :func:`solve_walk_graph`'s settings.

    Returns ``(solution, odometry, registration)``: the map in the plan's frame, the odometry
    scaled by the registration's scale, the :class:`~.plan_registration.PlanRegistration`.
    """
    odo, table, walkable, reg = onto_plan(odo, solution.positions, solution.table, plan,
                                          max_rotation_deg=max_rotation_deg)
    return solve_walk_graph(odo, pairs, anchor, table, walkable=walkable, **solver), odo, reg
