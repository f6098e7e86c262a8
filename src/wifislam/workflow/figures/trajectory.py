"""Trajectories of a fit (``trajectory.png`` of ``wifislam fit``) and dead-reckoning tracks
(``wifislam pdr``).

Both draw a trace of several walks one line per walk, each walk in its own colour and named by
its short name (:mod:`._walks`): in a legend for a few walks, on a colour bar for many (each
walk's number written at its start). A walk's ground truth is dashed, in a lighter version of
the walk's colour, and its error against that truth is written after its name. Scans on two or
more floors (``floor=``) are drawn one panel per floor, titled "floor k", the panels of a row
sharing their limits; a walk's line breaks where it leaves a floor.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...evaluation.metrics import align_trajectory
from ._base import (
    FigureInputError, _LINE_GREY, _TITLE_SIZE, _TRUTH_COLOR, _colorbar, _draw_ends,
    _draw_latent, _draw_path, _figure_legend, _finite_rows, _floor_values, _floors_drawn,
    _labels, _line_handle, _new_figure, _new_grid, _points, _runs, _segment_ids,
    _share_limits, _start_end_handles, _style, _times, _walk_rows,
)
from ._walks import walk_key

#: How the key names the walks' errors in each figure.
_MAP_ERROR_NOTE = "rmse in the aligned panel"
_RIGID_ERROR_NOTE = "rmse after its rigid alignment"
_TRUTH_LABEL = "ground truth (dashed, the walk's colour lighter)"
#: A walk's truth is wider than its estimate, which is drawn over it: both stay visible where
#: they agree.
_TRUTH_LW = 2.4
#: how a walk is drawn apart in the map and aligned panels: placed by the radio model alone
#: (dotted, its colour) or not placed at all (dotted, grey)
_ALONE, _UNPLACED = "alone", "unplaced"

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
    alone=(),
    unplaced=(),
    floor=None,
    plan=None,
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
    alone : collection of int
        Walks (values of ``segment``) the fit placed by its radio model alone, with no closure
        the map agrees with to any other walk (:mod:`~wifislam.evaluation.diagnosis`): drawn
        dotted and thin in the map panel and in the aligned panel (their truth as every
        walk's), so that they do not read as joined, and named in the legend.
    unplaced : collection of int
        Walks (values of ``segment``) the fit could not place at all (they share no strong AP
        with the map, :func:`~wifislam.evaluation.diagnosis.radio_groups`): drawn dotted and
        grey, not in their colour, and named in the legend apart from ``alone``.
    anchors : (index (k,) int array, xy (k, 2) array), optional
        Known positions the fit was given (``odometry_.anchor_index``, ``anchor_xy``): row
        ``index[i]`` of ``latent_2d`` was anchored at ``xy[i]`` (the map's frame, which is then
        the truth's). Drawn as black crosses in both panels, each joined to its scan's estimate,
        and named in the legend. None or empty: no anchors.
    plan : list of (k, 2) arrays, optional
        The polygon rings of a floor plan in the map's frame (a map fitted on the plan), drawn
        under the map panel. None: no plan.
    floor : (n,) array, optional
        Floor number of each scan (``ScanTrace.floor``; NaN or None where unknown). When the
        drawn scans are on two or more floors, each panel becomes one panel per floor (ascending,
        titled "floor k: ..."; the map panels in one row, the aligned panels in a second row
        below), each showing the scans of that floor (their estimate and their truth); the
        panels of a row share their limits. A walk's line breaks where it leaves a floor, and
        its start and end markers mark each stretch on a floor. Scans on no known floor are
        left out (the legend says how many). One floor, or None: one frame, as without it.
    """
    z, t, time_label, truth, aligned, seg, anchor = _trajectory_inputs(
        latent_2d, times, truth, aligned, segment, axis_labels, anchors)
    apart = {int(w): _ALONE for w in alone} | {int(w): _UNPLACED for w in unplaced}
    keep = _finite_rows(z, t)
    if not np.any(keep):
        raise FigureInputError("latent_2d has no finite rows")
    key = walk_key([int(seg[r[0]]) for r in _walk_rows(seg[keep])], segment_names)
    floor = _floor_values(floor, z.shape[0])
    floors = _floors_drawn(floor, keep)
    if floors:
        both = al_all = None
        if truth is not None:
            both, al_all = _aligned_rows(z, truth, aligned)
        fig, axes, handles, errors = _trajectory_by_floor(
            z, t, time_label, truth, al_all, both, seg, key, floor, floors, keep, axis_labels,
            map_label, anchor, apart)
        return _finish_trajectory(fig, axes, handles, key, errors, anchor, title, ate, alignment)

    fig, axes = _new_figure(1 if truth is None else 2, width=4.6 if truth is None else 8.8,
                            height=4.6)  # fmt: skip
    # legend below the panels: lines, markers; the walks have their own key
    handles = _draw_map_panel(fig, axes[0], z, t, time_label, keep, seg, key, apart, plan)
    if anchor is not None:
        _draw_anchors(axes[0], anchor[1], z[anchor[0]])
    _labels(axes[0], map_label, *axis_labels)
    errors = None
    if truth is not None:
        both, al_all = _aligned_rows(z, truth, aligned)
        errors = _draw_aligned_panel(axes[1], truth, al_all, both, seg, key, anchor, apart)
        handles += _aligned_handles(key, map_label)
    return _finish_trajectory(fig, axes, handles, key, errors, anchor, title, ate, alignment)


def _trajectory_inputs(latent_2d, times, truth, aligned, segment, axis_labels, anchors):
    """The checked inputs of :func:`plot_trajectory`: (z (n, 2), t (n,), time label,
    truth (n, 2) or None, aligned (n, 2) or None, walk index (n,) int, anchors or None)."""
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
    return z, t, time_label, truth, aligned, seg, _anchor_arrays(anchors, n)


def _draw_walk_stretch(ax, xy: np.ndarray, color, apart: str | None, many: bool) -> None:
    """One stretch ``xy`` (m, 2) of a walk in the map panel: points and a line with start and
    end markers, or (a walk placed by the radio model alone: ``apart`` is ``_ALONE``) a thin
    dotted line, grey where the walk is not placed at all (``_UNPLACED``)."""
    if apart is not None:
        _draw_apart(ax, xy, color, apart, zorder=1)
        return
    ax.scatter(xy[:, 0], xy[:, 1], color=color, s=7, lw=0, zorder=2)
    _draw_path(ax, xy, color, None, lw=0.9, ms=4 if many else 5)


def _draw_apart(ax, xy: np.ndarray, color, apart: str, zorder: int) -> None:
    """A walk drawn apart (``apart``: ``_ALONE`` or ``_UNPLACED``): a thin dotted line through
    ``xy`` (m, 2) in ``color``, grey where the walk is not placed; no end markers."""
    _draw_path(ax, xy, _LINE_GREY if apart == _UNPLACED else color, None, lw=0.7, ls=":",
               ends=False, zorder=zorder)


def _apart_handles(apart: dict, key) -> list:
    """The legend entries of the walks ``apart`` (walk -> ``_ALONE`` or ``_UNPLACED``) that
    the fit placed by the radio model alone or could not place (none drawn: [])."""
    drawn = set(key.ids)
    alone = sum(1 for w, how in apart.items() if w in drawn and how == _ALONE)
    lost = sum(1 for w, how in apart.items() if w in drawn and how == _UNPLACED)
    handles = []
    if alone:
        handles.append(_line_handle(f"placed by the radio model alone ({alone} walks, "
                                    "dotted): no closure the map agrees with", color="0.35",
                                    lw=0.7, ls=":"))
    if lost:
        handles.append(_line_handle(f"not placed ({lost} walks, grey dotted): no strong AP "
                                    "shared with the map", color=_LINE_GREY, lw=0.7, ls=":"))
    return handles


def _draw_map_panel(fig, ax, z, t, time_label, keep, seg, key, apart, plan) -> list:
    """The map panel of one frame: the plan's rings under the finite rows ``keep`` (n,) of
    ``z`` (n, 2), one walk coloured by time ``t`` (n,) with a colour bar, or one line per walk
    of ``key``; returns its legend handles."""
    for ring in plan or ():  # the floor plan under the map (a map in its frame)
        ax.fill(ring[:, 0], ring[:, 1], facecolor="0.93", edgecolor="0.6", lw=0.4, zorder=0)
    if key.n == 1:
        _draw_latent(fig, ax, z[keep], t[keep], None, time_label)
        _draw_ends(ax, z[keep], "0.25", ms=6)
        return []
    zk = z[keep]
    paths = [zk[seg[keep] == w] for w in key.ids]
    for w, xy, color in zip(key.ids, paths, key.colors):
        _draw_walk_stretch(ax, xy, color, apart.get(w), key.many)
    handles = _apart_handles(apart, key)
    if key.many:
        key.number_walks(ax, paths)
    ax.set_aspect("equal", adjustable="datalim")
    return handles


def _draw_truth_stretch(ax, tr: np.ndarray, al: np.ndarray, key, k: int,
                        apart: str | None = None) -> None:
    """One stretch of walk ``k``: its truth ``tr`` and its aligned estimate ``al`` ((m, 2)
    metres, the same scans). One walk: truth black, estimate blue; several: the truth dashed
    and wide in the walk's colour lighter, the estimate over it in the walk's colour, or drawn
    apart as in the map panel (``apart``: :func:`_draw_apart`)."""
    if key.n == 1:
        _draw_path(ax, tr, _TRUTH_COLOR, None, lw=1.0, ms=4)
        _draw_path(ax, al, "tab:blue", None, lw=1.3)
        return
    _draw_path(ax, tr, key.truth_color(k), None, lw=_TRUTH_LW, ls="--", ends=False, zorder=2)
    if apart is not None:
        _draw_apart(ax, al, key.colors[k], apart, zorder=3)
        return
    _draw_path(ax, al, key.colors[k], None, lw=1.1, ms=4 if key.many else 5)


def _walk_errors(truth, al_all, both, seg, key) -> np.ndarray:
    """Each walk's rmse (metres, (key.n,); NaN: no scan) of ``al_all`` against ``truth``
    ((n, 2)) over the rows ``both`` (n,)."""
    return np.array([_rmse(al_all[both & (seg == w)], truth[both & (seg == w)])
                     for w in key.ids])  # fmt: skip


def _aligned_handles(key, map_label: str) -> list:
    """The legend entries of the aligned panels: the truth and the aligned estimate."""
    if key.n == 1:
        return [_line_handle("ground truth", lw=1.0),
                _line_handle(f"aligned {map_label}", color="tab:blue", lw=1.3)]
    return [_line_handle(_TRUTH_LABEL, color=_LINE_GREY, lw=_TRUTH_LW, ls="--"),
            _line_handle(f"aligned {map_label} (the walk's colour)", color=_LINE_GREY,
                         lw=1.3)]  # fmt: skip


def _draw_aligned_panel(ax, truth, al_all, both, seg, key, anchor, apart):
    """The aligned panel of one frame: each walk's truth and aligned estimate (n, 2) over the
    rows ``both`` (the walks ``apart`` drawn apart), the anchors; returns each walk's rmse (m,
    (key.n,)), None for one walk."""
    errors = None
    if key.n == 1:
        _draw_truth_stretch(ax, truth[both], al_all[both], key, 0)
    else:
        paths = []
        for k, w in enumerate(key.ids):
            rows = both & (seg == w)
            paths.append(al_all[rows])
            _draw_truth_stretch(ax, truth[rows], al_all[rows], key, k, apart.get(w))
        if key.many:
            key.number_walks(ax, paths)
        errors = _walk_errors(truth, al_all, both, seg, key)
    if anchor is not None:
        _draw_anchors(ax, anchor[1], al_all[anchor[0]])
    _labels(ax, "aligned to ground truth", "x (m)", "y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    return errors


def _aligned_rows(z: np.ndarray, truth: np.ndarray, aligned: np.ndarray | None):
    """(rows finite in all three (n,) bool, the aligned trajectory (n, 2)): ``aligned``, or the
    similarity alignment of ``z`` onto ``truth`` over those rows (NaN elsewhere)."""
    both = _finite_rows(z, truth, aligned)
    if not np.any(both):
        raise FigureInputError("latent_2d and truth have no finite rows in common")
    if aligned is not None:
        return both, aligned
    al_all = np.full_like(z, np.nan)
    al_all[both] = align_trajectory(z[both], truth[both])[0]
    return both, al_all


def _finish_trajectory(fig, axes, handles, key, errors, anchor, title, ate, alignment) -> Figure:
    """The legends, the walk key and the title of :func:`plot_trajectory`."""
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


def _unknown_floor_handle(count: int) -> Line2D:
    return Line2D([], [], ls="none",
                  label=f"{count} scan{'s' if count != 1 else ''} on no known floor: not drawn")


def _trajectory_by_floor(z, t, time_label, truth, al_all, both, seg, key, floor, floors, keep,
                         axis_labels, map_label, anchor, apart):
    """The panels of :func:`plot_trajectory` split by floor: (figure, axes, legend handles,
    each walk's rmse in the aligned panels or None)."""
    n_rows = 1 if truth is None else 2
    fig, grid = _new_grid(n_rows, len(floors), width=4.3 * len(floors) + 0.6,
                          height=4.2 * n_rows + 0.6)
    handles = _floor_map_row(fig, grid[0], z, t, time_label, keep, seg, key, floor, floors,
                             anchor, apart, map_label, axis_labels)  # fmt: skip
    errors = None
    if truth is not None:
        errors = _floor_aligned_row(grid[1], truth, al_all, both, seg, key, floor, floors,
                                    anchor, apart)  # fmt: skip
        handles += _aligned_handles(key, map_label)
    unknown = int(np.sum(keep & np.isnan(floor)))
    if unknown:
        handles.append(_unknown_floor_handle(unknown))
    return fig, list(grid.ravel()), handles, errors


def _runs_by_walk(rows: np.ndarray, seg: np.ndarray, key) -> list[list[np.ndarray]]:
    """For each walk of ``key``: the index runs (consecutive scans) of its scans among the
    rows ``rows`` (n,) bool; a walk that leaves the rows and comes back has several."""
    return [_runs(rows & (seg == w)) for w in key.ids]


def _run_starts(xy: np.ndarray, runs_of: list) -> list:
    """Each walk's first point of ``xy`` (n, 2) in its first run, None where it has no run."""
    return [xy[runs[0]] if runs else None for runs in runs_of]


def _draw_floor_anchors(ax, anchor, floor: np.ndarray, f: int, est: np.ndarray) -> None:
    """The anchors on floor ``f`` (if any), each joined to its scan's estimate in ``est``."""
    if anchor is None:
        return
    sel = floor[anchor[0]] == f
    if sel.any():
        _draw_anchors(ax, anchor[1][sel], est[anchor[0][sel]])


def _draw_time_runs(ax, z: np.ndarray, t: np.ndarray, rows: np.ndarray, norm):
    """One walk's scans ``rows`` (n,) bool of ``z`` (n, 2), coloured by ``t`` (n,) under
    ``norm``, a grey line with start and end markers per run; returns the scatter."""
    for r in _runs(rows):
        ax.plot(z[r, 0], z[r, 1], "-", color=_LINE_GREY, lw=0.6, zorder=1)
        _draw_ends(ax, z[r], "0.25", ms=6)
    return ax.scatter(z[rows, 0], z[rows, 1], c=t[rows], cmap="viridis", norm=norm, s=9, lw=0,
                      zorder=2)  # fmt: skip


def _floor_map_row(fig, axes, z, t, time_label, keep, seg, key, floor, floors, anchor,
                   apart, map_label, axis_labels) -> list:
    """The map panels of :func:`_trajectory_by_floor`, one per floor of ``floors`` (on
    ``axes``), sharing their limits; returns their legend handles."""
    norm = Normalize(float(np.min(t[keep])), float(np.max(t[keep])))
    sc = None
    for ax, f in zip(axes, floors):
        rows = keep & (floor == f)
        if key.n == 1:
            sc = _draw_time_runs(ax, z, t, rows, norm)
        else:
            runs_of = _runs_by_walk(rows, seg, key)
            for k, (w, runs) in enumerate(zip(key.ids, runs_of)):
                for r in runs:
                    _draw_walk_stretch(ax, z[r], key.colors[k], apart.get(w), key.many)
            if key.many:
                key.number_walks(ax, _run_starts(z, runs_of))
        _draw_floor_anchors(ax, anchor, floor, f, z)
        _labels(ax, f"floor {f}: {map_label}", *axis_labels)
        ax.set_aspect("equal", adjustable="datalim")
    _share_limits(axes)
    if key.n == 1 and sc is not None:
        _colorbar(fig, sc, list(axes), time_label)
        return []
    return _apart_handles(apart, key)


def _floor_aligned_row(axes, truth, al_all, both, seg, key, floor, floors, anchor, apart):
    """The aligned panels of :func:`_trajectory_by_floor`, one per floor (on ``axes``; the
    walks ``apart`` drawn apart), sharing their limits; returns each walk's rmse (m, all
    floors), None for one walk."""
    errors = _walk_errors(truth, al_all, both, seg, key) if key.n > 1 else None
    for ax, f in zip(axes, floors):
        runs_of = _runs_by_walk(both & (floor == f), seg, key)
        for k, (w, runs) in enumerate(zip(key.ids, runs_of)):
            for r in runs:
                _draw_truth_stretch(ax, truth[r], al_all[r], key, k, apart.get(w))
        if key.many:
            key.number_walks(ax, _run_starts(al_all, runs_of))
        _draw_floor_anchors(ax, anchor, floor, f, al_all)
        _labels(ax, f"floor {f}: aligned to ground truth", "x (m)", "y (m)")
        ax.set_aspect("equal", adjustable="datalim")
    _share_limits(axes)
    return errors


# --------------------------------------------------------------------------- wifislam pdr


def plot_pdr_tracks(tracks, truths=None, names=None, title: str | None = None,
                    floors=None) -> Figure:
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
    floors : optional list of (k_w,) arrays (or None), one per track: the floor number at each
        of the track's instants (NaN where unknown). When the aligned points are on two or more
        floors, the aligned panel becomes one panel per floor (ascending, titled "floor k: ..."
        and sharing their limits), each with the stretches of the tracks on that floor; points
        on no known floor are left out (the legend says how many). The left panel stays one.
    """
    tracks = [_points("tracks", t) for t in tracks]
    if not tracks:
        raise FigureInputError("plot_pdr_tracks needs at least one track")
    if truths is not None and len(truths) != len(tracks):
        raise FigureInputError(f"{len(truths)} truths for {len(tracks)} tracks")
    if names is not None and len(names) != len(tracks):
        raise FigureInputError(f"{len(names)} names for {len(tracks)} tracks")
    if floors is not None and len(floors) != len(tracks):
        raise FigureInputError(f"{len(floors)} floor arrays for {len(tracks)} tracks")
    floor_of = [None if floors is None or floors[k] is None
                else _floor_values(floors[k], len(xy)) for k, xy in enumerate(tracks)]
    key = walk_key(range(len(tracks)), names)
    aligned, errors = _rigid_alignments(tracks, truths)
    with_truth = any(a is not None for a in aligned)
    drawn = [(f, a[2]) for f, a in zip(floor_of, aligned) if f is not None and a is not None]
    by_floor = _floors_drawn(np.concatenate([f for f, _ in drawn]),
                             np.concatenate([ok for _, ok in drawn])) if drawn else []
    fig, axes = _new_figure((1 + max(1, len(by_floor))) if with_truth else 1)
    _draw_pdr_tracks(axes[0], tracks, key)
    handles = [Line2D([], [], ls="none", marker="o", color="0.35", ms=4, label="start")]
    if with_truth and by_floor:
        _pdr_panels_by_floor(axes[1:], aligned, floor_of, by_floor, key, errors, handles)
    elif with_truth:
        _pdr_panel(axes[1], aligned, key, errors, handles)
    key.key(fig, axes, errors if with_truth else None,
            _RIGID_ERROR_NOTE if with_truth else None)  # fmt: skip
    _figure_legend(fig, handles)
    if title:
        fig.suptitle(title, fontsize=_TITLE_SIZE + 1)
    return fig


def _rigid_alignments(tracks: list, truths) -> tuple[list, np.ndarray]:
    """Each track (k_w, 2) rigidly aligned onto its truth (rotation and translation, no
    scale), over the rows finite in both: (per track (aligned (k_w, 2), truth (k_w, 2), those
    rows (k_w,) bool) or None where there is no truth or fewer than 2 such rows, each track's
    rmse after the alignment (metres, NaN: none))."""
    from ...evaluation.metrics import umeyama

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
    return aligned, errors


def _draw_pdr_tracks(ax, tracks: list, key) -> None:
    """The left panel of :func:`plot_pdr_tracks`: each track (k_w, 2) metres, from its own
    start at (0, 0), in its walk's colour with its start marked."""
    for k, xy in enumerate(tracks):
        ax.plot(xy[:, 0], xy[:, 1], color=key.colors[k], lw=1.3)
        ax.plot(xy[:1, 0], xy[:1, 1], "o", color=key.colors[k], ms=4)
    if key.many:
        key.number_walks(ax, tracks, at="end")
    _labels(ax, "dead-reckoning tracks (each from 0, 0)", "east (m)", "north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax)


def _draw_rigid_stretch(ax, tr: np.ndarray, al: np.ndarray, key, k: int) -> None:
    """One stretch of track ``k`` in an aligned panel: its truth ``tr`` dashed in the walk's
    colour lighter, under the aligned track ``al`` ((m, 2) metres) with its start marked."""
    ax.plot(tr[:, 0], tr[:, 1], ls="--", color=key.truth_color(k), lw=_TRUTH_LW, zorder=2)
    ax.plot(al[:, 0], al[:, 1], color=key.colors[k], lw=1.1, zorder=3)
    ax.plot(al[:1, 0], al[:1, 1], "o", color=key.colors[k], ms=4, zorder=4)


def _finish_rigid_panel(ax, head: str, key, errors: np.ndarray, scope: str = "") -> None:
    """Title an aligned panel ``head`` (one walk: with its rmse, metres, and ``scope``, as
    no key carries it), label its axes in metres, equal aspect."""
    if key.n == 1:  # no key to carry the error
        head += f"\nrmse {errors[0]:.2f} m{scope}"
    _labels(ax, head, "x (m)", "y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax)


def _rigid_truth_handle(key) -> Line2D:
    """The legend entry of the dashed truth in the aligned panels."""
    return _line_handle(_TRUTH_LABEL if key.n > 1 else "ground truth (dashed)",
                        color=_LINE_GREY, lw=_TRUTH_LW, ls="--")  # fmt: skip


def _pdr_panel(ax, aligned: list, key, errors: np.ndarray, handles: list) -> None:
    """The one aligned panel of :func:`plot_pdr_tracks` (on ``ax``): each aligned track over
    its truth (``aligned`` from :func:`_rigid_alignments`); appends to ``handles``."""
    starts = []
    for k, entry in enumerate(aligned):
        if entry is None:
            starts.append(None)
            continue
        al, truth, ok = entry
        _draw_rigid_stretch(ax, truth[ok], al, key, k)
        starts.append(al)
    if key.many:
        key.number_walks(ax, starts)
    _finish_rigid_panel(ax, "rigidly aligned to the ground truth", key, errors)
    handles.append(_rigid_truth_handle(key))


def _pdr_panels_by_floor(axes, aligned, floor_of, floors, key, errors, handles) -> None:
    """The aligned panel of :func:`plot_pdr_tracks`, one per floor of ``floors`` (on ``axes``);
    appends to ``handles``."""
    for ax, f in zip(axes, floors):
        starts = []
        for k, entry in enumerate(aligned):
            runs = ([] if entry is None or floor_of[k] is None
                    else _runs(entry[2] & (floor_of[k] == f)))
            starts.append(entry[0][runs[0]] if runs else None)
            for r in runs:
                _draw_rigid_stretch(ax, entry[1][r], entry[0][r], key, k)
        if key.many:
            key.number_walks(ax, starts)
        _finish_rigid_panel(ax, f"floor {f}: rigidly aligned to the ground truth", key, errors,
                            " (all floors)")  # fmt: skip
    _share_limits(axes)
    handles.append(_rigid_truth_handle(key))
    unknown = sum(int(np.sum(a[2] & np.isnan(f))) for a, f in zip(aligned, floor_of)
                  if a is not None and f is not None)
    if unknown:
        points = f"{unknown} point{'s' if unknown != 1 else ''}"
        handles.append(Line2D([], [], ls="none", label=f"{points} on no known floor: not drawn"))
