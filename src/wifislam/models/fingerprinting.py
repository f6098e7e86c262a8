"""Labelled fingerprinting references: localizers trained *with* ground-truth positions.

These are not WiFi-SLAM (they need position labels for the training scans); they give the ceiling
that a label-free latent map can be compared with. Both follow scikit-learn conventions
(constructor stores parameters, ``fit`` returns ``self`` and sets attributes ending in ``_``),
and, like the latent models, raise :class:`~wifislam.errors.NotFittedError` when used unfitted.

* :class:`KNNFingerprinting`: RADAR-style nearest neighbours in signal space (Bahl and
  Padmanabhan 2000): the estimate is the mean of the positions of the ``k`` training scans whose
  preprocessed signal vectors are closest (Euclidean).
* :class:`GPRegressionFingerprinting`: Gaussian-process regression from the signal vector to the
  position (both coordinates share one kernel, an RBF plus white noise, with normalised targets).

On the UW robot data (train = lap 1, test = lap 2, ``uw-classic`` preprocessing) kNN gives
2.58 m (k = 1) and 2.23 m (k = 5) mean error and the isotropic GP 2.50 m.
Note that kNN with ``k = 1`` is exactly what the nearest-neighbour evaluation protocol
(:func:`wifislam.evaluation.nearest_neighbour_positions`) gives for the identity "embedding" of
the signals: any latent map that merely preserves signal neighbourhoods scores the same.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel
from sklearn.neighbors import KNeighborsRegressor

from ..errors import WifiSlamError
from .base import check_fitted

__all__ = ["KNNFingerprinting", "GPRegressionFingerprinting"]


def _check_signals(Y, name: str = "Y") -> np.ndarray:
    """(n, p) finite float array; NaN signals (``nan-floor`` preprocessing) are refused."""
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2:
        raise WifiSlamError(f"{name} must be a 2-D (scans x APs) array, got shape {Y.shape}")
    if not np.all(np.isfinite(Y)):
        raise WifiSlamError(
            f"{name} contains NaN or infinite values; fingerprinting needs complete signals "
            "(use a preprocessing that fills absent APs, e.g. 'uw-classic')"
        )
    return Y


def _check_training(Y, positions) -> tuple[np.ndarray, np.ndarray]:
    Y = _check_signals(Y)
    positions = np.asarray(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[0] != Y.shape[0]:
        raise WifiSlamError(
            f"positions must have shape ({Y.shape[0]}, 2), got {positions.shape}"
        )
    if not np.all(np.isfinite(positions)):
        raise WifiSlamError("positions contain NaN; drop the scans without ground truth first")
    return Y, positions


def _check_new(Y_new, n_features: int) -> np.ndarray:
    Y_new = _check_signals(Y_new, "Y_new")
    if Y_new.shape[1] != n_features:
        raise WifiSlamError(
            f"Y_new has {Y_new.shape[1]} APs but the model was fitted on {n_features}"
        )
    return Y_new


class KNNFingerprinting(BaseEstimator):
    """k-nearest-neighbour fingerprinting in signal space.

    Parameters
    ----------
    k : int
        Number of neighbours (``k = 1``: the position of the closest training scan).
    weights : {"uniform", "distance"}
        ``"uniform"``: plain mean of the ``k`` positions; ``"distance"``: weighted by inverse
        signal distance.

    Attributes
    ----------
    n_features_in_ : int
        Number of APs ``p`` seen at fit time.
    """

    def __init__(self, k: int = 1, weights: str = "uniform"):
        self.k = k
        self.weights = weights

    def __sklearn_is_fitted__(self) -> bool:
        return "n_features_in_" in vars(self)

    def fit(self, Y, positions) -> "KNNFingerprinting":
        """Store the training fingerprints.

        Parameters
        ----------
        Y : (n, p) array
            Preprocessed signals of the training scans.
        positions : (n, 2) array
            Their ground-truth positions.
        """
        Y, positions = _check_training(Y, positions)
        if not (isinstance(self.k, (int, np.integer)) and 1 <= self.k <= Y.shape[0]):
            raise WifiSlamError(f"k must be an integer in [1, {Y.shape[0]}], got {self.k!r}")
        if self.weights not in ("uniform", "distance"):
            raise WifiSlamError(f"weights must be 'uniform' or 'distance', got {self.weights!r}")
        self._knn = KNeighborsRegressor(
            n_neighbors=int(self.k), weights=self.weights, algorithm="brute"
        ).fit(Y, positions)
        self.n_features_in_ = Y.shape[1]
        return self

    def predict(self, Y_new) -> np.ndarray:
        """Positions (m, 2) of new scans ``Y_new`` (m, p)."""
        check_fitted(self, "n_features_in_", "fit(Y, positions)")
        return self._knn.predict(_check_new(Y_new, self.n_features_in_))

    def kneighbors(self, Y_new) -> tuple[np.ndarray, np.ndarray]:
        """Signal distances (m, k) and indices (m, k) of the nearest training scans."""
        check_fitted(self, "n_features_in_", "fit(Y, positions)")
        return self._knn.kneighbors(_check_new(Y_new, self.n_features_in_))


class GPRegressionFingerprinting(BaseEstimator):
    """Gaussian-process regression from signals (p,) to position (2,).

    Kernel ``c * RBF(l) + WhiteKernel(noise)`` on the preprocessed signals, targets normalised
    (``normalize_y``), hyperparameters by maximum marginal likelihood with L-BFGS-B and
    ``n_restarts`` extra random starts drawn with ``seed``.

    Parameters
    ----------
    seed : int
        Seed of the restarts' initial hyperparameters: the fit is deterministic.
    ard : bool
        One length scale per AP (ARD) instead of a single one. On the UW data ARD over-fits
        (30 length scales from 215 scans; 3.3 m mean error against 2.5 m isotropic) and is ~60
        times slower, hence the isotropic default.
    n_restarts : int
        Optimiser restarts after the first run.

    Attributes
    ----------
    kernel_ : sklearn kernel
        The fitted kernel.
    n_features_in_ : int
    """

    def __init__(self, seed: int = 0, ard: bool = False, n_restarts: int = 3):
        self.seed = seed
        self.ard = ard
        self.n_restarts = n_restarts

    def __sklearn_is_fitted__(self) -> bool:
        return "n_features_in_" in vars(self)

    def fit(self, Y, positions) -> "GPRegressionFingerprinting":
        """Fit the GP hyperparameters on training signals (n, p) and positions (n, 2)."""
        Y, positions = _check_training(Y, positions)
        p = Y.shape[1]
        length_scale = np.ones(p) if self.ard else 1.0
        kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(length_scale, (1e-2, 1e3)) + WhiteKernel(
            0.1, (1e-6, 1e1)
        )
        self._gp = GaussianProcessRegressor(
            kernel=kernel,
            normalize_y=True,
            n_restarts_optimizer=int(self.n_restarts),
            random_state=np.random.RandomState(self.seed),
        ).fit(Y, positions)
        self.kernel_ = self._gp.kernel_
        self.n_features_in_ = p
        return self

    def predict(self, Y_new, return_std: bool = False):
        """Posterior mean positions (m, 2) of new scans ``Y_new`` (m, p).

        With ``return_std=True`` also the posterior standard deviation (m, 2) of each coordinate.
        """
        check_fitted(self, "n_features_in_", "fit(Y, positions)")
        return self._gp.predict(_check_new(Y_new, self.n_features_in_), return_std=return_std)
