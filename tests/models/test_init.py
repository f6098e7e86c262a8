"""Initial latent points (wifislam.models.init), including user-given starting points."""

import json

import numpy as np
import pytest

from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models.init import check_init, initial_latents
from wifislam.models.map_gplvm import GPLVMWiFiSLAM
from wifislam.models.persistence import load_model, save_model


def test_pca_init_has_unit_variance_per_dimension():
    Y = np.random.default_rng(0).standard_normal((40, 6))
    X = initial_latents(Y, 2, "pca")
    np.testing.assert_allclose(X.mean(0), 0, atol=1e-12)
    np.testing.assert_allclose(X.std(0), 1, rtol=1e-12)


def test_array_init_is_centred_and_scaled_as_a_whole():
    Y = np.zeros((4, 3))
    X0 = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 2.0], [0.0, 2.0]]) + 100.0  # a 10 x 2 box
    X = initial_latents(Y, 2, X0)
    np.testing.assert_allclose(X.mean(0), 0, atol=1e-12)
    assert np.mean(X.var(0)) == pytest.approx(1.0)
    assert X[:, 0].std() / X[:, 1].std() == pytest.approx(5.0)  # the aspect ratio is kept
    np.testing.assert_allclose(X, (X0 - X0.mean(0)) / np.sqrt(np.mean(X0.var(0))))
    with pytest.raises(WifiSlamError, match=r"expected \(4, 3\)"):
        initial_latents(Y, 3, X0)
    with pytest.raises(WifiSlamError, match="unknown init 'spectral'"):
        initial_latents(Y, 2, "spectral")


@pytest.mark.parametrize("init, match", [
    ("spectral", "unknown init 'spectral'"),
    (np.zeros(5), "must be 2-D"),
    (np.array([[0.0, np.nan]]), "NaN or inf"),
    ([["a", "b"]], "array of numbers"),
    (object(), "array of numbers"),
])
def test_check_init_rejects_bad_settings(init, match):
    with pytest.raises(WifiSlamError, match=match):
        check_init(init)


@pytest.fixture(scope="module")
def lap():
    return simulate(seed=3, laps=1)


@pytest.mark.parametrize("cls, kw", [
    (BayesianGPLVM, dict(latent_dim=2, num_inducing=10, dynamics=True)),
    (GPLVMWiFiSLAM, dict(back_constraints=False)),
])
def test_fit_starts_at_given_points_and_saves_them(lap, cls, kw, tmp_path):
    rng = np.random.default_rng(1)
    start = lap.positions + rng.normal(0, 0.5, lap.positions.shape)  # e.g. dead reckoning
    model = cls(init=start, max_iter=2, seed=0, **kw).fit(lap)
    X = model.latent_mean_
    corr = [abs(np.corrcoef(X[:, d], start[:, d])[0, 1]) for d in range(2)]
    assert min(corr) > 0.98  # two iterations leave it near the start
    json.dumps(model.settings_json())  # the array is saved as a nested list
    save_model(model, tmp_path / "m")
    again = load_model(tmp_path / "m")
    np.testing.assert_allclose(np.asarray(again.init), start)
    with pytest.raises(WifiSlamError, match="expected"):
        cls(init=start[:-1], max_iter=2, **kw).fit(lap)


def test_pca_init_through_the_gram_matrix_matches_the_svd(monkeypatch):
    """From GRAM_PCA_MIN_ROWS rows on the principal axes come from the chunked Gram matrix
    (bounded memory): the same components as the SVD (missing readings, an all-missing AP, more
    rows than a chunk)."""
    from wifislam.models import init as init_mod

    rng = np.random.default_rng(1)
    Y = rng.standard_normal((9000, 12)) @ rng.standard_normal((12, 12))
    Y[rng.random(Y.shape) < 0.3] = np.nan
    Y[:, 4] = np.nan
    svd = init_mod.pca_init(Y, 3)
    monkeypatch.setattr(init_mod, "GRAM_PCA_MIN_ROWS", 100)
    gram = init_mod.pca_init(Y, 3)
    np.testing.assert_allclose(gram, svd, atol=1e-9)
