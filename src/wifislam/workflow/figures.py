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
:func:`plot_localization`      ``wifislam evaluate``: localized scans against ground truth,
                               and their error CDF
=============================  ===========================================================

The two dimensions of a 2-D latent map are called z1 and z2 everywhere (axis labels default to
them). A trace of several walks (*segments*: ``segment`` gives the walk index of each scan) is
drawn as one line per walk, never with a line from one walk's end to the next walk's start.

Rows with NaN or infinite coordinates are dropped (with their times / variances); inputs left
empty, or of the wrong shape, raise :class:`FigureInputError` (a ``ValueError``).
"""

from __future__ import annotations

import math
import textwrap
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection, LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ..errors import WifiSlamError
from ..io import atomic_open
from ..evaluation.metrics import align_trajectory, error_cdf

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
    "plot_localization",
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


#: Line styles combined with the colours, so that up to 20 curves differ in (colour, style).
_LINE_STYLES = ("-", "--", ":", "-.")


def _method_style(i: int) -> tuple[str, str]:
    """(colour, line style) of the ``i``-th curve: both change from one curve to the next.

    Colour ``i mod 10`` and style ``i mod 4`` give 20 distinct pairs (lcm(10, 4)), and two
    neighbouring curves never share either.
    """
    return _method_color(i), _LINE_STYLES[i % len(_LINE_STYLES)]


def _segment_ids(segment, n: int) -> np.ndarray:
    """The walk index of each of ``n`` rows as an int array (all 0 when ``segment`` is None)."""
    if segment is None:
        return np.zeros(n, dtype=int)
    s = np.asarray(segment).ravel()
    if s.shape != (n,):
        raise FigureInputError(f"segment must have shape ({n},), got {np.asarray(segment).shape}")
    if not np.issubdtype(s.dtype, np.integer):
        f = np.asarray(s, dtype=float)
        if not (np.all(np.isfinite(f)) and np.all(f == np.round(f))):
            raise FigureInputError("segment must hold whole walk indices")
        s = f
    return s.astype(int)


def _walk_rows(seg: np.ndarray) -> list[np.ndarray]:
    """Row indices of each walk of ``seg`` (walks in order of first appearance)."""
    if seg.size == 0:
        return []
    _, first = np.unique(seg, return_index=True)
    return [np.flatnonzero(seg == seg[i]) for i in np.sort(first)]


def _draw_path(ax, xy: np.ndarray, color: str, label: str | None, lw: float = 1.3, halo=False,
               walks: Sequence[np.ndarray] | None = None, ms: float = 5):
    """A trajectory as a line with a start marker (circle) and an end marker (square).

    ``walks`` (row indices of each walk, see :func:`_walk_rows`) draws one line per walk, each
    with its own start and end markers; only the first line carries ``label``.
    """
    kw = {"path_effects": _HALO} if halo else {}
    for k, rows in enumerate([np.arange(len(xy))] if walks is None else walks):
        p = xy[rows]
        if len(p) == 0:
            continue
        ax.plot(p[:, 0], p[:, 1], "-", color=color, lw=lw, label=label if k == 0 else None,
                zorder=3, **kw)  # fmt: skip
        _draw_ends(ax, p, color, ms)


def _draw_ends(ax, xy: np.ndarray, color, ms: float = 5) -> None:
    """The start marker (circle) and the end marker (square) of one walk ``xy``."""
    ax.plot(xy[0, 0], xy[0, 1], "o", color=color, ms=ms, mec="white", mew=0.8, zorder=4)
    ax.plot(xy[-1, 0], xy[-1, 1], "s", color=color, ms=ms, mec="white", mew=0.8, zorder=4)


def _start_end_handles() -> list[Line2D]:
    """Legend entries that explain the start (circle) and end (square) markers."""
    kw = {"ls": "none", "color": "0.35", "ms": 6, "mec": "white", "mew": 0.8}
    return [Line2D([], [], marker="o", label="start", **kw),
            Line2D([], [], marker="s", label="end", **kw)]  # fmt: skip


def _line_handle(label: str, color: str = _TRUTH_COLOR, lw: float = 1.2, ls: str = "-"):
    return Line2D([], [], color=color, lw=lw, ls=ls, label=label)


def _figure_legend(fig, handles, ncol: int | None = None) -> None:
    """One legend for the whole figure, below the panels."""
    fig.legend(handles=handles, loc="outside lower center", fontsize=_LEGEND_SIZE,
               ncol=ncol or min(len(handles), 6), frameon=False)  # fmt: skip


def _shorten(text: str, width: int = 22) -> str:
    text = str(text)
    return text if len(text) <= width else text[: width - 1] + "\u2026"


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
    xlabel: str = "z1",
    ylabel: str = "z2",
    levels: int = 20,
    segment=None,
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
        Axis labels, used as given: "z1"/"z2" (e.g. "z1 (latent dim 4)") for a latent map,
        "x (m)"/"y (m)" for a physical one.
    levels : int
        Number of filled contour levels.
    segment : (n,) int array, optional
        Walk index of each row of ``path_xy``: each walk is drawn as its own line (no line joins
        one walk's end to the next walk's start). None: one walk.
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
    walks = None
    if path is not None:
        seg = _segment_ids(segment, path.shape[0])
        keep = _finite_rows(path)
        path, seg = path[keep], seg[keep]
        if path.shape[0] == 0:
            raise FigureInputError("path_xy has no finite rows")
        walks = _walk_rows(seg)
    elif segment is not None:
        raise FigureInputError("segment needs path_xy")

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
            _draw_path(ax, path, _TRUTH_COLOR, "path", lw=1.2, halo=True, walks=walks)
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
    fig, axes = _grid_figure(n)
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
    # One legend for all panels: what the lines and markers mean.
    handles = [_line_handle("ground truth", lw=1.0),
               _line_handle("aligned map (panel colour)", color=_LINE_GREY, lw=1.3)]
    handles += _start_end_handles()
    if scans.size:
        diamond = {"ls": "none", "marker": "D", "ms": 6, "mew": 0.6}
        handles += [
            Line2D([], [], color=_TRUTH_COLOR, mec="white", label="true corners", **diamond),
            Line2D([], [], color=_LINE_GREY, mec="black",
                   label="the same scans on the map (joined to their corner)", **diamond),
        ]
    wide = fig.get_figwidth() >= 3 * _PANEL_W  # room for one row of entries
    _figure_legend(fig, handles, ncol=min(len(handles), 6 if wide else 3))
    return fig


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


# --------------------------------------------------------------------------- wifislam fit


def plot_trajectory(
    latent_2d,
    times=None,
    truth=None,
    aligned=None,
    title: str | None = None,
    ate: float | None = None,
    *,
    segment=None,
    segment_names: Sequence[str] | None = None,
    axis_labels: tuple[str, str] = ("z1", "z2"),
) -> Figure:
    """Latent trajectory of a fit, and its alignment to the ground truth when that is known.

    Parameters
    ----------
    latent_2d : (n, 2) array
        Latent means of the map dimensions (z1, z2).
    times : (n,) array, optional
        Scan times (seconds); None colours by scan index. Used for the colours of a single walk.
    truth : (n, 2) array, optional
        Ground-truth positions (metres). With it a second panel shows the aligned trajectory over
        the ground truth; ``aligned`` defaults to the similarity alignment of ``latent_2d``
        (:func:`~wifislam.evaluation.metrics.align_trajectory`, reflections allowed).
    aligned : (n, 2) array, optional
        The aligned trajectory; needs ``truth``.
    title : str, optional
        Figure title.
    ate : float, optional
        Absolute trajectory error (metres), shown in the figure title as "ATE 2.97 m".
    segment : (n,) int array, optional
        Walk index of each scan (a trace of several walks, e.g. ``ScanTrace.segment``). Each walk
        is drawn as its own line, in its own colour, with its own start and end markers; no line
        joins one walk's end to the next walk's start. Up to 10 walks are named in the legend
        (``segment_names``); more are coloured by walk number, read off a colour bar "walk".
        None: one walk, coloured by time.
    segment_names : list of str, optional
        Name of each walk, indexed by the values of ``segment`` (``ScanTrace.segment_names``).
    axis_labels : (str, str)
        Labels of the latent panel's axes, e.g. ``("z1 (latent dim 4)", "z2 (latent dim 1)")``.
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
    seg = _segment_ids(segment, n)
    if len(axis_labels) != 2:
        raise FigureInputError(f"axis_labels must be two labels, got {axis_labels!r}")
    keep = _finite_rows(z, t)
    if not np.any(keep):
        raise FigureInputError("latent_2d has no finite rows")
    walk_ids = [int(seg[r[0]]) for r in _walk_rows(seg[keep])]
    names = _walk_names(walk_ids, segment_names)
    colors = _walk_colors(len(walk_ids))

    fig, axes = _new_figure(1 if truth is None else 2, width=4.6 if truth is None else 8.8,
                            height=4.6)  # fmt: skip
    ax = axes[0]
    handles, walk_handles = [], []  # legend: lines, start / end markers, then the walks
    if len(walk_ids) == 1:
        _draw_latent(fig, ax, z[keep], t[keep], None, time_label)
        _draw_ends(ax, z[keep], "0.25", ms=6)
    else:
        walks = [np.flatnonzero(seg[keep] == w) for w in walk_ids]
        zk = z[keep]
        for rows, color in zip(walks, colors):
            ax.scatter(zk[rows, 0], zk[rows, 1], color=color, s=7, lw=0, zorder=2)
            _draw_path(ax, zk[rows], color, None, lw=0.9)
        ax.set_aspect("equal", adjustable="datalim")
        if len(walk_ids) <= _MAX_NAMED_WALKS:
            walk_handles = [_line_handle(name, color=c) for name, c in zip(names, colors)]
        else:
            _walk_colorbar(fig, ax, len(walk_ids))
    _labels(ax, "latent trajectory", *axis_labels)
    if truth is not None:
        both = _finite_rows(z, truth, aligned)
        if not np.any(both):
            raise FigureInputError("latent_2d and truth have no finite rows in common")
        if aligned is None:
            al, _, _ = align_trajectory(z[both], truth[both])
        else:
            al = aligned[both]
        tr = truth[both]
        walks = [np.flatnonzero(seg[both] == w) for w in walk_ids]
        ax = axes[1]
        _draw_path(ax, tr, _TRUTH_COLOR, None, lw=1.0, walks=walks, ms=4)
        if len(walk_ids) == 1:
            _draw_path(ax, al, "tab:blue", None, lw=1.3, walks=walks)
            handles.append(_line_handle("aligned latent trajectory", color="tab:blue", lw=1.3))
        else:
            for rows, color in zip(walks, colors):
                _draw_path(ax, al[rows], color, None, lw=1.3)
            handles.append(_line_handle("aligned latent trajectory (colour = walk)",
                                        color=_LINE_GREY, lw=1.3))  # fmt: skip
        handles.insert(0, _line_handle("ground truth", lw=1.0))
        _labels(ax, "aligned to ground truth", "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
    handles += _start_end_handles() + walk_handles
    _figure_legend(fig, handles, ncol=4 if walk_handles else None)
    head = title or ""
    if ate is not None and np.isfinite(ate):
        head += ("\n" if head else "") + f"ATE {float(ate):.2f} m (after similarity alignment)"
    if head:
        fig.suptitle(head, fontsize=_TITLE_SIZE + 1)
    return fig


#: Walks named in a legend; more are told apart by a colour bar "walk".
_MAX_NAMED_WALKS = 10


def _walk_names(walk_ids: Sequence[int], segment_names) -> list[str]:
    """Legend names of the walks: ``segment_names[id]`` (shortened), else "walk k"."""
    if segment_names is None:
        return [f"walk {w + 1}" for w in walk_ids]
    names = list(segment_names)
    if walk_ids and max(walk_ids) >= len(names):
        raise FigureInputError(
            f"segment_names has {len(names)} names, segment refers to walk {max(walk_ids)}"
        )
    return [_shorten(names[w]) for w in walk_ids]


def _walk_colors(n_walks: int) -> list:
    """One colour per walk: tab10 for a few walks, a continuous colour map for many."""
    if n_walks <= _MAX_NAMED_WALKS:
        return [_method_color(k) for k in range(n_walks)]
    cmap = matplotlib.colormaps[_WALK_CMAP]
    return [cmap(k / (n_walks - 1)) for k in range(n_walks)]


#: Colour map of many walks (walk k of n at k / (n - 1)); read off the colour bar "walk".
_WALK_CMAP = "turbo"


def _walk_colorbar(fig, ax, n_walks: int) -> None:
    """A colour bar with one band per walk, labelled "walk" (1 .. n_walks)."""
    cmap = matplotlib.colormaps[_WALK_CMAP].resampled(n_walks)
    norm = BoundaryNorm(np.arange(0.5, n_walks + 1.5), n_walks)
    cbar = _colorbar(fig, ScalarMappable(norm=norm, cmap=cmap), ax, "walk")
    cbar.ax.yaxis.set_major_locator(MaxNLocator(nbins=8, integer=True))


# --------------------------------------------------------------------------- objective


def plot_objective_history(
    history,
    title: str = "ELBO",
    ylabel: str | None = None,
    *,
    noise_release: int | None = None,
    xlabel: str = "iteration",
) -> Figure:
    """The objective (e.g. the evidence lower bound) per iteration (or per epoch: ``xlabel``).

    The y-range is set by the converged part of the history (from where the objective stays
    within 5 % of its range of the final value; at least the last half, at most the last 90 % of
    the iterations), so that its last changes are visible; when the first iterations lie far
    outside it, an inset shows the whole history (the main panel's y-range shaded).

    Parameters
    ----------
    history : sequence of float
        One value per iteration (iteration ``i`` is ``history[i]``); non-finite values leave a gap.
    title : str
    ylabel : str, optional
        Defaults to "ELBO (nats)" when ``title`` names the ELBO, else "objective".
    noise_release : int, optional
        Iteration at which the fit released the noise variance (it was held fixed before): a
        vertical dashed line, named in the legend.
    """
    h = np.asarray(list(history) if history is not None else [], dtype=float).ravel()
    if h.size == 0:
        raise FigureInputError("plot_objective_history needs at least one value")
    finite = np.isfinite(h)
    if not np.any(finite):
        raise FigureInputError("history has no finite values")
    if noise_release is not None:
        if isinstance(noise_release, bool) or not isinstance(noise_release, (int, np.integer)):
            raise FigureInputError(
                f"noise_release must be an iteration index, got {noise_release!r}"
            )
        if not 0 <= int(noise_release) < h.size:
            raise FigureInputError(
                f"noise_release {noise_release} is outside the history (0 .. {h.size - 1})"
            )
    it = np.arange(h.size)
    fig, (ax,) = _new_figure(1, width=5.4, height=3.8)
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
    window = _converged_window(h)
    if window is not None:
        ax.set_ylim(*window)
        _full_history_inset(ax, it, h, window, rising=h[last] >= 0.5 * (window[0] + window[1]))
    if noise_release is not None:
        k = int(noise_release)
        ax.axvline(k, color="0.3", ls="--", lw=1.0, zorder=1,
                   label=f"noise variance released (iteration {k})")  # fmt: skip
        ax.legend(fontsize=_LEGEND_SIZE, loc="upper left" if k > 0.5 * h.size else "upper right",
                  framealpha=0.9)  # fmt: skip
    default = "ELBO (nats)" if "ELBO" in (title or "") else "objective"
    _labels(ax, title, xlabel, ylabel or default)
    return fig


#: The converged part of a history: from where the objective stays within this fraction of its
#: whole range of the final value.
_CONVERGED_BAND = 0.05


def _converged_window(h: np.ndarray) -> tuple[float, float] | None:
    """y-limits that show the converged part of ``h``; None when one scale shows it all anyway.

    The window covers the iterations from the first one after which the objective stays within
    5 % (of its whole range) of the final value, but at least the last half and at most the
    last 90 % of the iterations.
    """
    ok = np.isfinite(h)
    full = h[ok]
    final = float(full[-1])
    band = _CONVERGED_BAND * float(full.max() - full.min())
    outside = np.flatnonzero(ok & (np.abs(h - final) > band))
    settled = int(outside[-1]) + 1 if outside.size else 0
    start = min(max(settled, int(0.1 * h.size)), h.size // 2)
    tail = h[start:]
    tail = tail[np.isfinite(tail)]
    if tail.size < 2:
        return None
    lo, hi = float(tail.min()), float(tail.max())
    if hi - lo >= 0.3 * float(full.max() - full.min()):
        return None  # the converged part spans much of the range: one scale shows everything
    span = hi - lo if hi > lo else max(abs(hi), 1.0) * 1e-3
    return lo - 0.08 * span, hi + 0.12 * span


def _full_history_inset(ax, it, h, window, rising: bool) -> None:
    """A small inset with the whole history, the main panel's y-range shaded."""
    # an increasing curve leaves the lower right corner free, a decreasing one the upper right
    box = [0.52, 0.1, 0.44, 0.36] if rising else [0.52, 0.55, 0.44, 0.36]
    inset = ax.inset_axes(box)
    inset.plot(it, h, "-", color="tab:blue", lw=0.9)
    inset.axhspan(*window, color="tab:orange", alpha=0.2, lw=0)
    inset.set_title("all iterations", fontsize=_TICK_SIZE - 1, pad=2)
    inset.tick_params(labelsize=_TICK_SIZE - 2)
    inset.xaxis.get_major_locator().set_params(integer=True, nbins=4)
    inset.yaxis.set_major_locator(MaxNLocator(nbins=3))
    inset.set_facecolor("white")


# --------------------------------------------------------------------------- CDF


def plot_error_cdf(errors: Mapping, title: str | None = None, xlabel: str = "error (m)") -> Figure:
    """Empirical CDFs of localization errors, one curve per method.

    Parameters
    ----------
    errors : dict name -> (k,) array
        Errors in metres; non-finite entries are dropped. The legend gives each median. Each
        curve has its own (colour, line style) pair (distinct for up to 20 methods).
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
    many = len(curves) > 5  # then the legend goes beside the axes
    fig, (ax,) = _new_figure(1, width=8.6 if many else 5.4, height=4.2 if many else 3.8)
    for i, (name, xs, fs) in enumerate(curves):
        color, ls = _method_style(i)
        x0 = min(0.0, float(xs[0]))
        ax.step(np.r_[x0, xs], np.r_[0.0, fs], where="post", color=color, ls=ls, lw=1.6,
                label=f"{name} (median {np.median(xs):.2f} m)")  # fmt: skip
    ax.set_ylim(0, 1.02)
    ax.set_xlim(left=min(0.0, min(float(c[1][0]) for c in curves)))
    if many:
        fig.legend(*ax.get_legend_handles_labels(), loc="outside right upper",
                   fontsize=_LEGEND_SIZE, frameon=False)  # fmt: skip
    else:
        ax.legend(fontsize=_LEGEND_SIZE, loc="lower right", framealpha=0.85)
    _labels(ax, title, xlabel, "fraction of scans")
    return fig


# --------------------------------------------------------------------------- wifislam evaluate


def plot_localization(estimate, truth, errors=None, title: str | None = None,
                      segment=None) -> Figure:
    """Localized scans against their ground truth (left) and the CDF of their errors (right).

    Parameters
    ----------
    estimate : (n, 2) array
        Estimated position of each scan (metres); NaN rows are scans that could not be placed
        and are skipped.
    truth : (n, 2) array
        Ground-truth position of each scan (metres), drawn as the walked path (one line per
        walk) with a thin grey line from each estimate to its truth.
    errors : (n,) array, optional
        Localization error of each scan (metres); defaults to the distance between estimate and
        truth. Non-finite entries (and unplaced scans) are left out of the CDF.
    title : str, optional
        Figure title.
    segment : (n,) int array, optional
        Walk index of each scan: the truth path is drawn per walk (no line between walks).
    """
    est = _points("estimate", estimate)
    tr = _points("truth", truth)
    if est.shape != tr.shape:
        raise FigureInputError(f"estimate has shape {est.shape}, truth has {tr.shape}")
    n = est.shape[0]
    seg = _segment_ids(segment, n)
    placed = _finite_rows(est, tr)
    if not np.any(placed):
        raise FigureInputError("no scan has both a finite estimate and a finite truth")
    if errors is None:
        err = np.linalg.norm(est - tr, axis=1)
    else:
        err = _vector("errors", errors, n)
    err = err[placed & np.isfinite(err)]
    if err.size == 0:
        raise FigureInputError("errors has no finite value at a placed scan")

    fig, (ax, ax_cdf) = _new_figure(2, width=10.0, height=4.6)
    ok_truth = _finite_rows(tr)
    _draw_path(ax, tr[ok_truth], _TRUTH_COLOR, None, lw=1.0,
               walks=_walk_rows(seg[ok_truth]), ms=4)  # fmt: skip
    links = np.stack([est[placed], tr[placed]], axis=1)  # (k, 2 ends, 2 coordinates)
    ax.add_collection(LineCollection(links, colors=_LINE_GREY, linewidths=0.6, zorder=2))
    ax.scatter(est[placed, 0], est[placed, 1], s=10, color="tab:blue", lw=0, zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    k = int(placed.sum())
    head = "localized scans" + (f" ({k} of {n} placed)" if k < n else f" ({n})")
    _labels(ax, head, "x (m)", "y (m)")
    handles = [
        _line_handle("ground truth path", lw=1.0),
        Line2D([], [], ls="none", marker="o", ms=4, color="tab:blue", label="estimate"),
        _line_handle("estimate to its truth", color=_LINE_GREY, lw=0.8),
    ]
    ax.legend(handles=handles, fontsize=_LEGEND_SIZE, loc="best", framealpha=0.85)

    xs, fs = error_cdf(err)
    ax_cdf.step(np.r_[min(0.0, float(xs[0])), xs], np.r_[0.0, fs], where="post",
                color="tab:blue", lw=1.6, label="error CDF")  # fmt: skip
    median, mean = float(np.median(err)), float(np.mean(err))
    ax_cdf.axvline(median, color="tab:red", ls="--", lw=1.0, label=f"median {median:.2f} m")
    ax_cdf.axvline(mean, color="0.3", ls=":", lw=1.2, label=f"mean {mean:.2f} m")
    ax_cdf.set_ylim(0, 1.02)
    ax_cdf.set_xlim(left=min(0.0, float(xs[0])))
    ax_cdf.legend(fontsize=_LEGEND_SIZE, loc="lower right", framealpha=0.85)
    _labels(ax_cdf, f"error CDF of {err.size} scans", "error (m)", "fraction of scans")
    if title:
        fig.suptitle(title, fontsize=_TITLE_SIZE + 1)
    return fig


def plot_pdr_tracks(tracks, truths=None, names=None, title: str | None = None) -> Figure:
    """Dead-reckoning tracks, one line per walk, each from its own start at (0, 0).

    tracks : list of (k_w, 2) arrays, metres (the PDR positions of each walk)
    truths : optional list of (k_w, 2) arrays: the ground truth at the same instants (NaN rows
        allowed); when given, a second panel shows each track rigidly aligned (rotation and
        translation, no scale) onto its truth, the shape the steps and headings alone give
    names : optional walk names for the legend (at most 10 are named)
    """
    from ..evaluation.metrics import umeyama

    tracks = [_points("tracks", t) for t in tracks]
    with_truth = truths is not None and any(
        t is not None and np.isfinite(np.asarray(t, float)).all(axis=1).sum() >= 2 for t in truths)
    fig, axes = _new_figure(2 if with_truth else 1)
    axes = np.atleast_1d(axes)
    named = names is not None and len(tracks) <= 10
    for k, xy in enumerate(tracks):
        color = _method_color(k)
        label = str(names[k]) if named else None
        axes[0].plot(xy[:, 0], xy[:, 1], color=color, lw=1.3, label=label)
        axes[0].plot(xy[:1, 0], xy[:1, 1], "o", color=color, ms=4)
    _labels(axes[0], "dead-reckoning tracks (each from 0, 0)", "east (m)", "north (m)")
    axes[0].set_aspect("equal", adjustable="datalim")
    _style(axes[0])
    if named:
        axes[0].legend(fontsize=7, loc="best")
    if with_truth:
        ax = axes[1]
        for k, (xy, truth) in enumerate(zip(tracks, truths)):
            if truth is None:
                continue
            truth = np.asarray(truth, float)
            ok = np.isfinite(truth).all(axis=1) & np.isfinite(xy).all(axis=1)
            if ok.sum() < 2:
                continue
            tf = umeyama(xy[ok], truth[ok], with_scale=False, allow_reflection=False)
            aligned = tf.apply(xy)
            color = _method_color(k)
            ax.plot(truth[ok, 0], truth[ok, 1], color="black", lw=1.0,
                    label="ground truth" if k == 0 else None)
            ax.plot(aligned[:, 0], aligned[:, 1], color=color, lw=1.3)
        _labels(ax, "rigidly aligned to the ground truth", "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        _style(ax)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title)
    return fig
