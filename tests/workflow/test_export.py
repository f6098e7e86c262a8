"""Tests of ``wifislam export`` (wifislam.workflow.export): GeoJSON, signal maps, plan overlay."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
from test_cli_product import run  # the same helpers as the other CLI tests

from wifislam.cli import main
from wifislam.data.formats import ipin
from wifislam.errors import WifiSlamError
from wifislam.workflow.export import (MapFrame, export_geojson, export_signal_maps, map_frame,
                                      plan_path_for)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
IPIN_WALKS = ("IPIN2023_T3_TrainingTrial02_repetition01",
              "IPIN2023_T3_TrainingTrial02_repetition02")


def latent_rows(run_dir):
    with open(run_dir / "latent.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def by_kind(doc, kind):
    return [f for f in doc["features"] if f["properties"]["kind"] == kind]


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """(simulated CSV, a fast dglvm run on it): a WiFi-only map in latent units."""
    root = tmp_path_factory.mktemp("export")
    data = root / "sim.csv"
    assert main(["simulate", "--out", str(data), "--laps", "1", "--quiet"]) == 0
    assert main(["fit", str(data), "--inducing", "15", "--max-iter", "20", "--out",
                 str(root / "run"), "--quiet"]) == 0
    return data, root / "run"


@pytest.fixture
def metre_run(sim, tmp_path):
    """A copy of the simulated run that says its map is in metres (as an odometry map's)."""
    dest = tmp_path / "run_m"
    shutil.copytree(sim[1], dest)
    fit = json.loads((dest / "fit.json").read_text())
    fit["latent_units"] = "m"
    (dest / "fit.json").write_text(json.dumps(fit))
    return dest


# ---------------------------------------------------------------------------- GeoJSON
def test_geojson_of_a_latent_map(sim, tmp_path, capsys):
    _, run_dir = sim
    out = tmp_path / "sim.geojson"
    rc, stdout, err = run(capsys, "export", run_dir, "--geojson", out)
    assert rc == 0, err
    assert str(out) in stdout
    doc = json.loads(out.read_text())
    assert doc["type"] == "FeatureCollection"
    assert doc["frame"]["crs"] == "latent" and doc["frame"]["units"] is None
    rows = latent_rows(run_dir)
    (line,) = by_kind(doc, "walk")
    assert line["type"] == "Feature" and line["geometry"]["type"] == "LineString"
    assert len(line["geometry"]["coordinates"]) == len(rows)
    props = line["properties"]
    assert props["walk"] == "sim" and props["n_scans"] == len(rows) == props["n_placed"]
    assert props["start_time"] == pytest.approx(float(rows[0]["time"]))
    assert props["end_time"] == pytest.approx(float(rows[-1]["time"]))
    points = by_kind(doc, "scan")
    assert len(points) == len(rows)
    first = points[0]
    assert first["geometry"]["type"] == "Point"
    assert first["geometry"]["coordinates"] == pytest.approx(
        [float(rows[0]["z1"]), float(rows[0]["z2"])], abs=1e-3)
    assert set(first["properties"]) == {"kind", "trace", "scan", "time", "sd_x", "sd_y"}
    assert first["properties"]["sd_x"] == pytest.approx(np.sqrt(float(rows[0]["v1"])), rel=1e-3)
    assert [p["properties"]["scan"] for p in points] == list(range(len(rows)))
    assert len(doc["bbox"]) == 4
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_existing_output_needs_force(sim, tmp_path, capsys):
    out = tmp_path / "a.geojson"
    out.write_text("mine")
    rc, _, err = run(capsys, "export", sim[1], "--geojson", out)
    assert rc == 2 and "--force" in err and len(err.strip().splitlines()) == 1
    assert out.read_text() == "mine"
    rc, _, err = run(capsys, "export", sim[1], "--geojson", out, "--force", "--quiet")
    assert rc == 0, err
    assert json.loads(out.read_text())["type"] == "FeatureCollection"


def test_latent_map_takes_no_origin_or_plan(sim, tmp_path, capsys):
    rc, _, err = run(capsys, "export", sim[1], "--geojson", tmp_path / "a.geojson",
                     "--origin", "49.46,11.11")
    assert rc == 2 and "latent units" in err
    plan = tmp_path / "plan.geojson"
    plan.write_text(json.dumps({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, 1]]]}))
    rc, _, err = run(capsys, "export", sim[1], "--geojson", tmp_path / "b.geojson",
                     "--floor-plan", plan, "--plan-frame", "map")
    assert rc == 2 and "latent units" in err
    assert not (tmp_path / "a.geojson").exists() and not (tmp_path / "b.geojson").exists()
    rc, _, err = run(capsys, "export", sim[1])
    assert rc == 2 and "nothing to export" in err


def test_metre_map_local_and_with_an_origin(metre_run, tmp_path):
    rows = latent_rows(metre_run)
    xy = np.array([[float(r["z1"]), float(r["z2"])] for r in rows])
    local = json.loads(export_geojson(metre_run, tmp_path / "local.geojson").read_text())
    assert local["frame"]["crs"] == "local" and local["frame"]["units"] == "m"
    assert "not georeferenced" in local["frame"]["source"]
    pts = np.array([f["geometry"]["coordinates"] for f in by_kind(local, "scan")])
    assert np.allclose(pts, xy, atol=1e-3)

    origin = (49.46, 11.11)
    geo = json.loads(export_geojson(metre_run, tmp_path / "geo.geojson", origin=origin)
                     .read_text())
    assert geo["frame"]["crs"] == "WGS-84"
    assert geo["frame"]["origin"] == {"lat": 49.46, "lon": 11.11}
    lonlat = np.array([f["geometry"]["coordinates"] for f in by_kind(geo, "scan")])
    assert np.allclose(ipin.project(lonlat[:, 1], lonlat[:, 0], origin), xy, atol=0.01)
    (line,) = by_kind(geo, "walk")
    assert np.allclose(line["geometry"]["coordinates"], lonlat)


def test_frame_inverts_the_ipin_projection():
    frame = MapFrame("wgs84", "m", (49.46, 11.11))
    lat = np.array([49.4611492539213, 49.4613773410567, 49.459])
    lon = np.array([11.1102840572794, 11.1113948026304, 11.108])
    back = frame.to_lonlat(ipin.project(lat, lon, frame.origin))
    assert np.allclose(back, np.column_stack([lon, lat]), atol=1e-10)
    assert np.allclose(frame.from_lonlat(back), ipin.project(lat, lon, frame.origin))
    with pytest.raises(WifiSlamError):
        MapFrame("local", "m").to_lonlat([[0.0, 0.0]])


def test_origin_values(metre_run):
    assert map_frame(metre_run, "local").kind == "local"
    assert map_frame(metre_run, "30.5,104.1").origin == (30.5, 104.1)
    for bad in ("30.5", "north,east", "95,10"):
        with pytest.raises(WifiSlamError):
            map_frame(metre_run, bad)
    with pytest.raises(WifiSlamError, match="IPIN"):
        map_frame(metre_run, "ipin")  # a CSV, not IPIN logfiles


# ---------------------------------------------------------------------------- floor plan
def test_floor_plan_overlay(metre_run, tmp_path, capsys):
    xy = np.array([[float(r["z1"]), float(r["z2"])] for r in latent_rows(metre_run)])
    lo, hi = xy.min(0) - 1, xy.max(0) + 1
    ring = [[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]]
    plan_m = tmp_path / "plan_m.geojson"
    plan_m.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon",
                                                           "coordinates": [ring]}}]}))
    out = tmp_path / "m.geojson"
    rc, _, err = run(capsys, "export", metre_run, "--geojson", out, "--floor-plan", plan_m,
                     "--plan-frame", "map")
    assert rc == 0, err
    assert "do not overlap" not in err
    png = plan_path_for(out)
    assert png.name == "m_plan.png" and png.read_bytes()[:8] == PNG_MAGIC

    # the same plan in WGS-84: needs the map's origin
    origin = (49.46, 11.11)
    frame = MapFrame("wgs84", "m", origin)
    plan_geo = tmp_path / "plan_geo.geojson"
    plan_geo.write_text(json.dumps({"type": "Polygon", "coordinates": [
        frame.to_lonlat(np.array(ring)).tolist()]}))
    rc, _, err = run(capsys, "export", metre_run, "--geojson", tmp_path / "g.geojson",
                     "--floor-plan", plan_geo)
    assert rc == 2 and "--origin" in err
    rc, _, err = run(capsys, "export", metre_run, "--geojson", tmp_path / "g.geojson",
                     "--floor-plan", plan_geo, "--origin", "49.46,11.11")
    assert rc == 0, err
    assert "do not overlap" not in err
    assert (tmp_path / "g_plan.png").read_bytes()[:8] == PNG_MAGIC
    # a WGS-84 plan read as metres lies far away: said, still drawn
    rc, _, err = run(capsys, "export", metre_run, "--geojson", tmp_path / "w.geojson",
                     "--floor-plan", plan_geo, "--plan-frame", "map")
    assert rc == 0 and "do not overlap" in err


# ---------------------------------------------------------------------------- signal maps
def test_signal_map_grids(sim, tmp_path, capsys):
    data, run_dir = sim
    aps = data.read_text().splitlines()[0].split(",")[3:5]
    out = tmp_path / "grids"
    rc, _, err = run(capsys, "export", run_dir, "--signal-maps", out, "--ap", *aps,
                     "--resolution", "12")
    assert rc == 0, err
    with np.load(out / "signal_maps.npz") as z:
        assert z["x"].shape == (12,) and z["y"].shape == (12,)
        assert z["mean"].shape == z["sd"].shape == (2, 12, 12)
        assert list(z["ap_ids"]) == aps and str(z["units"]) == "latent"
        assert (z["sd"] > 0).all() and np.isfinite(z["mean"]).all()  # dBm, extrapolated at corners
        mean0, x, y = z["mean"][0], z["x"], z["y"]
    safe = "".join(c if c.isalnum() else "-" for c in aps[0])
    with open(out / f"map_{safe}.csv", newline="") as fh:
        cells = list(csv.DictReader(fh))
    assert len(cells) == 144 and list(cells[0]) == ["x", "y", "mean_dbm", "sd_dbm"]
    assert float(cells[13]["x"]) == pytest.approx(x[1], rel=1e-4)
    assert float(cells[13]["y"]) == pytest.approx(y[1], rel=1e-4)
    assert float(cells[13]["mean_dbm"]) == pytest.approx(mean0[1, 1], abs=1e-3)
    assert (out / f"map_{safe}.png").read_bytes()[:8] == PNG_MAGIC
    rc, _, err = run(capsys, "export", run_dir, "--signal-maps", out, "--ap", aps[0])
    assert rc == 2 and "--force" in err
    with pytest.raises(WifiSlamError, match="not in the model"):
        export_signal_maps(run_dir, tmp_path / "x", aps=["no-such-ap"])


def test_no_signal_maps_without_a_signal_model(sim, tmp_path, capsys):
    data, _ = sim
    run_dir = tmp_path / "iso"
    rc, _, err = run(capsys, "fit", data, "--method", "isomap", "--out", run_dir, "--quiet")
    assert rc == 0, err
    rc, _, err = run(capsys, "export", run_dir, "--signal-maps", tmp_path / "g")
    assert rc == 2 and "no signal model" in err and "isomap" in err
    assert not (tmp_path / "g").exists()


# ---------------------------------------------------------------------------- real data
def test_ipin_walks_anchored_at_landmarks_land_on_the_building(shared_data, tmp_path, capsys):
    logs = shared_data / "ipin2023_track3" / "logfiles"
    files = [logs / f"{w}.txt.gz" for w in IPIN_WALKS]
    if not all(f.is_file() for f in files):
        pytest.skip(f"IPIN 2023 logfiles not available in {logs}")
    marks = {w: ipin.read_landmarks(f) for w, f in zip(IPIN_WALKS, files)}
    rows = ["trace,time,x,y"]
    for w, lm in marks.items():
        xy = ipin.project(lm.lat, lm.lon, ipin.default_origin(lm.lat[0], lm.lon[0]))
        for k in (0, len(lm.times) // 2):
            rows.append(f"{w},{lm.times[k]:.3f},{xy[k, 0]:.3f},{xy[k, 1]:.3f}")
    anchors = tmp_path / "anchors.csv"
    anchors.write_text("\n".join(rows) + "\n")
    run_dir = tmp_path / "pg"
    rc, _, err = run(capsys, "fit", *files, "--method", "graphslam", "--anchors", anchors,
                     "--out", run_dir, "--quiet")
    assert rc == 0, err

    out = tmp_path / "museum.geojson"
    rc, _, err = run(capsys, "export", run_dir, "--geojson", out)
    assert rc == 0, err
    doc = json.loads(out.read_text())
    assert doc["frame"]["crs"] == "WGS-84"
    assert doc["frame"]["origin"] == {"lat": 49.46, "lon": 11.11}  # the loader's default
    lines = by_kind(doc, "walk")
    assert [f["properties"]["walk"] for f in lines] == list(IPIN_WALKS)
    n = {w: sum(r["trace"] == w for r in latent_rows(run_dir)) for w in IPIN_WALKS}
    assert [len(f["geometry"]["coordinates"]) for f in lines] == [n[w] for w in IPIN_WALKS]
    points = by_kind(doc, "scan")
    assert len(points) == sum(n.values())
    # the scan nearest in time to each landmark lies near that landmark's latitude/longitude
    gaps = []
    for w, lm in marks.items():
        mine = [p for p in points if p["properties"]["trace"] == w]
        t = np.array([p["properties"]["time"] for p in mine])
        lonlat = np.array([p["geometry"]["coordinates"] for p in mine])
        for k in range(len(lm.times)):
            i = int(np.argmin(np.abs(t - lm.times[k])))
            d = ipin.project([lonlat[i, 1]], [lonlat[i, 0]], (lm.lat[k], lm.lon[k]))[0]
            gaps.append(float(np.hypot(*d)))
    assert np.median(gaps) < 3.0 and max(gaps) < 10.0, gaps

    rc, _, err = run(capsys, "export", run_dir, "--signal-maps", tmp_path / "g")
    assert rc == 2 and "no signal model" in err and "graphslam" in err


def test_a_plan_in_its_floor_frame(tmp_path):
    """--plan-frame floor reads the plan as ``fit --floor-plan`` does (the floor's own metre
    frame), the default for a run fitted on a plan."""
    import math

    from wifislam.walks.floor_plan import EARTH_RADIUS_M
    from wifislam.workflow.export import MapFrame, _fitted_on_plan, read_floor_plan

    deg = math.degrees(1.0 / EARTH_RADIUS_M)  # degrees of latitude per metre
    lon = lambda x: 10.0 + x * deg / math.cos(math.radians(50.0 + 20 * deg))  # noqa: E731
    ring = [[lon(x), 50.0 + y * deg] for x, y in ((0, 0), (60, 0), (60, 40), (0, 40), (0, 0))]
    plan = tmp_path / "geojson_map.json"
    plan.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {},
         "geometry": {"type": "Polygon", "coordinates": [ring]}}]}))
    rings = read_floor_plan(plan, "floor", MapFrame("local", "m"))
    assert len(rings) == 1 and rings[0][0] == "polygon"
    assert rings[0][1].min(0) == pytest.approx([0, 0], abs=0.05)
    assert rings[0][1].max(0) == pytest.approx([60, 40], abs=0.05)
    run = tmp_path / "run"
    run.mkdir()
    assert not _fitted_on_plan(run)
    (run / "model.json").write_text(json.dumps({"settings": {"floor_plan": str(plan)}}))
    assert _fitted_on_plan(run)
