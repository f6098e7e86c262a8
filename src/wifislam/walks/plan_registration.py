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
    from scipy.optimize import minimize
    from scipy.signal import fftconvolve

    P = np.asarray(points, float).reshape(-1, 2)
    w = np.ones(len(P)) if weights is None else np.asarray(weights, float).reshape(-1)
    if w.shape != (len(P),):
        raise WifiSlamError(f"weights must have one value per point ({len(P)}), not {w.shape}")
    ok = np.isfinite(P).all(axis=1) & np.isfinite(w) & (w > 0)
    if ok.sum() < 3:
        raise WifiSlamError("registering a map onto a floor plan needs at least 3 finite points")
    P, w = P[ok], w[ok] / w[ok].sum()
    centre = np.average(P, axis=0, weights=w)
    Q = P - centre

    # stage 1: coarse cost raster (robust cost of the distance), block-averaged to coarse cells
    origin, _, dist = plan._raster()
    f = max(1, int(round(coarse_resolution / plan.resolution)))
    rc = plan.resolution * f
    ny, nx = (dist.shape[0] // f) * f, (dist.shape[1] // f) * f
    cost_fine = _robust(dist[:ny, :nx], cap)[0]
    C = cost_fine.reshape(ny // f, f, nx // f, f).mean(axis=(1, 3))
    cny, cnx = C.shape
    best = []  # (cost, angle, tx, ty)
    grid = np.arange(0.0, 360.0, angle_step_deg)
    if max_rotation_deg is not None:
        lim = float(max_rotation_deg)
        grid = np.arange(-lim, lim + 1e-9, angle_step_deg) if lim < 180 else grid
    for ang in np.deg2rad(grid):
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
    best.sort(key=lambda b: b[0])
    starts, used = [], []
    for cst, ang, t in best:
        apart = math.radians(2.5 * angle_step_deg)
        if all(abs((ang - u + math.pi) % (2 * math.pi) - math.pi) > apart for u in used):
            starts.append((ang, t))
            used.append(ang)
        if len(starts) >= candidates:
            break

    def objective(theta):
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

    ls_bound = math.log1p(max_scale_change) if scale else 0.0
    results = []
    for ang, t in starts:
        x0 = np.array([ang, t[0], t[1], 0.0])
        ab = ((None, None) if max_rotation_deg is None or max_rotation_deg >= 180 else
              (-math.radians(max_rotation_deg), math.radians(max_rotation_deg)))
        bounds = [ab, (None, None), (None, None), (-ls_bound, ls_bound)]
        res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": 200})
        results.append((float(res.fun), res.x))
    fun, x = min(results, key=lambda r: r[0])
    reg = PlanRegistration(float((x[0] + math.pi) % (2 * math.pi) - math.pi),
                           float(math.exp(x[3])), np.array(x[1:3]),
                           centre, fun, 0.0)
    on = float(np.average(plan.walkable(reg.apply(P)), weights=w))
    return PlanRegistration(reg.angle, reg.scale, reg.translation, centre, fun, on)
