"""A building-floor WiFi simulator, calibrated to the University of Washington robot data.

The simulator produces :class:`~wifislam.data.trace.ScanTrace` objects with ground truth, for tests,
demos and experiments where the truth must be known. It has three parts:

**The floor** (:class:`Floor`). Corridors are axis-aligned centre-line segments of a given width
that form loops and right-angled intersections. Walls are line segments: the two side walls of every
corridor (open where another corridor joins) and, optionally, the walls of a row of rooms on each
side of every corridor (partitions every ``room_width`` metres and a back wall ``room_depth`` metres
from the corridor). Access points (APs) sit in those rooms; a fraction of them sit on the floors
above and below, which is why some APs of a real trace are barely ever heard. A floor also carries
the *route* of one lap: a closed polyline along the corridors. :func:`make_floor` builds the layouts
``"loop"`` (one rectangle, the default ~20 x 37 m like the UW building), ``"two_loops"`` (the same
rectangle with a cross corridor) and ``"grid"`` (several loops); :func:`floor_from_corridors`
builds a floor from your own corridors and route.

**The radio model.** The mean RSSI of AP ``j`` at position ``x`` is the log-distance path loss
(Rappaport's multi-wall model)::

    P_j - 10 n log10(d / d0) - L_wall * walls(x, a_j) - L_floor * |level_j| + f_j(x)

with ``P_j`` the AP's power at ``d0 = 1 m`` (drawn per AP, ~ N(-37, 5^2) dBm), ``d`` the 3-D
distance (``floor_height`` = 3.5 m per level; 40 % of the APs are one storey up or down, behind a
15 dB slab), ``n`` the path-loss exponent (default 2.4, within the indoor range 1.6-3.5 of
Rappaport's tables), ``walls`` the number of walls the straight line crosses (:func:`wall_crossings`,
vectorised; ``L_wall`` = 2 dB, light partitions) and ``f_j`` a shadowing field (std 5 dB): a stationary Gaussian random field
with squared-exponential covariance ``s^2 exp(-|x - x'|^2 / (2 l^2))``, ``l = 3.5 m`` (the length
scale a GP fitted to the UW data finds). ``f_j`` is drawn with random Fourier features
(``f(x) = s sqrt(2/D) sum_k cos(w_k . x + b_k)``, ``w_k ~ N(0, I / l^2)``, ``b_k ~ U(0, 2 pi)``,
``D = 128``): its covariance is the squared-exponential kernel in expectation, it is smooth and can be
evaluated at any point without a grid, and the same seed gives the same field wherever it is looked
at. Each reading adds i.i.d. Gaussian noise (2.4 dB, the UW value), is rounded to integer dBm like a
real device (optional), and is *not heard* (NaN) below the sensitivity floor (-90 dBm). A scan keeps
only its ``max_aps_per_scan`` strongest APs (default 15: real devices track a limited number, and the
UW scans hold 11-15 APs; ``None`` keeps all), and
readings up to ``clip_below_db`` under the floor are reported *at* the floor (the UW device reports
1819 of its 5503 readings as exactly -90 dBm).

**The walk.** A walker (or robot) follows the route for ``laps`` laps at ``speed`` m/s, with a slowly
varying speed (AR(1), +-10 %) and a smooth lateral wander inside the corridor, and scans every
``scan_interval`` s (jittered slightly; times strictly increasing). The default pace is the UW
robot's: two laps of the default floor give ~394 scans, like ``uw-floor.txt`` (a person walks at
~0.5-1.2 m/s: pass ``speed=``). A multi-lap walk gets the splits ``train`` = first lap and ``test`` =
the other laps, like the UW data; a single lap gets its first and second halves.

Randomness: ``seed`` feeds a :class:`numpy.random.SeedSequence` whose independent children draw the
radio environment (the shadowing fields) and each walk with its noise, through
:func:`numpy.random.default_rng`. So the same seed gives bit-identical traces, every walk of one seed
sees the same radio environment, and walk ``k`` does not depend on how many walks are simulated.
The floor (AP positions and powers) has its own ``seed`` in :func:`make_floor`.

The calibration targets (measured on ``uw-floor.txt``) are in :data:`UW_CALIBRATION`;
:func:`calibration_report` measures the same statistics on any trace. The defaults were chosen by a
sweep over AP power, exponent, wall loss and the other-storey fraction; on the default simulation
(seeds 0-5) they give 14.8-14.9 APs heard per scan, 11-13 at least (UW 14.0, 11), per-AP std
7.5-8.3 dB (UW 7.7), missing fraction 0.50-0.51 (UW 0.53), strongest reading -33..-43 dBm (UW -34),
380-408 scans (UW 394). Two noise draws at the same points give 2.3 dB (2.4 less the floor cut).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from scipy.signal import lfilter

from .trace import MIN_SCANS, ScanTrace, concatenate as _concatenate

__all__ = [
    "Floor",
    "make_floor",
    "floor_from_corridors",
    "default_floor",
    "demo_floor",
    "simulate",
    "simulate_readings",
    "demo_trace",
    "wall_crossings",
    "calibration_report",
    "UW_CALIBRATION",
]

#: Statistics of the UW robot trace (``uw-floor.txt``, 394 scans x 30 APs) as
#: :func:`calibration_report` measures them; the simulator's defaults are tuned to match them.
#: ``noise_std_db`` is the GP fit's value quoted in the project notes; the report's own estimate from
#: scan pairs closer than 0.1 m (the robot stands still at times) is ``noise_std_pairs_db``.
UW_CALIBRATION = {
    "scans": 394,
    "aps": 30,
    "mean_aps_per_scan": 13.97,
    "min_aps_per_scan": 11,
    "max_aps_per_scan": 15,
    "missing_fraction": 0.534,
    "per_ap_std_db": 7.73,
    "rssi_min_dbm": -90.0,
    "rssi_max_dbm": -34.0,
    "rssi_mean_dbm": -77.1,
    "scan_interval_s": 1.503,
    "speed_m_per_s": 0.314,
    "noise_std_db": 2.4,
    "noise_std_pairs_db": 2.73,
    "shadowing_length_m": 3.5,
}

_D0 = 1.0  # reference distance of the path-loss model, metres
_N_FEATURES = 128  # random Fourier features per AP shadowing field
_CHUNK = 256  # points per block in the vectorised (points x APs x ...) computations


# ====================================================================== floor
@dataclasses.dataclass(frozen=True, eq=False)
class Floor:
    """Geometry of one building floor and its access points.

    Parameters
    ----------
    corridors : (k, 4) array
        Corridor centre lines ``x0, y0, x1, y1`` in metres, each horizontal or vertical.
    corridor_width : float
        Width of every corridor, metres.
    walls : (m, 4) array
        Wall segments ``x0, y0, x1, y1``; a radio path crossing one loses ``wall_loss_db``.
    aps : (p, 2) array
        AP positions (in plan), metres.
    ap_power : (p,) array
        Received power at 1 m from each AP, dBm.
    ap_ids : tuple of str
        AP identifiers (MAC-like strings, in sorted order).
    route : (r, 2) array
        One lap: a closed polyline along corridor centre lines (first point == last point).
    ap_level : (p,) int array, optional
        Storey of each AP relative to this floor (0 = this floor, +-1 = above/below).
    floor_height : float
        Storey height, metres (used in the 3-D distance to APs on other floors).
    floor_loss_db : float
        Attenuation of one concrete floor slab, dB.
    name : str
        Display name (used in trace names).
    """

    corridors: np.ndarray
    corridor_width: float
    walls: np.ndarray
    aps: np.ndarray
    ap_power: np.ndarray
    ap_ids: tuple
    route: np.ndarray
    ap_level: np.ndarray | None = None
    floor_height: float = 3.5
    floor_loss_db: float = 15.0
    name: str = "floor"

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen dataclass)
        corridors = np.asarray(self.corridors, dtype=np.float64).reshape(-1, 4)
        if corridors.shape[0] == 0:
            raise ValueError("a floor needs at least one corridor")
        axis_aligned = np.isclose(corridors[:, 0], corridors[:, 2]) | np.isclose(corridors[:, 1], corridors[:, 3])
        if not axis_aligned.all():
            raise ValueError("corridors must be horizontal or vertical segments")
        walls = np.asarray(self.walls, dtype=np.float64).reshape(-1, 4)
        aps = np.asarray(self.aps, dtype=np.float64).reshape(-1, 2)
        p = aps.shape[0]
        if p == 0:
            raise ValueError("a floor needs at least one access point")
        power = np.broadcast_to(np.asarray(self.ap_power, dtype=np.float64), (p,)).copy()
        level = (
            np.zeros(p, dtype=np.int64)
            if self.ap_level is None
            else np.broadcast_to(np.asarray(self.ap_level, dtype=np.int64), (p,)).copy()
        )
        ids = tuple(str(a) for a in self.ap_ids)
        if len(ids) != p or len(set(ids)) != p:
            raise ValueError(f"need {p} distinct AP ids, got {len(set(ids))}")
        route = np.asarray(self.route, dtype=np.float64).reshape(-1, 2)
        if route.shape[0] < 2:
            raise ValueError("the route needs at least two points")
        if not np.allclose(route[0], route[-1]):
            route = np.vstack([route, route[:1]])
        if self.corridor_width <= 0:
            raise ValueError("corridor_width must be positive")
        off = self.distance_to_corridors(route, corridors=corridors)
        if (off > 1e-6).any():
            raise ValueError(f"route point {int(np.argmax(off))} is not on a corridor centre line")
        for arr in (corridors, walls, aps, power, level, route):
            arr.setflags(write=False)
        set_("corridors", corridors)
        set_("walls", walls)
        set_("aps", aps)
        set_("ap_power", power)
        set_("ap_level", level)
        set_("ap_ids", ids)
        set_("route", route)
        set_("corridor_width", float(self.corridor_width))

    @property
    def n_aps(self) -> int:
        return self.aps.shape[0]

    @property
    def route_length(self) -> float:
        """Length of one lap, metres."""
        return float(np.linalg.norm(np.diff(self.route, axis=0), axis=1).sum())

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the corridor centre lines."""
        c = self.corridors
        return (float(c[:, [0, 2]].min()), float(c[:, [1, 3]].min()),
                float(c[:, [0, 2]].max()), float(c[:, [1, 3]].max()))

    def distance_to_corridors(self, points, corridors=None) -> np.ndarray:
        """(n,) distance of each point to the nearest corridor centre line, metres."""
        c = self.corridors if corridors is None else corridors
        return _point_segment_distance(np.asarray(points, dtype=np.float64).reshape(-1, 2), c).min(axis=1)

    def on_corridor(self, points) -> np.ndarray:
        """(n,) bool: the point lies inside a corridor (within half a width of a centre line)."""
        return self.distance_to_corridors(points) <= self.corridor_width / 2 + 1e-9

    def route_point(self, arc, blend: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Points at arc lengths ``arc`` (taken modulo the lap length) along the route, and the unit
        normals (left of the direction of travel) there: two (n, 2) arrays.

        With ``blend > 0`` the normal turns gradually from one segment's to the next over ``blend``
        metres either side of each vertex (at most half of either segment), so that a path offset
        sideways along the normals rounds the corners instead of jumping across them.
        """
        seg = np.diff(self.route, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        keep = seg_len > 0
        start, seg, seg_len = self.route[:-1][keep], seg[keep], seg_len[keep]
        cum = np.concatenate([[0.0], np.cumsum(seg_len)])
        a = np.mod(np.asarray(arc, dtype=np.float64).reshape(-1), cum[-1])
        k = np.clip(np.searchsorted(cum, a, side="right") - 1, 0, len(seg_len) - 1)
        u = seg / seg_len[:, None]
        xy = start[k] + u[k] * (a - cum[k])[:, None]
        normals = np.column_stack([-u[:, 1], u[:, 0]])
        normal = normals[k]
        if blend > 0 and len(seg_len) > 1:
            # radius at the vertex that starts segment v (the route is closed: cyclic neighbours)
            radius = np.minimum(blend, np.minimum(seg_len, np.roll(seg_len, 1)) / 2)
            nxt, prv = (k + 1) % len(seg_len), (k - 1) % len(seg_len)
            to_end, from_start = cum[k + 1] - a, a - cum[k]
            w_next = 0.5 * np.clip(1 - to_end / radius[nxt], 0, 1)
            w_prev = 0.5 * np.clip(1 - from_start / radius[k], 0, 1)
            mixed = ((1 - w_next - w_prev)[:, None] * normal + w_next[:, None] * normals[nxt]
                     + w_prev[:, None] * normals[prv])
            norm = np.linalg.norm(mixed, axis=1, keepdims=True)
            normal = np.where(norm > 1e-6, mixed / np.maximum(norm, 1e-12), normal)  # U-turn: keep
        return xy, normal


def _point_segment_distance(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(n, k) Euclidean distance from each point to each segment ``x0, y0, x1, y1``."""
    a, b = segs[:, :2], segs[:, 2:]
    ab = b - a
    len2 = np.maximum((ab**2).sum(axis=1), 1e-300)
    ap = points[:, None, :] - a[None]
    t = np.clip((ap * ab[None]).sum(axis=2) / len2, 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=2)


def _corridor_rects(corridors: np.ndarray, width: float) -> np.ndarray:
    """(k, 4) rectangles ``xmin, ymin, xmax, ymax`` of the corridors (centre line +- width/2)."""
    h = width / 2
    return np.column_stack([
        np.minimum(corridors[:, 0], corridors[:, 2]) - h,
        np.minimum(corridors[:, 1], corridors[:, 3]) - h,
        np.maximum(corridors[:, 0], corridors[:, 2]) + h,
        np.maximum(corridors[:, 1], corridors[:, 3]) + h,
    ])


def _subtract_rects(wall: Sequence[float], rects: np.ndarray, tol: float = 1e-9) -> list[tuple]:
    """Pieces of an axis-aligned wall segment outside the open interiors of ``rects``."""
    x0, y0, x1, y1 = wall
    horizontal = abs(y1 - y0) <= abs(x1 - x0)
    if horizontal:
        fixed, lo, hi = y0, min(x0, x1), max(x0, x1)
        cut = [(r[0], r[2]) for r in rects if r[1] + tol < fixed < r[3] - tol]
    else:
        fixed, lo, hi = x0, min(y0, y1), max(y0, y1)
        cut = [(r[1], r[3]) for r in rects if r[0] + tol < fixed < r[2] - tol]
    pieces = [(lo, hi)]
    for c0, c1 in cut:
        nxt = []
        for p0, p1 in pieces:
            if c1 <= p0 or c0 >= p1:
                nxt.append((p0, p1))
                continue
            if c0 > p0:
                nxt.append((p0, c0))
            if c1 < p1:
                nxt.append((c1, p1))
        pieces = nxt
    pieces = [(p0, p1) for p0, p1 in pieces if p1 - p0 > 1e-6]
    if horizontal:
        return [(p0, fixed, p1, fixed) for p0, p1 in pieces]
    return [(fixed, p0, fixed, p1) for p0, p1 in pieces]


def _floor_walls(corridors: np.ndarray, width: float, rooms: bool, room_depth: float,
                 room_width: float, open_inside: bool) -> np.ndarray:
    """Corridor side walls and, with ``rooms``, room partitions and back walls along each corridor."""
    h = width / 2
    rects = _corridor_rects(corridors, width)
    xmin, ymin = corridors[:, [0, 2]].min(), corridors[:, [1, 3]].min()
    xmax, ymax = corridors[:, [0, 2]].max(), corridors[:, [1, 3]].max()
    raw = []
    for (x0, y0, x1, y1) in corridors:
        horizontal = abs(y1 - y0) <= abs(x1 - x0)
        # work in (along, across) coordinates: along runs a0..a1, the centre line sits at `c`
        a0, a1 = (min(x0, x1), max(x0, x1)) if horizontal else (min(y0, y1), max(y0, y1))
        c = y0 if horizontal else x0

        def seg(u0, v0, u1, v1):  # (along, across) -> (x, y)
            return (u0, v0, u1, v1) if horizontal else (v0, u0, v1, u1)

        for side in (-1.0, 1.0):
            raw.append(seg(a0 - h, c + side * h, a1 + h, c + side * h))
            if not rooms:
                continue
            mid_across = c + side * (h + room_depth / 2)
            mid_along = (a0 + a1) / 2
            mx, my = (mid_along, mid_across) if horizontal else (mid_across, mid_along)
            if open_inside and xmin < mx < xmax and ymin < my < ymax:
                continue  # an open area instead of rooms inside the loops
            back = c + side * (h + room_depth)
            raw.append(seg(a0 - h, back, a1 + h, back))
            n_rooms = max(1, int(round((a1 - a0 + width) / room_width)))
            for u in np.linspace(a0 - h, a1 + h, n_rooms + 1):
                raw.append(seg(u, c + side * h, u, back))
    walls = []
    for w in raw:
        walls.extend(_subtract_rects(w, rects))
    walls = np.array(walls, dtype=np.float64).reshape(-1, 4)
    # drop exact duplicates (rooms of crossing corridors can share a wall line)
    _, first = np.unique(np.round(walls, 6), axis=0, return_index=True)
    return walls[np.sort(first)]


def _place_aps(corridors: np.ndarray, width: float, n_aps: int, room_depth: float,
               rng: np.random.Generator) -> np.ndarray:
    """AP positions in the rooms beside the corridors (not inside any corridor)."""
    rects = _corridor_rects(corridors, width)
    lengths = np.abs(corridors[:, 2:] - corridors[:, :2]).sum(axis=1) + width
    out = np.empty((0, 2))
    while out.shape[0] < n_aps:
        m = 4 * n_aps
        k = rng.choice(len(corridors), size=m, p=lengths / lengths.sum())
        along = rng.uniform(-width / 2, lengths[k] - width / 2)
        side = rng.choice([-1.0, 1.0], size=m)
        across = side * rng.uniform(width / 2 + 0.5, width / 2 + max(room_depth, 1.5) - 0.5, size=m)
        c = corridors[k]
        d = c[:, 2:] - c[:, :2]
        u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
        u[np.linalg.norm(d, axis=1) == 0] = (1.0, 0.0)
        start = np.minimum(c[:, :2], c[:, 2:])
        u = np.abs(u)
        normal = np.column_stack([-u[:, 1], u[:, 0]])
        pts = start + u * along[:, None] + normal * across[:, None]
        inside = ((pts[:, None, 0] > rects[None, :, 0] - 0.3) & (pts[:, None, 0] < rects[None, :, 2] + 0.3)
                  & (pts[:, None, 1] > rects[None, :, 1] - 0.3) & (pts[:, None, 1] < rects[None, :, 3] + 0.3))
        out = np.vstack([out, pts[~inside.any(axis=1)]])
    return out[:n_aps]


def _mac_ids(n: int) -> tuple:
    """``n`` locally administered MAC addresses, in sorted order."""
    return tuple(f"02:00:5e:00:{k // 256:02x}:{k % 256:02x}" for k in range(n))


def floor_from_corridors(corridors, route, *, n_aps: int = 30, corridor_width: float = 2.0,
                         rooms: bool = True, room_depth: float = 6.0, room_width: float = 4.0,
                         open_area: bool = False, other_floor_fraction: float = 0.4,
                         ap_power_mean: float = -37.0, ap_power_std: float = 5.0,
                         floor_height: float = 3.5, floor_loss_db: float = 15.0,
                         seed: int = 0, name: str = "floor") -> Floor:
    """Build a :class:`Floor` from corridor centre lines and the route of one lap.

    Walls are the corridor side walls (open where corridors meet) and, with ``rooms``, a row of rooms
    ``room_depth`` deep and ~``room_width`` wide on each side of every corridor; ``open_area`` leaves
    the inside of the loops (within the corridors' bounding box) free of rooms. ``n_aps`` APs are
    placed at random in the rooms (``seed``); a fraction ``other_floor_fraction`` of them is put on
    the storeys above/below. AP powers at 1 m are ``N(ap_power_mean, ap_power_std^2)`` dBm.
    """
    corridors = np.asarray(corridors, dtype=np.float64).reshape(-1, 4)
    rng = np.random.default_rng(seed)
    walls = _floor_walls(corridors, corridor_width, rooms, room_depth, room_width, open_area)
    aps = _place_aps(corridors, corridor_width, n_aps, room_depth, rng)
    power = ap_power_mean + ap_power_std * rng.standard_normal(n_aps)
    n_other = int(round(other_floor_fraction * n_aps))
    level = np.zeros(n_aps, dtype=np.int64)
    level[rng.permutation(n_aps)[:n_other]] = rng.choice([-1, 1], size=n_other)
    return Floor(corridors=corridors, corridor_width=corridor_width, walls=walls, aps=aps,
                 ap_power=power, ap_ids=_mac_ids(n_aps), route=route, ap_level=level,
                 floor_height=floor_height, floor_loss_db=floor_loss_db, name=name)


def _grid_route(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """A closed lap covering every line of a corridor grid: a serpentine along the rows, one along
    the columns, and the way back to the start along the outer corridors."""
    pts = [(xs[0], ys[0])]
    for i, y in enumerate(ys):
        row = (xs[0], xs[-1]) if i % 2 == 0 else (xs[-1], xs[0])
        pts += [(row[0], y), (row[1], y)]
    x_end, y_end = pts[-1]
    cols = xs if np.isclose(x_end, xs[0]) else xs[::-1]
    top_first = np.isclose(y_end, ys[-1])
    for j, x in enumerate(cols):
        down = (j % 2 == 0) == top_first
        col = (ys[-1], ys[0]) if down else (ys[0], ys[-1])
        pts += [(x, col[0]), (x, col[1])]
    x_end, y_end = pts[-1]
    pts += [(xs[0], y_end), (xs[0], ys[0])]
    pts = np.array(pts, dtype=np.float64)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
    return pts[keep]


def make_floor(layout: str = "loop", *, width: float = 20.0, height: float = 37.0,
               grid_shape: tuple[int, int] = (2, 2), n_aps: int = 30, seed: int = 0,
               **kwargs) -> Floor:
    """A floor of a standard layout; ``kwargs`` go to :func:`floor_from_corridors`.

    ``layout``:

    * ``"loop"``: one rectangular corridor loop ``width x height`` m (default 20 x 37 m, the extent
      of the UW building's loop); the lap goes round it anticlockwise from the lower-left corner.
    * ``"two_loops"``: the same rectangle with a cross corridor at mid height, i.e. two loops and two
      T-junctions; the lap is a figure of eight covering every corridor (the cross one twice).
    * ``"grid"``: ``grid_shape = (columns, rows)`` loops side by side (all grid lines are corridors,
      with four-way intersections inside); the lap covers every corridor.
    """
    W, H = float(width), float(height)
    if layout == "loop":
        corridors = [(0, 0, W, 0), (W, 0, W, H), (W, H, 0, H), (0, H, 0, 0)]
        route = [(0, 0), (W, 0), (W, H), (0, H), (0, 0)]
    elif layout == "two_loops":
        m = H / 2
        corridors = [(0, 0, W, 0), (W, 0, W, H), (W, H, 0, H), (0, H, 0, 0), (0, m, W, m)]
        route = [(0, 0), (W, 0), (W, m), (0, m), (0, H), (W, H), (W, m), (0, m), (0, 0)]
    elif layout == "grid":
        nx, ny = (int(g) for g in grid_shape)
        if nx < 1 or ny < 1:
            raise ValueError(f"grid_shape must be positive, got {grid_shape}")
        xs, ys = np.linspace(0, W, nx + 1), np.linspace(0, H, ny + 1)
        corridors = [(0, y, W, y) for y in ys] + [(x, 0, x, H) for x in xs]
        route = _grid_route(xs, ys)
    else:
        raise ValueError(f"unknown layout {layout!r} (known: loop, two_loops, grid)")
    return floor_from_corridors(corridors, route, n_aps=n_aps, seed=seed,
                                name=kwargs.pop("name", layout), **kwargs)


def default_floor() -> Floor:
    """The UW-like default: one ~20 x 37 m corridor loop with rooms and 30 APs."""
    return make_floor("loop")


def demo_floor() -> Floor:
    """The small floor of :func:`demo_trace`: one 12 x 22 m loop with 24 APs."""
    return make_floor("loop", width=12.0, height=22.0, n_aps=24, seed=1, name="demo")


# ====================================================================== radio model
def wall_crossings(points, aps, walls) -> np.ndarray:
    """(n, p) number of walls the straight segment from each point to each AP crosses.

    A wall counts when the two segments properly intersect (touching at an end point does not count).
    Vectorised over points x APs x walls, in blocks of points.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    aps = np.asarray(aps, dtype=np.float64).reshape(-1, 2)
    walls = np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    n, p = points.shape[0], aps.shape[0]
    if walls.shape[0] == 0:
        return np.zeros((n, p), dtype=np.int64)
    r, s = walls[:, :2], walls[:, 2:]
    rs = s - r

    def cross(u, v):
        return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]

    # side of the wall line on which each AP lies: (p, m)
    side_ap = np.sign(cross(rs[None], aps[:, None, :] - r[None]))
    out = np.empty((n, p), dtype=np.int64)
    for i0 in range(0, n, _CHUNK):
        pt = points[i0:i0 + _CHUNK]
        side_pt = np.sign(cross(rs[None], pt[:, None, :] - r[None]))  # (b, m)
        straddle_wall = side_pt[:, None, :] * side_ap[None] < 0  # (b, p, m)
        pq = aps[None, :, None, :] - pt[:, None, None, :]  # (b, p, 1, 2)
        c_r = cross(pq, r[None, None] - pt[:, None, None, :])
        c_s = cross(pq, s[None, None] - pt[:, None, None, :])
        straddle_path = c_r * c_s < 0
        out[i0:i0 + _CHUNK] = (straddle_wall & straddle_path).sum(axis=2)
    return out


class _Environment:
    """The noise-free radio map of one floor: path loss, walls and one shadowing field per AP."""

    def __init__(self, floor: Floor, rng: np.random.Generator, *, path_loss_exponent: float,
                 wall_loss_db: float, shadowing_std: float, shadowing_length: float):
        if shadowing_length <= 0:
            raise ValueError("shadowing_length must be positive")
        self.floor = floor
        self.n = float(path_loss_exponent)
        self.wall_loss = float(wall_loss_db)
        self.sigma = float(shadowing_std)
        p = floor.n_aps
        self.freq = rng.standard_normal((p, _N_FEATURES, 2)) / shadowing_length
        self.phase = rng.uniform(0.0, 2 * np.pi, size=(p, _N_FEATURES))

    def shadowing(self, points: np.ndarray) -> np.ndarray:
        """(n, p) shadowing field values, dB."""
        p = self.floor.n_aps
        out = np.empty((points.shape[0], p))
        scale = self.sigma * np.sqrt(2.0 / _N_FEATURES)
        freq = self.freq.reshape(-1, 2).T  # (2, p * D)
        phase = self.phase.reshape(-1)
        for i0 in range(0, points.shape[0], _CHUNK):
            arg = points[i0:i0 + _CHUNK] @ freq + phase
            out[i0:i0 + _CHUNK] = scale * np.cos(arg).reshape(-1, p, _N_FEATURES).sum(axis=2)
        return out

    def mean_rssi(self, points) -> np.ndarray:
        """(n, p) noise-free RSSI in dBm at ``points``."""
        f = self.floor
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        d2 = ((points[:, None, :] - f.aps[None]) ** 2).sum(axis=2) + (f.ap_level * f.floor_height)[None] ** 2
        d = np.maximum(np.sqrt(d2), _D0)
        rssi = f.ap_power[None] - 10.0 * self.n * np.log10(d / _D0) - f.floor_loss_db * np.abs(f.ap_level)[None]
        if self.wall_loss:
            rssi -= self.wall_loss * wall_crossings(points, f.aps, f.walls)
        if self.sigma:
            rssi += self.shadowing(points)
        return rssi


def _observe(mean: np.ndarray, rng: np.random.Generator, *, noise_std: float, floor_dbm: float,
             clip_below_db: float, max_aps_per_scan: int | None, quantize: bool) -> np.ndarray:
    """Noisy readings of a mean RSSI array (..., p): noise, rounding, sensitivity floor, AP cap."""
    r = mean + noise_std * rng.standard_normal(mean.shape)
    if quantize:
        r = np.round(r)
    r = np.minimum(r, -1.0)  # RSSI is negative dBm; only reachable with absurd AP powers
    heard = r >= floor_dbm
    if clip_below_db > 0:
        pile = ~heard & (r >= floor_dbm - clip_below_db)
        r[pile] = floor_dbm
        heard |= pile
    r[~heard] = np.nan
    if max_aps_per_scan is not None and max_aps_per_scan < r.shape[-1]:
        if max_aps_per_scan < 1:
            raise ValueError("max_aps_per_scan must be at least 1")
        order = np.argsort(np.where(heard, -r, np.inf), axis=-1, kind="stable")
        drop = np.take_along_axis(np.ones(r.shape, dtype=bool), order, axis=-1)
        drop[..., :max_aps_per_scan] = False
        mask = np.empty_like(drop)
        np.put_along_axis(mask, order, drop, axis=-1)
        r[mask] = np.nan
    return r


# ====================================================================== walks
def _walk(floor: Floor, rng: np.random.Generator, *, laps: float, speed: float, speed_jitter: float,
          scan_interval: float, interval_jitter: float, lateral_std: float, random_start: bool):
    """Scan times, positions and lap indices of one walk along the floor's route."""
    L = floor.route_length
    total = laps * L
    step_mean = speed * scan_interval
    n_max = int(np.ceil(total / (0.15 * step_mean))) + 2  # enough even at the slowest speed and interval
    start = rng.uniform(0.0, L) if random_start else 0.0
    direction = rng.choice([-1.0, 1.0]) if random_start else 1.0
    dt = scan_interval + interval_jitter * rng.standard_normal(n_max - 1)
    dt = np.clip(dt, 0.5 * scan_interval, 1.5 * scan_interval)
    rho = 0.95  # speed changes over ~20 scans
    z = lfilter([np.sqrt(1 - rho**2)], [1.0, -rho], rng.standard_normal(n_max - 1))
    v = speed * np.clip(1.0 + speed_jitter * z, 0.3, 1.7)
    s = np.concatenate([[0.0], np.cumsum(v * dt)])
    n = max(int(np.searchsorted(s, total, side="left")), MIN_SCANS)
    s, dt = s[:n], dt[: n - 1]
    times = np.concatenate([[0.0], np.cumsum(dt)])
    xy, normal = floor.route_point(start + direction * s, blend=floor.corridor_width / 2)
    if direction < 0:
        normal = -normal
    # smooth lateral wander: a 1-D random Fourier feature process in arc length (scale 4 m)
    w = rng.standard_normal(16) / 4.0
    b = rng.uniform(0, 2 * np.pi, 16)
    lateral = lateral_std * np.sqrt(2 / 16) * np.cos(np.outer(s, w) + b).sum(axis=1)
    half = max(floor.corridor_width / 2 - 0.25, 0.0)
    xy = xy + np.clip(lateral, -half, half)[:, None] * normal
    lap = np.floor(s / L + 1e-12).astype(np.int64)
    return times, xy, lap


def _streams(seed: int, n: int) -> list[np.random.Generator]:
    """Independent generators: [environment, readings, walk 0, walk 1, ...]."""
    return [np.random.default_rng(c) for c in np.random.SeedSequence(seed).spawn(2 + n)]


_RADIO_DEFAULTS = dict(path_loss_exponent=2.4, wall_loss_db=2.0, shadowing_std=5.0,
                       shadowing_length=3.5)
_OBS_DEFAULTS = dict(noise_std=2.4, floor_dbm=-90.0, clip_below_db=0.0, max_aps_per_scan=15,
                     quantize=True)


def simulate(floor: Floor | None = None, *, laps: float = 2, n_traces: int = 1, seed: int = 0,
             scan_interval: float = 1.5, speed: float = 0.385, speed_jitter: float = 0.1,
             interval_jitter: float = 0.01, lateral_std: float = 0.3,
             path_loss_exponent: float = 2.4, wall_loss_db: float = 2.0,
             shadowing_std: float = 5.0, shadowing_length: float = 3.5, noise_std: float = 2.4,
             floor_dbm: float = -90.0, clip_below_db: float = 0.0,
             max_aps_per_scan: int | None = 15, quantize: bool = True,
             concatenate: bool = False, name: str | None = None) -> ScanTrace | list[ScanTrace]:
    """Simulate WiFi scans of walks round a floor, with ground truth.

    Parameters
    ----------
    floor : Floor, optional
        The floor (default :func:`default_floor`, the UW-like 20 x 37 m loop with 30 APs).
    laps : float
        Laps of the floor's route per walk (the walk ends when they are done).
    n_traces : int
        Number of walks. Walk 0 starts at the route's start going forward; the others start at a
        random point in a random direction. All walks see the same radio environment.
    seed : int
        Seed of everything random except the floor (see the module docstring).
    scan_interval, interval_jitter : float
        Mean time between scans and the std of its jitter, seconds.
    speed, speed_jitter : float
        Mean speed in m/s (default: the UW robot's pace, 2 laps = ~394 scans; a person walks at
        ~0.5-1.2 m/s) and the relative std of its slow variation.
    lateral_std : float
        Std of the smooth sideways wander about the corridor centre line, metres.
    path_loss_exponent, wall_loss_db : float
        Log-distance exponent ``n`` and the loss per wall crossed, dB.
    shadowing_std, shadowing_length : float
        Std (dB) and length scale (m) of the per-AP shadowing field.
    noise_std : float
        Std of the i.i.d. measurement noise per reading, dB.
    floor_dbm : float
        Sensitivity floor: weaker readings are not heard (NaN).
    clip_below_db : float
        Readings up to this many dB below the floor are reported at the floor instead of missing.
    max_aps_per_scan : int or None
        Keep only the strongest ``k`` APs of each scan (default 15, like the UW device); None: all.
    quantize : bool
        Round readings to integer dBm.
    concatenate : bool
        With ``n_traces > 1``: return one trace with one segment per walk (splits ``train`` = walk 0,
        ``test`` = the others) instead of a list of traces.
    name : str, optional
        Trace name (default ``"sim-<floor name>-s<seed>"``; walks of a list get ``-w<k>``).

    Returns
    -------
    ScanTrace, or a list of ``n_traces`` ScanTraces when ``n_traces > 1`` and not ``concatenate``.
    Each walk's splits are ``train`` = first lap and ``test`` = the rest (halves for one lap).
    """
    floor = default_floor() if floor is None else floor
    if n_traces < 1:
        raise ValueError("n_traces must be at least 1")
    if laps <= 0 or speed <= 0 or scan_interval <= 0:
        raise ValueError("laps, speed and scan_interval must be positive")
    rngs = _streams(seed, n_traces)
    env = _Environment(floor, rngs[0], path_loss_exponent=path_loss_exponent, wall_loss_db=wall_loss_db,
                       shadowing_std=shadowing_std, shadowing_length=shadowing_length)
    base = name or f"sim-{floor.name}-s{seed}"
    traces = []
    for k in range(n_traces):
        rng = rngs[2 + k]
        times, xy, lap = _walk(floor, rng, laps=laps, speed=speed, speed_jitter=speed_jitter,
                               scan_interval=scan_interval, interval_jitter=interval_jitter,
                               lateral_std=lateral_std, random_start=k > 0)
        rssi = _observe(env.mean_rssi(xy), rng, noise_std=noise_std, floor_dbm=floor_dbm,
                        clip_below_db=clip_below_db, max_aps_per_scan=max_aps_per_scan,
                        quantize=quantize)
        n = len(times)
        if lap.max() >= 1:
            splits = {"train": np.flatnonzero(lap == 0), "test": np.flatnonzero(lap >= 1)}
            labels = {"train": "lap 1", "test": "laps 2+" if lap.max() >= 2 else "lap 2"}
        else:
            splits = {"train": np.arange(n // 2), "test": np.arange(n // 2, n)}
            labels = {"train": "first half", "test": "second half"}
        traces.append(ScanTrace(
            rssi=rssi, times=times, ap_ids=floor.ap_ids, positions=xy,
            interpolated=np.zeros(n, dtype=bool),
            name=base if n_traces == 1 else f"{base}-w{k}",
            source=f"wifislam.simulate(floor={floor.name!r}, seed={seed})", format="simulated",
            splits=splits, split_labels=labels,
        ))
    if n_traces == 1:
        return traces[0]
    if not concatenate:
        return traces
    joined = _concatenate(traces, name=base)
    n0 = traces[0].n_scans
    return dataclasses.replace(joined, splits={"train": np.arange(n0), "test": np.arange(n0, joined.n_scans)},
                               split_labels={"train": "walk 1", "test": "the other walks"})


def simulate_readings(floor: Floor | None, points, repeats: int = 1, *, seed: int = 0,
                      **params) -> np.ndarray:
    """Readings at fixed ``points``: a (repeats, n, p) array, NaN where not heard.

    The radio environment is the one :func:`simulate` uses with the same ``seed`` and radio
    parameters (``path_loss_exponent``, ``wall_loss_db``, ``shadowing_std``, ``shadowing_length``);
    every repeat draws fresh measurement noise (``noise_std``, ``floor_dbm``, ``clip_below_db``,
    ``max_aps_per_scan``, ``quantize`` as in :func:`simulate`). Useful to measure the noise level
    or to build a fingerprint database.
    """
    floor = default_floor() if floor is None else floor
    unknown = set(params) - set(_RADIO_DEFAULTS) - set(_OBS_DEFAULTS)
    if unknown:
        raise TypeError(f"unknown parameters {sorted(unknown)}")
    radio = {**_RADIO_DEFAULTS, **{k: v for k, v in params.items() if k in _RADIO_DEFAULTS}}
    obs = {**_OBS_DEFAULTS, **{k: v for k, v in params.items() if k in _OBS_DEFAULTS}}
    rngs = _streams(seed, 0)
    env = _Environment(floor, rngs[0], **radio)
    mean = env.mean_rssi(points)
    return _observe(np.broadcast_to(mean, (int(repeats),) + mean.shape), rngs[1], **obs)


def demo_trace(seed: int = 0) -> ScanTrace:
    """A small simulated trace for ``wifislam demo``: two laps of :func:`demo_floor` (12 x 22 m,
    24 APs) at a walking pace of 0.6 m/s, ~150 scans; ``train`` = lap 1, ``test`` = lap 2."""
    return simulate(demo_floor(), laps=2, seed=seed, speed=0.6, name=f"demo-s{seed}")


# ====================================================================== calibration
def calibration_report(trace: ScanTrace, repeat_radius: float = 0.1) -> dict:
    """Statistics of a trace to compare with :data:`UW_CALIBRATION`.

    Keys: ``scans``, ``aps``, ``mean/min/max_aps_per_scan`` (APs heard per scan),
    ``missing_fraction`` (of the scans x APs cells), ``per_ap_std_db`` (std of the heard RSSI of each
    AP over the trace, averaged over APs heard at least twice), ``rssi_min/max/mean_dbm``,
    ``scan_interval_s``, ``duration_s`` and, with ground truth, ``path_length_m``,
    ``speed_m_per_s`` (path length / duration) and ``noise_std_db``: the std of the difference of
    two readings of one AP at scans less than ``repeat_radius`` metres apart, over sqrt(2) (NaN when
    no such pair exists), with ``noise_pairs`` the number of readings pairs used.
    """
    heard = trace.heard
    vals = trace.rssi[heard]
    per_scan = heard.sum(axis=1)
    counts = heard.sum(axis=0)
    cols = trace.rssi[:, counts >= 2]
    report = {
        "scans": trace.n_scans,
        "aps": trace.n_aps,
        "mean_aps_per_scan": float(per_scan.mean()),
        "min_aps_per_scan": int(per_scan.min()),
        "max_aps_per_scan": int(per_scan.max()),
        "missing_fraction": float(1.0 - heard.mean()),
        "per_ap_std_db": float(np.nanstd(cols, axis=0).mean()) if cols.shape[1] else float("nan"),
        "rssi_min_dbm": float(vals.min()) if vals.size else float("nan"),
        "rssi_max_dbm": float(vals.max()) if vals.size else float("nan"),
        "rssi_mean_dbm": float(vals.mean()) if vals.size else float("nan"),
        "scan_interval_s": trace.scan_interval,
        "duration_s": trace.duration,
    }
    if trace.positions is not None and trace.has_ground_truth:
        pos = trace.positions
        same = trace.segment[1:] == trace.segment[:-1]
        steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)[same]
        length = float(np.nansum(steps))
        report["path_length_m"] = length
        report["speed_m_per_s"] = length / report["duration_s"] if report["duration_s"] > 0 else float("nan")
        diffs = []
        for i0 in range(0, trace.n_scans, _CHUNK):  # pairs (i, j > i) closer than repeat_radius
            block = np.linalg.norm(pos[i0:i0 + _CHUNK, None, :] - pos[None], axis=2)
            ii, jj = np.nonzero(block < repeat_radius)
            ii = ii + i0
            keep = jj > ii
            if keep.any():
                d = trace.rssi[ii[keep]] - trace.rssi[jj[keep]]
                diffs.append(d[np.isfinite(d)])
        diffs = np.concatenate(diffs) if diffs else np.array([])
        report["noise_std_db"] = float(np.std(diffs) / np.sqrt(2)) if diffs.size >= 2 else float("nan")
        report["noise_pairs"] = int(diffs.size)
    return report
