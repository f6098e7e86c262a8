"""Tests of the labelled fingerprinting references (kNN, GP regression) on synthetic and UW data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from sklearn.base import clone

from wifislam.data.preprocess import Preprocessing
from wifislam.errors import WifiSlamError
from wifislam.evaluation import error_stats, nn_localization_errors
from wifislam.models.fingerprinting import GPRegressionFingerprinting, KNNFingerprinting

UW_FILE = Path("/work/shared/data/uw_robot_wireless/uw-floor.txt")
UW_N_TRAIN = 215  # lap 1 = scans 1-215, lap 2 (test) = scans 216-394


def read_uw_floor(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Minimal reader of ``uw-floor.txt`` (lines ``unix_time mac x y rssi``) for these tests.

    Returns rssi (n, p) dBm with NaN = not heard (one row per timestamp, in file order; columns =
    MACs sorted as strings) and positions (n, 2).
    """
    rows: dict[str, tuple[tuple[float, float], dict[str, float]]] = {}
    for line in path.read_text().splitlines():
        fields = line.split()
        if len(fields) != 5:
            continue
        time, mac, x, y, rssi = fields
        xy, readings = rows.setdefault(time, ((float(x), float(y)), {}))
        readings[mac] = float(rssi)
    macs = sorted({mac for _, readings in rows.values() for mac in readings})
    column = {mac: j for j, mac in enumerate(macs)}
    rssi = np.full((len(rows), len(macs)), np.nan)
    positions = np.empty((len(rows), 2))
    for i, (xy, readings) in enumerate(rows.values()):
        positions[i] = xy
        for mac, value in readings.items():
            rssi[i, column[mac]] = value
    return rssi, positions


@pytest.fixture(scope="module")
def uw():
    """(Y_train, pos_train, Y_test, pos_test) of the UW data with uw-classic preprocessing."""
    if not UW_FILE.exists():
        pytest.skip(f"{UW_FILE} not present")
    rssi, positions = read_uw_floor(UW_FILE)
    assert rssi.shape == (394, 30)
    prep = Preprocessing("uw-classic")
    Y_train = prep.fit_transform(rssi[:UW_N_TRAIN])
    Y_test = prep.transform(rssi[UW_N_TRAIN:])
    return Y_train, positions[:UW_N_TRAIN], Y_test, positions[UW_N_TRAIN:]


@pytest.fixture(scope="module")
def line_data():
    """Positions along a 20 m corridor; 8 APs with smooth log-distance signals plus 1 dB noise."""
    rng = np.random.default_rng(0)
    ap_x = np.linspace(-2.0, 22.0, 8)

    def signals(x):  # (n,) -> (n, 8) scaled like uw-classic
        dist = np.sqrt((x[:, None] - ap_x[None, :]) ** 2 + 2.0**2)
        dbm = -40.0 - 25.0 * np.log10(dist) + rng.normal(scale=1.0, size=dist.shape)
        return (dbm + 85.0) / 15.0

    x_train = np.linspace(0.0, 20.0, 101)
    x_test = rng.uniform(0.5, 19.5, size=40)
    to_xy = lambda x: np.column_stack([x, np.full_like(x, 3.0)])  # noqa: E731
    return signals(x_train), to_xy(x_train), signals(x_test), to_xy(x_test)


def errors_of(model, data):
    Y_train, pos_train, Y_test, pos_test = data
    predicted = model.fit(Y_train, pos_train).predict(Y_test)
    assert predicted.shape == pos_test.shape
    return np.linalg.norm(predicted - pos_test, axis=1)


# ---------------------------------------------------------------------------------------------
# Synthetic corridor


@pytest.mark.parametrize("k", [1, 3, 5])
def test_knn_synthetic_line_small_errors(line_data, k):
    stats = error_stats(errors_of(KNNFingerprinting(k=k), line_data))
    assert stats["mean"] < 1.0
    assert stats["max"] < 3.0


def test_knn_distance_weights(line_data):
    stats = error_stats(errors_of(KNNFingerprinting(k=5, weights="distance"), line_data))
    assert stats["mean"] < 1.0


def test_gp_synthetic_line_small_errors(line_data):
    stats = error_stats(errors_of(GPRegressionFingerprinting(seed=0), line_data))
    assert stats["mean"] < 0.5
    assert stats["max"] < 2.0


def test_gp_predict_std_and_determinism(line_data):
    Y_train, pos_train, Y_test, _ = line_data
    a = GPRegressionFingerprinting(seed=1).fit(Y_train, pos_train)
    b = GPRegressionFingerprinting(seed=1).fit(Y_train, pos_train)
    np.testing.assert_array_equal(a.predict(Y_test), b.predict(Y_test))
    mean, std = a.predict(Y_test, return_std=True)
    assert mean.shape == std.shape == (len(Y_test), 2)
    assert np.all(std > 0)


def test_knn_k1_is_nn_protocol_on_identity_embedding(line_data):
    # The evaluation protocol applied to the signals themselves ("identity embedding").
    Y_train, pos_train, Y_test, pos_test = line_data
    knn = errors_of(KNNFingerprinting(k=1), line_data)
    protocol = nn_localization_errors(Y_train, pos_train, Y_test, pos_test)
    np.testing.assert_allclose(knn, protocol)


def test_knn_hand_example():
    Y = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    pos = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    model = KNNFingerprinting(k=2).fit(Y, pos)
    np.testing.assert_allclose(model.predict([[0.9, 0.1]]), [[5.0, 0.0]])  # mean of scans 1 and 0
    np.testing.assert_allclose(KNNFingerprinting().fit(Y, pos).predict([[0.1, 0.8]]), [[0.0, 10.0]])
    dist, idx = model.kneighbors([[0.9, 0.1]])
    assert idx.tolist() == [[1, 0]]


def test_sklearn_conventions():
    knn = KNNFingerprinting(k=3, weights="distance")
    assert knn.get_params() == {"k": 3, "weights": "distance"}
    assert clone(knn).get_params() == knn.get_params()
    gp = GPRegressionFingerprinting(seed=4)
    assert clone(gp).get_params() == {"seed": 4, "ard": False, "n_restarts": 3}
    Y, pos = np.random.default_rng(0).standard_normal((6, 3)), np.zeros((6, 2))
    assert knn.fit(Y, pos) is knn


def test_input_validation():
    Y, pos = np.random.default_rng(0).standard_normal((6, 3)), np.zeros((6, 2))
    with pytest.raises(WifiSlamError):
        KNNFingerprinting(k=7).fit(Y, pos)
    with pytest.raises(WifiSlamError):
        KNNFingerprinting(weights="gaussian").fit(Y, pos)
    with pytest.raises(WifiSlamError):
        KNNFingerprinting().fit(np.where(Y > 1, np.nan, Y), pos)  # nan-floor style signals
    with pytest.raises(WifiSlamError):
        KNNFingerprinting().fit(Y, pos[:5])
    with pytest.raises(WifiSlamError):
        KNNFingerprinting().fit(Y, pos).predict(np.zeros((2, 4)))


# ---------------------------------------------------------------------------------------------
# UW robot data (reference numbers: /work/shared/reference/notes.md)


@pytest.mark.realdata
@pytest.mark.parametrize(
    "k, mean, median, p90", [(1, 2.58, 1.86, 6.14), (5, 2.22, 1.70, 4.48)]
)
def test_knn_uw_reference(uw, k, mean, median, p90):
    stats = error_stats(errors_of(KNNFingerprinting(k=k), uw))
    assert stats["n"] == 179
    assert stats["mean"] == pytest.approx(mean, abs=0.1)
    assert stats["median"] == pytest.approx(median, abs=0.1)
    assert stats["p90"] == pytest.approx(p90, abs=0.2)


@pytest.mark.realdata
def test_gp_regression_uw_reference(uw):
    stats = error_stats(errors_of(GPRegressionFingerprinting(seed=0), uw))
    assert stats["mean"] == pytest.approx(2.51, abs=0.3)
    assert stats["median"] == pytest.approx(2.03, abs=0.3)
    assert stats["p90"] == pytest.approx(4.38, abs=0.5)
