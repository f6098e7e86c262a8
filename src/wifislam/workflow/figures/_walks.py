"""The walks of a multi-walk figure: short unique names, one colour each, and their key.

A figure of several walks gives each walk a colour: matplotlib's tab10 for up to
:data:`_MAX_NAMED_WALKS` walks, named in a legend; more walks take evenly spaced colours of a
continuous colour map and are named on a colour bar with one labelled band per walk, each walk's
number also written at its start point (neighbouring colours of the map look alike; the number
tells them apart). A walk's ground truth is drawn dashed in a lighter version of its colour, so
that each truth pairs with its estimate.

Walk names are the trace's segment names cut to what tells them apart (:func:`short_walk_names`):
the prefix and suffix common to all are dropped and named once (the key's title), and names
still longer than :data:`_NAME_WIDTH` are cut to the shortest head or tail that is unique.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib import patheffects
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm, to_rgb

from ._base import (
    FigureInputError, _LABEL_SIZE, _LEGEND_SIZE, _TICK_SIZE, _line_handle, _method_color,
)

#: Walks named in a legend; more are named on a colour bar "walk" and numbered at their start.
_MAX_NAMED_WALKS = 10
#: Names longer than this (after the common prefix and suffix are dropped) are cut further.
_NAME_WIDTH = 16
#: Colour map of many walks: walk k of n at ``0.05 + 0.9 k / (n - 1)`` (its darkest and
#: lightest ends left out).
_WALK_CMAP = "turbo"
#: How far a walk's ground truth is blended towards white from the walk's colour.
_TRUTH_LIGHTEN = 0.5
_ELLIPSIS = "\u2026"
#: Characters per line of the title of a walk legend (beside the panels).
_TITLE_WIDTH = 28
#: Characters per line of the (vertical) label of a walk colour bar.
_CBAR_TITLE_WIDTH = 48
_NUMBER_HALO = [patheffects.withStroke(linewidth=2.2, foreground="white")]


def _common_prefix_length(names: Sequence[str]) -> int:
    """Length of the prefix common to all ``names``, never cutting a run of digits in two and
    leaving at least one character of every name."""
    limit = min(len(s) for s in names) - 1
    k = 0
    while k < limit and all(s[k] == names[0][k] for s in names):
        k += 1
    # "Trial0" + "1", "Trial0" + "2": keep the number whole ("01", "02")
    while k > 0 and names[0][k - 1].isdigit() and any(s[k].isdigit() for s in names):
        k -= 1
    return k


def _unique_cut(rest: Sequence[str], width: int) -> list[str] | None:
    """The shortest heads ("abc…") or tails ("…xyz") of ``rest``, 3 to ``width`` characters,
    that are all different; None when no such length exists."""
    for k in range(3, width):
        for tail in (True, False):  # a tail first: ids often end in a counter
            parts = [s[-k:] if tail else s[:k] for s in rest]
            if len(set(parts)) == len(parts):
                return [s if len(s) <= k else (_ELLIPSIS + p if tail else p + _ELLIPSIS)
                        for p, s in zip(parts, rest)]
    return None


def short_walk_names(names: Sequence[str], width: int = _NAME_WIDTH) -> tuple[list[str], str]:
    """Short names of the walks ``names``, unique whenever the names are, and what was dropped.

    Returns ``(short, common)``. The prefix and the suffix common to all names are dropped (a
    number is kept whole: "Trial01", "Trial02" give "01", "02"); names still longer than
    ``width`` are cut to the shortest tail (then head) of at least 3 characters that tells them
    all apart, marked by an ellipsis ("…a5ab"), else to their first and last characters.
    Repeated names are not stripped and stay apart as "name (k)" (k the position, from 1).
    ``common`` describes what all names share, e.g. ``"IPIN2023_T3_TrainingTrial03_repetition…"``
    (empty when nothing was dropped).
    A single name is only cut to ``width``, with no common part.
    """
    names = [str(s) for s in names]
    if not names:
        return [], ""
    common = ""
    rest = list(names)
    if len(set(names)) == len(names) > 1 and min(len(s) for s in names) > 1:
        p = _common_prefix_length(names)
        rev = [s[p:][::-1] for s in names]
        q = _common_prefix_length(rev) if min(len(s) for s in rev) > 1 else 0
        rest = [s[p:len(s) - q] for s in names]
        if p or q:
            common = names[0][:p] + _ELLIPSIS + (names[0][len(names[0]) - q:] if q else "")
    if max(len(s) for s in rest) > width:
        cut = _unique_cut(rest, width) if len(set(rest)) == len(rest) else None
        if cut is None:
            head = (width - 1) // 2
            cut = [s if len(s) <= width else s[:head] + _ELLIPSIS + s[-(width - 1 - head):]
                   for s in rest]
        rest = cut
    if len(set(rest)) < len(rest):
        seen = {s: rest.count(s) for s in rest}
        rest = [f"{s} ({k + 1})" if seen[s] > 1 else s for k, s in enumerate(rest)]
    return rest, common


def _wrap_name(text: str, width: int) -> list[str]:
    """``text`` on lines of at most ``width`` characters, broken after a "_", "-", "." or
    space where one falls in the last two thirds of a line."""
    lines = []
    while len(text) > width:
        cut = max(text.rfind(c, width // 3, width) for c in "_-. ")
        cut = width if cut < 0 else cut + 1
        lines.append(text[:cut])
        text = text[cut:]
    return lines + ([text] if text else [])


def lighter(color, amount: float = _TRUTH_LIGHTEN) -> tuple:
    """``color`` blended towards white by ``amount`` (0: unchanged, 1: white), as RGB."""
    rgb = np.asarray(to_rgb(color))
    return tuple(rgb + (1.0 - rgb) * amount)


@dataclasses.dataclass(frozen=True)
class WalkKey:
    """The walks of a figure in drawing order: their segment ids, short names and colours.

    ``common`` is what all the walks' names share (see :func:`short_walk_names`). ``many`` is
    True above :data:`_MAX_NAMED_WALKS` walks: then the colours come from a continuous map, the
    names go on a colour bar (:meth:`colorbar`) and each walk's number (``k + 1``) at its start
    (:meth:`number_walks`); else the names go in a legend (:meth:`handles`).
    """

    ids: tuple
    names: tuple
    colors: tuple
    common: str = ""

    @property
    def n(self) -> int:
        return len(self.ids)

    @property
    def many(self) -> bool:
        return self.n > _MAX_NAMED_WALKS

    def truth_color(self, k: int):
        """The colour of walk ``k``'s ground truth: its colour, lighter."""
        return lighter(self.colors[k])

    def title(self, errors_note: str | None = None, width: int | None = None) -> str:
        """The key's title: "walk" with the common part of the names and what an error is;
        with ``width``, on lines of about that many characters."""
        if not width:
            head = "walk" + (f" ({self.common})" if self.common else "")
            return head + (f", {errors_note}" if errors_note else "")
        lines = _wrap_name("walk " + self.common if self.common else "walk", width)
        return "\n".join(lines + ([errors_note] if errors_note else []))

    def labels(self, errors=None) -> list[str]:
        """One label per walk: its name (its number first when there are many), and its error
        in metres when ``errors`` (one per walk, NaN: none) is given."""
        out = []
        for k, name in enumerate(self.names):
            label = f"{k + 1} {name}" if self.many else name
            if errors is not None and np.isfinite(errors[k]):
                label += f": {float(errors[k]):.1f} m"
            out.append(label)
        return out

    def handles(self, errors=None, ls: str = "-") -> list:
        """Legend lines, one per walk in its colour (for :data:`_MAX_NAMED_WALKS` walks or
        fewer)."""
        return [_line_handle(label, color=c, ls=ls)
                for label, c in zip(self.labels(errors), self.colors)]

    def colorbar(self, fig, axes, errors=None, errors_note: str | None = None):
        """A colour bar beside ``axes`` with one band per walk, each labelled with the walk's
        number, name and error; titled by :meth:`title`."""
        cmap = matplotlib.colors.ListedColormap(list(self.colors))
        norm = BoundaryNorm(np.arange(0.5, self.n + 1.5), self.n)
        cbar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=axes, shrink=0.95,
                            pad=0.01, aspect=40)  # fmt: skip
        step = max(1, math.ceil(self.n / 40))  # at most 40 labels
        ticks = np.arange(1, self.n + 1)[::step]
        cbar.set_ticks(ticks, labels=[self.labels(errors)[t - 1] for t in ticks])
        cbar.ax.tick_params(labelsize=_TICK_SIZE - (2 if self.n > 20 else 1), length=2)
        cbar.ax.invert_yaxis()  # walk 1 at the top, as in a legend
        cbar.set_label(self.title(errors_note, width=_CBAR_TITLE_WIDTH), fontsize=_LABEL_SIZE - 1)
        return cbar

    def number_walks(self, ax, paths: Sequence, at: str = "start") -> None:
        """Write each walk's number beside its first point (``at="start"``) or its last
        (``"end"``); ``paths[k]`` holds walk k's (m, 2) points, or None."""
        for k, xy in enumerate(paths):
            if xy is None or len(xy) == 0:
                continue
            ax.annotate(str(k + 1), xy[0 if at == "start" else -1], textcoords="offset points",
                        xytext=(3, 3), fontsize=_LEGEND_SIZE - 1, color=self.colors[k],
                        fontweight="bold", path_effects=_NUMBER_HALO, zorder=6,
                        gid="walk number")  # fmt: skip

    def key(self, fig, axes, errors=None, errors_note: str | None = None) -> None:
        """Name the walks (two or more): a legend right of the panels, titled by
        :meth:`title` (a few walks), or a colour bar beside ``axes`` (many)."""
        if self.n <= 1:
            return
        if self.many:
            self.colorbar(fig, axes, errors, errors_note)
        else:
            leg = fig.legend(handles=self.handles(errors), loc="outside right upper",
                             fontsize=_LEGEND_SIZE, frameon=False,
                             title=self.title(errors_note, width=_TITLE_WIDTH))  # fmt: skip
            leg.get_title().set_fontsize(_LEGEND_SIZE)


def walk_key(walk_ids: Sequence[int], segment_names=None) -> WalkKey:
    """The :class:`WalkKey` of the walks ``walk_ids`` (segment ids, in drawing order).

    ``segment_names[id]`` names walk ``id`` (shortened by :func:`short_walk_names` over the
    walks drawn); without names the walks are "walk 1", "walk 2", ... Raises
    :class:`FigureInputError` when an id has no name.
    """
    walk_ids = [int(w) for w in walk_ids]
    if segment_names is None:
        names, common = [f"walk {w + 1}" for w in walk_ids], ""
    else:
        all_names = list(segment_names)
        if walk_ids and max(walk_ids) >= len(all_names):
            raise FigureInputError(
                f"segment_names has {len(all_names)} names, segment refers to walk "
                f"{max(walk_ids)}"
            )
        names, common = short_walk_names([all_names[w] for w in walk_ids])
    return WalkKey(tuple(walk_ids), tuple(names), tuple(walk_colors(len(walk_ids))), common)


def walk_colors(n_walks: int) -> list:
    """One colour per walk: tab10 for up to :data:`_MAX_NAMED_WALKS` walks, else evenly spaced
    colours of :data:`_WALK_CMAP`."""
    if n_walks <= _MAX_NAMED_WALKS:
        return [_method_color(k) for k in range(n_walks)]
    cmap = matplotlib.colormaps[_WALK_CMAP]
    return [cmap(0.05 + 0.9 * k / (n_walks - 1)) for k in range(n_walks)]
