"""Isomap WiFi-SLAM: the unsupervised baseline of the DGLVM paper's section 5 (Tenenbaum et al. 2000).

The preprocessed signal vectors of the training scans are embedded with scikit-learn's Isomap:
a k-nearest-neighbour graph in signal space, geodesic (shortest-path) distances over it, and
classical MDS of those distances into ``latent_dim`` dimensions. New scans are placed by Isomap's
out-of-sample extension (``Isomap.transform``: geodesic distances through their neighbours in the
training graph, then the MDS projection).

The embedding's coordinates are distances in one common metric, so localization (nearest
training latent point, the DGLVM paper's protocol) uses plain Euclidean distance
(``metric_weights`` are ones); ``relevance_`` is the variance of each embedding dimension
(relative to the largest), which only orders the dimensions for the 2-D map.
"""

from __future__ import annotations

import time

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from .base import LatentModel, PreparedData
from .fit.records import FitResult
from .init import fill_missing

__all__ = ["IsomapSLAM"]


class IsomapSLAM(LatentModel):
    """Isomap embedding of the training scans' signals (the DGLVM paper's Isomap baseline).

    Parameters
    ----------
    latent_dim : embedding dimensions (2: the embedding is directly a map)
    n_neighbors : neighbours of each scan in the signal-space graph (capped at n - 1)
    preprocessing : a :class:`~wifislam.data.Preprocessing` or its method name; missing readings
        (NaN-aware preprocessing) are filled with the AP's training mean
    eigen_solver : scikit-learn's eigen solver; "dense" (default) is exact and deterministic,
        "arpack" starts from a random vector
    min_ap_scans : drop APs heard in fewer training scans

    The fit is closed-form: ``fit``'s ``checkpoint`` and ``should_stop`` are ignored, and it
    cannot be resumed (``resume`` raises).
    """

    method = "isomap"

    def __init__(self, latent_dim: int = 2, n_neighbors: int = 8, preprocessing="uw-classic",
                 eigen_solver: str = "dense", min_ap_scans: int = 1):
        self.latent_dim = latent_dim
        self.n_neighbors = n_neighbors
        self.preprocessing = preprocessing
        self.eigen_solver = eigen_solver
        self.min_ap_scans = min_ap_scans

    def _fill(self, Y):
        Y = np.asarray(Y, float)
        return np.where(np.isnan(Y), self.fill_values_[None, :], Y)

    def _validate_params(self):
        super()._validate_params()
        if int(self.latent_dim) < 1:
            raise WifiSlamError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if int(self.n_neighbors) < 1:
            raise WifiSlamError(f"n_neighbors must be >= 1, got {self.n_neighbors}")

    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume):
        """Embed the scans of ``trace`` (its ground truth is ignored)."""
        from sklearn.manifold import Isomap

        start = time.perf_counter()
        prep = self._fit_preprocessing(trace)
        n = prep.Y.shape[0]
        q = int(self.latent_dim)
        if q >= n:
            raise WifiSlamError(f"latent_dim {q} needs more than {q} scans, got {n}")
        self.fill_values_ = fill_missing(prep.Y).mean(0) if np.isnan(prep.Y).any() else prep.Y.mean(0)
        Y = self._fill(prep.Y)
        self.n_neighbors_ = min(int(self.n_neighbors), n - 1)
        self.isomap_ = Isomap(n_neighbors=self.n_neighbors_, n_components=q,
                              eigen_solver=self.eigen_solver)
        X = np.asarray(self.isomap_.fit_transform(Y), float)
        # fix each component's sign (eigenvectors are defined up to sign): largest |x| positive
        self.signs_ = np.where(X[np.abs(X).argmax(0), range(q)] < 0, -1.0, 1.0)
        X = X * self.signs_
        self.latent_mean_ = X
        self.latent_var_ = np.zeros_like(X)
        var = X.var(0)
        self.relevance_ = var / var.max() if var.max() > 0 else np.ones(q)
        # classical MDS "stress"-like summary: the embedding's reconstruction error (lower=better)
        self.objective_ = -float(self.isomap_.reconstruction_error())
        wall = time.perf_counter() - start
        self.fit_result_ = FitResult(params={}, objective_history=[self.objective_], n_iter=0,
                                     wall_time=wall, converged=True, message="closed form")

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays["fill_values"] = self.fill_values_
        arrays["signs"] = self.signs_
        meta["model"] = {"n_neighbors": int(self.n_neighbors_), "objective": self.objective_}
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        """scikit-learn's Isomap cannot be stored without pickle, so it is refitted on the saved
        training signals (deterministic with the dense eigen solver) and checked against the
        saved embedding."""
        from sklearn.manifold import Isomap

        model = super()._load_state(arrays, meta)
        model.fill_values_ = np.asarray(arrays["fill_values"], float)
        model.signs_ = np.asarray(arrays["signs"], float)
        model.n_neighbors_ = int(meta["model"]["n_neighbors"])
        model.objective_ = float(meta["model"]["objective"])
        model.isomap_ = Isomap(n_neighbors=model.n_neighbors_, n_components=model.latent_dim_,
                               eigen_solver=model.eigen_solver)
        X = np.asarray(model.isomap_.fit_transform(model._fill(model.train_signals_)), float)
        X = X * model.signs_
        if not np.allclose(X, model.latent_mean_, atol=1e-6 * (1 + np.abs(X).max())):
            raise ValueError("refitting Isomap on the saved signals does not reproduce the "
                             "saved embedding (different scikit-learn version or eigen solver?)")
        model.latent_mean_ = X
        return model

    def metric_weights(self) -> np.ndarray:
        """Ones: Euclidean distance in the embedding (all dimensions in the same units)."""
        return np.ones(self.latent_dim_)

    def _infer(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:
        """Isomap's out-of-sample extension for new scans; variances zero."""
        Y = self._fill(data.Y)
        if Y.shape[0] == 0:
            return np.zeros((0, self.latent_dim_)), np.zeros((0, self.latent_dim_))
        X = np.asarray(self.isomap_.transform(Y), float) * self.signs_
        return X, np.zeros_like(X)
