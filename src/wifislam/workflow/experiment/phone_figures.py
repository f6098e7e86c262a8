"""The figures of the phone experiment (:mod:`.phones`): one per group, one panel per method,
each walk of the aligned joint map drawn as its own coloured line over the grey ground truth."""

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


def draw_group_maps(path, group: str, truth, segment, maps: dict) -> Path:
    """Write ``path``: one panel per entry of ``maps`` (label -> ``(aligned (n, 2), metrics)``,
    the map after the joint similarity alignment, NaN where not scored, and its row of
    :func:`~wifislam.evaluation.map_scores.score_map`), each walk its own colour, the truth of
    every walk in grey."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..figures import save_figure

    T = np.asarray(truth, float)
    seg = np.asarray(segment).reshape(-1)
    walks = list(dict.fromkeys(seg.tolist()))
    n = max(len(maps), 1)
    cols = min(_COLUMNS, n)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(_PANEL_IN * cols, _PANEL_IN * rows + 0.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[len(maps):]:
        ax.set_axis_off()
    okT = np.isfinite(T).all(axis=1)
    for ax, (label, (aligned, m)) in zip(axes, maps.items()):
        A = np.asarray(aligned, float)
        okA = okT & np.isfinite(A).all(axis=1)
        for k, w in enumerate(walks):
            rows_w = seg == w
            for r in _runs(rows_w & okT):
                ax.plot(T[r, 0], T[r, 1], "-", color="0.75", lw=2.2, zorder=1)
            colour = _walk_colour(k, len(walks))
            for r in _runs(rows_w & okA):
                ax.plot(A[r, 0], A[r, 1], "-", color=colour, lw=1.1, zorder=3)
                ax.plot(A[r[0], 0], A[r[0], 1], "o", color=colour, ms=3, zorder=4)
        ate = m.get("ate_sim_m")
        joined = m.get("joined")
        ax.set_title(f"{label}\nATE {ate:.2f} m (ratio {m.get('ratio', float('nan')):.2f}), "
                     f"joined {joined:.0%}" if ate is not None and np.isfinite(ate) else label,
                     fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.grid(True, color="0.9", linewidth=0.5)
        ax.set_xlabel("x (m)", fontsize=8)
        ax.set_ylabel("y (m)", fontsize=8)
    fig.suptitle(f"{group}: {len(walks)} walk(s), each its own colour (aligned map) over the "
                 "ground truth (grey)", fontsize=10)
    return save_figure(fig, path)
