"""A floor plan as a user's input: where people can walk, in the metre frame of the floor.

A plan is an optional input, like anchors (:mod:`wifislam.data.anchors`): it is never the
ground truth, but it fixes the map's frame (a map registered onto it needs no alignment) and
tells where a walk can be (walkable space: inside the floor's outline, outside every shop, room
or other polygon drawn on it).

**The ILC plan's frame.** The Indoor Location Competition's ``geojson_map.json`` holds the plan
in WGS-84 longitude/latitude: one feature is the floor's outline (the feature with the largest
bounding box, a MultiPolygon in the ILC files), every other feature a polygon drawn on the floor
(shops, rooms, voids, lifts). The source does not say how it maps onto the metre frame of the
walks' ``TYPE_WAYPOINT`` lines. :func:`read_floor_plan` uses a local equirectangular projection
(east = ``R cos(lat0) dlon``, north = ``R dlat`` with ``R`` = 6378137 m and ``lat0`` the latitude
of the outline's bounding-box centre), x east from the outline's west edge and y north from its
south edge, **no flip of either axis**: the outline's extent is then ``floor_info.json``'s
``map_info`` width and height to 1e-6 on site 1 F1, F2 and site 2 F4, F5, and every waypoint of
those four floors (742, 699, 193, 278) lies inside the outline; outside every other polygon lie
100 %, 98.4 %, 100 %, 100 % of them (F2's exceptions stand in polygons named as rest areas and one
shop). Mirrored x, flipped y, both, or a 2 m shift east put 4-77 % of them on walkable space
(``tests/walks/test_floor_plan.py`` checks it on the real files). Where ``floor_info.json`` is
given, the plan is scaled per axis onto its ``[0, width] x [0, height]`` (a no-op on those floors),
and a plan whose projected extent is more than 2 % off it is refused.

**The distance field.** :meth:`FloorPlan.distance` returns each point's distance (metres) to the
nearest walkable place (0 on walkable space) and its gradient, from a raster of the walkable
mask at :attr:`FloorPlan.resolution` metres (0.5 m by default) through
:func:`scipy.ndimage.distance_transform_edt`, interpolated bilinearly: a penalty that pulls a
position onto walkable space (:func:`.plan_registration.register_to_plan` uses it to put a fitted
map into the plan's frame).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import DataFormatError, WifiSlamError

__all__ = ["FloorPlan", "read_floor_plan", "as_floor_plan", "check_floor_plan", "plan_path", "points_in_polygon", "EARTH_RADIUS_M",
           "WALKABLE_WEIGHT", "WALKABLE_CAP_M"]

#: WGS-84 equatorial radius (metres) of the local projection of :func:`read_floor_plan`
EARTH_RADIUS_M = 6378137.0
#: largest relative difference of the projected outline's extent from floor_info.json's
EXTENT_TOLERANCE = 0.02
#: margin (metres) of the distance raster beyond the plan's extent on every side
RASTER_MARGIN_M = 30.0
#: weight and cap (metres) of the walkable-space factor of a map on a plan
#: (:class:`wifislam.walks.factors.Walkable`): the first setting tried on ILC F1 (weights 0.25-16
#: and caps 3-10 m were no better there; F2, F4, F5 unchanged; benchmarks/floor_plan.py)
WALKABLE_WEIGHT, WALKABLE_CAP_M = 1.0, 3.0


def points_in_polygon(points, rings) -> np.ndarray:
    """Whether each point lies inside a polygon given as rings (even-odd rule).

    Parameters
    ----------
    points:
        (n, 2) positions (any unit, the rings' unit).
    rings:
        Sequence of (k, 2) closed or open rings: the exterior and its holes (a point inside a
        hole is outside the polygon; the rings' orientation does not matter).

    Returns
    -------
    (n,) bool. A point exactly on an edge may come out either way.
    """
    P = np.asarray(points, float).reshape(-1, 2)
    inside = np.zeros(len(P), bool)
    for ring in rings:
        R = np.asarray(ring, float).reshape(-1, 2)
        if len(R) < 3:
            continue
        lo, hi = R.min(0), R.max(0)
        cand = np.flatnonzero((P[:, 0] >= lo[0]) & (P[:, 0] <= hi[0])
                              & (P[:, 1] >= lo[1]) & (P[:, 1] <= hi[1]))
        if cand.size == 0:
            continue
        x, y = P[cand, 0][:, None], P[cand, 1][:, None]
        x0, y0 = R[:, 0][None, :], R[:, 1][None, :]
        x1, y1 = np.roll(R[:, 0], -1)[None, :], np.roll(R[:, 1], -1)[None, :]
        straddles = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        crossings = np.count_nonzero(straddles & (x < xc), axis=1)
        inside[cand] ^= (crossings % 2).astype(bool)
    return inside


def _polygon_area(rings) -> float:
    """Area of a polygon (exterior minus holes; shoelace formula, the rings' unit squared)."""
    total = 0.0
    for i, ring in enumerate(rings):
        R = np.asarray(ring, float)
        a = 0.5 * abs(float(np.dot(R[:, 0], np.roll(R[:, 1], -1))
                            - np.dot(R[:, 1], np.roll(R[:, 0], -1))))
        total += a if i == 0 else -a
    return total


@dataclass(frozen=True)
class FloorPlan:
    """Walkable space of one floor, in metres in the floor's frame.

    Attributes
    ----------
    floor:
        Polygons of the floor (each a tuple of (k, 2) rings in metres: exterior, then holes): a
        point is on the floor when it is inside any of them.
    obstacles:
        Polygons drawn on the floor (shops, rooms, voids) in the same form: not walkable.
    width, height:
        The frame's extent (metres): the plan lies in ``[0, width] x [0, height]``.
    resolution:
        Cell size (metres) of the raster behind :meth:`distance`.
    source:
        The file it was read from, or None.
    """

    floor: tuple
    obstacles: tuple = ()
    width: float = 0.0
    height: float = 0.0
    resolution: float = 0.5
    source: str | None = None
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        if not self.floor:
            raise WifiSlamError("a floor plan needs at least one floor polygon")
        if not (self.resolution > 0 and math.isfinite(self.resolution)):
            raise WifiSlamError("a floor plan's raster resolution must be > 0 m, not "
                                f"{self.resolution}")
        if not (self.width > 0 and self.height > 0):
            lo, hi = self._bounds()
            object.__setattr__(self, "width", float(max(hi[0], 0.0)))
            object.__setattr__(self, "height", float(max(hi[1], 0.0)))

    def _bounds(self):
        pts = np.concatenate([np.asarray(r, float).reshape(-1, 2)
                              for poly in self.floor for r in poly])
        return pts.min(0), pts.max(0)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the frame in metres: ``(0, width, 0, height)``."""
        return 0.0, float(self.width), 0.0, float(self.height)

    def walkable(self, points) -> np.ndarray:
        """Whether each of (n, 2) positions (metres, the plan's frame) is walkable: inside a
        floor polygon and outside every obstacle. Returns (n,) bool (exact polygons, no raster)."""
        P = np.asarray(points, float).reshape(-1, 2)
        on_floor = np.zeros(len(P), bool)
        for poly in self.floor:
            on_floor |= points_in_polygon(P, poly)
        blocked = np.zeros(len(P), bool)
        idx = np.flatnonzero(on_floor)
        for poly in self.obstacles:
            if idx.size == 0:
                break
            blocked[idx] |= points_in_polygon(P[idx], poly)
        return on_floor & ~blocked & np.isfinite(P).all(axis=1)

    # -- the raster and its distance field ------------------------------------------------
    def _raster(self):
        """(origin (2,), mask (ny, nx) bool, distance (ny, nx) metres) of cell centres
        ``origin + (i + 0.5) resolution``, over the extent plus :data:`RASTER_MARGIN_M`."""
        if "raster" not in self._cache:
            from scipy.ndimage import distance_transform_edt

            r = float(self.resolution)
            origin = np.array([-RASTER_MARGIN_M, -RASTER_MARGIN_M])
            nx = int(math.ceil((self.width + 2 * RASTER_MARGIN_M) / r))
            ny = int(math.ceil((self.height + 2 * RASTER_MARGIN_M) / r))
            xs = origin[0] + (np.arange(nx) + 0.5) * r
            ys = origin[1] + (np.arange(ny) + 0.5) * r
            gx, gy = np.meshgrid(xs, ys)
            mask = self.walkable(np.c_[gx.ravel(), gy.ravel()]).reshape(ny, nx)
            if not mask.any():
                raise WifiSlamError(f"{self.source or 'floor plan'}: no walkable cell at "
                                    f"{r} m resolution (every floor cell is under an obstacle)")
            dist = distance_transform_edt(~mask) * r
            self._cache["raster"] = (origin, mask, dist)
        return self._cache["raster"]

    def distance_raster(self):
        """(origin (2,), distance (ny, nx) metres): each raster cell centre's distance to the
        nearest walkable cell centre (0 on walkable space), the cells as :meth:`walkable_mask`'s;
        what :meth:`distance` interpolates."""
        origin, _, dist = self._raster()
        return origin.copy(), dist.copy()

    def walkable_mask(self):
        """(origin (2,), mask (ny, nx) bool): the raster of walkable space; cell (i, j) has its
        centre at ``origin + ((j + 0.5) resolution, (i + 0.5) resolution)`` metres."""
        origin, mask, _ = self._raster()
        return origin, mask

    def walkable_fraction(self) -> float:
        """Fraction of the frame ``[0, width] x [0, height]`` that is walkable (raster)."""
        origin, mask, _ = self._raster()
        m = int(round(RASTER_MARGIN_M / self.resolution))
        inner = mask[m:mask.shape[0] - m, m:mask.shape[1] - m]
        return float(inner.mean())

    def distance(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Distance of each position to walkable space and its gradient.

        Parameters
        ----------
        points:
            (n, 2) positions in metres in the plan's frame.

        Returns
        -------
        (d (n,), grad (n, 2)): metres to the nearest walkable cell centre (0 on walkable space,
        to within a cell), bilinear in the raster's cells, and its exact gradient (d d / d x,
        d d / d y). Beyond the raster (more than :data:`RASTER_MARGIN_M` outside the frame) the
        distance grows as the edge's value plus the distance to the raster's edge. Non-finite
        points give NaN.
        """
        origin, _, dist = self._raster()
        P = np.asarray(points, float).reshape(-1, 2)
        r = float(self.resolution)
        ny, nx = dist.shape
        # continuous cell coordinates: cell centre j at u = j
        u = (P[:, 0] - origin[0]) / r - 0.5
        v = (P[:, 1] - origin[1]) / r - 0.5
        uc = np.clip(u, 0.0, nx - 1.0)
        vc = np.clip(v, 0.0, ny - 1.0)
        bad = ~np.isfinite(P).all(axis=1)
        uc[bad] = 0.0
        vc[bad] = 0.0
        j0 = np.minimum(np.floor(uc).astype(int), nx - 2)
        i0 = np.minimum(np.floor(vc).astype(int), ny - 2)
        fu, fv = uc - j0, vc - i0
        d00, d01 = dist[i0, j0], dist[i0, j0 + 1]
        d10, d11 = dist[i0 + 1, j0], dist[i0 + 1, j0 + 1]
        d = (1 - fv) * ((1 - fu) * d00 + fu * d01) + fv * ((1 - fu) * d10 + fu * d11)
        gu = (1 - fv) * (d01 - d00) + fv * (d11 - d10)
        gv = (1 - fu) * (d10 - d00) + fu * (d11 - d01)
        grad = np.c_[gu, gv] / r
        # outside the raster: add the distance to it, pointing away from it
        ex = (u - uc) * r
        ey = (v - vc) * r
        out = np.hypot(ex, ey)
        far = out > 0
        if far.any():  # the clipped axis's derivative is that of the added distance
            d = d + out
            grad[ex != 0, 0] = 0.0
            grad[ey != 0, 1] = 0.0
            grad[far] += np.c_[ex[far], ey[far]] / out[far, None]
        d[bad] = np.nan
        grad[bad] = np.nan
        return d, grad

    def penalty(self, points, cap: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
        """A robust least-squares residual of each position's distance to walkable space.

        ``r = d / sqrt(d^2 + cap^2)`` with ``d`` from :meth:`distance`: 0 on walkable space,
        ``d / cap`` close to it, tending to 1 far off (so a badly placed scan costs at most 1 in
        a sum of squares); ``r^2`` is the cost :func:`.plan_registration.register_to_plan` minimises.

        Parameters
        ----------
        points:
            (n, 2) positions in metres in the plan's frame.
        cap:
            The distance (metres) where the cost is half its maximum.

        Returns
        -------
        (r (n,), dr (n, 2)): the residuals and their gradients with respect to the positions.
        """
        d, g = self.distance(points)
        q = np.sqrt(d * d + cap * cap)
        return d / q, (cap * cap / q ** 3)[:, None] * g


def _as_number(v, path, what):
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise DataFormatError(f"{what} is not a number: {v!r}", path=path) from None
    if not math.isfinite(x):
        raise DataFormatError(f"{what} is not finite: {v!r}", path=path)
    return x


def _read_floor_info(path: Path) -> tuple[float, float]:
    """(width, height) metres from an ILC ``floor_info.json``'s ``map_info``."""
    try:
        info = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise DataFormatError(f"cannot read the floor info: {exc.strerror or exc}",
                              path=path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DataFormatError(f"not a JSON file: {exc}", path=path) from None
    mi = info.get("map_info") if isinstance(info, dict) else None
    if not isinstance(mi, dict) or "width" not in mi or "height" not in mi:
        raise DataFormatError("expected {'map_info': {'width': metres, 'height': metres}}",
                              path=path)
    w = _as_number(mi["width"], path, "map_info.width")
    h = _as_number(mi["height"], path, "map_info.height")
    if w <= 0 or h <= 0:
        raise DataFormatError(f"map_info width and height must be > 0 m, not {w} x {h}", path=path)
    return w, h


def _feature_polygons(feature, path, k):
    """The polygons of one GeoJSON feature: a list of lists of (m, 2) lon/lat rings."""
    geom = feature.get("geometry") if isinstance(feature, dict) else None
    if not isinstance(geom, dict):
        raise DataFormatError(f"feature {k} has no geometry", path=path)
    kind, coords = geom.get("type"), geom.get("coordinates")
    if kind == "Polygon":
        polys = [coords]
    elif kind == "MultiPolygon":
        polys = coords
    else:
        return []  # points, lines: nothing to walk round
    out = []
    try:
        for poly in polys:
            rings = [np.asarray(r, float)[:, :2] for r in poly]
            if rings and all(len(r) >= 3 for r in rings):
                out.append(rings)
            else:
                raise ValueError("a ring has fewer than 3 points")
    except (TypeError, ValueError, IndexError) as exc:
        raise DataFormatError(f"feature {k} ({kind}): bad coordinates ({exc})", path=path) from None
    for rings in out:
        for r in rings:
            if not np.isfinite(r).all():
                raise DataFormatError(f"feature {k} ({kind}): non-finite coordinates", path=path)
            if (np.abs(r[:, 0]) > 180).any() or (np.abs(r[:, 1]) > 90).any():
                raise DataFormatError(f"feature {k} ({kind}): coordinates are not WGS-84 "
                                      "longitude/latitude degrees (|lon| <= 180, |lat| <= 90)",
                                      path=path)
    return out


def read_floor_plan(path, floor_info=None, *, resolution: float = 0.5) -> FloorPlan:
    """Read an ILC floor plan (``geojson_map.json``) into the floor's metre frame.

    Parameters
    ----------
    path:
        A GeoJSON FeatureCollection in WGS-84 lon/lat: the feature with the largest bounding box
        is the floor's outline (its polygons are the floor), every other polygon feature an
        obstacle (shop, room, void). Or a folder holding ``geojson_map.json``.
    floor_info:
        ILC ``floor_info.json`` (``map_info.width/height`` in metres); by default the one next to
        the plan when there is one. Given, the projected plan is scaled per axis onto
        ``[0, width] x [0, height]`` (its extent must agree to 2 %). ``False``: not used.
    resolution:
        Cell size (metres) of the distance raster (:meth:`FloorPlan.distance`).

    Returns
    -------
    :class:`FloorPlan` in metres: x east from the outline's west edge, y north from its south
    edge (the frame of the ILC waypoints; module docstring).

    Raises
    ------
    DataFormatError (a :class:`WifiSlamError`) naming the file: unreadable, not JSON, not a
    FeatureCollection, no polygon, coordinates not lon/lat, or an extent that disagrees with
    ``floor_info.json``.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "geojson_map.json"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise DataFormatError("no such floor plan file", path=path) from None
    except OSError as exc:
        raise DataFormatError(f"cannot read the floor plan: {exc.strerror or exc}",
                              path=path) from None
    except UnicodeDecodeError:
        raise DataFormatError("not a GeoJSON text file (not UTF-8)", path=path) from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataFormatError(f"not a JSON file: {exc}", path=path) from None
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" \
            or not isinstance(doc.get("features"), list):
        raise DataFormatError("expected a GeoJSON FeatureCollection (a 'features' list)", path=path)
    feats = [(k, _feature_polygons(f, path, k)) for k, f in enumerate(doc["features"])]
    feats = [(k, p) for k, p in feats if p]
    if not feats:
        raise DataFormatError("no Polygon or MultiPolygon feature: nothing to take as the floor",
                              path=path)

    def bbox_area(polys):
        pts = np.concatenate([r for rings in polys for r in rings])
        span = pts.max(0) - pts.min(0)
        return float(span[0] * span[1])

    outline_k = max(feats, key=lambda kp: bbox_area(kp[1]))[0]
    outline = next(p for k, p in feats if k == outline_k)
    pts = np.concatenate([r for rings in outline for r in rings])
    lo, hi = pts.min(0), pts.max(0)
    lat0 = math.radians(0.5 * (lo[1] + hi[1]))
    kx = math.radians(1.0) * EARTH_RADIUS_M * math.cos(lat0)
    ky = math.radians(1.0) * EARTH_RADIUS_M
    width, height = (hi[0] - lo[0]) * kx, (hi[1] - lo[1]) * ky
    if width <= 0 or height <= 0:
        raise DataFormatError("the floor outline has no area", path=path)
    sx = sy = 1.0
    if floor_info is None:
        cand = path.parent / "floor_info.json"
        floor_info = cand if cand.is_file() else False
    if floor_info is not False:
        fw, fh = _read_floor_info(Path(floor_info))
        off = max(abs(width / fw - 1), abs(height / fh - 1))
        if off > EXTENT_TOLERANCE:
            raise DataFormatError(
                f"the plan's outline spans {width:.2f} x {height:.2f} m, but {floor_info} says "
                f"{fw:.2f} x {fh:.2f} m ({100 * off:.1f} % off, more than "
                f"{100 * EXTENT_TOLERANCE:.0f} %): not the same floor, or not the ILC convention",
                path=path)
        sx, sy = fw / width, fh / height
        width, height = fw, fh

    def to_m(ring):
        return np.c_[(ring[:, 0] - lo[0]) * kx * sx, (ring[:, 1] - lo[1]) * ky * sy]

    floor = tuple(tuple(to_m(r) for r in rings) for rings in outline)
    obstacles = tuple(tuple(to_m(r) for r in rings)
                      for k, polys in feats if k != outline_k for rings in polys)
    return FloorPlan(floor, obstacles, float(width), float(height), float(resolution), str(path))


def check_floor_plan(plan, name: str = "floor_plan") -> None:
    """Raise :class:`~wifislam.errors.WifiSlamError` unless ``plan`` is None, a
    :class:`FloorPlan` or the path of a file or folder that exists (read later)."""
    if plan is None or isinstance(plan, FloorPlan):
        return
    if not isinstance(plan, (str, os.PathLike)):
        raise WifiSlamError(f"{name} must be a GeoJSON file's path or a FloorPlan, got "
                            f"{type(plan).__name__}")
    if not Path(plan).exists():
        raise WifiSlamError(f"{name}: no such file or folder: {plan}")


def plan_path(plan) -> str:
    """The absolute path of ``plan`` (a path, or a :class:`FloorPlan` read from a file), as a
    model's settings record it; a plan built in memory has none and cannot be recorded."""
    source = getattr(plan, "source", None) if isinstance(plan, FloorPlan) else plan
    if source is None:
        raise WifiSlamError("floor_plan: a FloorPlan built in memory cannot be recorded in "
                            "model.json or fit.json; read it from its GeoJSON file "
                            "(wifislam.walks.floor_plan.read_floor_plan)")
    return str(Path(source).resolve())


def as_floor_plan(plan) -> FloorPlan:
    """``plan`` itself if it is a :class:`FloorPlan`, else the plan read from that file
    (:func:`read_floor_plan`)."""
    return plan if isinstance(plan, FloorPlan) else read_floor_plan(plan)
