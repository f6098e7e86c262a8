"""Export a fitted run's map for use outside wifislam: GeoJSON, signal-map grids, a plan overlay.

Frames
------
Every export is in the *map's frame*, :class:`MapFrame`, resolved from the run's ``fit.json``:

``latent``
    The map of a WiFi-only fit (``latent_units`` None): unitless latent coordinates, defined
    only up to a rotation, translation and scale. Exported as they are; never georeferenced.
``local``
    A map in metres (``latent_units`` "m": the odometry model, the pose graph): ``x``, ``y``
    metres. With ``--anchors`` it is the building's frame in which the anchors were given,
    otherwise the walks' own dead-reckoning frame.
``wgs84``
    A map in metres whose frame is a local east-north frame with a known geographic origin
    ``(lat0, lon0)``: converted to WGS-84 longitude, latitude by the inverse of the
    equirectangular projection of the IPIN loader (:func:`wifislam.data.formats.ipin.project`,
    WGS-84 radii of curvature at ``lat0``: exact inverse of that projection, so a landmark the
    loader projected comes back to its own latitude and longitude). The origin is the user's
    (``origin=(lat, lon)``), or, for a run fitted on IPIN logfiles with anchors at their
    landmarks, the loader's default origin (:func:`~wifislam.data.formats.ipin.default_origin`
    of the files' first landmarks), recognised by every anchor lying within
    :data:`LANDMARK_MATCH_M` of a projected landmark of the input files.

GeoJSON
-------
RFC 7946 coordinates are WGS-84 longitude, latitude. A ``wgs84`` export follows it. A ``local``
or ``latent`` export writes the map's own coordinates (RFC 7946, section 4: another CRS only by
prior arrangement between the parties): its top-level foreign member ``"frame"`` says so (its
``"crs"`` is ``"local"`` or ``"latent"``), and a GIS that assumes WGS-84 will misplace it.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import warnings
from pathlib import Path
from typing import Sequence, Union

import numpy as np

from ..errors import WifiSlamError
from ..io import atomic_open, write_text
from .records import FitSummary

__all__ = ["MapFrame", "map_frame", "LatentTable", "read_latent_csv", "geojson_features",
           "export_geojson", "export_signal_maps", "read_floor_plan", "draw_floor_plan",
           "plan_path_for", "LANDMARK_MATCH_M", "SIGNAL_MAPS_NPZ"]

#: a file path
PathLike = Union[str, "os.PathLike[str]"]
#: what ``origin=`` takes: None or "auto", "ipin", "local", (lat, lon) or "LAT,LON" degrees
Origin = Union[None, str, Sequence[float]]
#: an anchor this close (metres) to a projected IPIN landmark counts as taken from it
LANDMARK_MATCH_M = 0.5
#: the NPZ of all exported signal maps, in ``export_signal_maps``'s folder
SIGNAL_MAPS_NPZ = "signal_maps.npz"
_DEG_DIGITS = 8  # 1e-8 degree ~ 1 mm
_M_DIGITS = 3


# ---------------------------------------------------------------------------- frames
@dataclasses.dataclass(frozen=True)
class MapFrame:
    """The frame of a run's map: ``kind`` "latent", "local" or "wgs84" (module docstring),
    ``units`` "m" or None, the geographic ``origin`` ``(lat0, lon0)`` of a "wgs84" frame, and
    ``source``: one line saying how the frame was established (or why it is not geographic)."""

    kind: str
    units: str | None
    origin: tuple[float, float] | None = None
    source: str = ""

    def __post_init__(self):
        if self.kind not in ("latent", "local", "wgs84"):
            raise ValueError(f"unknown frame kind {self.kind!r}")
        if (self.kind == "wgs84") != (self.origin is not None):
            raise ValueError("a wgs84 frame needs an origin, and only it has one")

    def _degrees_per_metre(self) -> tuple[float, float]:
        """(degrees of longitude per metre east, degrees of latitude per metre north) of the
        loader's projection at the origin (exactly linear in the angles, so exactly inverted)."""
        from ..data.formats.ipin import project

        lat0, lon0 = self.origin
        east = float(project(lat0, lon0 + 1.0, self.origin)[0, 0])
        north = float(project(lat0 + 1.0, lon0, self.origin)[0, 1])
        return 1.0 / east, 1.0 / north

    def to_lonlat(self, xy) -> np.ndarray:
        """(k, 2) WGS-84 longitude, latitude (degrees) of ``xy`` (k, 2) metres east and north
        of the origin: the inverse of :func:`wifislam.data.formats.ipin.project`."""
        if self.kind != "wgs84":
            raise WifiSlamError(f"a {self.kind} map has no geographic coordinates")
        xy = np.asarray(xy, float).reshape(-1, 2)
        dlon, dlat = self._degrees_per_metre()
        lat0, lon0 = self.origin
        lon = (lon0 + xy[:, 0] * dlon + 180.0) % 360.0 - 180.0
        return np.column_stack([lon, lat0 + xy[:, 1] * dlat])

    def from_lonlat(self, lonlat) -> np.ndarray:
        """(k, 2) metres east and north of the origin of WGS-84 ``lonlat`` (k, 2) degrees."""
        from ..data.formats.ipin import project

        if self.kind != "wgs84":
            raise WifiSlamError(f"a {self.kind} map has no geographic origin: WGS-84 "
                                "coordinates cannot be put in it (give --origin LAT,LON)")
        lonlat = np.asarray(lonlat, float).reshape(-1, 2)
        return project(lonlat[:, 1], lonlat[:, 0], self.origin)

    def to_json(self) -> dict:
        """The GeoJSON's top-level ``"frame"`` member."""
        if self.kind == "wgs84":
            lat0, lon0 = self.origin
            return {"crs": "WGS-84", "coordinates": "longitude, latitude (degrees, RFC 7946)",
                    "origin": {"lat": lat0, "lon": lon0},
                    "projection": "the map's x east, y north metres from the origin, by the "
                                  "inverse equirectangular projection (WGS-84 radii of "
                                  "curvature at the origin's latitude)",
                    "sd_units": "m", "source": self.source}
        if self.kind == "local":
            return {"crs": "local", "units": "m",
                    "coordinates": "x, y metres of the map's own frame, NOT WGS-84 longitude/"
                                   "latitude (RFC 7946 section 4: another CRS by prior "
                                   "arrangement only)",
                    "sd_units": "m", "source": self.source}
        return {"crs": "latent", "units": None,
                "coordinates": "z1, z2: unitless latent map coordinates (defined up to a "
                               "rotation, translation and scale), NOT WGS-84",
                "sd_units": "latent", "source": self.source}


def _parse_origin(origin) -> tuple[float, float]:
    if isinstance(origin, str):
        parts = origin.replace(" ", "").split(",")
    else:
        parts = list(origin)
    try:
        lat, lon = (float(v) for v in parts)
    except (TypeError, ValueError):
        raise WifiSlamError(f"origin must be LAT,LON in degrees, got {origin!r}") from None
    if not (math.isfinite(lat) and math.isfinite(lon) and -90 < lat < 90 and -180 <= lon <= 360):
        raise WifiSlamError(f"origin {origin!r} is not a latitude, longitude in degrees")
    return lat, lon


def _ipin_origin(summary: FitSummary, check_anchors: bool) -> tuple[tuple[float, float] | None,
                                                                        str]:
    """(the IPIN loader's default origin of the run's input files, how it was found), or
    (None, why not). With ``check_anchors``, every anchor must lie on a projected landmark."""
    from ..data.formats import detect_format, ipin

    files = [Path(p) for p in summary.input_files]
    if not files:
        return None, "fit.json names no input files"
    missing = [p for p in files if not p.is_file()]
    if missing:
        return None, f"input file {missing[0]} is not there to read its landmarks"
    try:
        if any(detect_format(p) != "ipin" for p in files):
            return None, "the inputs are not IPIN logfiles"
    except WifiSlamError as exc:
        return None, f"the inputs cannot be read ({exc})"
    landmarks = [ipin.read_landmarks(p) for p in files]
    origins = {ipin.default_origin(lm.lat[0], lm.lon[0]) for lm in landmarks if lm.times.size}
    if len(origins) != 1:
        return None, ("the logfiles have no landmarks" if not origins
                      else f"the logfiles' default origins differ ({sorted(origins)})")
    (origin,) = origins
    how = (f"the IPIN loader's default origin of the input logfiles ({origin[0]:g} N, "
           f"{origin[1]:g} E: the first landmark rounded to "
           f"{ipin.ORIGIN_ROUNDING_DEG:g} degree)")
    if not check_anchors:
        return origin, how
    anchors = summary.anchors or {}
    if not anchors.get("file"):
        return None, "the fit had no anchors: the map is not in the building's frame"
    from ..data.anchors import read_anchors

    try:
        xy = np.asarray(read_anchors(anchors["file"]).xy, float)
    except (OSError, WifiSlamError) as exc:
        return None, f"the anchors file cannot be read ({exc})"
    marks = np.vstack([ipin.project(lm.lat, lm.lon, origin) for lm in landmarks])
    gap = np.linalg.norm(xy[:, None, :] - marks[None, :, :], axis=2).min(axis=1)
    if not (gap <= LANDMARK_MATCH_M).all():
        return None, (f"anchor {int(np.argmax(gap)) + 1} is {gap.max():.1f} m from every "
                      "landmark of the logfiles: the anchors' frame is not known")
    return origin, f"{how}; the {len(xy)} anchors lie on the logfiles' landmarks"


def map_frame(run_dir: PathLike, origin: Origin = None) -> MapFrame:
    """The frame of the map of the run folder ``run_dir`` (module docstring).

    ``origin``: None or "auto" (WGS-84 when the run's inputs are IPIN logfiles anchored at
    their landmarks, else the map's own frame), "ipin" (the IPIN loader's default origin of the
    input logfiles, whatever the anchors; an error when the inputs are not IPIN logfiles),
    "local" (never WGS-84), or ``(lat, lon)`` / ``"LAT,LON"`` degrees: the geographic origin of
    the map's x-east, y-north metre frame. A georeferenced frame needs a map in metres.
    """
    summary = FitSummary.read(Path(run_dir) / FitSummary.FILE)
    metres = summary.latent_units == "m"
    if not metres:
        if origin not in (None, "auto", "local"):
            raise WifiSlamError("the run's map is in latent units, not metres (a WiFi-only "
                                "fit): it cannot be given a geographic origin")
        return MapFrame("latent", None, source="a WiFi-only map: latent units")
    if origin is None or origin == "auto":
        found, why = _ipin_origin(summary, check_anchors=True)
        if found is None:
            return MapFrame("local", "m", source=f"not georeferenced: {why}")
        return MapFrame("wgs84", "m", found, why)
    if origin == "local":
        return MapFrame("local", "m", source="the map's own metre frame (origin 'local')")
    if origin == "ipin":
        found, why = _ipin_origin(summary, check_anchors=False)
        if found is None:
            raise WifiSlamError(f"origin 'ipin': {why}")
        return MapFrame("wgs84", "m", found, why)
    lat, lon = _parse_origin(origin)
    return MapFrame("wgs84", "m", (lat, lon),
                    f"origin {lat:g}, {lon:g} given by the user (the map's x east, y north)")


# ---------------------------------------------------------------------------- the trajectory
@dataclasses.dataclass(frozen=True)
class LatentTable:
    """``latent.csv`` of a run: per scan its walk name, scan index in the walk, time (s), map
    position ``xy`` (n, 2; z1, z2, NaN where not written) and its sd ``sd`` (n, 2; sqrt of v1,
    v2), in file order."""

    walks: tuple
    scans: np.ndarray
    times: np.ndarray
    xy: np.ndarray
    sd: np.ndarray


def _cell(text: str) -> float:
    return float(text) if text.strip() else math.nan


def read_latent_csv(path: PathLike) -> LatentTable:
    """Read a run's ``latent.csv`` (``trace,scan,time,z1,z2,...,v1,v2,...``)."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except FileNotFoundError:
        raise WifiSlamError(f"{path.parent} is not a run folder: no {path.name} "
                            "(written by 'wifislam fit')") from None
    need = ("trace", "scan", "time", "z1", "z2", "v1", "v2")
    if not rows or any(c not in rows[0] for c in need):
        raise WifiSlamError(f"{path}: not a latent.csv (needs the columns {', '.join(need)})")
    try:
        xy = np.array([[_cell(r["z1"]), _cell(r["z2"])] for r in rows])
        var = np.array([[_cell(r["v1"]), _cell(r["v2"])] for r in rows])
        return LatentTable(tuple(r["trace"] for r in rows),
                           np.array([int(r["scan"]) for r in rows]),
                           np.array([float(r["time"]) for r in rows]), xy,
                           np.sqrt(np.maximum(var, 0.0)))
    except (TypeError, ValueError) as exc:
        raise WifiSlamError(f"{path}: a cell is not a number ({exc})") from None


def _refuse_existing(paths: Sequence[Path], force: bool) -> None:
    if force:
        return
    there = [p for p in paths if Path(p).exists()]
    if there:
        more = f" (and {len(there) - 1} more)" if len(there) > 1 else ""
        raise WifiSlamError(f"{there[0]} exists{more}: not overwritten (--force replaces it)")


def _num(v: float, digits: int) -> float | None:
    return round(float(v), digits) if math.isfinite(v) else None


def _walk_order(walks: Sequence[str]) -> list[tuple[str, np.ndarray]]:
    """(walk name, its rows) in the order the walks first appear."""
    names = list(dict.fromkeys(walks))
    arr = np.asarray(walks, dtype=object)
    return [(n, np.flatnonzero(arr == n)) for n in names]


def geojson_features(table: LatentTable, frame: MapFrame) -> dict:
    """The GeoJSON FeatureCollection (RFC 7946) of a run's trajectory in ``frame``.

    One ``LineString`` per walk (properties ``kind`` "walk", ``walk``, ``n_scans``, ``n_placed``
    (scans with a position), ``start_time``, ``end_time`` in seconds of the walk's clock); a walk
    with one placed scan repeats its position (a LineString has two or more positions); a walk
    with none has no line. Then one ``Point`` per placed scan (``kind`` "scan", ``trace``,
    ``scan`` (0-based index in its walk), ``time`` (s), ``sd_x``, ``sd_y``: the latent sd of the
    position along x/east and y/north, in the frame's ``sd_units``). Coordinates are lon, lat
    degrees for a "wgs84" frame, else the map's x, y.
    """
    ok = np.isfinite(table.xy).all(axis=1)
    if frame.kind == "wgs84":
        coords, digits = np.full_like(table.xy, np.nan), _DEG_DIGITS
        coords[ok] = frame.to_lonlat(table.xy[ok])
    else:
        coords, digits = table.xy, _M_DIGITS
    pos = [[round(float(a), digits), round(float(b), digits)] for a, b in coords]
    features = []
    for name, rows in _walk_order(table.walks):
        placed = rows[ok[rows]]
        if placed.size == 0:
            continue
        line = [pos[i] for i in placed] * (2 if placed.size == 1 else 1)
        features.append({"type": "Feature",
                         "geometry": {"type": "LineString", "coordinates": line},
                         "properties": {"kind": "walk", "walk": name, "n_scans": int(rows.size),
                                        "n_placed": int(placed.size),
                                        "start_time": float(table.times[rows].min()),
                                        "end_time": float(table.times[rows].max())}})
    sd_digits = 4
    for i in np.flatnonzero(ok):
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": pos[i]},
                         "properties": {"kind": "scan", "trace": table.walks[i],
                                        "scan": int(table.scans[i]),
                                        "time": float(table.times[i]),
                                        "sd_x": _num(table.sd[i, 0], sd_digits),
                                        "sd_y": _num(table.sd[i, 1], sd_digits)}})
    out = {"type": "FeatureCollection", "frame": frame.to_json(), "features": features}
    if ok.any():
        lo, hi = np.nanmin(coords[ok], axis=0), np.nanmax(coords[ok], axis=0)
        out["bbox"] = [round(float(v), digits) for v in (*lo, *hi)]
    return out


def plan_path_for(geojson_path: PathLike) -> Path:
    """Where the floor-plan overlay of ``OUT.geojson`` goes: ``OUT_plan.png``."""
    p = Path(geojson_path)
    return p.with_name(p.stem + "_plan.png")


def export_geojson(run_dir: PathLike, path: PathLike, origin: Origin = None,
                   floor_plan: PathLike | None = None, plan_frame: str | None = None,
                   force: bool = False) -> Path:
    """Write the run's trajectory and scans as GeoJSON (:func:`geojson_features`) to ``path``.

    ``origin``: the frame, as :func:`map_frame` takes it (None: automatic). ``floor_plan``: a
    GeoJSON plan to draw under the trajectory in ``OUT_plan.png`` (:func:`draw_floor_plan`,
    ``plan_frame`` "wgs84", "map" or "floor"; None: "floor" for a run fitted on a floor plan,
    ``fit --floor-plan``, else "wgs84"). Written atomically; an existing output is an error unless
    ``force``. Returns ``path``.
    """
    from .run_folder import recover

    run_dir, path = Path(run_dir), Path(path)
    recover(run_dir)
    outputs = [path] + ([plan_path_for(path)] if floor_plan is not None else [])
    _refuse_existing(outputs, force)
    frame = map_frame(run_dir, origin)
    table = read_latent_csv(run_dir / "latent.csv")
    if plan_frame is None:
        plan_frame = "floor" if _fitted_on_plan(run_dir) else "wgs84"
    plan = read_floor_plan(floor_plan, plan_frame, frame) if floor_plan is not None else None
    write_text(path, json.dumps(geojson_features(table, frame), allow_nan=False) + "\n")
    if plan is not None:
        draw_floor_plan(table, frame, plan, outputs[1], title=f"{run_dir.name} on "
                        f"{Path(floor_plan).name}")
    return path


# ---------------------------------------------------------------------------- floor plans
def _rings(geometry) -> list[tuple[str, np.ndarray]]:
    """("polygon" | "line", (k, 2) coordinates) of every ring or line of a GeoJSON geometry
    (points are skipped)."""
    if not isinstance(geometry, dict):
        return []
    kind, c = geometry.get("type"), geometry.get("coordinates")
    if kind == "GeometryCollection":
        return [r for g in geometry.get("geometries") or [] for r in _rings(g)]
    polys = {"Polygon": [c], "MultiPolygon": c}.get(kind)
    if polys is not None:
        return [("polygon", np.asarray(ring, float)[:, :2]) for poly in polys for ring in poly]
    lines = {"LineString": [c], "MultiLineString": c}.get(kind)
    if lines is not None:
        return [("line", np.asarray(line, float)[:, :2]) for line in lines]
    return []


def _fitted_on_plan(run_dir: Path) -> bool:
    """Whether the run's model was fitted on a floor plan (its ``floor_plan`` setting)."""
    try:
        settings = json.loads((run_dir / "model.json").read_text(encoding="utf-8"))["settings"]
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return isinstance(settings, dict) and settings.get("floor_plan") is not None


def read_floor_plan(path: PathLike, plan_frame: str,
                    frame: MapFrame) -> list[tuple[str, np.ndarray]]:
    """The polygons and lines of a GeoJSON floor plan, in the map's metre frame.

    ``plan_frame``: "wgs84" (RFC 7946 lon, lat degrees: converted with the frame's origin, so the
    map must be georeferenced), "map" (already in the map's x, y metres) or "floor" (the floor's
    own frame of :func:`wifislam.walks.floor_plan.read_floor_plan`, the frame of a map fitted
    with ``fit --floor-plan``). Only a map in metres can take a plan. Returns
    ``[(kind "polygon" | "line", (k, 2) metres)]``.
    """
    path = Path(path)
    if plan_frame not in ("wgs84", "map", "floor"):
        raise WifiSlamError(f"the plan's frame must be 'wgs84', 'map' or 'floor', got "
                            f"{plan_frame!r}")
    if frame.units != "m":
        raise WifiSlamError("the run's map is in latent units, not metres: a floor plan cannot "
                            "be put under it")
    if plan_frame == "floor":
        from ..walks.floor_plan import read_floor_plan as read_plan

        plan = read_plan(path)
        return [("polygon", ring) for polygons in (plan.floor, plan.obstacles)
                for rings in polygons for ring in rings]
    if plan_frame == "wgs84" and frame.kind != "wgs84":
        raise WifiSlamError(f"the plan {path.name} is in WGS-84 but the map is not "
                            f"georeferenced ({frame.source}): give --origin LAT,LON, the map "
                            "frame's geographic origin, or --plan-frame map for a plan in the "
                            "map's metres")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise WifiSlamError(f"{path}: not a GeoJSON file ({exc})") from None
    if isinstance(doc, dict) and doc.get("type") == "FeatureCollection":
        geometries = [f.get("geometry") for f in doc.get("features") or [] if isinstance(f, dict)]
    elif isinstance(doc, dict) and doc.get("type") == "Feature":
        geometries = [doc.get("geometry")]
    else:
        geometries = [doc]
    try:
        rings = [r for g in geometries for r in _rings(g)]
    except (TypeError, ValueError, IndexError) as exc:
        raise WifiSlamError(f"{path}: a geometry's coordinates are malformed ({exc})") from None
    rings = [(k, r) for k, r in rings if r.ndim == 2 and len(r) >= 2 and np.isfinite(r).all()]
    if not rings:
        raise WifiSlamError(f"{path}: no polygon or line to draw")
    if plan_frame == "wgs84":
        allc = np.vstack([r for _, r in rings])
        if (np.abs(allc[:, 1]) > 90).any() or (np.abs(allc[:, 0]) > 360).any():
            raise WifiSlamError(f"{path}: coordinates outside longitude/latitude degrees: is the "
                                "plan in metres? (--plan-frame map)")
        rings = [(k, frame.from_lonlat(r)) for k, r in rings]
    return rings


def _bbox_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    lo = np.maximum(a.min(0), b.min(0))
    hi = np.minimum(a.max(0), b.max(0))
    return bool((lo <= hi).all())


def draw_floor_plan(table: LatentTable, frame: MapFrame, plan: Sequence[tuple[str, np.ndarray]],
                    path: PathLike, title: str = "") -> Path:
    """PNG of the plan's polygons (filled) and lines under the walks of ``table``, in the map's
    metre frame (x east, y north for a georeferenced map). Warns when the plan and the
    trajectory do not overlap at all (a plan in another frame). Returns ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon

    from .figures import save_figure

    ok = np.isfinite(table.xy).all(axis=1)
    plan_xy = np.vstack([r for _, r in plan])
    if ok.any() and not _bbox_overlap(plan_xy, table.xy[ok]):
        warnings.warn("the floor plan and the trajectory do not overlap: are they in the same "
                      "frame? (the plan is drawn where its coordinates put it)")
    fig = Figure(figsize=(7.5, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for kind, ring in plan:
        if kind == "polygon":
            ax.add_patch(Polygon(ring, closed=True, facecolor="0.92", edgecolor="0.45", lw=0.6,
                                 zorder=1))
        else:
            ax.plot(ring[:, 0], ring[:, 1], color="0.45", lw=0.6, zorder=1)
    walks = _walk_order(table.walks)
    colors = [f"C{k % 10}" for k in range(len(walks))]
    for (name, rows), color in zip(walks, colors):
        rows = rows[ok[rows]]
        if rows.size:
            ax.plot(table.xy[rows, 0], table.xy[rows, 1], "-", color=color, lw=1.2, zorder=3,
                    label=name if len(walks) <= 8 else None)
            ax.plot(table.xy[rows, 0], table.xy[rows, 1], ".", color=color, ms=3, zorder=4)
            ax.plot(*table.xy[rows[0]], "o", color=color, ms=5, mec="k", mew=0.5, zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    where = (f"from {frame.origin[0]:g} N, {frame.origin[1]:g} E" if frame.kind == "wgs84"
             else "map frame")
    ax.set_xlabel(f"x east (m, {where})" if frame.kind == "wgs84" else f"x (m, {where})")
    ax.set_ylabel(f"y north (m, {where})" if frame.kind == "wgs84" else f"y (m, {where})")
    ax.set_title(title or "trajectory on the floor plan", fontsize=10)
    if len(walks) <= 8:
        ax.legend(fontsize=7, loc="best")
    ax.grid(True, lw=0.3, alpha=0.5)
    return save_figure(fig, path)


# ---------------------------------------------------------------------------- signal maps
def _safe(ap: str) -> str:
    """An AP id as :func:`~wifislam.workflow.outputs.draw_signal_maps` names its PNG."""
    return "".join(c if c.isalnum() else "-" for c in ap)


def export_signal_maps(run_dir: PathLike, out_dir: PathLike, aps: Sequence[str] | None = None,
                       resolution: int = 60, force: bool = False) -> list[Path]:
    """Write the signal map of each AP of ``aps`` (default: every AP of the model) as a grid.

    The grid is :func:`~wifislam.workflow.outputs.signal_map_grid`'s over the map plane (x, y in
    the map's frame: metres for a map in metres, else latent units; other latent dimensions at
    their mean); the values are the model's predictive mean and sd in dBm (the sd includes the
    measurement noise). Files in ``out_dir``:

    * ``map_<AP>.csv`` per AP: ``x,y,mean_dbm,sd_dbm``, one row per cell (x fastest);
    * ``map_<AP>.png`` per AP: :func:`~wifislam.workflow.outputs.draw_signal_maps`'s figure;
    * :data:`SIGNAL_MAPS_NPZ`: ``x`` (gx,), ``y`` (gy,), ``mean`` and ``sd`` (n_aps, gy, gx) dBm,
      ``ap_ids`` (n_aps,) str, ``units`` (the unit of x, y: "m" or "latent").

    Only models with a signal model (``predict_signal``: bgplvm, dglvm); others raise
    :class:`~wifislam.errors.WifiSlamError`. Written atomically; an existing output is an error
    unless ``force``. Returns the paths written (NPZ first, then CSV and PNG per AP).
    """
    from ..models.persistence import load_model
    from .outputs import draw_signal_maps, signal_map_grid
    from .run_folder import recover

    run_dir, out_dir = Path(run_dir), Path(out_dir)
    recover(run_dir)
    model = load_model(run_dir)
    if not hasattr(model, "predict_signal"):
        raise WifiSlamError(f"method '{model.method}' has no signal model: no signal maps to "
                            "export (fit with --method dglvm or bgplvm)")
    ap_ids = list(model.ap_ids_)
    aps = list(dict.fromkeys(aps)) if aps else ap_ids
    unknown = [a for a in aps if a not in ap_ids]
    if unknown:
        raise WifiSlamError(f"AP '{unknown[0]}' is not in the model (it has {len(ap_ids)} APs)")
    names = [_safe(a) for a in aps]
    if len(set(names)) < len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise WifiSlamError(f"two of the APs would share the file name map_{dup}: export them "
                            "one at a time (--ap) into different folders")
    npz_path = out_dir / SIGNAL_MAPS_NPZ
    per_ap = [(out_dir / f"map_{n}.csv", out_dir / f"map_{n}.png") for n in names]
    _refuse_existing([npz_path] + [p for pair in per_ap for p in pair], force)

    gx, gy, X = signal_map_grid(model, resolution)
    mean, sd = model.predict_signal(X)
    cols = [ap_ids.index(a) for a in aps]
    grid_mean = np.asarray(mean)[:, cols].T.reshape(len(aps), len(gy), len(gx))
    grid_sd = np.asarray(sd)[:, cols].T.reshape(len(aps), len(gy), len(gx))
    units = "m" if getattr(model, "map_in_metres", False) else "latent"
    with atomic_open(npz_path, "wb") as fh:
        np.savez_compressed(fh, x=np.asarray(gx), y=np.asarray(gy), mean=grid_mean, sd=grid_sd,
                            ap_ids=np.asarray(aps, dtype=str), units=np.asarray(units))
    written = [npz_path]
    XX, YY = np.meshgrid(gx, gy)
    for k, (csv_path, _) in enumerate(per_ap):
        lines = ["x,y,mean_dbm,sd_dbm"]
        lines += [f"{x:.6g},{y:.6g},{m:.4f},{s:.4f}" for x, y, m, s in
                  zip(XX.ravel(), YY.ravel(), grid_mean[k].ravel(), grid_sd[k].ravel())]
        written.append(write_text(csv_path, "\n".join(lines) + "\n"))
    pngs = draw_signal_maps(model, aps, out_dir, resolution=resolution)
    return written + [Path(p) for p in pngs]

