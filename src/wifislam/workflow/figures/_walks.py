"""Names, colours and the colour bar of the walks of a multi-walk trace."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib
import numpy as np
from matplotlib.cm import ScalarMappable
from matplotlib.colors import BoundaryNorm
from matplotlib.ticker import MaxNLocator

from ._base import FigureInputError, _colorbar, _method_color, _shorten


#: Walks named in a legend; more are told apart by a colour bar "walk".
_MAX_NAMED_WALKS = 10


def _walk_names(walk_ids: Sequence[int], segment_names) -> list[str]:
    """Legend names of the walks: ``segment_names[id]`` (shortened), else "walk k"."""
    if segment_names is None:
        return [f"walk {w + 1}" for w in walk_ids]
    names = list(segment_names)
    if walk_ids and max(walk_ids) >= len(names):
        raise FigureInputError(
            f"segment_names has {len(names)} names, segment refers to walk {max(walk_ids)}"
        )
    return [_shorten(names[w]) for w in walk_ids]


def _walk_colors(n_walks: int) -> list:
    """One colour per walk: tab10 for a few walks, a continuous colour map for many."""
    if n_walks <= _MAX_NAMED_WALKS:
        return [_method_color(k) for k in range(n_walks)]
    cmap = matplotlib.colormaps[_WALK_CMAP]
    return [cmap(k / (n_walks - 1)) for k in range(n_walks)]


#: Colour map of many walks (walk k of n at k / (n - 1)); read off the colour bar "walk".
_WALK_CMAP = "turbo"


def _walk_colorbar(fig, ax, n_walks: int) -> None:
    """A colour bar with one band per walk, labelled "walk" (1 .. n_walks)."""
    cmap = matplotlib.colormaps[_WALK_CMAP].resampled(n_walks)
    norm = BoundaryNorm(np.arange(0.5, n_walks + 1.5), n_walks)
    cbar = _colorbar(fig, ScalarMappable(norm=norm, cmap=cmap), ax, "walk")
    cbar.ax.yaxis.set_major_locator(MaxNLocator(nbins=8, integer=True))
