"""Tests of the building-floor WiFi simulator: calibration to the UW data, determinism, geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wifislam.data.simulator import (
    UW_CALIBRATION,
    Floor,
    calibration_report,
    default_floor,
    demo_floor,
    demo_trace,
    make_floor,
    simulate,
    simulate_readings,
    wall_crossings,
)
from wifislam.data.trace import ScanTrace

UW_FILE = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "uw_robot_wireless" / "uw-floor.txt"


@pytest.fixture(scope="module")
def sim() -> ScanTrace:
    """The default simulation (UW-like floor, two laps), computed once for the module."""
    return simulate(seed=0)


@pytest.fixture(scope="module")
def report(sim) -> dict:
    return calibration_report(sim)


def _steps(trace: ScanTrace) -> np.ndarray:
    """Speeds between consecutive scans of one walk, m/s."""
    same = trace.segment[1:] == trace.segment[:-1]
    dist = np.linalg.norm(np.diff(trace.positions, axis=0), axis=1)
    return (dist / np.diff(trace.times))[same]


# ---------------------------------------------------------------- calibration to the UW data
def test_calibration_aps_per_scan(report):
    assert 11 <= report["mean_aps_per_scan"] <= 17
    assert report["max_aps_per_scan"] <= 15  # the default device cap, like UW's 11-15


def test_calibration_per_ap_std(report):
    assert 5.5 <= report["per_ap_std_db"] <= 10.0


def test_calibration_rssi_range_and_missing(report):
    assert report["rssi_min_dbm"] >= -90.0
    assert -45.0 <= report["rssi_max_dbm"] <= -25.0
    assert 0.4 <= report["missing_fraction"] <= 0.65


def test_calibration_walk_like_uw(sim, report):
    assert 350 <= sim.n_scans <= 440  # UW: 394 scans in two laps
    assert abs(report["scan_interval_s"] - 1.5) < 0.05
    assert 0.3 <= report["speed_m_per_s"] <= 0.5
    assert sim.n_aps == 30


def test_noise_from_repeated_readings():
    floor = default_floor()
    points = simulate(floor, seed=1, laps=1).positions
    r = simulate_readings(floor, points, repeats=2, seed=1)
    d = r[0] - r[1]
    d = d[np.isfinite(d)]
    assert d.size > 1000
    noise = d.std() / np.sqrt(2)
    assert 2.0 <= noise <= 2.8


def test_shadowing_field_statistics():
    """With no path loss, walls or noise, readings minus the AP power are the shadowing field: its
    std and its correlation at one length scale must match the squared-exponential model."""
    floor = make_floor(other_floor_fraction=0.0, n_aps=30, seed=4)
    x = np.linspace(0.0, 20.0, 81)
    pts = np.column_stack([x, np.zeros_like(x)])
    r = simulate_readings(floor, pts, seed=5, path_loss_exponent=0.0, wall_loss_db=0.0,
                          shadowing_std=5.0, shadowing_length=3.5, noise_std=0.0,
                          floor_dbm=-500.0, max_aps_per_scan=None, quantize=False)[0]
    f = r - floor.ap_power[None]
    assert 4.0 <= f.std() <= 6.0
    lag = int(round(3.5 / (x[1] - x[0])))
    a, b = f[:-lag].ravel(), f[lag:].ravel()
    corr = np.corrcoef(a - a.mean(), b - b.mean())[0, 1]
    assert abs(corr - np.exp(-0.5)) < 0.15


def test_calibration_report_keys(report):
    for key in ("mean_aps_per_scan", "per_ap_std_db", "missing_fraction", "rssi_min_dbm",
                "rssi_max_dbm", "scan_interval_s", "speed_m_per_s", "noise_std_db"):
        assert key in report
        assert np.isfinite(report[key])


@pytest.mark.realdata
def test_report_on_uw_matches_reference():
    if not UW_FILE.exists():
        pytest.skip(f"UW data not found at {UW_FILE}")
    rows = [line.split() for line in UW_FILE.read_text().splitlines() if line.strip()]
    t = np.array([float(r[0]) for r in rows])
    times, scan = np.unique(t, return_inverse=True)
    macs, col = np.unique([r[1] for r in rows], return_inverse=True)
    rssi = np.full((times.size, macs.size), np.nan)
    rssi[scan, col] = [float(r[4]) for r in rows]
    pos = np.zeros((times.size, 2))
    pos[scan] = [(float(r[2]), float(r[3])) for r in rows]
    uw = calibration_report(ScanTrace(rssi=rssi, times=times - times[0], ap_ids=macs, positions=pos))
    for key in ("mean_aps_per_scan", "per_ap_std_db", "missing_fraction", "rssi_max_dbm",
                "rssi_mean_dbm", "speed_m_per_s"):
        assert uw[key] == pytest.approx(UW_CALIBRATION[key], abs=0.02 * abs(UW_CALIBRATION[key]))
    assert uw["noise_std_db"] == pytest.approx(UW_CALIBRATION["noise_std_pairs_db"], abs=0.05)


# ---------------------------------------------------------------- determinism and the walk
def test_same_seed_bit_identical():
    a, b = simulate(seed=7), simulate(seed=7)
    assert np.array_equal(a.rssi, b.rssi, equal_nan=True)
    assert np.array_equal(a.times, b.times)
    assert np.array_equal(a.positions, b.positions)


def test_different_seed_differs(sim):
    other = simulate(seed=1)
    n = min(sim.n_scans, other.n_scans)
    assert not np.array_equal(sim.rssi[:n], other.rssi[:n], equal_nan=True)


def test_times_strictly_increasing(sim):
    assert (np.diff(sim.times) > 0).all()
    assert sim.times[0] == 0.0


@pytest.mark.parametrize("layout", ["loop", "two_loops", "grid"])
def test_positions_on_corridors(layout):
    floor = make_floor(layout, grid_shape=(3, 2))
    trace = simulate(floor, laps=1, seed=2, speed=0.8)
    assert floor.on_corridor(trace.positions).all()
    assert not floor.on_corridor(floor.aps).any()


@pytest.mark.parametrize("layout", ["two_loops", "grid"])
def test_route_covers_every_corridor(layout):
    floor = make_floor(layout, grid_shape=(3, 2))
    dense = np.vstack([np.linspace(a, b, 50) for a, b in zip(floor.route[:-1], floor.route[1:])])
    c = floor.corridors
    for t in (0.25, 0.5, 0.75):
        pts = c[:, :2] + t * (c[:, 2:] - c[:, :2])
        dist = np.linalg.norm(pts[:, None] - dense[None], axis=2).min(axis=1)
        assert (dist < 0.5).all()


def test_speed_realistic():
    trace = simulate(seed=3, speed=0.8)
    v = _steps(trace)
    assert 0.65 <= np.median(v) <= 0.9
    assert np.percentile(v, 5) >= 0.3 and v.max() <= 1.5  # slower only where a corner is cut
    assert 0.3 <= np.median(_steps(simulate(seed=3))) <= 0.5  # default: the UW robot's pace


def test_splits_first_lap_and_rest(sim):
    train, test = sim.splits["train"], sim.splits["test"]
    assert np.array_equal(np.concatenate([train, test]), np.arange(sim.n_scans))
    assert abs(len(train) - len(test)) <= 0.1 * sim.n_scans
    lap1 = np.linalg.norm(np.diff(sim.positions[train], axis=0), axis=1).sum()
    assert lap1 == pytest.approx(default_floor().route_length, rel=0.05)
    one = simulate(seed=0, laps=1)
    assert len(one.splits["train"]) == one.n_scans // 2


def test_readings_valid_and_quantised(sim):
    vals = sim.rssi[sim.heard]
    assert (vals < 0).all()
    assert np.array_equal(vals, np.round(vals))
    raw = simulate(seed=0, quantize=False)
    assert not np.array_equal(raw.rssi[raw.heard], np.round(raw.rssi[raw.heard]))


# ---------------------------------------------------------------- options
def test_ap_cap_keeps_strongest():
    capped = simulate(seed=4, max_aps_per_scan=8)
    free = simulate(seed=4, max_aps_per_scan=None)
    assert capped.heard.sum(axis=1).max() <= 8
    assert free.heard.sum(axis=1).max() > 8
    kept = capped.heard
    assert np.array_equal(capped.rssi[kept], free.rssi[kept])
    for row_c, row_f in zip(capped.rssi, free.rssi):
        dropped = row_f[np.isfinite(row_f) & np.isnan(row_c)]
        if dropped.size:
            assert np.nanmin(row_c) >= dropped.max()


def test_clip_below_floor_piles_up_at_floor():
    trace = simulate(seed=0, clip_below_db=6.0, max_aps_per_scan=None)
    free = simulate(seed=0, max_aps_per_scan=None)
    assert (trace.rssi[trace.heard] >= -90).all()
    assert (trace.rssi == -90).sum() > (free.rssi == -90).sum()


def test_multiple_traces_list_and_segments():
    walks = simulate(n_traces=3, seed=5, laps=1)
    assert isinstance(walks, list) and len(walks) == 3
    single = simulate(seed=5, laps=1)
    assert np.array_equal(walks[0].rssi, single.rssi, equal_nan=True)
    assert not np.allclose(walks[1].positions[0], walks[0].positions[0])
    joined = simulate(n_traces=3, seed=5, laps=1, concatenate=True)
    assert joined.n_segments == 3
    assert joined.n_scans == sum(w.n_scans for w in walks)
    assert np.array_equal(joined.splits["train"], np.arange(walks[0].n_scans))


def test_floor_options():
    open_floor = make_floor(open_area=True)
    assert len(open_floor.walls) < len(default_floor().walls)
    bare = make_floor(rooms=False)
    assert len(bare.walls) == 8  # two side walls per side of the rectangle
    assert make_floor(n_aps=12).n_aps == 12
    with pytest.raises(ValueError):
        make_floor("spiral")
    with pytest.raises(ValueError):
        Floor(corridors=[(0, 0, 1, 1)], corridor_width=2, walls=[], aps=[(0, 2)], ap_power=-40,
              ap_ids=["a"], route=[(0, 0), (1, 1)])


# ---------------------------------------------------------------- walls
def _crossings_brute(points, aps, walls):
    def ccw(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    out = np.zeros((len(points), len(aps)), dtype=int)
    for i, p in enumerate(points):
        for j, q in enumerate(aps):
            for w in walls:
                r, s = w[:2], w[2:]
                if ccw(r, s, p) * ccw(r, s, q) < 0 and ccw(p, q, r) * ccw(p, q, s) < 0:
                    out[i, j] += 1
    return out


def test_wall_crossings_matches_brute_force():
    rng = np.random.default_rng(0)
    points, aps, walls = rng.uniform(0, 10, (20, 2)), rng.uniform(0, 10, (7, 2)), rng.uniform(0, 10, (15, 4))
    assert np.array_equal(wall_crossings(points, aps, walls), _crossings_brute(points, aps, walls))


def test_wall_crossings_simple_geometry():
    walls = np.array([[1, -1, 1, 1], [2, -1, 2, 1], [3, 5, 3, 6]])
    counts = wall_crossings([(0, 0), (2.5, 3)], [(2.5, 0)], walls)
    assert counts.tolist() == [[2], [0]]


def test_walls_attenuate():
    floor = default_floor()
    points = simulate(floor, seed=0, laps=1).positions
    quiet = dict(noise_std=0.0, floor_dbm=-500.0, max_aps_per_scan=None, quantize=False)
    with_walls = simulate_readings(floor, points, seed=0, wall_loss_db=4.0, **quiet)[0]
    no_walls = simulate_readings(floor, points, seed=0, wall_loss_db=0.0, **quiet)[0]
    n_walls = wall_crossings(points, floor.aps, floor.walls)
    assert n_walls.max() >= 3
    assert np.allclose(no_walls - with_walls, 4.0 * n_walls)
    # on average, at similar distances, a reading through more walls is weaker
    default = simulate_readings(floor, points, seed=0, **quiet)[0]
    d = np.linalg.norm(points[:, None] - floor.aps[None], axis=2)
    near = (d > 5) & (d < 10) & (floor.ap_level == 0)[None]
    few, many = near & (n_walls <= 1), near & (n_walls >= 3)
    assert few.sum() > 50 and many.sum() > 50
    assert default[few].mean() > default[many].mean() + 3.0


# ---------------------------------------------------------------- demo (speed: benchmarks/)
def test_demo_trace_small():
    trace = demo_trace(0)
    assert 150 <= trace.n_scans <= 250
    assert 20 <= trace.n_aps <= 30
    assert {"train", "test"} <= set(trace.splits)
    assert demo_floor().on_corridor(trace.positions).all()
