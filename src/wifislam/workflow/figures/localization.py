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
