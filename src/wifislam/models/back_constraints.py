"""Back constraints: latent means as a smooth function of the signals (signal -> location).

Ferris, Fox and Lawrence (2007) constrain the GPLVM so that scans with similar signals get similar
locations, by writing the latent points as a kernel regression on the signals (Lawrence and
Quinonero-Candela 2006):

    mu = K_y(Y, Y_train) A,      K_y(y, y') = exp(-||y - y'||^2 / (2 w^2)),

with the weights ``A`` (n, q) optimised instead of ``mu``. ``w`` is fixed before fitting by the
median heuristic (median pairwise signal distance of the training scans times ``width_factor``).
New scans get their constrained latent point directly: ``mu* = K_y(Y*, Y_train) A``.
Missing readings (NaN) are compared over the APs both scans heard, rescaled to all APs.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["KernelBackConstraint", "signal_sq_distances", "nearest_signal"]


def signal_sq_distances(Y1, Y2):
    """Squared Euclidean distances (n1, n2) between signal rows; NaN-aware (see module doc)."""
    Y1 = np.asarray(Y1, float)
    Y2 = np.asarray(Y2, float)
    if not (np.isnan(Y1).any() or np.isnan(Y2).any()):
        d = (Y1**2).sum(1)[:, None] + (Y2**2).sum(1)[None, :] - 2 * Y1 @ Y2.T
        return np.maximum(d, 0.0)
    M1, M2 = ~np.isnan(Y1), ~np.isnan(Y2)
    A, B = np.where(M1, Y1, 0.0), np.where(M2, Y2, 0.0)
    both = M1.astype(float) @ M2.T.astype(float)
    d = (A**2) @ M2.T + M1 @ (B**2).T - 2 * A @ B.T
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(both > 0, d * Y1.shape[1] / both, np.inf)
    return np.maximum(d, 0.0)


def nearest_signal(Y, Y_train) -> np.ndarray:
    """(k,) index of the training scan nearest to each row of Y in signal space (NaN-aware; a
    scan sharing no AP with any training scan gets index 0). The start point of test-time
    inference."""
    d = signal_sq_distances(Y, Y_train)
    return np.argmin(np.where(np.isfinite(d), d, np.inf), axis=1)


@dataclasses.dataclass
class KernelBackConstraint:
    """RBF kernel regression from signals to latent means.

    Parameters
    ----------
    width_factor : multiplier of the median pairwise signal distance giving the kernel width w.
    """

    width_factor: float = 1.0
    width_: float | None = None
    Y_train_: np.ndarray | None = None

    def fit(self, Y) -> "KernelBackConstraint":
        Y = np.asarray(Y, float)
        d = signal_sq_distances(Y, Y)
        off = d[~np.eye(len(Y), dtype=bool) & np.isfinite(d)]
        med = float(np.sqrt(np.median(off))) if off.size else 1.0
        self.width_ = max(med, 1e-6) * self.width_factor
        self.Y_train_ = Y
        return self

    def features(self, Y) -> np.ndarray:
        """K_y(Y, Y_train) (k, n); rows for scans sharing no AP are zero."""
        d = signal_sq_distances(Y, self.Y_train_)
        K = np.exp(-0.5 * d / self.width_**2)
        return np.where(np.isfinite(K), K, 0.0)

    def initial_weights(self, K, mu0, ridge: float = 1e-3) -> np.ndarray:
        """Weights A with K A ~= mu0 (ridge least squares), to start from a given embedding."""
        n = K.shape[0]
        return np.linalg.solve(K.T @ K + ridge * np.eye(n), K.T @ mu0)
