"""The one nearest-neighbour search in latent space (numpy and scipy only, cheap to import).

Localization (:meth:`.base.LatentModel.localize`, the DGLVM paper's section 5 protocol) and the
evaluation's :func:`wifislam.evaluation.metrics.nearest_neighbour_positions` both place a point at
its nearest training latent point, with distances

    d(a, b)^2 = sum_k w_k (a_k - b_k)^2

where ``w`` are the *metric weights*: weights of the squared differences (ARD relevances,
``1 / lengthscale^2``, for the GP models; None = all 1, Euclidean). Ties go to the lowest
training index. The distances are computed in blocks of test points, so memory stays bounded
(``_CHUNK_ELEMENTS`` distances at a time) whatever the sizes.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

__all__ = ["nearest_points"]

#: at most this many (test, training) distances are held at once
_CHUNK_ELEMENTS = 4_000_000


def nearest_points(train, test, metric_weights=None) -> np.ndarray:
    """(m,) index of the nearest row of ``train`` (n, q) for each row of ``test`` (m, q).

    ``metric_weights`` (q,) non-negative (see the module docstring); the inputs are not
    validated here (finite arrays, n >= 1).
    """
    train = np.asarray(train, dtype=float)
    test = np.asarray(test, dtype=float)
    if metric_weights is not None:
        root = np.sqrt(np.asarray(metric_weights, dtype=float).ravel())
        train = train * root
        test = test * root
    n, m = train.shape[0], test.shape[0]
    index = np.empty(m, dtype=np.intp)
    chunk = max(1, _CHUNK_ELEMENTS // n)  # test rows per block, bounding the (b, n) distances
    for start in range(0, m, chunk):
        d2 = cdist(test[start : start + chunk], train, "sqeuclidean")  # (b, n)
        index[start : start + chunk] = np.argmin(d2, axis=1)
    return index
