"""A fitted map put into a floor plan's frame: the rotation (no mirror), translation and scale
that put its tracks on the plan's walkable space (:class:`~.floor_plan.FloorPlan`), found with
no ground truth (:func:`register_to_plan`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import WifiSlamError
from .floor_plan import FloorPlan

__all__ = ["PlanRegistration", "register_to_plan"]


@dataclass(frozen=True)
class PlanRegistration:
    """A similarity transform ``x_plan = scale R(angle) (x - centre) + translation``.

    Attributes
    ----------
    angle:
        Rotation (radians in [-pi, pi), counter-clockwise; never a mirror).
    scale:
        Scale factor (1 for a rigid registration).
    translation:
        (2,) metres: where the map's ``centre`` lands in the plan's frame.
    centre:
        (2,) the map's point it rotates about (the points' mean), in the map's frame.
    cost:
        Mean robust cost of the registered points (lower is better).
    on_walkable:
        Fraction of the registered points on walkable space (exact polygons).
    """

    angle: float
    scale: float
    translation: np.ndarray
    centre: np.ndarray
    cost: float
    on_walkable: float

    def apply(self, points) -> np.ndarray:
        """(n, 2) map positions -> (n, 2) positions in the plan's frame (metres)."""
        P = np.asarray(points, float).reshape(-1, 2)
        c, s = math.cos(self.angle), math.sin(self.angle)
        R = np.array([[c, -s], [s, c]])
        return self.scale * (P - self.centre) @ R.T + self.translation


def _robust(d, cap):
    """Robust cost of distances ``d`` (metres) and its derivative: ``d^2 / (d^2 + cap^2)``."""
    q = d * d + cap * cap
    return d * d / q, 2 * d * cap * cap / (q * q)


def register_to_plan(points, plan: FloorPlan, *, scale: bool = True, max_scale_change: float = 0.2,
                     angle_step_deg: float = 3.0, coarse_resolution: float = 1.0,
                     cap: float = 3.0, candidates: int = 8, weights=None,
                     max_rotation_deg: float | None = None) -> PlanRegistration:
    """Put a fitted map into the plan's frame: the rotation (no mirror), translation and
    (optionally) scale that put its points on walkable space.

    Minimises the mean robust cost ``rho(d) = d^2 / (d^2 + cap^2)`` of the points' distances
    ``d`` to walkable space (:meth:`FloorPlan.distance`): a point on walkable space costs 0, one
    far off costs at most 1, so a few badly placed scans cannot drag the map. Two stages:

    1. **Exhaustive coarse search** over every rotation on a grid of ``angle_step_deg`` and every
       translation on a ``coarse_resolution`` grid over the plan's raster, at scale 1: for each
       angle, the rotated points' histogram is cross-correlated (FFT) with the cost raster.
    2. **Refinement** of the ``candidates`` best coarse poses (distinct angles) by L-BFGS-B over
       angle, translation and log-scale (bounded by ``max_scale_change``; fixed when
       ``scale=False``), on the bilinear distance field; the best refined pose is returned.

    Parameters
    ----------
    points:
        (n, 2) positions of the map (metres; its scale metric to a few %): scans, or track
        points. Non-finite rows are ignored.
    plan:
        The :class:`FloorPlan`.
    weights:
        Optional (n,) non-negative weights of the points (default equal).
    max_rotation_deg:
        When given, rotations are searched only within this many degrees of the map's own frame
        (default: all rotations). A phone map's frame is the magnetic one (x east, y north, from
        the rotation vector's yaw) and an ILC plan's frame the geographic one, so they differ by
        the declination plus the indoor magnetic bias of the map's walks: ``90`` rules out the
        half-turned maps a free search can prefer on a poor map.

    Returns
    -------
    :class:`PlanRegistration`.
    """
    P, w = _finite_weighted(points, weights)
    centre = np.average(P, axis=0, weights=w)
    Q = P - centre
    origin, rc, C = _coarse_cost(plan, coarse_resolution, cap)
    best = _coarse_poses(Q, w, C, origin, rc, _angle_grid(angle_step_deg, max_rotation_deg))
    starts = _distinct_starts(best, angle_step_deg, candidates)
    fun, x = _refine(starts, Q, w, plan, cap, scale, max_scale_change, max_rotation_deg)
    reg = PlanRegistration(float((x[0] + math.pi) % (2 * math.pi) - math.pi),
                           float(math.exp(x[3])), np.array(x[1:3]),
                           centre, fun, 0.0)
    on = float(np.average(plan.walkable(reg.apply(P)), weights=w))
    return PlanRegistration(reg.angle, reg.scale, reg.translation, centre, fun, on)


def _finite_weighted(points, weights) -> tuple[np.ndarray, np.ndarray]:
    """``(P, w)``: the (k, 2) points with finite coordinates and a finite positive weight, and
    their (k,) weights normalised to sum 1 (``weights`` None: equal); at least 3 of them."""
    P = np.asarray(points, float).reshape(-1, 2)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, float).reshape(-1)
    if w.shape != (len(P),):
        raise WifiSlamError(f"weights must have one value per point ({len(P)}), not {w.shape}")
    ok = np.isfinite(P).all(axis=1) & np.isfinite(w) & (w > 0)
    if ok.sum() < 3:
        raise WifiSlamError("registering a map onto a floor plan needs at least 3 finite points")
    return P[ok], w[ok] / w[ok].sum()


def _coarse_cost(plan: FloorPlan, coarse_resolution: float, cap: float):
    """``(origin, rc, C)``: the plan raster's robust cost (:func:`_robust` of the distance to
    walkable space, ``cap`` m) block-averaged to cells of ``rc`` m (the multiple of the plan's
    resolution nearest ``coarse_resolution``); ``C[i, j]`` covers ``origin + (j, i) rc`` onwards
    (x by columns, y by rows)."""
    origin, _, dist = plan._raster()
    f = max(1, int(round(coarse_resolution / plan.resolution)))
    rc = plan.resolution * f
    ny, nx = (dist.shape[0] // f) * f, (dist.shape[1] // f) * f
    cost_fine = _robust(dist[:ny, :nx], cap)[0]
    C = cost_fine.reshape(ny // f, f, nx // f, f).mean(axis=(1, 3))
    return origin, rc, C


def _angle_grid(angle_step_deg: float, max_rotation_deg: float | None) -> np.ndarray:
    """The rotations (degrees) of the coarse search: every ``angle_step_deg`` over the full turn,
    or within +-``max_rotation_deg`` of 0 when that is below 180."""
    grid = np.arange(0.0, 360.0, angle_step_deg)
    if max_rotation_deg is not None:
        lim = float(max_rotation_deg)
        grid = np.arange(-lim, lim + 1e-9, angle_step_deg) if lim < 180 else grid
    return grid


def _coarse_poses(Q: np.ndarray, w: np.ndarray, C: np.ndarray, origin, rc: float,
                  grid_deg: np.ndarray) -> list[tuple]:
    """The best translation at scale 1 for each rotation of ``grid_deg`` (degrees) at which the
    centred points ``Q`` (k, 2) fit into the cost raster ``C`` (:func:`_coarse_cost`): a list of
    ``(mean cost, angle rad, (2,) translation m)``, by FFT correlation of the points' histogram
    (weights ``w`` (k,)) with ``C``; an error when they fit at no rotation."""
    from scipy.signal import fftconvolve

    cny, cnx = C.shape
    best = []  # (cost, angle, tx, ty)
    for ang in np.deg2rad(grid_deg):
        c, s = math.cos(ang), math.sin(ang)
        X = Q @ np.array([[c, -s], [s, c]]).T
        lo = X.min(0)
        ij = np.floor((X - lo) / rc).astype(int)
        hy, hx = ij[:, 1].max() + 1, ij[:, 0].max() + 1
        if hy > cny or hx > cnx:
            continue  # the map does not fit into the raster at this angle
        H = np.zeros((hy, hx))
        np.add.at(H, (ij[:, 1], ij[:, 0]), w)
        # score[a, b] = sum H[i, j] C[a + i, b + j]  (correlation; 'valid' offsets only)
        S = fftconvolve(C, H[::-1, ::-1], mode="valid")
        a, b = np.unravel_index(np.argmin(S), S.shape)
        # (a point in histogram cell j, about lo + (j + 0.5) rc, goes to C's cell b + j, centred
        # at origin + (b + j + 0.5) rc: the translation is origin + b rc - lo)
        t = origin + rc * np.array([b, a]) - lo
        best.append((float(S[a, b]), float(ang), t))
    if not best:
        raise WifiSlamError("the map is larger than the floor plan's raster at every rotation")
    return best


def _distinct_starts(best: list[tuple], angle_step_deg: float, candidates: int) -> list[tuple]:
    """Up to ``candidates`` ``(angle rad, translation)`` of the coarse poses ``best``, cheapest
    first, each more than 2.5 angle steps from the angles of those before it."""
    best = sorted(best, key=lambda b: b[0])
    starts, used = [], []
    for cst, ang, t in best:
        apart = math.radians(2.5 * angle_step_deg)
        if all(abs((ang - u + math.pi) % (2 * math.pi) - math.pi) > apart for u in used):
            starts.append((ang, t))
            used.append(ang)
        if len(starts) >= candidates:
            break
    return starts


def _pose_cost(theta, Q: np.ndarray, w: np.ndarray, plan: FloorPlan, cap: float):
    """The mean robust cost (weights ``w`` (k,)) of the centred points ``Q`` (k, 2) put at the
    pose ``theta = (angle rad, tx m, ty m, log scale)`` on the plan, and its (4,) gradient."""
    ang, tx, ty, ls = theta
    sc = math.exp(ls)
    c, s = math.cos(ang), math.sin(ang)
    R = np.array([[c, -s], [s, c]])
    RQ = Q @ R.T
    X = sc * RQ + (tx, ty)
    d, g = plan.distance(X)
    rho, drho = _robust(d, cap)
    G = (w * drho)[:, None] * g  # d cost / d X
    dR = np.array([[-s, -c], [c, -s]])
    return float(w @ rho), np.array([
        float(np.sum(G * (sc * Q @ dR.T))), float(G[:, 0].sum()), float(G[:, 1].sum()),
        float(np.sum(G * (sc * RQ)))])


def _refine(starts: list[tuple], Q: np.ndarray, w: np.ndarray, plan: FloorPlan, cap: float,
            scale: bool, max_scale_change: float, max_rotation_deg: float | None):
    """``(cost, x)``: the best of the L-BFGS-B refinements of :func:`_pose_cost` from each start
    ``(angle rad, translation)``, ``x = (angle rad, tx m, ty m, log scale)``; the log-scale
    bounded by ``log1p(max_scale_change)`` (0 without ``scale``), the angle by
    ``max_rotation_deg`` when that is below 180."""
    from scipy.optimize import minimize

    ls_bound = math.log1p(max_scale_change) if scale else 0.0
    results = []
    for ang, t in starts:
        x0 = np.array([ang, t[0], t[1], 0.0])
        ab = ((None, None) if max_rotation_deg is None or max_rotation_deg >= 180 else
              (-math.radians(max_rotation_deg), math.radians(max_rotation_deg)))
        bounds = [ab, (None, None), (None, None), (-ls_bound, ls_bound)]
        res = minimize(_pose_cost, x0, args=(Q, w, plan, cap), jac=True, method="L-BFGS-B",
                       bounds=bounds, options={"maxiter": 200})
        results.append((float(res.fun), res.x))
    return min(results, key=lambda r: r[0])
