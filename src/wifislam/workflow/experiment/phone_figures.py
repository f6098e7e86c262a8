"""The figures of the phone experiment (:mod:`.phones`): one per group, one panel per method,
each walk of the aligned joint map drawn as its own coloured line over the grey ground truth.
A group whose truth is on several floors gets one row per method and one panel per floor."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["draw_group_maps"]

#: panels per row of a group's figure, and a panel's size in inches
_COLUMNS, _PANEL_IN = 3, 4.2


def _walk_colour(k: int, n: int):
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20" if n <= 20 else "turbo"]
    return cmap(k % cmap.N) if n <= 20 else cmap(k / max(n - 1, 1))


def _runs(mask: np.ndarray) -> list[np.ndarray]:
    """Index runs of consecutive True entries of ``mask`` (a line never bridges missing truth)."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    return np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)


def draw_group_maps(path, group: str, truth, segment, maps: dict, floor=None) -> Path:
    """Write ``path``: one panel per entry of ``maps`` (label -> ``(aligned (n, 2), metrics)``,
    the map after the joint similarity alignment, NaN where not scored, and its row of
    :func:`~wifislam.evaluation.map_scores.score_map`), each walk its own colour, the truth of
    every walk in grey.

    ``floor`` (n,), optional: the floor number of each scan (``ScanTrace.floor``, NaN where
    unknown). When the scans with a truth are on two or more floors, each method gets a row of
    panels, one per floor (ascending, titled "floor k: method"), each with the scans of that
    floor; all panels then share their limits. One floor, or None: one panel per method.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..figures import save_figure
    from ..figures._base import _floor_values, _floors_drawn, _share_limits

    T = np.asarray(truth, float)
    seg = np.asarray(segment).reshape(-1)
    walks = list(dict.fromkeys(seg.tolist()))
    okT = np.isfinite(T).all(axis=1)
    fl = _floor_values(floor, len(T))
    floors = _floors_drawn(fl, okT)
    n = max(len(maps), 1)
    if floors:
        cols, rows = len(floors), n
    else:
        cols = min(_COLUMNS, n)
        rows = math.ceil(n / cols)
    fig = Figure(figsize=(_PANEL_IN * cols, _PANEL_IN * rows + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    panels = [(label, entry, None) for label, entry in maps.items()] if not floors else [
        (label, entry, f) for label, entry in maps.items() for f in floors]
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    for ax, (label, (aligned, m), f) in zip(axes, panels):
        A = np.asarray(aligned, float)
        on = okT if f is None else okT & (fl == f)
        okA = on & np.isfinite(A).all(axis=1)
        for k, w in enumerate(walks):
            rows_w = seg == w
            for r in _runs(rows_w & on):
                ax.plot(T[r, 0], T[r, 1], "-", color="0.75", lw=2.2, zorder=1)
            colour = _walk_colour(k, len(walks))
            for r in _runs(rows_w & okA):
                ax.plot(A[r, 0], A[r, 1], "-", color=colour, lw=1.1, zorder=3)
                ax.plot(A[r[0], 0], A[r[0], 1], "o", color=colour, ms=3, zorder=4)
        ate = m.get("ate_sim_m")
        joined = m.get("joined")
        head = label if f is None else f"floor {f}: {label}"
        ax.set_title(f"{head}\nATE {ate:.2f} m (ratio {m.get('ratio', float('nan')):.2f}), "
                     f"joined {joined:.0%}" if ate is not None and np.isfinite(ate) else head,
                     fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.grid(True, color="0.9", linewidth=0.5)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
    if floors:
        _share_limits(axes[:len(panels)])
    fig.suptitle(f"{group}: {len(walks)} walk(s), each its own colour (aligned map) over the "
                 "ground truth (grey)", fontsize=10)
    return save_figure(fig, path)
