"""IsomapSLAM: the Isomap baseline of the paper's section 5."""

import json

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error, error_stats
from wifislam.models.isomap import IsomapSLAM


def synthetic_walk(n=80, p=12, seed=0, noise_db=1.0):
    """A robot loop (a rounded rectangle, 40 m x 20 m) and smooth random RSSI fields, in dBm."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.c_[20 * np.sign(np.cos(t)) * np.abs(np.cos(t)) ** 0.5,
                10 * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** 0.5]
    W = rng.normal(scale=1 / 8.0, size=(2, p, 6))
    b = rng.uniform(0, 2 * np.pi, (p, 6))
    f = np.cos(np.einsum("nd,dpk->npk", pos, W) + b).sum(-1) / np.sqrt(3)
    rssi = np.minimum(-60 + 10 * f + noise_db * rng.standard_normal((n, p)), -20.0)
    return ScanTrace(rssi=rssi, times=2.0 * np.arange(n), ap_ids=[f"ap{j}" for j in range(p)],
                     positions=pos, name="synthetic")


def test_fit_and_beats_random_placement():
    tr = synthetic_walk()
    m = IsomapSLAM().fit(tr)
    assert m.latent_mean_.shape == (80, 2) and np.all(m.latent_var_ == 0)
    assert m.relevance_[0] == 1.0 and m.relevance_[1] <= 1.0
    assert m.fit_result_.n_iter == 0 and m.fit_result_.converged
    ate = absolute_trajectory_error(m.latent_map(), tr.positions)["rmse"]
    rng = np.random.default_rng(0)
    random_ate = np.median([absolute_trajectory_error(rng.standard_normal((80, 2)), tr.positions)["rmse"]
                            for _ in range(5)])
    assert ate < 0.6 * random_ate
    json.dumps(m.settings_json())


def test_deterministic_and_out_of_sample():
    tr = synthetic_walk(seed=1)
    a, b = IsomapSLAM().fit(tr), IsomapSLAM().fit(tr)
    np.testing.assert_array_equal(a.latent_mean_, b.latent_mean_)
    # training scans placed through the out-of-sample extension land near their own points
    loc = a.localize(tr)
    assert np.mean(np.abs(loc.nearest_scan - np.arange(80)) <= 2) > 0.8
    np.testing.assert_array_equal(a.metric_weights(), np.ones(2))


def test_nan_aware_preprocessing_and_small_traces():
    tr = synthetic_walk(n=20, seed=2)
    rssi = tr.rssi.copy()
    rssi[rssi < -68] = np.nan
    tr2 = ScanTrace(rssi=rssi, times=tr.times, ap_ids=tr.ap_ids, positions=tr.positions)
    m = IsomapSLAM(n_neighbors=50, preprocessing="nan-floor").fit(tr2)  # k capped at n - 1
    assert np.isfinite(m.latent_mean_).all()
    with pytest.raises(WifiSlamError):
        IsomapSLAM(latent_dim=0).fit(tr)


def test_uw_floor(shared_data):
    from wifislam.data import load

    tr = load(shared_data / "uw_robot_wireless" / "uw-floor.txt")
    m = IsomapSLAM().fit(tr.train)
    loc = m.localize(tr.test)
    e = error_stats(loc.errors)
    ate = absolute_trajectory_error(m.latent_map(), tr.train.positions)
    print(f"Isomap UW: lap 2 mean {e['mean']:.2f} median {e['median']:.2f} p90 {e['p90']:.2f} m; "
          f"lap 1 ATE rmse {ate['rmse']:.2f} mean {ate['mean']:.2f} m; fit {m.fit_result_.wall_time:.2f} s")
    assert e["mean"] < 6.0
    assert 3.0 < ate["mean"] < 7.0  # the reference notes: ~5.1 m
