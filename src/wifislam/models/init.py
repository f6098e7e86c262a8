"""Initialisation of latent points and inducing inputs."""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError

__all__ = ["fill_missing", "pca_init", "isomap_init", "initial_latents", "check_init",
           "kmeans_inducing"]


def fill_missing(Y):
    """Replace NaN by the column mean (or 0 for an all-NaN column), for initialisation only."""
    Y = np.array(Y, float)
    col = np.nanmean(np.where(np.isnan(Y).all(0), 0.0, Y), axis=0) if np.isnan(Y).any() else None
    if col is not None:
        Y = np.where(np.isnan(Y), col[None, :], Y)
    return Y


def _standardise(X):
    X = X - X.mean(0)
    s = X.std(0)
    return X / np.where(s > 1e-12, s, 1.0)


#: from this many rows on, :func:`pca_init` takes the principal axes from the p x p Gram matrix
#: accumulated over row chunks (memory O(chunk p + p^2)) instead of the SVD of the whole centred
#: matrix (several n x p copies: at 10^5 scans x 300 APs each is 240 MB)
GRAM_PCA_MIN_ROWS = 20_000
_CHUNK_ROWS = 8192


def _filled_chunks(Y, col_fill):
    """Row chunks of Y with NaN replaced by ``col_fill`` (p,), each a fresh (<= chunk, p) array."""
    for start in range(0, Y.shape[0], _CHUNK_ROWS):
        c = np.array(Y[start:start + _CHUNK_ROWS], dtype=float)
        holes = np.isnan(c)
        if holes.any():
            c[holes] = np.broadcast_to(col_fill, c.shape)[holes]
        yield c


def _pca_scores_gram(Y, k):
    """The scores ``U[:, :k] s[:k]`` of the centred, filled Y from the eigenvectors of its Gram
    matrix ``Yc^T Yc`` (p, p): the same subspace as the SVD, in chunks of rows. (Squaring the
    condition number costs nothing here: the leading components are separated from the rest.)"""
    Y = np.asarray(Y)
    # the column means of the observed readings, in chunks (no (n, p) temporary; an AP never
    # heard gets 0): they fill the holes, so they are also the filled matrix's column means
    total, count = np.zeros(Y.shape[1]), np.zeros(Y.shape[1])
    for start in range(0, Y.shape[0], _CHUNK_ROWS):
        c = np.asarray(Y[start:start + _CHUNK_ROWS], dtype=float)
        seen = ~np.isnan(c)
        total += np.where(seen, c, 0.0).sum(0)
        count += seen.sum(0)
    mean = np.divide(total, count, out=np.zeros_like(total), where=count > 0)
    G = np.zeros((Y.shape[1], Y.shape[1]))
    for c in _filled_chunks(Y, mean):
        c -= mean
        G += c.T @ c
    w, V = np.linalg.eigh(G)
    V = V[:, ::-1][:, :k]  # the k leading eigenvectors
    return np.concatenate([(c - mean) @ V for c in _filled_chunks(Y, mean)])


def pca_init(Y, q):
    """The first q principal components of Y, each scaled to unit variance (GPy's convention).
    From :data:`GRAM_PCA_MIN_ROWS` rows on (and more rows than columns) through the Gram matrix
    in chunks (:func:`_pca_scores_gram`), which bounds the memory."""
    n, p = np.shape(Y)
    if n >= GRAM_PCA_MIN_ROWS and n > p:
        X = _pca_scores_gram(Y, min(q, p))
    else:
        Yc = fill_missing(Y)
        Yc = Yc - Yc.mean(0)
        U, s, _ = np.linalg.svd(Yc, full_matrices=False)
        X = U[:, :q] * s[:q]
    if X.shape[1] < q:  # fewer components than q: pad with small deterministic values
        extra = np.linspace(-1e-2, 1e-2, X.shape[0])[:, None] * np.ones((1, q - X.shape[1]))
        X = np.hstack([X, extra])
    # fix the sign of each component so that the result does not depend on the SVD routine
    X = X * np.where(X[np.abs(X).argmax(0), range(q)] < 0, -1.0, 1.0)
    return _standardise(X)


def isomap_init(Y, q, n_neighbors=8):
    """Isomap embedding (scikit-learn) of Y into q dimensions, scaled to unit variance."""
    from sklearn.manifold import Isomap

    Yc = fill_missing(Y)
    k = min(n_neighbors, Yc.shape[0] - 1)
    X = Isomap(n_neighbors=k, n_components=min(q, Yc.shape[0] - 1),
               eigen_solver="dense").fit_transform(Yc)  # dense: deterministic (ARPACK starts at random)
    if X.shape[1] < q:
        X = np.hstack([X, pca_init(Y, q)[:, X.shape[1]:]])
    return _standardise(X)


def check_init(init, names=("pca", "isomap")):
    """Validate a model's ``init`` setting: one of ``names``, or an (n, q) array-like of finite
    starting points (its shape is checked against the data by :func:`initial_latents`)."""
    if isinstance(init, str):
        if init not in names:
            raise WifiSlamError(f"unknown init '{init}'; choose {' or '.join(map(repr, names))}, "
                                "or pass an (n, q) array of starting points")
        return
    try:
        X = np.asarray(init, dtype=float)
    except (TypeError, ValueError):
        raise WifiSlamError("init must be a method name or an (n, q) array of numbers, got "
                            f"{type(init).__name__}") from None
    if X.ndim != 2 or not np.isfinite(X).all():
        raise WifiSlamError(f"an init array must be 2-D (scans x latent dimensions) and finite; "
                            f"got shape {X.shape}" + ("" if X.ndim != 2 else " with NaN or inf"))


def _scale_keeping_shape(X):
    """Centre X and scale all dimensions by one factor to unit mean variance (the scale of the
    other initialisations, but with the aspect ratio of the given points kept)."""
    X = X - X.mean(0)
    s = np.sqrt(np.mean(X.var(0)))
    return X / (s if s > 1e-12 else 1.0)


def initial_latents(Y, q, method="pca", n_neighbors=8):
    """Initial latent points (n, q) for signals Y (n, p).

    method : "pca", "isomap", or an (n, q) array of starting points, e.g. a map from an earlier
        fit, dead reckoning or a sketch of the walk (in any units: it is centred and scaled as a
        whole, so its shape is kept; scikit-learn's TSNE and MDS take an ``init`` array likewise).
    """
    check_init(method)
    if isinstance(method, str):
        return pca_init(Y, q) if method == "pca" else isomap_init(Y, q, n_neighbors)
    X = np.array(method, dtype=float)
    if X.shape != (Y.shape[0], q):
        raise WifiSlamError(f"the init array has shape {X.shape}, but the fit has {Y.shape[0]} "
                            f"scans and {q} latent dimensions: expected ({Y.shape[0]}, {q})")
    return _scale_keeping_shape(X)


def kmeans_inducing(X, m, seed=0):
    """m inducing inputs: k-means centres of the initial latents (seeded); m >= n gives X itself."""
    from sklearn.cluster import KMeans

    n = X.shape[0]
    if m >= n:
        return np.array(X, float)
    km = KMeans(n_clusters=m, n_init=4, random_state=seed).fit(X)
    return np.asarray(km.cluster_centers_, float)
