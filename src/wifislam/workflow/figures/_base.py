"""Shared layout, input checks and drawing helpers of the figures, and :func:`save_figure`."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import patheffects
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import EllipseCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...errors import WifiSlamError
from ...io import atomic_open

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


def _new_grid(rows: int, cols: int, width: float | None = None,
              height: float | None = None):
    """A figure with ``rows`` x ``cols`` axes, constrained layout, Agg canvas; returns the
    figure and the (rows, cols) array of axes."""
    fig = Figure(figsize=(width or _PANEL_W * cols, height or _PANEL_H * rows),
                 layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax in axes.ravel():
        _style(ax)
    return fig, axes


def _floor_values(floor, n: int) -> np.ndarray | None:
    """``floor`` (n,) as float (NaN where unknown; None entries allowed), or None."""
    if floor is None:
        return None
    try:
        f = np.array(floor, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise FigureInputError("floor must hold floor numbers (NaN or None where unknown)") \
            from None
    if f.shape != (n,):
        raise FigureInputError(f"floor must have shape ({n},), got {np.shape(floor)}")
    known = f[~np.isnan(f)]
    if not (np.isfinite(known).all() and (known == np.round(known)).all()):
        raise FigureInputError("floor must hold whole floor numbers (NaN where unknown)")
    return f


def _floors_drawn(floor: np.ndarray | None, rows: np.ndarray) -> list[int]:
    """The floors (ascending) of the scans ``rows`` (a boolean mask) when there are two or
    more; ``[]`` when there are fewer (one frame then) or no floors at all."""
    if floor is None:
        return []
    known = floor[rows & ~np.isnan(floor)]
    floors = [int(v) for v in np.unique(known)]
    return floors if len(floors) > 1 else []


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index runs of consecutive True entries of ``mask``."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def _share_limits(axes) -> None:
    """Give every axis of ``axes`` the data limits of all of them together (the panels of
    one row then show the same stretch of the plane, at the same scale)."""
    axes = list(axes)
    boxes = [ax.dataLim for ax in axes if np.all(np.isfinite(ax.dataLim.get_points()))
             and ax.has_data()]
    if not boxes:
        return
    lo = np.min([b.get_points()[0] for b in boxes], axis=0)
    hi = np.max([b.get_points()[1] for b in boxes], axis=0)
    for ax in axes:
        ax.update_datalim(np.array([lo, hi]))
        ax.autoscale_view()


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


def _times(name: str, times, n: int) -> tuple[np.ndarray, str]:
    """(t, colour-bar label) of ``n`` points: ``times`` in seconds ("time (s)"), or the scan
    index ("scan index") when ``times`` is None."""
    if times is None:
        return np.arange(n, dtype=float), "scan index"
    return _vector(name, times, n), "time (s)"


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


def _draw_path(ax, xy: np.ndarray, color, label: str | None, lw: float = 1.3, halo=False,
               walks: Sequence[np.ndarray] | None = None, ms: float = 5, ls: str = "-",
               ends: bool = True, zorder: float = 3):
    """A trajectory as a line (style ``ls``) with a start marker (circle) and an end marker
    (square) unless ``ends`` is False.

    ``walks`` (row indices of each walk, see :func:`_walk_rows`) draws one line per walk, each
    with its own start and end markers; only the first line carries ``label``.
    """
    kw = {"path_effects": _HALO} if halo else {}
    for k, rows in enumerate([np.arange(len(xy))] if walks is None else walks):
        p = xy[rows]
        if len(p) == 0:
            continue
        ax.plot(p[:, 0], p[:, 1], ls=ls, color=color, lw=lw, label=label if k == 0 else None,
                zorder=zorder, **kw)  # fmt: skip
        if ends:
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
