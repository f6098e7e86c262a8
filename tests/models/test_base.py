"""What every latent model shares (wifislam.models.base): the choice of the 2-D map dimensions."""

import numpy as np

from wifislam.models.base import LatentModel


def _fitted(relevance, latent_mean):
    model = LatentModel()
    model.relevance_ = np.asarray(relevance, float)
    model.latent_mean_ = np.asarray(latent_mean, float)
    return model


def test_map_dims_weigh_the_ard_relevance_by_the_spread_of_the_latent_points():
    rng = np.random.default_rng(0)
    # dimension 0 has the largest ARD weight but the points hardly move along it
    X = rng.normal(size=(200, 3)) * np.array([0.01, 1.0, 2.0])
    model = _fitted([10.0, 1.0, 1.0], X)
    np.testing.assert_allclose(model.map_relevance_, [10.0, 1.0, 1.0] * X.var(axis=0))
    assert model.map_dims_ == (2, 1)
    np.testing.assert_array_equal(model.relevance_order_, [2, 1, 0])
    np.testing.assert_allclose(model.latent_map(), X[:, [2, 1]])
    np.testing.assert_allclose(model.latent_map(metric=True), X[:, [2, 1]] * 1.0)


def test_map_dims_follow_the_ard_weights_when_the_spreads_are_equal():
    X = np.array([[1.0, -1.0, 1.0], [-1.0, 1.0, -1.0]])  # unit variance in every dimension
    model = _fitted([0.5, 4.0, 2.0], X)
    assert model.map_dims_ == (1, 2)
    model = _fitted([1.0, 1.0, 1.0], X)
    assert model.map_dims_ == (0, 1)  # ties: the lower index first


def test_nearest_points_is_the_metric_of_the_evaluation_protocol(monkeypatch):
    from wifislam.evaluation.metrics import nearest_neighbour_positions
    from wifislam.models import neighbours

    rng = np.random.default_rng(1)
    train, test = rng.normal(size=(50, 3)), rng.normal(size=(30, 3))
    w = np.array([4.0, 0.25, 0.0])  # weights of the squared differences
    brute = np.argmin((((test[:, None] - train[None]) ** 2) * w).sum(-1), axis=1)
    np.testing.assert_array_equal(neighbours.nearest_points(train, test, w), brute)
    _, idx = nearest_neighbour_positions(train, np.zeros((50, 2)), test, w)
    np.testing.assert_array_equal(idx, brute)
    monkeypatch.setattr(neighbours, "_CHUNK_ELEMENTS", 120)  # blocks of 2 test points
    np.testing.assert_array_equal(neighbours.nearest_points(train, test, w), brute)
    # a model's metric_weights mean the same: the relevance, its square root scales the map
    model = _fitted(w, train)
    np.testing.assert_array_equal(model.metric_weights(), w)
    np.testing.assert_allclose(model.latent_map(metric=True),
                               train[:, list(model.map_dims_)] * np.sqrt(w[list(model.map_dims_)]))
