"""Figures of the DGLVM paper and of ``wifislam fit``, drawn from plain numpy arrays.

Every function builds a fresh :class:`matplotlib.figure.Figure` with the object API and an Agg
canvas (no pyplot, so no global figure state and no GUI backend), and returns it. Write it with
:func:`save_figure`, which stores the PNG atomically and releases the figure.

=============================  ===========================================================
:func:`plot_signal_map`        paper fig. 1: GP signal-strength map of one access point,
                               optionally its predictive std, with the walked path in black
                               (a line per walk), faded where the predictive sd is large
:func:`plot_latent_panels`     paper fig. 2: latent points, one panel per prior setting,
                               coloured by time, optionally with sqrt-variance ellipses
:func:`plot_aligned_trajectories`  paper fig. 3: each method's aligned trajectory over the
                               ground truth, plus a ground-truth-only panel
:func:`plot_method_errors`     paper fig. 4: mean localization error per method, std bars
:func:`plot_trajectory`        ``wifislam fit``: latent trajectory, and its alignment
:func:`plot_pdr_tracks`        ``wifislam pdr``: dead-reckoning tracks, aligned to the truth
:func:`plot_objective_history` the ELBO (or any objective) per iteration
:func:`plot_error_cdf`         empirical CDFs of localization errors
:func:`plot_localization`      ``wifislam evaluate``: localized scans against ground truth,
                               and their error CDF
=============================  ===========================================================

The two dimensions of a 2-D latent map are called z1 and z2 everywhere (axis labels default to
them). A trace of several walks (*segments*: ``segment`` gives the walk index of each scan) is
drawn as one line per walk, never with a line from one walk's end to the next walk's start.
Scans on several floors (``floor``: ``ScanTrace.floor``) are drawn one panel per floor by
:func:`plot_trajectory` and :func:`plot_pdr_tracks`, titled "floor k"; one floor, one frame.

Rows with NaN or infinite coordinates are dropped (with their times / variances); inputs left
empty, or of the wrong shape, raise :class:`FigureInputError` (a ``ValueError``).

The modules, by subject: :mod:`.signal_maps`, :mod:`.paper` (figs. 2-4), :mod:`.trajectory`
(``wifislam fit`` and ``wifislam pdr``), :mod:`.curves`, :mod:`.localization`; the shared helpers
in ``_base`` and ``_walks``.
"""

from ._base import FigureInputError, save_figure
from .curves import plot_error_cdf, plot_objective_history
from .localization import plot_localization
from .paper import plot_aligned_trajectories, plot_latent_panels, plot_method_errors
from .signal_maps import plot_signal_map
from .trajectory import plot_pdr_tracks, plot_trajectory

__all__ = [
    "FigureInputError",
    "save_figure",
    "plot_signal_map",
    "plot_latent_panels",
    "plot_aligned_trajectories",
    "plot_method_errors",
    "plot_trajectory",
    "plot_pdr_tracks",
    "plot_objective_history",
    "plot_error_cdf",
    "plot_localization",
]
