"""Figures of the DGLVM paper: latent panels (fig. 2), aligned trajectories (fig. 3) and method
errors (fig. 4)."""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ._base import (
    FigureInputError, _LABEL_SIZE, _LEGEND_SIZE, _LINE_GREY, _PANEL_H, _PANEL_W, _TICK_SIZE,
    _TITLE_SIZE, _TRUTH_COLOR, _draw_latent, _draw_path, _figure_legend, _finite_rows, _labels,
    _line_handle, _method_color, _new_figure, _points, _start_end_handles, _style, _times,
)


# --------------------------------------------------------------------------- fig. 2


def plot_latent_panels(
    panels: Sequence,
    xlabel: str = "z1",
    ylabel: str = "z2",
    suptitle: str | None = None,
) -> Figure:
    """Latent points under different priors, one panel each (paper fig. 2).

    Parameters
    ----------
    panels : list of (title, latent_2d, times, var_2d)
        ``latent_2d`` (n, 2) latent means; ``times`` (n,) seconds or None (then the scan index is
        used and the colour bar reads "scan index"); ``var_2d`` (n, 2) latent variances or None
        (then no ellipses). Ellipses have semi-axes ``sqrt(var)``. Rows with a non-finite value in
        any of the three arrays are dropped.
    xlabel, ylabel : str
    suptitle : str, optional
    """
    if panels is None or len(panels) == 0:
        raise FigureInputError("plot_latent_panels needs at least one panel")
    prepared = []
    for k, entry in enumerate(panels):
        if not isinstance(entry, (tuple, list)) or len(entry) not in (2, 3, 4):
            raise FigureInputError(
                f"panel {k} must be (title, latent_2d, times, var_2d), got {type(entry).__name__}"
            )
        title, z, t, var = (tuple(entry) + (None, None))[:4]
        z = _points(f"panel {k} latent_2d", z)
        n = z.shape[0]
        t, time_label = _times(f"panel {k} times", t, n)
        if var is not None:
            var = np.asarray(var, dtype=float)
            if var.shape != (n, 2):
                raise FigureInputError(
                    f"panel {k} var_2d must have shape ({n}, 2), got {var.shape}"
                )
        keep = _finite_rows(z, t, var)
        if not np.any(keep):
            raise FigureInputError(f"panel {k} ({title!r}) has no finite rows")
        prepared.append(
            (str(title) if title is not None else "", z[keep], t[keep],
             None if var is None else var[keep], time_label)
        )  # fmt: skip

    fig, axes = _new_figure(len(prepared), width=4.3 * len(prepared))
    for ax, (title, z, t, var, time_label) in zip(axes, prepared):
        _draw_latent(fig, ax, z, t, var, time_label)
        _labels(ax, title, xlabel, ylabel)
    if suptitle:
        fig.suptitle(suptitle, fontsize=_TITLE_SIZE + 1)
    return fig


# --------------------------------------------------------------------------- fig. 3


def plot_aligned_trajectories(
    truth,
    trajectories: Mapping,
    errors: Mapping | None = None,
    xlabel: str = "x (m)",
    ylabel: str = "y (m)",
    corners: Mapping | None = None,
    corner_scans=None,
) -> Figure:
    """Aligned trajectory of each method over the ground truth (paper fig. 3).

    Parameters
    ----------
    truth : (n, 2) array
        Ground-truth positions (metres).
    trajectories : dict name -> (n, 2) array
        Each method's trajectory already aligned to ``truth`` (e.g. by
        :func:`~wifislam.evaluation.metrics.align_trajectory`), in the order to draw.
    errors : dict name -> float or None, optional
        Absolute trajectory error (metres) per method, shown in the panel title.
    xlabel, ylabel : str
    corners : dict name -> float or None, optional
        Mean corner-angle error (degrees, :func:`~wifislam.evaluation.corners.corner_angles`) per
        method, shown in the panel title.
    corner_scans : sequence of int, optional
        Row indices of the ground-truth corners (e.g. ``corner_angles(...)["corners"]``). Each
        panel marks them on the truth (black diamonds) and the same scans on the map (diamonds in
        the method's colour), joined by a thin line: where the map puts the scans at which the
        walk turned. The figure's legend explains the markers.

    Rows non-finite in the truth or in a trajectory are dropped from that panel. The last panel
    shows the ground truth alone, titled "ground truth". Up to 3 panels stand in one row, more in
    two rows (at most 4 panels a row), all at one scale.
    """
    truth = _points("truth", truth)
    if not trajectories:
        raise FigureInputError("plot_aligned_trajectories needs at least one trajectory")
    errors = dict(errors or {})
    corners = dict(corners or {})
    unknown = (set(errors) | set(corners)) - set(trajectories)
    if unknown:
        raise FigureInputError(
            f"errors/corners name methods without a trajectory: {sorted(map(str, unknown))}"
        )
    scans = _corner_rows(corner_scans, len(truth))
    prepared = [_method_panel_data(truth, name, traj, errors.get(name), corners.get(name), scans)
                for name, traj in trajectories.items()]  # fmt: skip
    truth_ok = truth[_finite_rows(truth)]
    if truth_ok.shape[0] == 0:
        raise FigureInputError("truth has no finite rows")

    n = len(prepared) + 1
    fig, axes = _grid_figure(n)
    for i, (ax, entry) in enumerate(zip(axes, prepared)):
        _draw_method_panel(ax, i, entry, xlabel, ylabel)
    ax = axes[-1]
    _draw_path(ax, truth_ok, _TRUTH_COLOR, None, lw=1.3)
    _draw_true_corners(ax, truth[scans[_finite_rows(truth)[scans]]])
    _labels(ax, "ground truth" + ("\n " if any(p[3] is not None for p in prepared) else ""),
            xlabel, ylabel)  # fmt: skip
    _one_scale(axes, np.vstack([truth_ok] + [p[2] for p in prepared]))
    handles = _aligned_trajectory_handles(scans.size > 0)
    wide = fig.get_figwidth() >= 3 * _PANEL_W  # room for one row of entries
    _figure_legend(fig, handles, ncol=min(len(handles), 6 if wide else 3))
    return fig


def _corner_rows(corner_scans, n: int) -> np.ndarray:
    """``corner_scans`` as an int array of row indices in [0, n) (empty for None)."""
    scans = np.zeros(0, dtype=int) if corner_scans is None else np.asarray(corner_scans)
    if scans.ndim != 1 or (scans.size and (not np.issubdtype(scans.dtype, np.integer)
                                           or scans.min() < 0 or scans.max() >= n)):
        raise FigureInputError(f"corner_scans must be row indices in [0, {n}), "
                               f"got {corner_scans!r}")
    return scans.astype(int)  # an empty list arrives as float


def _method_panel_data(truth: np.ndarray, name, traj, ate, corner, scans: np.ndarray) -> tuple:
    """One method's panel of :func:`plot_aligned_trajectories`: (name, truth (m, 2), its
    trajectory (m, 2) over the rows finite in both, ATE (m) or None, corner error (degrees) or
    None, the true corners (c, 2), the same scans of the trajectory (c, 2))."""
    traj = _points(f"trajectory {name!r}", traj)
    if traj.shape != truth.shape:
        raise FigureInputError(
            f"trajectory {name!r} has shape {traj.shape}, truth has {truth.shape}"
        )
    keep = _finite_rows(truth, traj)
    if not np.any(keep):
        raise FigureInputError(f"trajectory {name!r} has no finite rows in common with truth")
    marks = scans[keep[scans]]
    return (str(name), truth[keep], traj[keep], ate, corner, truth[marks], traj[marks])


def _draw_true_corners(ax, t_c: np.ndarray) -> None:
    """The true corners ``t_c`` (c, 2) as black diamonds."""
    ax.plot(t_c[:, 0], t_c[:, 1], "D", color=_TRUTH_COLOR, ms=5, mec="white", mew=0.6, zorder=6)


def _draw_method_panel(ax, i: int, entry: tuple, xlabel: str, ylabel: str) -> None:
    """Method ``i``'s panel (``entry`` from :func:`_method_panel_data`): its trajectory over
    the truth, its corner scans joined to the true corners, its errors in the title."""
    name, t, traj, ate, corner, t_c, m_c = entry
    _draw_path(ax, t, _TRUTH_COLOR, "ground truth", lw=1.0)
    _draw_path(ax, traj, _method_color(i), name, lw=1.3)
    for a, b in zip(t_c, m_c):
        ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.45", lw=0.7, zorder=5)
    _draw_true_corners(ax, t_c)
    ax.plot(m_c[:, 0], m_c[:, 1], "D", color=_method_color(i), ms=5, mec="black", mew=0.6,
            zorder=6)
    notes = []
    if ate is not None and np.isfinite(ate):
        notes.append(f"ATE {float(ate):.2f} m")
    if corner is not None and np.isfinite(corner):
        notes.append(f"corners {float(corner):.0f}° off")
    title = name + ("\n" + ", ".join(notes) if notes else "")
    _labels(ax, title, xlabel, ylabel)


def _one_scale(axes, points: np.ndarray) -> None:
    """The same limits on every panel, around all ``points`` (k, 2) with a 5 % margin, equal
    aspect: the panels compare at one scale."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 1e-9)
    for ax in axes:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")


def _aligned_trajectory_handles(with_corners: bool) -> list:
    """One legend for all panels: what the lines and markers mean (the corner diamonds when
    ``with_corners``)."""
    handles = [_line_handle("ground truth", lw=1.0),
               _line_handle("aligned map (panel colour)", color=_LINE_GREY, lw=1.3)]
    handles += _start_end_handles()
    if with_corners:
        diamond = {"ls": "none", "marker": "D", "ms": 6, "mew": 0.6}
        handles += [
            Line2D([], [], color=_TRUTH_COLOR, mec="white", label="true corners", **diamond),
            Line2D([], [], color=_LINE_GREY, mec="black",
                   label="the same scans on the map (joined to their corner)", **diamond),
        ]
    return handles


def _grid_figure(n_panels: int):
    """A figure of ``n_panels`` square panels: one row up to 3, else two (or more) rows.

    Returns the figure and the ``n_panels`` axes in reading order (spare cells are removed).
    """
    ncols = n_panels if n_panels <= 3 else min(4, math.ceil(n_panels / 2))
    nrows = math.ceil(n_panels / ncols)
    fig = Figure(figsize=(_PANEL_W * ncols, _PANEL_H * nrows + 0.5), layout="constrained")
    FigureCanvasAgg(fig)
    cells = list(fig.subplots(nrows, ncols, squeeze=False).ravel())
    for ax in cells[n_panels:]:
        ax.remove()
    axes = cells[:n_panels]
    for ax in axes:
        _style(ax)
    return fig, axes


# --------------------------------------------------------------------------- fig. 4


def plot_method_errors(
    summary: Mapping,
    ylabel: str = "mean localization error (m)",
    reference_lines: Mapping | None = None,
    title: str | None = None,
) -> Figure:
    """Mean localization error per method with error bars (paper fig. 4).

    Parameters
    ----------
    summary : dict name -> {"mean": float, "std": float}
        Mean and standard deviation over runs; a missing or non-finite ``std`` draws no error bar,
        a non-finite ``mean`` drops the method.
    ylabel : str
    reference_lines : dict label -> float, optional
        Horizontal dashed lines, e.g. ``{"kNN (labelled)": 2.1}``; None values are skipped.
    title : str, optional
    """
    if not summary:
        raise FigureInputError("plot_method_errors needs at least one method")
    names, means, stds = [], [], []
    for name, entry in summary.items():
        if not isinstance(entry, Mapping) or "mean" not in entry:
            raise FigureInputError(f"summary[{name!r}] must be a dict with 'mean' (and 'std')")
        mu = entry["mean"]
        mu = float("nan") if mu is None else float(mu)
        if not math.isfinite(mu):
            continue
        sd = entry.get("std")
        sd = 0.0 if sd is None or not math.isfinite(float(sd)) else abs(float(sd))
        names.append(str(name))
        means.append(mu)
        stds.append(sd)
    if not names:
        raise FigureInputError("plot_method_errors: no method has a finite mean")
    refs = [
        (str(k), float(v))
        for k, v in (reference_lines or {}).items()
        if v is not None and math.isfinite(float(v))
    ]

    fig, (ax,) = _new_figure(1, width=max(4.0, 1.1 * len(names) + 1.5), height=4.0)
    ax.grid(False)
    ax.grid(True, axis="y", color="0.85", linewidth=0.5)
    x = np.arange(len(names))
    colors = [_method_color(i) for i in range(len(names))]
    ax.bar(x, means, width=0.6, color=colors, yerr=stds, capsize=4,
           error_kw={"elinewidth": 1.0, "ecolor": "0.2"}, zorder=2)  # fmt: skip
    top = max(m + s for m, s in zip(means, stds))
    top = max([top] + [v for _, v in refs])
    top = top if top > 0 else 1.0
    for xi, m, s in zip(x, means, stds):
        ax.text(xi, m + s + 0.015 * top, f"{m:.2f}", ha="center", va="bottom",
                fontsize=_LABEL_SIZE)  # fmt: skip
    for j, (label, v) in enumerate(refs):
        ax.axhline(v, ls="--", lw=1.0, color=("0.3", "tab:red", "tab:purple", "tab:brown")[j % 4],
                   label=f"{label} ({v:.2f})", zorder=3)  # fmt: skip
    # long method names: wrapped onto several lines so that neighbouring labels never overlap
    ax.set_xticks(x, [textwrap.fill(n, 14) for n in names], fontsize=_TICK_SIZE)
    ax.set_xlim(-0.6, len(names) - 0.4)
    lo = min(0.0, min(means) - max(stds) * 1.2)
    ax.set_ylim(lo, top * (1.15 + 0.07 * len(refs)))  # head room for the legend above the bars
    if refs:
        ax.legend(fontsize=_LEGEND_SIZE, loc="upper center", ncol=min(len(refs), 3),
                  framealpha=0.9)
    _labels(ax, title, None, ylabel)
    return fig
