"""When a latent map is degenerate: nearly every scan in one spot (:func:`map_collapse`)."""

from __future__ import annotations

import numpy as np

__all__ = ["map_collapse", "COLLAPSE_RELATIVE", "COLLAPSE_METRES", "COLLAPSE_SHARE"]

#: a latent map has collapsed when nearly all its scans (:data:`COLLAPSE_SHARE`) lie closer to one
#: point than this fraction of the spread the latent models start from: every initialisation
#: (PCA, Isomap, an init array) is scaled to unit variance per dimension, RMS distance sqrt(q)
#: from its centre
COLLAPSE_RELATIVE = 1e-6
#: a map in metres has collapsed when nearly all its scans lie within this many metres of one point
COLLAPSE_METRES = 0.01
#: the share of the scans that "nearly all" means (a walk that stands still for half its scans
#: still gives a map)
COLLAPSE_SHARE = 0.9


def map_collapse(latent, in_metres: bool) -> str | None:
    """Why the map ``latent`` (n, q) is degenerate, or None when it is not.

    It is degenerate when :data:`COLLAPSE_SHARE` of its (finite) scans lie within a radius of
    one point (their coordinate-wise median): :data:`COLLAPSE_METRES` for a map in metres, else
    :data:`COLLAPSE_RELATIVE` times sqrt(q), the spread a latent fit starts from. Such a map gives
    every scan (nearly) the same place: its positions and errors mean nothing.
    """
    X = np.asarray(latent, float)
    X = X[np.isfinite(X).all(axis=1)]
    if X.ndim != 2 or len(X) < 2:
        return None
    radius = float(np.quantile(np.linalg.norm(X - np.median(X, axis=0), axis=1), COLLAPSE_SHARE))
    share = f"{COLLAPSE_SHARE:.0%} of the {len(X):,} scans lie within"
    if in_metres:
        if radius >= COLLAPSE_METRES:
            return None
        where = f"{share} {100 * radius:.2g} cm of one point"
    else:
        start = float(np.sqrt(X.shape[1]))
        if radius >= COLLAPSE_RELATIVE * start:
            return None
        where = (f"{share} {radius:.2g} of one point, where the fit started from a spread of "
                 f"{start:.3g}")
    return (f"the map collapsed to a point: the scans carry no signal differences ({where}); "
            "its positions and errors are meaningless")
