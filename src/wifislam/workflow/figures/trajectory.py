"""Trajectories of a fit (``trajectory.png`` of ``wifislam fit``) and dead-reckoning tracks (``wifislam pdr``)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from ...evaluation.metrics import align_trajectory
from ._base import (
    FigureInputError, _LINE_GREY, _TITLE_SIZE, _TRUTH_COLOR, _draw_ends, _draw_latent,
    _draw_path, _figure_legend, _finite_rows, _labels, _line_handle, _method_color,
    _new_figure, _points, _segment_ids, _start_end_handles, _style, _vector, _walk_rows,
)
from ._walks import _MAX_NAMED_WALKS, _walk_colorbar, _walk_colors, _walk_names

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


def plot_pdr_tracks(tracks, truths=None, names=None, title: str | None = None) -> Figure:
    """Dead-reckoning tracks, one line per walk, each from its own start at (0, 0).

    tracks : list of (k_w, 2) arrays, metres (the PDR positions of each walk)
    truths : optional list of (k_w, 2) arrays: the ground truth at the same instants (NaN rows
        allowed); when given, a second panel shows each track rigidly aligned (rotation and
        translation, no scale) onto its truth, the shape the steps and headings alone give
    names : optional walk names for the legend (at most 10 are named)
    """
    from ...evaluation.metrics import umeyama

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
