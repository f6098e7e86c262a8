"""Curves: the objective per iteration and error CDFs."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ...evaluation.metrics import error_cdf
from ._base import FigureInputError, _LEGEND_SIZE, _TICK_SIZE, _labels, _method_style, _new_figure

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
