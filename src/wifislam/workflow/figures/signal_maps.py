"""Signal-strength maps of one access point (paper fig. 1, ``wifislam map``).

The walked path is drawn one line per walk (no line joins one walk's end to the next walk's
start), with start and end markers per walk for up to :data:`_MAX_MARKED_WALKS` walks and none
for more. Where the predictive standard deviation is above a limit (``fade_above``: where the
map knows little, far from every scan), the map is faded and hatched, and a note under the
panels says what is faded.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from ._base import (
    FigureInputError, _TITLE_SIZE, _TRUTH_COLOR, _colorbar, _draw_path,
    _figure_legend, _finite_rows, _labels, _line_handle, _new_figure, _points, _segment_ids,
    _start_end_handles, _walk_rows,
)

#: Walks whose start and end are marked on a signal map; more are drawn as plain lines.
_MAX_MARKED_WALKS = 4
#: How the cells where the map knows little are drawn: white at this opacity, then hatched.
_FADE_ALPHA = 0.6
_FADE_HATCH = "////"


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
    fade_above: float | None = None,
    fade_note: str | None = None,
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
        one walk's end to the next walk's start), with its own start and end markers for up to
        4 walks, none for more. None: one walk.
    fade_above : float, optional
        Standard deviation (dB, needs ``std``) above which a cell is faded (white at 60 %) and
        hatched in every panel, and marked on the std colour bar: where the map is little more
        than its prior. The faded region is a filled contour with gid "faded" around those
        cells. The legend under the panels says "faded: predictive sd above X dB" followed by
        ``fade_note`` (why that limit, e.g. in terms of the prior sd).
    fade_note : str, optional
        The reason for ``fade_above``, appended to the note.
    """
    gx_, gy_ = _grid_coords(grid_x, grid_y)
    m, s = _map_fields(mean, std, (gy_.size, gx_.size))
    if fade_above is not None:
        if s is None:
            raise FigureInputError("fade_above needs std")
        if not np.isfinite(fade_above) or fade_above <= 0:
            raise FigureInputError(f"fade_above must be a positive sd (dB), got {fade_above!r}")
    path, walks = _walked_path(path_xy, segment)

    panels = [("predictive mean", m, "viridis", "RSSI (dBm)")]
    if s is not None:
        panels.append(("predictive std", s, "YlOrRd", "std (dB)"))
    faded = None if fade_above is None else np.isfinite(s) & (s > fade_above)
    marked = walks is not None and len(walks) <= _MAX_MARKED_WALKS
    fig, axes = _new_figure(len(panels), width=4.6 * len(panels), height=4.4)
    for ax, (name, field, cmap, clabel) in zip(axes, panels):
        cbar, hi = _draw_field(fig, ax, gx_, gy_, field, cmap, clabel, levels)
        if faded is not None and faded.any():
            _fade(ax, gx_, gy_, faded)
            if field is s:
                cbar.ax.axhline(fade_above, color="black", lw=1.2)
                cbar.ax.axhspan(fade_above, hi, facecolor="white", alpha=_FADE_ALPHA, lw=0)
        if path is not None:
            _draw_path(ax, path, _TRUTH_COLOR, "path", lw=1.2, halo=True, walks=walks,
                       ends=marked)  # fmt: skip
        ax.set_xlim(gx_.min(), gx_.max())
        ax.set_ylim(gy_.min(), gy_.max())
        ax.set_aspect("equal", adjustable="box")
        ax.grid(False)
        _labels(ax, name if len(panels) > 1 else None, xlabel, ylabel)
    handles = _signal_map_handles(walks, marked, faded, fade_above, fade_note)
    if handles:
        _figure_legend(fig, handles, ncol=len(handles))
    head = title or "signal strength map"
    if ap_label:
        head = f"{head}: {ap_label}"
    fig.suptitle(head, fontsize=_TITLE_SIZE + 1)
    return fig


def _grid_coords(grid_x, grid_y) -> tuple[np.ndarray, np.ndarray]:
    """The grid's column (gx,) and row (gy,) coordinates as finite float arrays, 2+ each."""
    gx_ = np.asarray(grid_x, dtype=float).ravel()
    gy_ = np.asarray(grid_y, dtype=float).ravel()
    if gx_.size < 2 or gy_.size < 2:
        raise FigureInputError(
            f"grid_x and grid_y need at least 2 values each, got {gx_.size} and {gy_.size}"
        )
    if not (np.all(np.isfinite(gx_)) and np.all(np.isfinite(gy_))):
        raise FigureInputError("grid_x and grid_y must be finite")
    return gx_, gy_


def _map_fields(mean, std, shape: tuple[int, int]):
    """The mean (dBm) and std (dB, or None) maps as float arrays of ``shape`` (gy, gx), each
    with at least one finite cell."""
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
    return m, s


def _walked_path(path_xy, segment):
    """(the finite rows (m, 2) of ``path_xy``, each walk's row indices into them), or
    (None, None) without a path."""
    path = _points("path_xy", path_xy, allow_none=True)
    if path is None:
        if segment is not None:
            raise FigureInputError("segment needs path_xy")
        return None, None
    seg = _segment_ids(segment, path.shape[0])
    keep = _finite_rows(path)
    path, seg = path[keep], seg[keep]
    if path.shape[0] == 0:
        raise FigureInputError("path_xy has no finite rows")
    return path, _walk_rows(seg)


def _draw_field(fig, ax, gx, gy, field: np.ndarray, cmap: str, clabel: str, levels: int):
    """``field`` (gy, gx) as filled contours of about ``levels`` round levels (NaN cells
    blank) with a colour bar labelled ``clabel``; returns (the colour bar, the top level's
    value: the field's maximum, or half a unit above a constant field)."""
    masked = np.ma.masked_invalid(field)
    lo, hi = float(masked.min()), float(masked.max())
    if hi - lo < 1e-9:  # a constant field: contourf needs a non-empty range
        lo, hi = lo - 0.5, hi + 0.5
    ticks = MaxNLocator(nbins=levels, steps=[1, 2, 2.5, 5, 10]).tick_values(lo, hi)
    cs = ax.contourf(gx, gy, masked, levels=ticks, cmap=cmap, extend="neither")
    return _colorbar(fig, cs, ax, clabel), hi


def _signal_map_handles(walks, marked: bool, faded, fade_above, fade_note) -> list:
    """The legend entries under a signal map: the walked path (``walks``: each walk's rows,
    None without a path), its start and end markers when ``marked``, the faded cells."""
    handles = []
    if walks is not None:
        k = len(walks)
        handles.append(_line_handle("walked path" + (f" ({k} walks, one line each)" if k > 1
                                                    else ""), lw=1.2))  # fmt: skip
        if marked:
            handles += _start_end_handles()
    if faded is not None:
        note = f"faded: predictive sd above {fade_above:.1f} dB" + (
            f"\n({fade_note})" if fade_note else "")
        handles.append(Patch(facecolor="white", edgecolor="0.3", hatch=_FADE_HATCH, lw=0.6,
                             label=note))
    return handles


def _fade(ax, gx: np.ndarray, gy: np.ndarray, faded: np.ndarray) -> None:
    """White, then hatching, over the cells ``faded`` (gy, gx) of a map on the grid gx, gy: one
    filled contour (gid "faded") around them."""
    ax.contourf(gx, gy, faded.astype(float), levels=[0.5, 1.5], colors="white",
                alpha=_FADE_ALPHA, zorder=1.5).set_gid("faded")  # fmt: skip
    ax.contourf(gx, gy, faded.astype(float), levels=[0.5, 1.5], colors="none",
                hatches=[_FADE_HATCH], zorder=1.6)  # fmt: skip
