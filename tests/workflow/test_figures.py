"""Tests of wifislam.workflow.figures: every figure on a small synthetic square loop."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from matplotlib.figure import Figure

from wifislam.workflow import figures as F
from wifislam.evaluation.metrics import absolute_trajectory_error

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
DPI = 40  # small files, fast tests


def square_loop(n: int = 40, side: float = 10.0) -> np.ndarray:
    """``n`` points walked counter-clockwise around a ``side``-metre square, from the origin."""
    u = np.linspace(0.0, 4.0, n, endpoint=False)
    k, f = np.floor(u).astype(int), u - np.floor(u)
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
    return side * (corners[k] + f[:, None] * (corners[k + 1] - corners[k]))


@pytest.fixture
def loop():
    rng = np.random.default_rng(0)
    truth = square_loop()
    times = 0.5 * np.arange(len(truth))
    theta = 0.6
    rot = np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    latent = 0.1 * truth @ rot.T * np.array([1.0, -1.0]) + rng.normal(0, 0.03, truth.shape)
    var = np.full(truth.shape, 0.002)
    return truth, times, latent, var


def check_png(path) -> None:
    assert path.is_file()
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert len(data) > 2000
    leftovers = [p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")]
    assert leftovers == []


def save(fig, tmp_path, name: str):
    assert isinstance(fig, Figure)
    out = F.save_figure(fig, tmp_path / name, dpi=DPI)
    assert out == tmp_path / name
    check_png(out)
    return out


def with_nan_rows(a: np.ndarray, rows=(0, 7)) -> np.ndarray:
    a = np.array(a, dtype=float)
    for r in rows:
        a[r, 0] = np.nan
    return a


# ----------------------------------------------------------------------------- save_figure


def test_save_figure_is_atomic_and_creates_parents(tmp_path, loop):
    truth, times, latent, _ = loop
    target = tmp_path / "sub" / "dir" / "traj.png"
    F.save_figure(F.plot_trajectory(latent, times), target, dpi=DPI)
    check_png(target)
    assert sorted(p.name for p in target.parent.iterdir()) == ["traj.png"]


def test_save_figure_failure_leaves_nothing(tmp_path, loop, monkeypatch):
    fig = F.plot_objective_history([1.0, 2.0, 3.0])

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(fig, "savefig", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        F.save_figure(fig, tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_save_figure_rejects_non_figure(tmp_path):
    with pytest.raises(ValueError):
        F.save_figure("not a figure", tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == []


def test_no_pyplot_figures_leak(tmp_path, loop):
    truth, times, latent, _ = loop
    plt = sys.modules.get("matplotlib.pyplot")
    before = list(plt.get_fignums()) if plt is not None else []
    F.save_figure(F.plot_trajectory(latent, times, truth), tmp_path / "t.png", dpi=DPI)
    plt = sys.modules.get("matplotlib.pyplot")
    after = list(plt.get_fignums()) if plt is not None else []
    assert after == before


def test_errors_are_value_errors_and_wifislam_errors():
    from wifislam.errors import WifiSlamError

    assert issubclass(F.FigureInputError, ValueError)
    assert issubclass(F.FigureInputError, WifiSlamError)


# ----------------------------------------------------------------------------- fig. 1


def signal_grid():
    gx = np.linspace(-2, 12, 30)
    gy = np.linspace(-2, 12, 25)
    xx, yy = np.meshgrid(gx, gy)
    mean = -40.0 - 20.0 * np.log10(1.0 + np.hypot(xx - 3, yy - 7))
    std = 1.0 + 0.1 * np.hypot(xx - 5, yy - 5)
    return gx, gy, mean, std


def test_signal_map_mean_std_and_path(tmp_path, loop):
    truth = loop[0]
    gx, gy, mean, std = signal_grid()
    fig = F.plot_signal_map(gx, gy, mean, std, truth, title="AP map", ap_label="ap-1",
                            xlabel="x (m)", ylabel="y (m)")  # fmt: skip
    maps = [ax for ax in fig.axes if ax.get_xlabel() == "x (m)"]
    assert len(maps) == 2
    assert "ap-1" in fig.get_suptitle()
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert "RSSI (dBm)" in labels
    save(fig, tmp_path, "signal.png")


def test_signal_map_mean_only_defaults_and_nan(tmp_path, loop):
    gx, gy, mean, _ = signal_grid()
    mean = mean.copy()
    mean[0, :5] = np.nan  # blank cells
    fig = F.plot_signal_map(gx, gy, mean, None, with_nan_rows(loop[2]))
    maps = [ax for ax in fig.axes if ax.get_xlabel() == "z1"]  # the map dimensions: z1, z2
    assert len(maps) == 1 and maps[0].get_ylabel() == "z2"
    save(fig, tmp_path, "signal_mean.png")


def test_signal_map_constant_field(tmp_path):
    gx, gy = np.arange(4.0), np.arange(3.0)
    save(F.plot_signal_map(gx, gy, np.full((3, 4), -70.0)), tmp_path, "const.png")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mean": np.zeros((4, 5))},  # transposed
        {"std": np.zeros((4, 5))},
        {"mean": np.full((5, 4), np.nan)},
        {"grid_x": np.array([1.0])},
        {"path_xy": np.zeros((3, 3))},
        {"path_xy": np.full((3, 2), np.nan)},
    ],
)
def test_signal_map_bad_input(kwargs):
    args = {"grid_x": np.arange(4.0), "grid_y": np.arange(5.0), "mean": np.zeros((5, 4))}
    args.update(kwargs)
    with pytest.raises(ValueError):
        F.plot_signal_map(**args)


# ----------------------------------------------------------------------------- fig. 2


def test_latent_panels(tmp_path, loop):
    truth, times, latent, var = loop
    rng = np.random.default_rng(1)
    panels = [
        ("(a) no priors", rng.normal(size=latent.shape), times, None),
        ("(b) dynamics", latent + rng.normal(0, 0.1, latent.shape), times, var),
        ("(c) dynamics + diversity", latent, times, var),
    ]
    fig = F.plot_latent_panels(panels)
    titles = [ax.get_title() for ax in fig.axes if ax.get_title()]
    assert titles == [p[0] for p in panels]
    assert sum(ax.get_ylabel() == "time (s)" for ax in fig.axes) == 3  # one colour bar each
    save(fig, tmp_path, "latent.png")


def test_latent_panels_nan_rows_and_missing_times(tmp_path, loop):
    _, times, latent, var = loop
    t = times.copy()
    t[3] = np.nan
    fig = F.plot_latent_panels([("nan", with_nan_rows(latent), t, with_nan_rows(var, (9,))),
                                ("no times", latent, None, None)])  # fmt: skip
    assert any(ax.get_ylabel() == "scan index" for ax in fig.axes)
    # Panel 1: 40 rows, minus rows 0, 7 (latent), 3 (time), 9 (variance).
    scatter = fig.axes[0].collections[-1]
    assert len(scatter.get_offsets()) == 36
    save(fig, tmp_path, "latent_nan.png")


@pytest.mark.parametrize(
    "panels",
    [
        [],
        [("x", np.zeros((0, 2)), None, None)],
        [("x", np.zeros((5, 3)), None, None)],
        [("x", np.zeros((5, 2)), np.zeros(4), None)],
        [("x", np.zeros((5, 2)), None, np.zeros((5, 1)))],
        [("x", np.full((5, 2), np.nan), None, None)],
        ["not a tuple"],
    ],
)
def test_latent_panels_bad_input(panels):
    with pytest.raises(ValueError):
        F.plot_latent_panels(panels)


# ----------------------------------------------------------------------------- fig. 3


def test_aligned_trajectories(tmp_path, loop):
    truth, _, latent, _ = loop
    rng = np.random.default_rng(2)
    trajs, errs = {}, {}
    for name, z in [("Isomap", latent + rng.normal(0, 0.2, latent.shape)), ("DGLVM", latent)]:
        r = absolute_trajectory_error(z, truth)
        trajs[name], errs[name] = r["aligned"], r["rmse"]
    errs["Isomap"] = None  # ATE unknown: title without it
    fig = F.plot_aligned_trajectories(truth, trajs, errs)
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "Isomap"
    assert titles[1] == f"DGLVM\nATE {errs['DGLVM']:.2f} m"
    assert titles[-1].strip() == "ground truth"
    assert all(ax.get_xlabel() == "x (m)" for ax in fig.axes)
    save(fig, tmp_path, "traj.png")
    fig = F.plot_aligned_trajectories(truth, trajs, errs, corners={"DGLVM": 12.4, "Isomap": None})
    titles = [ax.get_title() for ax in fig.axes]
    assert titles[0] == "Isomap"
    assert titles[1] == f"DGLVM\nATE {errs['DGLVM']:.2f} m, corners 12° off"


def test_aligned_trajectories_nan_rows(tmp_path, loop):
    truth, _, latent, _ = loop
    aligned = absolute_trajectory_error(latent, truth)["aligned"]
    fig = F.plot_aligned_trajectories(with_nan_rows(truth, (5,)), {"m": with_nan_rows(aligned)})
    save(fig, tmp_path, "traj_nan.png")


def test_aligned_trajectories_mark_the_corner_scans(tmp_path, loop):
    truth, _, latent, _ = loop
    aligned = absolute_trajectory_error(latent, truth)["aligned"]
    scans = [3, 10, 20]
    fig = F.plot_aligned_trajectories(with_nan_rows(truth, (10,)), {"m": aligned},
                                      corner_scans=scans)
    marks = [ln for ln in fig.axes[0].lines if ln.get_marker() == "D"]
    assert len(marks) == 2  # truth corners, map corners
    np.testing.assert_allclose(marks[1].get_xydata(), aligned[[3, 20]])  # row 10 is NaN: dropped
    truth_marks = [ln for ln in fig.axes[-1].lines if ln.get_marker() == "D"]
    assert len(truth_marks) == 1 and len(truth_marks[0].get_xydata()) == 2
    save(fig, tmp_path, "traj_corners.png")
    fig = F.plot_aligned_trajectories(truth, {"m": aligned}, corner_scans=[])  # none to mark
    assert all(len(ln.get_xydata()) == 0 for ln in fig.axes[0].lines if ln.get_marker() == "D")


def test_aligned_trajectories_bad_input(loop):
    truth = loop[0]
    with pytest.raises(ValueError):
        F.plot_aligned_trajectories(truth, {})
    with pytest.raises(ValueError):
        F.plot_aligned_trajectories(truth, {"m": truth[:-1]})
    with pytest.raises(ValueError):
        F.plot_aligned_trajectories(truth, {"m": truth}, {"other": 1.0})
    with pytest.raises(ValueError):
        F.plot_aligned_trajectories(truth, {"m": truth}, corners={"other": 10.0})
    with pytest.raises(ValueError):
        F.plot_aligned_trajectories(np.zeros((0, 2)), {"m": np.zeros((0, 2))})
    with pytest.raises(ValueError, match="corner_scans"):
        F.plot_aligned_trajectories(truth, {"m": truth}, corner_scans=[len(truth)])
    with pytest.raises(ValueError, match="corner_scans"):
        F.plot_aligned_trajectories(truth, {"m": truth}, corner_scans=[1.5])


# ----------------------------------------------------------------------------- fig. 4


def test_method_errors(tmp_path):
    summary = {
        "Isomap": {"mean": 4.1, "std": 0.6},
        "GPLVM": {"mean": 3.2, "std": 0.4},
        "DGLVM": {"mean": 2.3, "std": None},
        "broken": {"mean": float("nan"), "std": 1.0},  # dropped
    }
    fig = F.plot_method_errors(summary, reference_lines={"kNN": 1.8, "missing": None})
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["Isomap", "GPLVM", "DGLVM"]
    texts = {t.get_text() for t in ax.texts}
    assert {"4.10", "3.20", "2.30"} <= texts
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["kNN (1.80)"]
    assert ax.get_ylabel() == "mean localization error (m)"
    save(fig, tmp_path, "errors.png")


@pytest.mark.parametrize(
    "summary",
    [{}, {"a": {"std": 1.0}}, {"a": 3.0}, {"a": {"mean": float("nan"), "std": 0.1}}],
)
def test_method_errors_bad_input(summary):
    with pytest.raises(ValueError):
        F.plot_method_errors(summary)


# ----------------------------------------------------------------------------- fit trajectory


def test_trajectory_latent_only(tmp_path, loop):
    _, times, latent, _ = loop
    fig = F.plot_trajectory(latent, times, title="fit")
    assert fig.axes[0].get_title() == "latent trajectory"
    assert not any(ax.get_xlabel() == "x (m)" for ax in fig.axes)
    save(fig, tmp_path, "fit1.png")


def test_trajectory_with_truth_and_nan(tmp_path, loop):
    truth, times, latent, _ = loop
    r = absolute_trajectory_error(latent, truth)
    fig = F.plot_trajectory(with_nan_rows(latent), times, truth, r["aligned"], "fit", ate=r["rmse"])
    assert sum(ax.get_xlabel() == "x (m)" for ax in fig.axes) == 1
    save(fig, tmp_path, "fit2.png")
    # Truth without an alignment: aligned internally.
    save(F.plot_trajectory(latent, None, truth), tmp_path, "fit3.png")


def test_trajectory_bad_input(loop):
    truth, times, latent, _ = loop
    with pytest.raises(ValueError):
        F.plot_trajectory(np.zeros((0, 2)), np.zeros(0))
    with pytest.raises(ValueError):
        F.plot_trajectory(latent, times[:-1])
    with pytest.raises(ValueError):
        F.plot_trajectory(latent, times, None, latent)  # aligned without truth
    with pytest.raises(ValueError):
        F.plot_trajectory(latent, times, truth[:-1])
    with pytest.raises(ValueError):
        F.plot_trajectory(np.full((4, 2), np.nan), np.arange(4.0))


# ----------------------------------------------------------------------------- objective / CDF


@pytest.mark.parametrize(
    "history",
    [[-5.0], [-100.0, -50.0, float("nan"), -20.0], list(-1000 * np.exp(-np.arange(300) / 30))],
)
def test_objective_history(tmp_path, history):
    fig = F.plot_objective_history(history)
    ax = fig.axes[0]
    assert ax.get_title() == "ELBO"
    assert ax.get_xlabel() == "iteration" and ax.get_ylabel() == "ELBO (nats)"
    save(fig, tmp_path, "elbo.png")


@pytest.mark.parametrize("history", [[], [float("nan")], None])
def test_objective_history_bad_input(history):
    with pytest.raises(ValueError):
        F.plot_objective_history(history)


def test_error_cdf(tmp_path):
    rng = np.random.default_rng(3)
    errs = {"DGLVM": rng.gamma(2.0, 0.5, 50), "GPLVM": np.r_[rng.gamma(2.0, 1.0, 50), np.nan]}
    fig = F.plot_error_cdf(errs)
    ax = fig.axes[0]
    assert ax.get_xlabel() == "error (m)" and ax.get_ylabel() == "fraction of scans"
    lines = ax.get_lines()
    assert len(lines) == 2
    y = lines[1].get_ydata()
    assert y[0] == 0.0 and y[-1] == pytest.approx(1.0) and len(y) == 51  # NaN dropped
    save(fig, tmp_path, "cdf.png")


@pytest.mark.parametrize("errors", [{}, {"a": []}, {"a": [np.nan]}])
def test_error_cdf_bad_input(errors):
    with pytest.raises(ValueError):
        F.plot_error_cdf(errors)


# ----------------------------------------------------------------------------- several walks


def walks_of(n: int, k: int) -> np.ndarray:
    """Walk index of ``n`` scans cut into ``k`` consecutive walks."""
    return np.minimum(np.arange(n) * k // n, k - 1)


def solid_lines(ax):
    """The drawn lines (not markers) of an axes, each as an (m, 2) array of its points."""
    return [ln.get_xydata() for ln in ax.get_lines()
            if ln.get_linestyle() == "-" and len(ln.get_xydata()) > 1]


def dashed_lines(ax):
    """The dashed lines of an axes (the walks' ground truth), as (m, 2) arrays."""
    return [ln.get_xydata() for ln in ax.get_lines()
            if ln.get_linestyle() == "--" and len(ln.get_xydata()) > 1]


def assert_one_walk_per_line(lines, points, seg):
    """Every line joins points of one walk only (no line from one walk's end to the next)."""
    for xy in lines:
        rows = [int(np.flatnonzero(np.all(np.isclose(points, p), axis=1))[0]) for p in xy]
        assert len(set(seg[rows])) == 1


def legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def test_trajectory_draws_each_walk_as_its_own_line(tmp_path, loop):
    truth, times, latent, _ = loop
    seg = walks_of(len(truth), 3)
    r = absolute_trajectory_error(latent, truth)
    fig = F.plot_trajectory(latent, times, truth, r["aligned"], title="fit", ate=r["rmse"],
                            segment=seg, segment_names=["lap-a", "lap-b", "lap-c"],
                            axis_labels=("z1 (latent dim 4)", "z2 (latent dim 1)"))
    lat_ax, map_ax = fig.axes[0], fig.axes[1]
    assert len(solid_lines(lat_ax)) == 3  # one line per walk
    assert_one_walk_per_line(solid_lines(lat_ax), latent, seg)
    assert len(solid_lines(map_ax)) == 3  # aligned, per walk
    assert len(dashed_lines(map_ax)) == 3  # truth, per walk
    assert_one_walk_per_line(solid_lines(map_ax) + dashed_lines(map_ax),
                             np.vstack([truth, r["aligned"]]), np.r_[seg, seg])
    texts = legend_texts(fig)
    assert {"start", "end"} <= set(texts)
    assert any(t.startswith("ground truth") for t in texts)
    assert [t.split(":")[0] for t in texts if t[:2] in ("a:", "b:", "c:")] == ["a", "b", "c"]
    assert "ATE" in fig.get_suptitle() and f"{r['rmse']:.2f} m" in fig.get_suptitle()
    assert lat_ax.get_xlabel() == "z1 (latent dim 4)"
    assert lat_ax.get_ylabel() == "z2 (latent dim 1)"
    assert map_ax.get_xlabel() == "x (m)"
    save(fig, tmp_path, "walks3.png")


def test_trajectory_many_walks_use_a_walk_colour_bar(tmp_path):
    rng = np.random.default_rng(5)
    n, k = 26 * 8, 26
    seg = walks_of(n, k)
    truth = np.cumsum(rng.normal(0, 1, (n, 2)), axis=0)
    latent = 0.1 * truth + rng.normal(0, 0.05, truth.shape)
    fig = F.plot_trajectory(latent, np.arange(n, dtype=float), truth, segment=seg,
                            segment_names=[f"walk-{i:02d}" for i in range(k)])
    assert len(solid_lines(fig.axes[0])) == k
    assert_one_walk_per_line(solid_lines(fig.axes[0]), latent, seg)
    assert any(ax.get_ylabel().startswith("walk") for ax in fig.axes)  # the colour bar
    texts = legend_texts(fig)
    assert "start" in texts and "end" in texts
    assert not any(t.startswith("walk-") for t in texts)  # 26 names would not be readable
    save(fig, tmp_path, "walks26.png")


def test_trajectory_draws_walks_placed_alone_and_not_placed_apart(tmp_path, loop):
    """A walk placed by the radio model alone is dotted in its colour, one not placed dotted
    and grey; the legend counts each kind."""
    truth, times, latent, _ = loop
    seg = walks_of(len(truth), 4)
    fig = F.plot_trajectory(latent, times, truth, segment=seg, segment_names=list("abcd"),
                            alone=[1, 2, 3], unplaced=[3])
    dotted = [ln for ln in fig.axes[0].get_lines() if ln.get_linestyle() == ":"]
    assert len(solid_lines(fig.axes[0])) == 1 and len(dotted) == 3
    grey = [ln for ln in dotted if ln.get_color() == "0.6"]
    assert len(grey) == 1 and np.allclose(grey[0].get_xydata(), latent[seg == 3])
    texts = legend_texts(fig)
    assert any(t.startswith("placed by the radio model alone (2 walks") for t in texts)
    assert any(t.startswith("not placed (1 walks") for t in texts)
    # the aligned panel: the same walks' estimates dotted (the unplaced one grey), every truth
    # dashed, the placed walk's estimate solid
    al = fig.axes[1]
    dotted = [ln for ln in al.get_lines() if ln.get_linestyle() == ":"]
    assert len(dotted) == 3 and sum(ln.get_color() == "0.6" for ln in dotted) == 1
    assert len([ln for ln in al.get_lines() if ln.get_linestyle() == "--"]) == 4
    assert len(solid_lines(al)) == 1
    save(fig, tmp_path, "apart.png")


def test_trajectory_one_walk_legend_and_labels(loop):
    truth, times, latent, _ = loop
    fig = F.plot_trajectory(latent, times, truth, ate=1.234)
    assert {"start", "end", "ground truth"} <= set(legend_texts(fig))
    assert fig.get_suptitle().startswith("ATE 1.23 m")
    assert (fig.axes[0].get_xlabel(), fig.axes[0].get_ylabel()) == ("z1", "z2")
    fig = F.plot_trajectory(latent, times)  # no truth: start / end still explained
    assert {"start", "end"} <= set(legend_texts(fig))
    assert fig.get_suptitle() == ""


def test_trajectory_walk_bad_input(loop):
    truth, times, latent, _ = loop
    with pytest.raises(ValueError, match="segment"):
        F.plot_trajectory(latent, times, segment=np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match="segment"):
        F.plot_trajectory(latent, times, segment=np.full(len(latent), 0.5))
    with pytest.raises(ValueError, match="segment_names"):
        F.plot_trajectory(latent, times, segment=walks_of(len(latent), 3), segment_names=["a"])
    with pytest.raises(ValueError, match="axis_labels"):
        F.plot_trajectory(latent, times, axis_labels=("z1",))


def test_signal_map_uses_labels_and_splits_walks(loop):
    truth = loop[0]
    gx, gy, mean, std = signal_grid()
    seg = walks_of(len(truth), 2)
    fig = F.plot_signal_map(gx, gy, mean, std, truth, xlabel="z1 (latent dim 2)",
                            ylabel="z2 (latent dim 1)", segment=seg)
    maps = [ax for ax in fig.axes if ax.get_xlabel() == "z1 (latent dim 2)"]
    assert len(maps) == 2 and all(ax.get_ylabel() == "z2 (latent dim 1)" for ax in maps)
    for ax in maps:
        assert len(solid_lines(ax)) == 2
        assert_one_walk_per_line(solid_lines(ax), truth, seg)
    with pytest.raises(ValueError, match="segment"):
        F.plot_signal_map(gx, gy, mean, segment=seg)  # no path to split


# ----------------------------------------------------------------------------- objective scale


@pytest.mark.parametrize("n", [30, 300])
def test_objective_history_shows_the_converged_part(n):
    it = np.arange(n)
    h = -5000.0 + 4000.0 * (1 - np.exp(-it / (n / 30))) + 5 * np.log1p(it)
    fig = F.plot_objective_history(h)
    ax = fig.axes[0]
    lo, hi = ax.get_ylim()
    tail = h[n // 2:]
    assert lo <= tail.min() and hi >= tail.max()  # at least the last half is in view ...
    assert hi - lo < 0.1 * (h.max() - h.min())  # ... at a scale that shows its changes
    assert lo > h[int(0.1 * n)]  # not set by the steep start
    assert ax.child_axes and ax.child_axes[0].get_title() == "all iterations"  # whole history
    flat = F.plot_objective_history(np.linspace(-10.0, -9.0, 50))  # nothing to hide: no inset
    assert not flat.axes[0].child_axes


def test_objective_history_noise_release_and_names():
    h = list(-1000 * np.exp(-np.arange(100) / 30))
    fig = F.plot_objective_history(h, noise_release=40)
    ax = fig.axes[0]
    release = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(release) == 1 and np.allclose(release[0].get_xdata(), 40)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "noise variance released (iteration 40)"]
    assert ax.get_ylabel() == "ELBO (nats)"
    other = F.plot_objective_history(h, title="objective")
    assert other.axes[0].get_ylabel() == "objective" and other.axes[0].get_legend() is None
    named = F.plot_objective_history(h, title="dglvm: ELBO per iteration")
    assert named.axes[0].get_ylabel() == "ELBO (nats)"
    for bad in (-1, 100, 2.5, True):
        with pytest.raises(ValueError, match="noise_release"):
            F.plot_objective_history(h, noise_release=bad)


# ----------------------------------------------------------------------------- CDF styles


def test_error_cdf_twelve_methods_look_different(tmp_path):
    rng = np.random.default_rng(4)
    errs = {f"method {i}": rng.gamma(2.0, 0.5 + 0.1 * i, 40) for i in range(12)}
    fig = F.plot_error_cdf(errs)
    lines = fig.axes[0].get_lines()
    assert len(lines) == 12
    styles = {(ln.get_color(), ln.get_linestyle()) for ln in lines}
    assert len(styles) == 12
    assert len(legend_texts(fig)) == 12  # beside the axes
    save(fig, tmp_path, "cdf12.png")


# ----------------------------------------------------------------------------- fig. 3 layout


def test_aligned_trajectories_two_rows_and_marker_legend(loop):
    truth, _, latent, _ = loop
    aligned = absolute_trajectory_error(latent, truth)["aligned"]
    trajs = {f"m{i}": aligned + 0.1 * i for i in range(5)}
    fig = F.plot_aligned_trajectories(truth, trajs, corner_scans=[10, 20, 30])
    assert len(fig.axes) == 6
    rows = {round(ax.get_position().y0, 3) for ax in fig.axes}
    cols = {round(ax.get_position().x0, 3) for ax in fig.axes}
    assert len(rows) == 2 and len(cols) == 3
    texts = legend_texts(fig)
    assert "true corners" in texts
    assert any(t.startswith("the same scans on the map") for t in texts)
    assert {"start", "end", "ground truth"} <= set(texts)
    fig = F.plot_aligned_trajectories(truth, {"m": aligned})  # two panels: one row, no diamonds
    assert len({round(ax.get_position().y0, 3) for ax in fig.axes}) == 1
    assert "true corners" not in legend_texts(fig)


# ----------------------------------------------------------------------------- localization


def test_localization(tmp_path, loop):
    truth = loop[0]
    rng = np.random.default_rng(6)
    est = truth + rng.normal(0, 0.5, truth.shape)
    est[[2, 9]] = np.nan  # not placed
    seg = walks_of(len(truth), 2)
    fig = F.plot_localization(est, truth, title="evaluate", segment=seg)
    ax, ax_cdf = fig.axes[:2]
    assert fig.get_suptitle() == "evaluate"
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x (m)", "y (m)")
    assert ax.get_aspect() == 1.0
    assert len(ax.collections[0].get_segments()) == 38  # estimate -> truth, placed scans only
    assert len(ax.collections[1].get_offsets()) == 38
    assert len(solid_lines(ax)) == 2  # the truth path, per walk
    assert_one_walk_per_line(solid_lines(ax), truth, seg)
    assert "38 of 40 placed" in ax.get_title()
    err = np.linalg.norm(est - truth, axis=1)
    texts = [t.get_text() for t in ax_cdf.get_legend().get_texts()]
    assert f"median {np.nanmedian(err):.2f} m" in texts
    assert f"mean {np.nanmean(err):.2f} m" in texts
    assert ax_cdf.get_xlabel() == "error (m)"
    save(fig, tmp_path, "localization.png")
    # given errors (e.g. the NN errors) are used for the CDF
    fig = F.plot_localization(est, truth, errors=np.full(len(truth), 2.0))
    texts = [t.get_text() for t in fig.axes[1].get_legend().get_texts()]
    assert "median 2.00 m" in texts and "mean 2.00 m" in texts


def test_localization_bad_input(loop):
    truth = loop[0]
    with pytest.raises(ValueError):
        F.plot_localization(truth[:-1], truth)
    with pytest.raises(ValueError):
        F.plot_localization(np.full(truth.shape, np.nan), truth)
    with pytest.raises(ValueError):
        F.plot_localization(truth, truth, errors=np.zeros(3))
    with pytest.raises(ValueError):
        F.plot_localization(truth, truth, errors=np.full(len(truth), np.nan))


# ----------------------------------------------------------------------------- many walks

from types import SimpleNamespace  # noqa: E402

from wifislam.workflow.figures._walks import lighter, short_walk_names  # noqa: E402

IPIN = [f"IPIN2023_T3_TrainingTrial{r:02d}_repetition{k:02d}" for r in (2, 3, 5, 22, 23, 25, 26)
        for k in (1, 2, 3, 4)]
ILC = ["5dd3a32544333f00067aa5ab", "5dd3a33227889b0006b76d2d", "5dd3a34c44333f00067aa5c0",
       "5dd3abef27889b0006b76daf", "5dd5205350e04e0006f5645c", "5dd52058d48f840006f149d1"]


def walks_data(k: int, per: int = 10, seed: int = 5):
    """``k`` random walks of ``per`` scans: (segment, truth, latent)."""
    rng = np.random.default_rng(seed)
    n = k * per
    truth = np.cumsum(rng.normal(0, 1, (n, 2)), axis=0)
    latent = 0.1 * truth + rng.normal(0, 0.05, truth.shape)
    return walks_of(n, k), truth, latent


def colorbar_labels(fig) -> list[str]:
    """The tick labels of the walk colour bar (the axes labelled "walk ...")."""
    bars = [ax for ax in fig.axes if ax.get_ylabel().startswith("walk")]
    assert len(bars) == 1
    return [t.get_text() for t in bars[0].get_yticklabels()]


def test_short_walk_names_drop_the_common_parts():
    names, common = short_walk_names(IPIN[4:8])  # one route, four repetitions
    assert names == ["01", "02", "03", "04"]
    assert common == "IPIN2023_T3_TrainingTrial03_repetition\u2026"
    names, common = short_walk_names(IPIN)  # seven routes
    assert names[0] == "02_repetition01" and names[-1] == "26_repetition04"
    assert len(set(names)) == len(IPIN) and common == "IPIN2023_T3_TrainingTrial\u2026"
    names, _ = short_walk_names(ILC)  # ids: cut to a unique tail
    assert len(set(names)) == len(ILC) and all(len(s) <= 16 for s in names)
    assert names[0].endswith("5ab")
    assert short_walk_names(["lap", "lap"])[0] == ["lap (1)", "lap (2)"]
    assert short_walk_names(["one"]) == (["one"], "")


def test_trajectory_few_walks_short_names_errors_and_truth_colours():
    seg, truth, latent = walks_data(4)
    r = absolute_trajectory_error(latent, truth)
    fig = F.plot_trajectory(latent, None, truth, r["aligned"], segment=seg,
                            segment_names=IPIN[4:8])
    texts = legend_texts(fig)
    walk_labels = [t for t in texts if t[:3] in ("01:", "02:", "03:", "04:")]
    assert len(walk_labels) == 4 and not any("IPIN" in t for t in walk_labels)
    for k, label in enumerate(walk_labels):  # each walk's rmse in the aligned panel
        rows = seg == k
        rmse = np.sqrt(np.mean(np.sum((r["aligned"][rows] - truth[rows]) ** 2, axis=1)))
        assert label == f"0{k + 1}: {rmse:.1f} m"
    titles = [leg.get_title().get_text() for leg in fig.legends]
    assert any("TrainingTrial03_repetition" in t and "rmse" in t for t in titles)
    map_ax = fig.axes[1]
    estimates = [ln.get_color() for ln in map_ax.get_lines()
                 if ln.get_linestyle() == "-" and len(ln.get_xydata()) > 1]
    truths = [ln.get_color() for ln in map_ax.get_lines() if ln.get_linestyle() == "--"]
    assert len(truths) == 4  # no black truth: each in its walk's colour, lighter
    assert [tuple(np.round(c, 6)) for c in truths] == \
        [tuple(np.round(lighter(c), 6)) for c in estimates]


def test_trajectory_many_walks_name_every_walk_on_the_colour_bar(tmp_path):
    seg, truth, latent = walks_data(26)
    names = ILC * 4 + ILC[:2]
    names = [f"{s}-{i:02d}" for i, s in enumerate(names)]
    fig = F.plot_trajectory(latent, None, truth, segment=seg, segment_names=names)
    labels = colorbar_labels(fig)
    assert len(labels) == 26 and len(set(labels)) == 26
    assert labels[0].startswith("1 ") and labels[0].endswith(" m")  # number, name, error
    numbers = [t.get_text() for ax in fig.axes[:2] for t in ax.texts
               if t.get_gid() == "walk number"]
    assert sorted(numbers, key=int) == sorted([str(k + 1) for k in range(26)] * 2, key=int)
    colors = {tuple(np.round(ln.get_color(), 4)) for ln in fig.axes[0].get_lines()
              if ln.get_linestyle() == "-"}
    assert len(colors) == 26  # no colour repeated
    save(fig, tmp_path, "walks26-key.png")


def test_trajectory_draws_anchors(tmp_path, loop):
    truth, times, latent, _ = loop
    seg = walks_of(len(truth), 2)
    index = np.array([0, 25])
    fig = F.plot_trajectory(latent, times, truth, segment=seg, anchors=(index, truth[index]))
    for ax in fig.axes[:2]:
        marks = [ln for ln in ax.get_lines() if ln.get_gid() == "anchor"]
        assert len(marks) == 1 and np.allclose(marks[0].get_xydata(), truth[index])
    assert "anchor (2 known positions given to the fit)" in legend_texts(fig)
    fig = F.plot_trajectory(latent, times, anchors=(np.zeros(0, int), np.zeros((0, 2))))
    assert not any(ln.get_gid() == "anchor" for ln in fig.axes[0].get_lines())
    with pytest.raises(ValueError, match="anchor"):
        F.plot_trajectory(latent, times, anchors=(np.array([99]), np.zeros((1, 2))))
    save(fig, tmp_path, "anchors.png")


def test_draw_fit_figures_passes_the_anchors(tmp_path, monkeypatch):
    from wifislam.workflow import outputs

    seen = {}
    monkeypatch.setattr(F, "plot_trajectory", lambda *a, **kw: seen.update(kw) or Figure())
    monkeypatch.setattr(F, "save_figure", lambda fig, path: path)
    odo = SimpleNamespace(n_anchors=2, anchor_index=np.array([0, 3]),
                          anchor_xy=np.array([[1.0, 2.0], [3.0, 4.0]]))
    model = SimpleNamespace(latent_map=lambda metric=False: np.zeros((5, 2)), method="graphslam",
                            odometry_=odo, map_in_metres=True)
    trace = SimpleNamespace(name="t", n_segments=1, positions=None, n_scans=5,
                            segment=np.zeros(5, int), segment_names=["w"], times=np.arange(5.0))
    summary = SimpleNamespace(elbo_history=[], ate_m=None, ate_metric_m=None)
    outputs.draw_fit_figures(tmp_path, model, trace, summary)
    index, xy = seen["anchors"]
    assert list(index) == [0, 3] and xy.shape == (2, 2)


def test_pdr_tracks_many_walks_distinct_colours_and_rigid_errors(tmp_path):
    rng = np.random.default_rng(2)
    tracks = [np.cumsum(rng.normal(0, 1, (15, 2)), axis=0) for _ in IPIN]
    truths = [t + rng.normal(0, 0.3, t.shape) for t in tracks]
    fig = F.plot_pdr_tracks(tracks, truths, IPIN)
    left, right = fig.axes[:2]
    colors = [tuple(np.round(ln.get_color(), 4)) for ln in left.get_lines()
              if len(ln.get_xydata()) > 1]
    assert len(set(colors)) == len(IPIN)  # 28 walks, 28 colours
    labels = colorbar_labels(fig)
    assert labels[0].startswith("1 02_repetition01: ") and labels[0].endswith(" m")
    assert "rigid" in [ax for ax in fig.axes if ax.get_ylabel().startswith("walk")][0].get_ylabel()
    assert not any(ln.get_color() == "black" for ln in right.get_lines())
    assert len([ln for ln in right.get_lines() if ln.get_linestyle() == "--"]) == len(IPIN)
    save(fig, tmp_path, "pdr28.png")
    few = F.plot_pdr_tracks(tracks[:3], truths[:3], IPIN[:3])
    assert {"01", "02", "03"} <= {t.split(":")[0] for t in legend_texts(few)}


def far_field():
    """A 30 x 30 grid, a path along its bottom-left diagonal and an sd growing away from it."""
    gx = np.linspace(0.0, 10.0, 30)
    gy = np.linspace(0.0, 10.0, 30)
    XX, YY = np.meshgrid(gx, gy)
    path = np.c_[np.linspace(0, 5, 40), np.linspace(0, 5, 40)]
    d = np.min(np.hypot(XX[..., None] - path[:, 0], YY[..., None] - path[:, 1]), axis=-1)
    return gx, gy, -60.0 - 3.0 * d, 3.0 + 2.0 * d, path


def test_signal_map_fades_where_the_sd_is_large(tmp_path):
    gx, gy, mean, std, path = far_field()
    fig = F.plot_signal_map(gx, gy, mean, std, path, fade_above=8.0, fade_note="why")
    for ax in [ax for ax in fig.axes if ax.get_xlabel() == "z1"]:
        faded = [c for c in ax.collections if c.get_gid() == "faded"]
        assert len(faded) == 1
        region = faded[0].get_paths()[0]
        assert region.contains_point((9.5, 9.5))  # far from every scan
        assert not region.contains_point((2.0, 2.0))  # on the path
    assert "faded: predictive sd above 8.0 dB\n(why)" in legend_texts(fig)
    save(fig, tmp_path, "faded.png")
    with pytest.raises(ValueError, match="fade_above"):
        F.plot_signal_map(gx, gy, mean, None, path, fade_above=8.0)


def test_signal_map_many_walks_no_markers_and_a_line_each():
    gx, gy, mean, std, _ = far_field()
    seg, truth, _ = walks_data(6)
    fig = F.plot_signal_map(gx, gy, mean, std, truth / 5 + 5, segment=seg)
    ax = fig.axes[0]
    assert len(solid_lines(ax)) == 6
    assert not [ln for ln in ax.get_lines() if ln.get_marker() in ("o", "s")]
    assert "walked path (6 walks, one line each)" in legend_texts(fig)
    fig = F.plot_signal_map(gx, gy, mean, std, truth[seg < 2] / 5 + 5, segment=seg[seg < 2])
    assert len([ln for ln in fig.axes[0].get_lines() if ln.get_marker() == "o"]) == 2


def test_draw_signal_maps_draws_the_walks_and_fades(tmp_path, monkeypatch):
    from wifislam.workflow import outputs

    seen = {}
    monkeypatch.setattr(F, "plot_signal_map", lambda *a, **kw: seen.update(kw) or Figure())
    monkeypatch.setattr(F, "save_figure", lambda fig, path: path)
    lat = np.c_[np.arange(6.0), np.zeros(6)]
    model = SimpleNamespace(
        method="dglvm", ap_ids_=["a", "b"], latent_mean_=lat, map_dims_=(0, 1), latent_dim_=2,
        map_in_metres=True, train_segment_=np.array([0, 0, 0, 1, 1, 1]),
        kernel_variance_=0.5, noise_variance_=0.1,
        preprocessing_=SimpleNamespace(dbm_scale=lambda: 10.0),
        latent_map=lambda metric=False: lat,
        predict_signal=lambda X: (np.zeros((len(X), 2)), np.ones((len(X), 2))))
    outputs.draw_signal_maps(model, ["b"], tmp_path, resolution=5)
    assert list(seen["segment"]) == [0, 0, 0, 1, 1, 1]
    assert seen["fade_above"] == pytest.approx(10.0 * np.sqrt(0.1 + 0.25))
    assert "prior sd" in seen["fade_note"]


def test_localization_counts_agree_with_the_command_line(loop):
    truth = np.array(loop[0])
    rng = np.random.default_rng(6)
    est = truth + rng.normal(0, 0.5, truth.shape)
    truth[:10] = np.nan  # scans without ground truth (a phone log before its first landmark)
    fig = F.plot_localization(est, truth)
    ax = fig.axes[0]
    assert ax.get_title() == "localized scans (40 placed, 30 scored against ground truth)"
    assert len(ax.collections[2].get_offsets()) == 10  # the estimates without truth, hollow
    # placed on the map, but the nearest training scan has no ground truth: no position
    est[30:35] = np.nan
    fig = F.plot_localization(est, truth, placed=np.ones(40, bool),
                              position_source="nearest training scan's ground truth")
    ax = fig.axes[0]
    assert ax.get_title().splitlines() == [
        "localized scans (40 placed, 25 scored against ground truth)",
        "5 without a position (nearest training scan's ground truth unknown)"]
    texts = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "estimate: nearest training scan's ground truth" in texts
    assert fig.axes[1].get_title() == "error CDF of 25 scans with ground truth"


def test_trajectory_draws_the_floor_plan_under_the_map(loop):
    truth, t, z, _ = loop
    square = np.array([[-50.0, -50], [50, -50], [50, 50], [-50, 50], [-50, -50]])
    shop = square / 5.0
    fig = F.plot_trajectory(z, t, truth, plan=[square, shop])
    ax = fig.axes[0]
    drawn = [p for p in ax.patches if p.get_zorder() == 0]
    assert len(drawn) == 2  # both rings, under the walk (zorder 0)
    assert not [p for p in fig.axes[1].patches if p.get_zorder() == 0]  # not on the truth panel
    assert len([p for p in F.plot_trajectory(z, t, truth).axes[0].patches
                if p.get_zorder() == 0]) == 0
