"""Figures of the DGLVM paper and of ``wifislam fit``, drawn from plain numpy arrays.

Every function builds a fresh :class:`matplotlib.figure.Figure` with the object API and an Agg
canvas (no pyplot, so no global figure state and no GUI backend), and returns it. Write it with
:func:`save_figure`, which stores the PNG atomically and releases the figure.

=============================  ===========================================================
:func:`plot_signal_map`        paper fig. 1: GP signal-strength map of one access point,
                               optionally its predictive std, with the walked path in black
:func:`plot_latent_panels`     paper fig. 2: latent points, one panel per prior setting,
                               coloured by time, optionally with sqrt-variance ellipses
:func:`plot_aligned_trajectories`  paper fig. 3: each method's aligned trajectory over the
                               ground truth, plus a ground-truth-only panel
:func:`plot_method_errors`     paper fig. 4: mean localization error per method, std bars
:func:`plot_trajectory`        ``wifislam fit``: latent trajectory, and its alignment
:func:`plot_objective_history` the ELBO (or any objective) per iteration
:func:`plot_error_cdf`         empirical CDFs of localization errors
=============================  ===========================================================

Rows with NaN or infinite coordinates are dropped (with their times / variances); inputs left
empty, or of the wrong shape, raise :class:`FigureInputError` (a ``ValueError``).
"""

from __future__ import annotations

import math
import textwrap
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..errors import WifiSlamError
from ..io import atomic_open
from .metrics import align_trajectory, error_cdf

__all__ = [
    "FigureInputError",
    "save_figure",
    "plot_signal_map",
    "plot_latent_panels",
    "plot_aligned_trajectories",
    "plot_method_errors",
    "plot_trajectory",
    "plot_objective_history",
    "plot_error_cdf",
]

# Layout and type sizes shared by all figures.
_PANEL_W = 4.0  # inches per panel
_PANEL_H = 4.0
_TITLE_SIZE = 10
_LABEL_SIZE = 9
_TICK_SIZE = 8
_LEGEND_SIZE = 8
_TRUTH_COLOR = "black"
_LINE_GREY = "0.6"
#: Colours of the methods in the trajectory, bar and CDF figures (matplotlib's tab10).
_METHOD_COLORS = (
    "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple",
    "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray",
)  # fmt: skip
# A white halo keeps black lines readable over dark colour maps.
_HALO = [patheffects.withStroke(linewidth=2.8, foreground="white")]


class FigureInputError(WifiSlamError, ValueError):
    """A plotting function got empty, mis-shaped or entirely non-finite input."""


# --------------------------------------------------------------------------- helpers


def _new_figure(n_panels: int = 1, width: float | None = None, height: float = _PANEL_H):
    """A figure with ``n_panels`` axes in one row, constrained layout, Agg canvas."""
    w = _PANEL_W * n_panels if width is None else width
    fig = Figure(figsize=(w, height), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, n_panels, squeeze=False)[0]
    for ax in axes:
        _style(ax)
    return fig, list(axes)


def _style(ax, grid: bool = True) -> None:
    ax.tick_params(labelsize=_TICK_SIZE)
    if grid:
        ax.grid(True, color="0.85", linewidth=0.5)
        ax.set_axisbelow(True)


def _labels(ax, title=None, xlabel=None, ylabel=None) -> None:
    if title:
        ax.set_title(title, fontsize=_TITLE_SIZE)
    if xlabel:
        ax.set_xlabel(xlabel, fontsize=_LABEL_SIZE)
    if ylabel:
        ax.set_ylabel(ylabel, fontsize=_LABEL_SIZE)


def _colorbar(fig, mappable, ax, label: str):
    cbar = fig.colorbar(mappable, ax=ax, shrink=0.85, pad=0.02)
    cbar.set_label(label, fontsize=_LABEL_SIZE)
    cbar.ax.tick_params(labelsize=_TICK_SIZE)
    return cbar


def _points(name: str, a, allow_none: bool = False) -> np.ndarray | None:
    """An (n, 2) float array (NaN rows kept; the caller drops them together with their partners)."""
    if a is None:
        if allow_none:
            return None
        raise FigureInputError(f"{name} is required")
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise FigureInputError(f"{name} must have shape (n, 2), got {arr.shape}")
    if arr.shape[0] == 0:
        raise FigureInputError(f"{name} is empty")
    return arr


def _vector(name: str, a, n: int) -> np.ndarray:
    arr = np.asarray(a, dtype=float).ravel()
    if arr.shape != (n,):
        raise FigureInputError(f"{name} must have shape ({n},), got {np.asarray(a).shape}")
    return arr


def _finite_rows(*arrays) -> np.ndarray:
    """Boolean mask of the rows finite in every given array (None entries are ignored)."""
    mask = None
    for a in arrays:
        if a is None:
            continue
        ok = np.isfinite(a) if a.ndim == 1 else np.all(np.isfinite(a), axis=1)
        mask = ok if mask is None else mask & ok
    return mask


def _method_color(i: int) -> str:
    return _METHOD_COLORS[i % len(_METHOD_COLORS)]


def _draw_path(ax, xy: np.ndarray, color: str, label: str | None, lw: float = 1.3, halo=False):
    """A trajectory as a line with a start marker (circle) and an end marker (square)."""
    kw = {"path_effects": _HALO} if halo else {}
    ax.plot(xy[:, 0], xy[:, 1], "-", color=color, lw=lw, label=label, zorder=3, **kw)
    ax.plot(xy[0, 0], xy[0, 1], "o", color=color, ms=5, mec="white", mew=0.8, zorder=4)
    ax.plot(xy[-1, 0], xy[-1, 1], "s", color=color, ms=5, mec="white", mew=0.8, zorder=4)


# --------------------------------------------------------------------------- saving


def save_figure(fig: Figure, path, dpi: int = 120) -> Path:
    """Write ``fig`` as a PNG atomically (temporary file beside ``path``, then rename) and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : str or Path
        Destination; parent directories are created.
    dpi : int

    Returns
    -------
    Path
        ``path``.
    """
    if not isinstance(fig, Figure):
        raise FigureInputError(f"save_figure needs a matplotlib Figure, got {type(fig).__name__}")
    if not dpi or dpi <= 0:
        raise FigureInputError(f"dpi must be positive, got {dpi}")
    path = Path(path)
    try:
        if not isinstance(fig.canvas, FigureCanvasAgg):
            FigureCanvasAgg(fig)
        with atomic_open(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=dpi)
    finally:
        _close(fig)
    return path


def _close(fig: Figure) -> None:
    """Release ``fig``: unregister it from pyplot (if pyplot is in use) and drop its artists."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close(fig)
    fig.clear()


# --------------------------------------------------------------------------- fig. 1


def plot_signal_map(
    grid_x,
    grid_y,
    mean,
    std=None,
    path_xy=None,
    title: str | None = None,
    ap_label: str | None = None,
    xlabel: str = "latent 1",
    ylabel: str = "latent 2",
    levels: int = 20,
) -> Figure:
    """Signal-strength map of one access point (paper fig. 1).

    Parameters
    ----------
    grid_x : (gx,) array
        Increasing x coordinates of the grid columns.
    grid_y : (gy,) array
        Increasing y coordinates of the grid rows.
    mean : (gy, gx) array
        Predictive mean RSSI (dBm) at ``(grid_x[j], grid_y[i])``; NaN cells are left blank.
    std : (gy, gx) array, optional
        Predictive standard deviation (dB); drawn in a second panel.
    path_xy : (n, 2) array, optional
        The walked path, drawn on top in black (NaN rows dropped).
    title : str, optional
        Figure title; defaults to "signal strength map" (with ``ap_label`` appended).
    ap_label : str, optional
        Name of the access point (e.g. its BSSID), shown in the title.
    xlabel, ylabel : str
        Axis labels: "latent 1"/"latent 2" for a latent map, "x (m)"/"y (m)" for a physical one.
    levels : int
        Number of filled contour levels.
    """
    gx_ = np.asarray(grid_x, dtype=float).ravel()
    gy_ = np.asarray(grid_y, dtype=float).ravel()
    if gx_.size < 2 or gy_.size < 2:
        raise FigureInputError(
            f"grid_x and grid_y need at least 2 values each, got {gx_.size} and {gy_.size}"
        )
    if not (np.all(np.isfinite(gx_)) and np.all(np.isfinite(gy_))):
        raise FigureInputError("grid_x and grid_y must be finite")
    shape = (gy_.size, gx_.size)
    m = np.asarray(mean, dtype=float)
    if m.shape != shape:
        raise FigureInputError(
            f"mean must have shape (len(grid_y), len(grid_x)) = {shape}, got {m.shape}"
        )
    if not np.any(np.isfinite(m)):
        raise FigureInputError("mean has no finite values")
    s = None
    if std is not None:
        s = np.asarray(std, dtype=float)
        if s.shape != shape:
            raise FigureInputError(f"std must have shape {shape}, got {s.shape}")
        if not np.any(np.isfinite(s)):
            raise FigureInputError("std has no finite values")
    path = _points("path_xy", path_xy, allow_none=True)
    if path is not None:
        path = path[_finite_rows(path)]
        if path.shape[0] == 0:
            raise FigureInputError("path_xy has no finite rows")

    panels = [("predictive mean", m, "viridis", "RSSI (dBm)")]
    if s is not None:
        panels.append(("predictive std", s, "YlOrRd", "std (dB)"))
    fig, axes = _new_figure(len(panels), width=4.6 * len(panels), height=4.0)
    for ax, (name, field, cmap, clabel) in zip(axes, panels):
        masked = np.ma.masked_invalid(field)
        lo, hi = float(masked.min()), float(masked.max())
        if hi - lo < 1e-9:  # a constant field: contourf needs a non-empty range
            lo, hi = lo - 0.5, hi + 0.5
        ticks = MaxNLocator(nbins=levels, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
        cs = ax.contourf(gx_, gy_, masked, levels=ticks, cmap=cmap, extend="neither")
        _colorbar(fig, cs, ax, clabel)
        if path is not None:
            _draw_path(ax, path, _TRUTH_COLOR, "path", lw=1.2, halo=True)
        ax.set_xlim(gx_.min(), gx_.max())
        ax.set_ylim(gy_.min(), gy_.max())
        ax.set_aspect("equal", adjustable="box")
        ax.grid(False)
        _labels(ax, name if len(panels) > 1 else None, xlabel, ylabel)
    head = title or "signal strength map"
    if ap_label:
        head = f"{head}: {ap_label}"
    fig.suptitle(head, fontsize=_TITLE_SIZE + 1)
    return fig


# --------------------------------------------------------------------------- fig. 2


def _draw_latent(fig, ax, z, t, var, time_label: str, norm=None, colorbar: bool = True):
    """Latent points coloured by ``t``, joined in order, optional sqrt-variance ellipses."""
    ax.plot(z[:, 0], z[:, 1], "-", color=_LINE_GREY, lw=0.6, zorder=1)
    if var is not None:
        sd = np.sqrt(np.maximum(var, 0.0))
        ell = EllipseCollection(
            widths=2 * sd[:, 0],
            heights=2 * sd[:, 1],
            angles=np.zeros(len(z)),
            units="xy",
            offsets=z,
            offset_transform=ax.transData,
            facecolors="none",
            edgecolors="tab:blue",
            linewidths=0.4,
            alpha=0.35,
            zorder=1.5,
        )
        ax.add_collection(ell)
        # Make the autoscaled limits include the ellipses, not only their centres.
        ax.update_datalim(np.vstack([z - sd, z + sd]))
    sc = ax.scatter(z[:, 0], z[:, 1], c=t, cmap="viridis", norm=norm, s=9, lw=0, zorder=2)
    if colorbar:
        _colorbar(fig, sc, ax, time_label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    return sc


def plot_latent_panels(
    panels: Sequence,
    xlabel: str = "latent 1",
    ylabel: str = "latent 2",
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
        time_label = "time (s)"
        if t is None:
            t = np.arange(n, dtype=float)
            time_label = "scan index"
        else:
            t = _vector(f"panel {k} times", t, n)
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
        walk turned.

    Rows non-finite in the truth or in a trajectory are dropped from that panel. The last panel
    shows the ground truth alone, titled "ground truth".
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
    scans = np.zeros(0, dtype=int) if corner_scans is None else np.asarray(corner_scans)
    if scans.ndim != 1 or (scans.size and (not np.issubdtype(scans.dtype, np.integer)
                                           or scans.min() < 0 or scans.max() >= len(truth))):
        raise FigureInputError(f"corner_scans must be row indices in [0, {len(truth)}), "
                               f"got {corner_scans!r}")
    scans = scans.astype(int)  # an empty list arrives as float
    prepared = []
    for name, traj in trajectories.items():
        traj = _points(f"trajectory {name!r}", traj)
        if traj.shape != truth.shape:
            raise FigureInputError(
                f"trajectory {name!r} has shape {traj.shape}, truth has {truth.shape}"
            )
        keep = _finite_rows(truth, traj)
        if not np.any(keep):
            raise FigureInputError(f"trajectory {name!r} has no finite rows in common with truth")
        marks = scans[keep[scans]]
        prepared.append((str(name), truth[keep], traj[keep], errors.get(name), corners.get(name),
                         truth[marks], traj[marks]))
    truth_ok = truth[_finite_rows(truth)]
    if truth_ok.shape[0] == 0:
        raise FigureInputError("truth has no finite rows")

    n = len(prepared) + 1
    fig, axes = _new_figure(n)
    for i, (ax, (name, t, traj, ate, corner, t_c, m_c)) in enumerate(zip(axes, prepared)):
        _draw_path(ax, t, _TRUTH_COLOR, "ground truth", lw=1.0)
        _draw_path(ax, traj, _method_color(i), name, lw=1.3)
        for a, b in zip(t_c, m_c):
            ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.45", lw=0.7, zorder=5)
        ax.plot(t_c[:, 0], t_c[:, 1], "D", color=_TRUTH_COLOR, ms=5, mec="white", mew=0.6, zorder=6)
        ax.plot(m_c[:, 0], m_c[:, 1], "D", color=_method_color(i), ms=5, mec="black", mew=0.6,
                zorder=6)
        notes = []
        if ate is not None and np.isfinite(ate):
            notes.append(f"ATE {float(ate):.2f} m")
        if corner is not None and np.isfinite(corner):
            notes.append(f"corners {float(corner):.0f}° off")
        title = name + ("\n" + ", ".join(notes) if notes else "")
        _labels(ax, title, xlabel, ylabel)
        ax.legend(fontsize=_LEGEND_SIZE, loc="best", framealpha=0.8)
    ax = axes[-1]
    _draw_path(ax, truth_ok, _TRUTH_COLOR, None, lw=1.3)
    t_c = truth[scans[_finite_rows(truth)[scans]]]
    ax.plot(t_c[:, 0], t_c[:, 1], "D", color=_TRUTH_COLOR, ms=5, mec="white", mew=0.6, zorder=6)
    _labels(ax, "ground truth" + ("\n " if any(p[3] is not None for p in prepared) else ""),
            xlabel, ylabel)  # fmt: skip
    # Same limits everywhere, so the panels compare at one scale.
    allpts = np.vstack([truth_ok] + [p[2] for p in prepared])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    pad = 0.05 * max(float(np.max(hi - lo)), 1e-9)
    for ax in axes:
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
    return fig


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


# --------------------------------------------------------------------------- wifislam fit


def plot_trajectory(
    latent_2d,
    times=None,
    truth=None,
    aligned=None,
    title: str | None = None,
    ate: float | None = None,
) -> Figure:
    """Latent trajectory of a fit, and its alignment to the ground truth when that is known.

    Parameters
    ----------
    latent_2d : (n, 2) array
        Latent means of the map dimensions.
    times : (n,) array, optional
        Scan times (seconds); None colours by scan index.
    truth : (n, 2) array, optional
        Ground-truth positions (metres). With it a second panel shows the aligned trajectory over
        the ground truth; ``aligned`` defaults to the similarity alignment of ``latent_2d``
        (:func:`~wifislam.evaluation.metrics.align_trajectory`, reflections allowed).
    aligned : (n, 2) array, optional
        The aligned trajectory; needs ``truth``.
    title : str, optional
        Figure title.
    ate : float, optional
        Absolute trajectory error (metres) for the second panel's title.
    """
    z = _points("latent_2d", latent_2d)
    n = z.shape[0]
    time_label = "time (s)"
    if times is None:
        t = np.arange(n, dtype=float)
        time_label = "scan index"
    else:
        t = _vector("times", times, n)
    truth = _points("truth", truth, allow_none=True)
    aligned = _points("aligned", aligned, allow_none=True)
    if aligned is not None and truth is None:
        raise FigureInputError("aligned needs truth")
    if truth is not None and truth.shape != z.shape:
        raise FigureInputError(f"truth has shape {truth.shape}, latent_2d has {z.shape}")
    if aligned is not None and aligned.shape != z.shape:
        raise FigureInputError(f"aligned has shape {aligned.shape}, latent_2d has {z.shape}")
    keep = _finite_rows(z, t)
    if not np.any(keep):
        raise FigureInputError("latent_2d has no finite rows")

    fig, axes = _new_figure(1 if truth is None else 2, width=4.4 if truth is None else 8.4)
    _draw_latent(fig, axes[0], z[keep], t[keep], None, time_label)
    _labels(axes[0], "latent trajectory", "latent 1", "latent 2")
    if truth is not None:
        both = _finite_rows(z, truth, aligned)
        if not np.any(both):
            raise FigureInputError("latent_2d and truth have no finite rows in common")
        if aligned is None:
            al, _, _ = align_trajectory(z[both], truth[both])
        else:
            al = aligned[both]
        tr = truth[both]
        ax = axes[1]
        _draw_path(ax, tr, _TRUTH_COLOR, "ground truth", lw=1.0)
        _draw_path(ax, al, "tab:blue", "aligned", lw=1.3)
        head = "aligned to ground truth"
        if ate is not None and np.isfinite(ate):
            head += f"\nATE {float(ate):.2f} m"
        _labels(ax, head, "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=_LEGEND_SIZE, loc="best", framealpha=0.8)
    if title:
        fig.suptitle(title, fontsize=_TITLE_SIZE + 1)
    return fig


# --------------------------------------------------------------------------- objective


def plot_objective_history(history, title: str = "ELBO", ylabel: str | None = None) -> Figure:
    """The objective (e.g. the evidence lower bound) per iteration.

    Parameters
    ----------
    history : sequence of float
        One value per iteration (iteration ``i`` is ``history[i]``); non-finite values leave a gap.
    title : str
    ylabel : str, optional
        Defaults to "bound" when ``title`` is "ELBO", else "objective".
    """
    h = np.asarray(list(history) if history is not None else [], dtype=float).ravel()
    if h.size == 0:
        raise FigureInputError("plot_objective_history needs at least one value")
    finite = np.isfinite(h)
    if not np.any(finite):
        raise FigureInputError("history has no finite values")
    it = np.arange(h.size)
    fig, (ax,) = _new_figure(1, width=5.0, height=3.6)
    ax.plot(it, h, "-", color="tab:blue", lw=1.2, marker="o" if h.size <= 40 else None, ms=3)
    last = int(np.flatnonzero(finite)[-1])
    ax.plot(it[last], h[last], "o", color="tab:red", ms=5, zorder=3)
    ax.annotate(f"{h[last]:.4g}", (it[last], h[last]), textcoords="offset points",
                xytext=(-4, -12), ha="right", fontsize=_TICK_SIZE, color="tab:red")  # fmt: skip
    if h.size == 1:
        ax.set_xlim(-1, 1)
    else:
        pad = 0.03 * (h.size - 1)
        ax.set_xlim(-pad, h.size - 1 + pad)
    ax.xaxis.get_major_locator().set_params(integer=True)
    _labels(ax, title, "iteration", ylabel or ("bound" if title == "ELBO" else "objective"))
    return fig


# --------------------------------------------------------------------------- CDF


def plot_error_cdf(errors: Mapping, title: str | None = None, xlabel: str = "error (m)") -> Figure:
    """Empirical CDFs of localization errors, one curve per method.

    Parameters
    ----------
    errors : dict name -> (k,) array
        Errors in metres; non-finite entries are dropped. The legend gives each median.
    title : str, optional
    xlabel : str
    """
    if not errors:
        raise FigureInputError("plot_error_cdf needs at least one method")
    curves = []
    for name, e in errors.items():
        e = np.asarray(e, dtype=float).ravel()
        e = e[np.isfinite(e)]
        if e.size == 0:
            raise FigureInputError(f"errors[{name!r}] has no finite values")
        xs, fs = error_cdf(e)
        curves.append((str(name), xs, fs))
    fig, (ax,) = _new_figure(1, width=5.0, height=3.8)
    for i, (name, xs, fs) in enumerate(curves):
        x0 = min(0.0, float(xs[0]))
        ax.step(np.r_[x0, xs], np.r_[0.0, fs], where="post", color=_method_color(i), lw=1.4,
                label=f"{name} (median {np.median(xs):.2f} m)")  # fmt: skip
    ax.set_ylim(0, 1.02)
    ax.set_xlim(left=min(0.0, min(float(c[1][0]) for c in curves)))
    ax.legend(fontsize=_LEGEND_SIZE, loc="lower right", framealpha=0.85)
    _labels(ax, title, xlabel, "fraction of scans")
    return fig
