"""The floor plan (:mod:`wifislam.walks.floor_plan`): geometry on synthetic plans, the ILC
GeoJSON reader and its errors, the frame convention on the real floors, and the registration of
a map onto a plan."""

from __future__ import annotations

import gzip
import json
import math

import numpy as np
import pytest

from wifislam.errors import DataFormatError, WifiSlamError
from wifislam.walks.floor_plan import EARTH_RADIUS_M, FloorPlan, points_in_polygon, read_floor_plan
from wifislam.walks.plan_registration import register_to_plan

FLOORS = ["ilc1_site1_F1", "ilc1_site1_F2", "ilc2_site2_F4", "ilc2_site2_F5"]


def square(x0, y0, x1, y1):
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]], float)


def ring_plan(resolution=0.5):
    """A 20 x 20 m floor with a 10 x 10 m shop in its middle: a 5 m wide ring of corridor."""
    return FloorPlan(floor=((square(0, 0, 20, 20),),), obstacles=((square(5, 5, 15, 15),),),
                     width=20.0, height=20.0, resolution=resolution)


# -- geometry -------------------------------------------------------------------------------

def test_points_in_polygon_with_a_hole_ring():
    rings = (square(0, 0, 10, 10), square(4, 4, 6, 6)[::-1])  # orientation does not matter
    P = np.array([[1, 1], [5, 5], [11, 5], [4.5, 9], [-1, -1]])
    assert points_in_polygon(P, rings).tolist() == [True, False, False, True, False]


def test_walkable_is_floor_minus_obstacles():
    plan = ring_plan()
    P = np.array([[2.5, 10], [10, 10], [10, 17.5], [25, 10], [-0.1, 3], [np.nan, 1.0]])
    assert plan.walkable(P).tolist() == [True, False, True, False, False, False]
    assert plan.extent == (0.0, 20.0, 0.0, 20.0)
    assert plan.walkable_fraction() == pytest.approx(0.75, abs=0.02)


def test_distance_is_zero_on_walkable_space_and_metric_off_it():
    plan = ring_plan()
    P = np.array([[2.5, 10.0], [10.0, 10.0], [8.0, 10.0], [-3.0, 10.0], [10.0, 24.0],
                  [-60.0, 10.0]])
    d, g = plan.distance(P)
    assert d[0] == 0.0 and np.all(g[0] == 0.0)
    # in the shop: to its nearest edge (cell centres: within a cell)
    assert d[1] == pytest.approx(5.0, abs=plan.resolution)
    assert d[2] == pytest.approx(3.0, abs=plan.resolution)
    # outside the floor, and beyond the raster's margin
    assert d[3] == pytest.approx(3.0, abs=plan.resolution)
    assert d[4] == pytest.approx(4.0, abs=plan.resolution)
    assert d[5] == pytest.approx(60.0, abs=plan.resolution)
    # the gradient points away from walkable space
    assert g[2, 0] > 0.5 and g[3, 0] < -0.5 and g[4, 1] > 0.5 and g[5, 0] < -0.5
    assert np.isnan(plan.distance(np.array([[np.nan, 0.0]]))[0]).all()


def test_distance_gradient_is_the_derivative_of_the_distance():
    plan = ring_plan()
    rng = np.random.default_rng(0)
    P = rng.uniform(-40, 60, size=(200, 2))
    d, g = plan.distance(P)
    h = 1e-5
    for k in range(2):
        e = np.zeros(2)
        e[k] = h
        fd = (plan.distance(P + e)[0] - plan.distance(P - e)[0]) / (2 * h)
        # bilinear cells: the derivative jumps at cell edges, so compare away from them
        assert np.mean(np.abs(fd - g[:, k]) < 1e-4) > 0.95


def test_penalty_is_a_bounded_residual_with_its_gradient():
    plan = ring_plan()
    P = np.array([[2.5, 10.0], [8.0, 10.0], [-3.0, 10.0], [-500.0, 10.0]])
    r, dr = plan.penalty(P, cap=3.0)
    d, g = plan.distance(P)
    np.testing.assert_allclose(r, d / np.sqrt(d ** 2 + 9.0))
    assert r[0] == 0.0 and 0 < r[1] < 1 and r[3] == pytest.approx(1.0, abs=1e-4)
    h = 1e-5
    fd = (plan.penalty(P + [h, 0], 3.0)[0] - plan.penalty(P - [h, 0], 3.0)[0]) / (2 * h)
    np.testing.assert_allclose(dr[:, 0], fd, atol=1e-6)


def test_a_plan_needs_a_floor_and_a_walkable_cell():
    with pytest.raises(WifiSlamError):
        FloorPlan(floor=())
    blocked = FloorPlan(floor=((square(0, 0, 10, 10),),), obstacles=((square(-1, -1, 11, 11),),))
    with pytest.raises(WifiSlamError, match="no walkable cell"):
        blocked.distance(np.zeros((1, 2)))


# -- the GeoJSON reader ---------------------------------------------------------------------

LON0, LAT0 = 120.0, 30.0


def lonlat(xy):
    """Metres east/north of (LON0, LAT0) -> lon/lat (the reader's projection, inverted)."""
    xy = np.asarray(xy, float)
    lat0 = math.radians(LAT0 + 0.5 * 40 / (math.radians(1) * EARTH_RADIUS_M))
    return np.c_[LON0 + xy[:, 0] / (math.radians(1) * EARTH_RADIUS_M * math.cos(lat0)),
                 LAT0 + xy[:, 1] / (math.radians(1) * EARTH_RADIUS_M)].tolist()


def write_plan(tmp_path, width=60.0, height=40.0, info=True):
    feats = [
        {"type": "Feature", "properties": {"type": "floor"},
         "geometry": {"type": "MultiPolygon",
                      "coordinates": [[lonlat(square(0, 0, width, height))]]}},
        {"type": "Feature", "properties": {"name": "shop"},
         "geometry": {"type": "Polygon", "coordinates": [lonlat(square(10, 10, 30, 30))]}},
        {"type": "Feature", "properties": {"name": "sign"},
         "geometry": {"type": "Point", "coordinates": [LON0, LAT0]}},
    ]
    (tmp_path / "geojson_map.json").write_text(json.dumps({"type": "FeatureCollection",
                                                           "features": feats}))
    if info:
        (tmp_path / "floor_info.json").write_text(json.dumps(
            {"map_info": {"width": 60.0, "height": 40.0}}))
    return tmp_path / "geojson_map.json"


def test_read_floor_plan_puts_the_outline_on_the_floor_frame(tmp_path):
    path = write_plan(tmp_path)
    for arg in (path, tmp_path):  # the file or its folder
        plan = read_floor_plan(arg)
        assert (plan.width, plan.height) == (60.0, 40.0)
        assert len(plan.floor) == 1 and len(plan.obstacles) == 1
        shop = plan.obstacles[0][0]
        np.testing.assert_allclose(shop.min(0), [10, 10], atol=1e-6)
        np.testing.assert_allclose(shop.max(0), [30, 30], atol=1e-6)
    assert plan.walkable(np.array([[5, 20], [20, 20], [50, 35]])).tolist() == [True, False, True]
    # without floor_info.json the projected extent is used as it is
    plan = read_floor_plan(path, floor_info=False)
    assert plan.width == pytest.approx(60.0, abs=1e-4)
    assert plan.height == pytest.approx(40.0, abs=1e-4)


@pytest.mark.parametrize("content, message", [
    ("{not json", "not a JSON file"),
    ('{"type": "Feature"}', "FeatureCollection"),
    ('{"type": "FeatureCollection", "features": []}', "no Polygon"),
    ('{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
     '{"type": "Polygon", "coordinates": [[[0, 0], [500, 0], [500, 300]]]}}]}', "not WGS-84"),
    ('{"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": '
     '{"type": "Polygon", "coordinates": [[[0, 0], [1]]]}}]}', "bad coordinates"),
    ('{"type": "FeatureCollection", "features": [{"type": "Feature"}]}', "no geometry"),
])
def test_bad_plans_are_refused_naming_the_file(tmp_path, content, message):
    path = tmp_path / "plan.json"
    path.write_text(content)
    with pytest.raises(DataFormatError, match=message) as info:
        read_floor_plan(path)
    assert str(path) in str(info.value)


def test_missing_plan_and_disagreeing_floor_info_are_refused(tmp_path):
    with pytest.raises(DataFormatError, match="no such floor plan") as info:
        read_floor_plan(tmp_path / "absent.json")
    assert "absent.json" in str(info.value)
    path = write_plan(tmp_path, width=80.0)  # floor_info says 60 m
    with pytest.raises(DataFormatError, match="floor_info.json") as info:
        read_floor_plan(path)
    assert str(path) in str(info.value)
    (tmp_path / "floor_info.json").write_text('{"map_info": {"width": "wide"}}')
    with pytest.raises(DataFormatError, match="map_info"):
        read_floor_plan(path)


# -- registration ---------------------------------------------------------------------------

def corridor_plan():
    """An asymmetric plan: an L of 4 m corridors and a short spur (60 x 40 m)."""
    floor = ((square(0, 0, 60, 40),),)
    # walkable: x < 4 or y < 4 (the L), and the spur 30 < x < 34, y < 20
    obstacles = ((square(4, 4, 30, 40),), (square(34, 4, 60, 40),), (square(30, 20, 34, 40),))
    return FloorPlan(floor=floor, obstacles=obstacles, width=60.0, height=40.0, resolution=0.5)


def corridor_walk(rng):
    legs = [np.c_[np.full(40, 2.0), np.linspace(38, 2, 40)],
            np.c_[np.linspace(2, 58, 60), np.full(60, 2.0)],
            np.c_[np.full(20, 32.0), np.linspace(2, 19, 20)]]
    return np.concatenate(legs) + rng.normal(0, 0.3, size=(120, 2))


@pytest.mark.parametrize("angle_deg, scale", [(37.0, 1.0), (200.0, 1.04)])
def test_register_to_plan_recovers_a_rotated_shifted_map(angle_deg, scale):
    rng = np.random.default_rng(1)
    plan = corridor_plan()
    truth = corridor_walk(rng)
    a = math.radians(angle_deg)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    mapped = (truth @ R.T) / scale + np.array([500.0, -300.0])
    reg = register_to_plan(mapped, plan)
    err = np.linalg.norm(reg.apply(mapped) - truth, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 1.0
    assert reg.on_walkable > 0.9
    # distances to walkable space pin the scale only loosely (a map inside its corridors costs
    # nothing), so only its bounds are checked
    assert 0.9 <= reg.scale <= 1.1
    rigid = register_to_plan(mapped, plan, scale=False)
    assert rigid.scale == 1.0


def test_register_to_plan_searches_only_the_rotations_allowed():
    rng = np.random.default_rng(2)
    plan = corridor_plan()
    truth = corridor_walk(rng)
    for angle_deg, found in ((30.0, True), (150.0, False)):
        a = math.radians(angle_deg)
        R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        mapped = truth @ R.T  # the plan is the map turned by -angle
        reg = register_to_plan(mapped, plan, max_rotation_deg=90.0, scale=False)
        assert abs(reg.angle) <= math.radians(90.0) + 1e-9
        err = np.sqrt(np.mean(np.sum((reg.apply(mapped) - truth) ** 2, axis=1)))
        assert (err < 1.0) == found
        if found:
            assert reg.angle == pytest.approx(-a, abs=math.radians(2.0))


def test_register_to_plan_needs_points():
    with pytest.raises(WifiSlamError, match="at least 3"):
        register_to_plan(np.full((5, 2), np.nan), ring_plan())


# -- the real floors: the frame convention ---------------------------------------------------

def waypoints(folder):
    """(n, 2) metres of every TYPE_WAYPOINT line of a floor's walks (ground truth)."""
    pts = []
    for f in sorted((folder / "imu_wifi").glob("*.txt.gz")):
        with gzip.open(f, "rt", encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if "\tTYPE_WAYPOINT\t" in line:
                    a = line.rstrip("\n").split("\t")
                    pts.append((float(a[2]), float(a[3])))
    return np.array(pts)


@pytest.mark.realdata
@pytest.mark.parametrize("floor", FLOORS)
def test_waypoints_lie_on_walkable_space_of_the_plan(shared_data, floor):
    folder = shared_data / floor
    plan = read_floor_plan(folder / "geojson_map.json")
    info = json.loads((folder / "floor_info.json").read_text())["map_info"]
    assert plan.width == info["width"] and plan.height == info["height"]
    W = waypoints(folder)
    assert len(W) > 150
    on = plan.walkable(W).mean()
    assert on >= 0.95, f"{floor}: only {on:.3f} of the waypoints on walkable space"
    d, _ = plan.distance(W)
    assert np.median(d) == 0.0
    # every other convention does much worse: mirrored x, flipped y, both, or shifted 3 m
    others = {"mirror x": np.c_[plan.width - W[:, 0], W[:, 1]],
              "flip y": np.c_[W[:, 0], plan.height - W[:, 1]],
              "rotate 180": np.c_[plan.width - W[:, 0], plan.height - W[:, 1]],
              "shift 3 m east": W + [3.0, 0.0], "shift 3 m north": W + [0.0, 3.0]}
    for name, Q in others.items():
        assert plan.walkable(Q).mean() < on - 0.25, f"{floor}: '{name}' fits as well"
