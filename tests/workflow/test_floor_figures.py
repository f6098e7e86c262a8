"""Trajectory figures of scans on several floors: one panel per floor, titled "floor k"; one
floor (or no floor information) keeps the single frame."""

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.workflow import figures as F
from wifislam.workflow.experiment.phone_figures import draw_group_maps


def two_floor_trace():
    """Two walks of 30 scans; walk 0 on floor 0, then the stairs (no floor), then floor 1,
    then back on floor 0; walk 1 on floor 1."""
    n = 30
    s = np.linspace(0, 2 * np.pi, n)
    xy = np.c_[10 * np.cos(s), 6 * np.sin(s)]
    fl0 = np.r_[np.zeros(10), np.nan, np.nan, np.ones(8), np.zeros(10)]
    rng = np.random.default_rng(0)
    return ScanTrace(rssi=-60 - 10 * rng.random((2 * n, 4)),
                     times=np.r_[np.arange(n), np.arange(n)] * 2.0,
                     ap_ids=("a", "b", "c", "d"), positions=np.vstack([xy, xy + 1.0]),
                     segment=np.r_[np.zeros(n, int), np.ones(n, int)],
                     segment_names=("walk-a", "walk-b"), floor=np.r_[fl0, np.ones(n)])


def panel_titles(fig):
    return [ax.get_title() for ax in fig.axes if ax.get_title()]


def solid_lines(ax):
    return [ln for ln in ax.get_lines() if ln.get_linestyle() == "-" and len(ln.get_xydata()) > 1]


def test_trajectory_of_two_floors_has_a_panel_per_floor(tmp_path):
    trace = two_floor_trace()
    latent = 0.1 * trace.positions + np.random.default_rng(1).normal(0, 0.01, (60, 2))
    fig = F.plot_trajectory(latent, trace.times, trace.positions, segment=trace.segment,
                            segment_names=list(trace.segment_names), floor=trace.floor)
    assert panel_titles(fig) == ["floor 0: latent trajectory", "floor 1: latent trajectory",
                                 "floor 0: aligned to ground truth",
                                 "floor 1: aligned to ground truth"]
    map0, map1, al0, al1 = fig.axes[:4]
    assert len(solid_lines(map0)) == 2  # walk 0's two stretches on floor 0, not joined
    assert len(solid_lines(map1)) == 2  # walk 0's stretch and walk 1
    assert len(solid_lines(al0)) == 2
    assert len([ln for ln in al1.get_lines() if ln.get_linestyle() == "--"]) == 2
    assert al0.get_xlim() == pytest.approx(al1.get_xlim())  # one stretch of the plane
    assert any("2 scans on no known floor" in t.get_text() for leg in fig.legends
               for t in leg.get_texts())
    F.save_figure(fig, tmp_path / "floors.png")
    # no truth: one row of floor panels
    fig = F.plot_trajectory(latent, trace.times, floor=trace.floor)
    assert panel_titles(fig) == ["floor 0: latent trajectory", "floor 1: latent trajectory"]
    # a single walk, coloured by time: one colour bar for the row
    one = trace.subset(trace.segment == 0)
    fig = F.plot_trajectory(latent[:30], one.times, one.positions, floor=one.floor)
    assert [t for t in panel_titles(fig) if t.startswith("floor")] == [
        "floor 0: latent trajectory", "floor 1: latent trajectory",
        "floor 0: aligned to ground truth", "floor 1: aligned to ground truth"]


def test_one_floor_or_none_keeps_one_frame():
    trace = two_floor_trace()
    latent = 0.1 * trace.positions
    for floor in (None, np.zeros(60), np.r_[np.zeros(59), np.nan]):
        fig = F.plot_trajectory(latent, trace.times, trace.positions, segment=trace.segment,
                                floor=floor)
        assert panel_titles(fig) == ["latent trajectory", "aligned to ground truth"]
    with pytest.raises(ValueError, match="floor must have shape"):
        F.plot_trajectory(latent, trace.times, floor=np.zeros(3))
    with pytest.raises(ValueError, match="whole floor numbers"):
        F.plot_trajectory(latent, trace.times, floor=np.full(60, 0.5))


def test_pdr_tracks_of_two_floors():
    rng = np.random.default_rng(2)
    tracks = [np.cumsum(rng.normal(0, 1, (20, 2)), axis=0) for _ in range(2)]
    truths = [t + rng.normal(0, 0.2, t.shape) for t in tracks]
    floors = [np.r_[np.zeros(10), np.nan, np.ones(9)], np.ones(20)]
    fig = F.plot_pdr_tracks(tracks, truths, ["a", "b"], floors=floors)
    assert panel_titles(fig) == ["dead-reckoning tracks (each from 0, 0)",
                                 "floor 0: rigidly aligned to the ground truth",
                                 "floor 1: rigidly aligned to the ground truth"]
    fig = F.plot_pdr_tracks(tracks, truths, ["a", "b"], floors=[np.ones(20), None])
    assert len(panel_titles(fig)) == 2  # one floor: one aligned panel, as without floors


def test_phone_group_maps_of_two_floors(tmp_path, monkeypatch):
    trace = two_floor_trace()
    maps = {m: (trace.positions + 0.1, {"ate_sim_m": 0.5, "ratio": 0.1, "joined": 1.0})
            for m in ("graphslam", "dglvm")}
    captured = {}
    monkeypatch.setattr("wifislam.workflow.figures.save_figure",
                        lambda fig, path: captured.setdefault("fig", fig) and path)
    draw_group_maps(tmp_path / "g.png", "g", trace.positions, trace.segment, maps,
                    floor=trace.floor)
    titles = [t.split("\n")[0] for t in panel_titles(captured["fig"])]
    assert titles == ["floor 0: graphslam", "floor 1: graphslam", "floor 0: dglvm",
                      "floor 1: dglvm"]
    captured.clear()
    draw_group_maps(tmp_path / "g.png", "g", trace.positions, trace.segment, maps)
    assert [t.split("\n")[0] for t in panel_titles(captured["fig"])] == ["graphslam", "dglvm"]
