"""The floor: corridors, walls, access points and the route of one lap.

Corridors are axis-aligned centre-line segments of a given width that form loops and right-angled
intersections. Walls are line segments: the two side walls of every corridor (open where another
corridor joins) and, optionally, the walls of a row of rooms on each side of every corridor
(partitions every ``room_width`` metres and a back wall ``room_depth`` metres from the corridor).
Access points (APs) sit in those rooms, at random (the floor's own ``seed``); a fraction of them
(default 40 %) sit on the storeys above and below, which is why some APs of a real trace are barely
ever heard. AP powers at 1 m are drawn per AP, ``N(-37, 5^2)`` dBm by default. A floor also carries
the *route* of one lap: a closed polyline along the corridor centre lines.

:func:`make_floor` builds the standard layouts ``"loop"`` (one rectangle, by default ~20 x 37 m like
the UW building), ``"two_loops"`` (the same rectangle with a cross corridor) and ``"grid"`` (several
loops side by side); :func:`floor_from_corridors` builds a floor from your own corridors and route.
:func:`default_floor` is the UW-like loop with 30 APs, :func:`demo_floor` the small floor of
``wifislam demo``.

What a floor's walls and APs do to the signal is :mod:`.radio`'s business; how a walker follows the
route is :mod:`.walk`'s.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

__all__ = ["Floor", "floor_from_corridors", "make_floor", "default_floor", "demo_floor"]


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
