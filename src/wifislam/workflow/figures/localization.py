"""Localized scans against their ground truth (``localization.png`` of ``wifislam evaluate``)."""

from __future__ import annotations

import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ...evaluation.metrics import error_cdf
from ._base import (
    FigureInputError, _LEGEND_SIZE, _LINE_GREY, _TITLE_SIZE, _TRUTH_COLOR, _draw_path,
    _finite_rows, _labels, _line_handle, _new_figure, _points, _segment_ids, _vector,
    _walk_rows,
)

_ESTIMATE_COLOR = "tab:blue"

# --------------------------------------------------------------------------- wifislam evaluate


def plot_localization(estimate, truth, errors=None, title: str | None = None,
                      segment=None, position_source: str | None = None,
                      placed=None) -> Figure:
    """Localized scans against their ground truth (left) and the CDF of their errors (right).

    Parameters
    ----------
    estimate : (n, 2) array
        Estimated position of each scan (metres); NaN rows are scans that could not be placed
        and are skipped.
    truth : (n, 2) array
        Ground-truth position of each scan (metres; NaN rows: scans without one), drawn as the
        walked path (one line per walk) with a thin grey line from each estimate to its truth.
    errors : (n,) array, optional
        Localization error of each scan (metres); defaults to the distance between estimate and
        truth. Non-finite entries (and unplaced scans) are left out of the CDF.
    title : str, optional
        Figure title.
    segment : (n,) int array, optional
        Walk index of each scan: the truth path is drawn per walk (no line between walks).
    position_source : str, optional
        What an estimate is (``Localization.position_source``, e.g. "nearest training scan's
        ground truth"), named in the legend as "estimate: ...".
    placed : (n,) bool array, optional
        The scans the model placed on its map (``Localization.placed``); a placed scan may
        still have no position (NaN ``estimate``: e.g. its nearest training scan has no ground
        truth). Default: the scans with a finite estimate.

    The panel's title counts the scans as the command line does: "(k of n placed" (or "(n
    placed" when all are), then ", m scored against ground truth)" when only m of them have
    both a position and a truth; a second line says how many placed scans have no position.
    Scans with a position but no truth are drawn as hollow markers; the error CDF has the m
    scans with both.
    """
    est = _points("estimate", estimate)
    tr = _points("truth", truth)
    if est.shape != tr.shape:
        raise FigureInputError(f"estimate has shape {est.shape}, truth has {tr.shape}")
    n = est.shape[0]
    seg = _segment_ids(segment, n)
    located = _finite_rows(est)
    if placed is None:
        placed = located
    else:
        placed = np.asarray(placed, dtype=bool).ravel()
        if placed.shape != (n,):
            raise FigureInputError(f"placed must have shape ({n},), got {placed.shape}")
        placed = placed | located  # a scan with a position was placed
    scored = located & _finite_rows(tr)
    if not np.any(scored):
        raise FigureInputError("no scan has both a finite estimate and a finite truth")
    if errors is None:
        err = np.linalg.norm(est - tr, axis=1)
    else:
        err = _vector("errors", errors, n)
    err = err[scored & np.isfinite(err)]
    if err.size == 0:
        raise FigureInputError("errors has no finite value at a placed scan")

    fig, (ax, ax_cdf) = _new_figure(2, width=10.0, height=4.6)
    ok_truth = _finite_rows(tr)
    _draw_path(ax, tr[ok_truth], _TRUTH_COLOR, None, lw=1.0,
               walks=_walk_rows(seg[ok_truth]), ms=4)  # fmt: skip
    links = np.stack([est[scored], tr[scored]], axis=1)  # (k, 2 ends, 2 coordinates)
    ax.add_collection(LineCollection(links, colors=_LINE_GREY, linewidths=0.6, zorder=2))
    ax.scatter(est[scored, 0], est[scored, 1], s=10, color=_ESTIMATE_COLOR, lw=0, zorder=5)
    unscored = located & ~scored
    if unscored.any():
        ax.scatter(est[unscored, 0], est[unscored, 1], s=12, facecolors="none",
                   edgecolors=_ESTIMATE_COLOR, lw=0.8, zorder=5)  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.autoscale_view()
    k, m = int(placed.sum()), int(scored.sum())
    head = f"localized scans ({k} of {n} placed" if k < n else f"localized scans ({n} placed"
    head += f", {m} scored against ground truth)" if m < k else ")"
    no_position = int((placed & ~located).sum())
    if no_position:
        head += f"\n{no_position} without a position" + (
            f" ({position_source} unknown)" if position_source else "")
    _labels(ax, head, "x (m)", "y (m)")
    dot = {"ls": "none", "marker": "o", "ms": 4, "color": _ESTIMATE_COLOR}
    handles = [
        _line_handle("ground truth path", lw=1.0),
        Line2D([], [], label="estimate" + (f": {position_source}" if position_source else ""),
               **dot),
    ]
    if unscored.any():
        handles.append(Line2D([], [], mfc="none", label="estimate of a scan without ground truth",
                              **dot))  # fmt: skip
    handles.append(_line_handle("estimate to its truth", color=_LINE_GREY, lw=0.8))
    ax.legend(handles=handles, fontsize=_LEGEND_SIZE, loc="best", framealpha=0.85)

    xs, fs = error_cdf(err)
    ax_cdf.step(np.r_[min(0.0, float(xs[0])), xs], np.r_[0.0, fs], where="post",
                color=_ESTIMATE_COLOR, lw=1.6, label="error CDF")  # fmt: skip
    median, mean = float(np.median(err)), float(np.mean(err))
    ax_cdf.axvline(median, color="tab:red", ls="--", lw=1.0, label=f"median {median:.2f} m")
    ax_cdf.axvline(mean, color="0.3", ls=":", lw=1.2, label=f"mean {mean:.2f} m")
    ax_cdf.set_ylim(0, 1.02)
    ax_cdf.set_xlim(left=min(0.0, float(xs[0])))
    ax_cdf.legend(fontsize=_LEGEND_SIZE, loc="lower right", framealpha=0.85)
    _labels(ax_cdf, f"error CDF of {err.size} scans with ground truth", "error (m)",
            "fraction of scans")  # fmt: skip
    if title:
        fig.suptitle(title, fontsize=_TITLE_SIZE + 1)
    return fig
