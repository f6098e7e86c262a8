"""Trajectories of a fit (``trajectory.png`` of ``wifislam fit``) and dead-reckoning tracks
(``wifislam pdr``).

Both draw a trace of several walks one line per walk, each walk in its own colour and named by
its short name (:mod:`._walks`): in a legend for a few walks, on a colour bar for many (each
walk's number written at its start). A walk's ground truth is dashed, in a lighter version of
the walk's colour, and its error against that truth is written after its name.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...evaluation.metrics import align_trajectory
from ._base import (
    FigureInputError, _LINE_GREY, _TITLE_SIZE, _TRUTH_COLOR, _draw_ends, _draw_latent,
    _draw_path, _figure_legend, _finite_rows, _labels, _line_handle, _new_figure, _points,
    _segment_ids, _start_end_handles, _style, _times, _walk_rows,
)
from ._walks import walk_key

#: How the key names the walks' errors in each figure.
_MAP_ERROR_NOTE = "rmse in the aligned panel"
_RIGID_ERROR_NOTE = "rmse after its rigid alignment"
_TRUTH_LABEL = "ground truth (dashed, the walk's colour lighter)"
#: A walk's truth is wider than its estimate, which is drawn over it: both stay visible where
#: they agree.
_TRUTH_LW = 2.4

# --------------------------------------------------------------------------- wifislam fit


def _rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root mean square distance between the rows of ``a`` and ``b`` (NaN when empty)."""
    if len(a) == 0:
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _anchor_arrays(anchors, n: int):
    """(index (k,) int, xy (k, 2)) of ``anchors`` = (index, xy), checked against ``n`` rows."""
    if anchors is None:
        return None
    try:
        index, xy = anchors
    except (TypeError, ValueError):
        raise FigureInputError("anchors must be (index, xy)") from None
    index = np.asarray(index).reshape(-1)
    xy = np.asarray(xy, dtype=float).reshape(-1, 2) if np.size(xy) else np.zeros((0, 2))
    if index.size and (not np.issubdtype(index.dtype, np.integer) or index.min() < 0
                       or index.max() >= n):
        raise FigureInputError(f"anchor index must be rows in [0, {n}), got {index!r}")
    if xy.shape != (index.size, 2):
        raise FigureInputError(f"anchor xy must have shape ({index.size}, 2), got {xy.shape}")
    if index.size == 0:
        return None
    return index.astype(int), xy


def _draw_anchors(ax, xy: np.ndarray, scans: np.ndarray | None = None) -> None:
    """Anchors as black crosses at ``xy``, each joined by a thin line to ``scans`` (the
    estimate of its scan, same rows; NaN rows skipped)."""
    if scans is not None:
        for a, b in zip(xy, scans):
            if np.all(np.isfinite(b)):
                ax.plot([a[0], b[0]], [a[1], b[1]], "-", color="0.2", lw=0.7, zorder=5)
    ax.plot(xy[:, 0], xy[:, 1], "X", color=_TRUTH_COLOR, ms=7, mec="white", mew=0.7, zorder=7,
            ls="none", gid="anchor")  # fmt: skip


def _anchor_handle(k: int) -> Line2D:
    return Line2D([], [], ls="none", marker="X", color=_TRUTH_COLOR, mec="white", ms=7,
                  label=f"anchor ({k} known positions given to the fit)")  # fmt: skip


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
    anchors=None,
    map_label: str = "latent trajectory",
    alignment: str = "after similarity alignment",
    unjoined=(),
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
        joins one walk's end to the next walk's start. Up to 10 walks are named in a legend
        right of the panels (their short names, :func:`._walks.short_walk_names`); more are
        named on a colour bar, one band per walk, and numbered at their start. With ``truth``
        each walk's truth is dashed in a lighter version of its colour, and each walk's rmse in
        the aligned panel follows its name. None: one walk, coloured by time.
    segment_names : list of str, optional
        Name of each walk, indexed by the values of ``segment`` (``ScanTrace.segment_names``).
    axis_labels : (str, str)
        Labels of the latent panel's axes, e.g. ``("z1 (latent dim 4)", "z2 (latent dim 1)")``.
    map_label : str
        What the first panel shows, in its title and the legend ("latent trajectory"; a map in
        metres: "map (metres)").
    alignment : str
        How ``aligned`` was aligned, said after the ATE in the title ("after similarity
        alignment"; a map in metres: "after the best rigid transform, no mirror").
    unjoined : collection of int
        Walks (values of ``segment``) the fit could not join to the map
        (:mod:`~wifislam.evaluation.diagnosis`): drawn dotted and thin in the map panel, so that
        they do not read as placed, and named in the legend.
    anchors : (index (k,) int array, xy (k, 2) array), optional
        Known positions the fit was given (``odometry_.anchor_index``, ``anchor_xy``): row
        ``index[i]`` of ``latent_2d`` was anchored at ``xy[i]`` (the map's frame, which is then
        the truth's). Drawn as black crosses in both panels, each joined to its scan's estimate,
        and named in the legend. None or empty: no anchors.
    """
    z = _points("latent_2d", latent_2d)
    n = z.shape[0]
    t, time_label = _times("times", times, n)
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
    anchor = _anchor_arrays(anchors, n)
    keep = _finite_rows(z, t)
    if not np.any(keep):
        raise FigureInputError("latent_2d has no finite rows")
    key = walk_key([int(seg[r[0]]) for r in _walk_rows(seg[keep])], segment_names)

    fig, axes = _new_figure(1 if truth is None else 2, width=4.6 if truth is None else 8.8,
                            height=4.6)  # fmt: skip
    ax = axes[0]
    handles = []  # legend below the panels: lines, markers; the walks have their own key
    if key.n == 1:
        _draw_latent(fig, ax, z[keep], t[keep], None, time_label)
        _draw_ends(ax, z[keep], "0.25", ms=6)
    else:
        zk = z[keep]
        paths = [zk[seg[keep] == w] for w in key.ids]
        apart = {int(w) for w in unjoined}
        for w, xy, color in zip(key.ids, paths, key.colors):
            if w in apart:  # not joined to the map: its place is a guess
                _draw_path(ax, xy, color, None, lw=0.7, ls=":", ends=False, zorder=1)
                continue
            ax.scatter(xy[:, 0], xy[:, 1], color=color, s=7, lw=0, zorder=2)
            _draw_path(ax, xy, color, None, lw=0.9, ms=4 if key.many else 5)
        if apart & set(key.ids):
            handles.append(_line_handle(f"not joined to the map ({len(apart & set(key.ids))} "
                                        "walks, dotted): placed alone", color=_LINE_GREY,
                                        lw=0.7, ls=":"))
        if key.many:
            key.number_walks(ax, paths)
        ax.set_aspect("equal", adjustable="datalim")
    if anchor is not None:
        _draw_anchors(ax, anchor[1], z[anchor[0]])
    _labels(ax, map_label, *axis_labels)
    errors = None
    if truth is not None:
        both = _finite_rows(z, truth, aligned)
        if not np.any(both):
            raise FigureInputError("latent_2d and truth have no finite rows in common")
        if aligned is None:
            al_all = np.full_like(z, np.nan)
            al_all[both] = align_trajectory(z[both], truth[both])[0]
        else:
            al_all = aligned
        ax = axes[1]
        if key.n == 1:
            _draw_path(ax, truth[both], _TRUTH_COLOR, None, lw=1.0, ms=4)
            _draw_path(ax, al_all[both], "tab:blue", None, lw=1.3)
            handles += [_line_handle("ground truth", lw=1.0),
                        _line_handle(f"aligned {map_label}", color="tab:blue", lw=1.3)]
        else:
            errors = np.full(key.n, np.nan)
            paths = []
            for k, w in enumerate(key.ids):
                rows = both & (seg == w)
                tr, al = truth[rows], al_all[rows]
                paths.append(al)
                if not len(al):
                    continue
                _draw_path(ax, tr, key.truth_color(k), None, lw=_TRUTH_LW, ls="--", ends=False,
                           zorder=2)  # fmt: skip
                _draw_path(ax, al, key.colors[k], None, lw=1.1, ms=4 if key.many else 5)
                errors[k] = _rmse(al, tr)
            if key.many:
                key.number_walks(ax, paths)
            handles += [_line_handle(_TRUTH_LABEL, color=_LINE_GREY, lw=_TRUTH_LW, ls="--"),
                        _line_handle(f"aligned {map_label} (the walk's colour)",
                                     color=_LINE_GREY, lw=1.3)]  # fmt: skip
        if anchor is not None:
            _draw_anchors(ax, anchor[1], al_all[anchor[0]])
        _labels(ax, "aligned to ground truth", "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
    handles += _start_end_handles()
    if anchor is not None:
        handles.append(_anchor_handle(len(anchor[0])))
    key.key(fig, axes, errors, _MAP_ERROR_NOTE if errors is not None else None)
    _figure_legend(fig, handles, ncol=3 if len(handles) > 4 else None)
    head = title or ""
    if ate is not None and np.isfinite(ate):
        head += ("\n" if head else "") + f"ATE {float(ate):.2f} m ({alignment})"
    if head:
        fig.suptitle(head, fontsize=_TITLE_SIZE + 1)
    return fig


# --------------------------------------------------------------------------- wifislam pdr


def plot_pdr_tracks(tracks, truths=None, names=None, title: str | None = None) -> Figure:
    """Dead-reckoning tracks, one line per walk, each from its own start at (0, 0).

    tracks : list of (k_w, 2) arrays, metres (the PDR positions of each walk)
    truths : optional list of (k_w, 2) arrays (or None): the ground truth at the same instants
        (NaN rows allowed); when given, a second panel shows each track rigidly aligned
        (rotation and translation, no scale) onto its truth, the shape the steps and headings
        alone give, over the truth dashed in a lighter version of the track's colour; each
        walk's rmse after that alignment follows its name.
    names : optional walk names, one per track, shown by their short names
        (:func:`._walks.short_walk_names`): in a legend right of the panels for up to 10
        walks, else on a colour bar with one band per walk, each walk's number written at the
        end of its track (left panel, where all start at 0, 0) and at its start (right panel).
    """
    from ...evaluation.metrics import umeyama

    tracks = [_points("tracks", t) for t in tracks]
    if not tracks:
        raise FigureInputError("plot_pdr_tracks needs at least one track")
    if truths is not None and len(truths) != len(tracks):
        raise FigureInputError(f"{len(truths)} truths for {len(tracks)} tracks")
    if names is not None and len(names) != len(tracks):
        raise FigureInputError(f"{len(names)} names for {len(tracks)} tracks")
    key = walk_key(range(len(tracks)), names)
    aligned, errors = [None] * len(tracks), np.full(len(tracks), np.nan)
    for k, xy in enumerate(tracks):
        truth = None if truths is None or truths[k] is None else np.asarray(truths[k], float)
        if truth is None:
            continue
        if truth.shape != xy.shape:
            raise FigureInputError(f"truth {k} has shape {truth.shape}, its track {xy.shape}")
        ok = np.isfinite(truth).all(axis=1) & np.isfinite(xy).all(axis=1)
        if ok.sum() < 2:
            continue
        tf = umeyama(xy[ok], truth[ok], with_scale=False, allow_reflection=False)
        aligned[k] = (tf.apply(xy), truth, ok)
        errors[k] = _rmse(aligned[k][0][ok], truth[ok])
    with_truth = any(a is not None for a in aligned)
    fig, axes = _new_figure(2 if with_truth else 1)
    for k, xy in enumerate(tracks):
        axes[0].plot(xy[:, 0], xy[:, 1], color=key.colors[k], lw=1.3)
        axes[0].plot(xy[:1, 0], xy[:1, 1], "o", color=key.colors[k], ms=4)
    if key.many:
        key.number_walks(axes[0], tracks, at="end")
    _labels(axes[0], "dead-reckoning tracks (each from 0, 0)", "east (m)", "north (m)")
    axes[0].set_aspect("equal", adjustable="datalim")
    _style(axes[0])
    handles = [Line2D([], [], ls="none", marker="o", color="0.35", ms=4, label="start")]
    if with_truth:
        ax = axes[1]
        starts = []
        for k, entry in enumerate(aligned):
            if entry is None:
                starts.append(None)
                continue
            al, truth, ok = entry
            ax.plot(truth[ok, 0], truth[ok, 1], ls="--", color=key.truth_color(k),
                    lw=_TRUTH_LW, zorder=2)  # fmt: skip
            ax.plot(al[:, 0], al[:, 1], color=key.colors[k], lw=1.1, zorder=3)
            ax.plot(al[:1, 0], al[:1, 1], "o", color=key.colors[k], ms=4, zorder=4)
            starts.append(al)
        if key.many:
            key.number_walks(ax, starts)
        head = "rigidly aligned to the ground truth"
        if key.n == 1:  # no key to carry the error
            head += f"\nrmse {errors[0]:.2f} m"
        _labels(ax, head, "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
        _style(ax)
        handles.append(_line_handle(_TRUTH_LABEL if key.n > 1 else "ground truth (dashed)",
                                    color=_LINE_GREY, lw=_TRUTH_LW, ls="--"))  # fmt: skip
    key.key(fig, axes, errors if with_truth else None,
            _RIGID_ERROR_NOTE if with_truth else None)  # fmt: skip
    _figure_legend(fig, handles)
    if title:
        fig.suptitle(title, fontsize=_TITLE_SIZE + 1)
    return fig
