"""Data with nothing (or little) to map: constant signals, collapsed maps."""

import warnings

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.errors import WifiSlamError
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models.dglvm import DGLVM
from wifislam.models.map_gplvm import GPLVMWiFiSLAM

FAST = {"dglvm": lambda **kw: DGLVM(latent_dim=2, num_inducing=8, max_iter=5,
                                    init_noise_iters=2, **kw),
        "bgplvm": lambda **kw: BayesianGPLVM(latent_dim=2, num_inducing=8, max_iter=5,
                                             init_noise_iters=2, **kw),
        "gplvm": lambda **kw: GPLVMWiFiSLAM(max_iter=5, **kw)}


def _trace(rssi, name="flat"):
    rssi = np.asarray(rssi, float)
    n = rssi.shape[0]
    pos = np.c_[0.5 * np.arange(n), np.ones(n)]
    return ScanTrace(rssi=rssi, times=1.5 * np.arange(n), ap_ids=[f"ap{j}" for j in range(rssi.shape[1])],
                     positions=pos, name=name)


@pytest.mark.parametrize("method", sorted(FAST))
@pytest.mark.parametrize("preprocessing", ["uw-classic", "missing", "censored"])
@pytest.mark.parametrize("level, p", [(-60.0, 1), (-90.0, 3), (-120.0, 3)])
def test_every_reading_the_same_is_a_clear_error(method, preprocessing, level, p):
    trace = _trace(np.full((20, p), level))
    with pytest.raises(WifiSlamError, match="every reading is the same value.*nothing to map"):
        FAST[method](preprocessing=preprocessing).fit(trace)


def test_every_ap_at_its_own_constant_level_is_a_clear_error():
    trace = _trace(np.tile([-60.0, -70.0, -80.0], (20, 1)))
    with pytest.raises(WifiSlamError, match="nothing to map"):
        FAST["dglvm"]().fit(trace)


@pytest.mark.parametrize("method, preprocessing", [("gplvm", "missing"), ("bgplvm", "censored")])
def test_readings_of_one_level_heard_in_different_places_still_fit(method, preprocessing):
    # every heard reading is -60 dBm: the signal is only in which APs each scan hears (the
    # censored reading of the DGLVM; the -92 dBm fill of uw-classic); the spread of the heard
    # values is zero up to rounding, which must not reach the positive transforms' inverse
    n, p = 30, 4
    rssi = np.full((n, p), np.nan)
    for j in range(p):
        rssi[(np.arange(n) // 5 + j) % p < 2, j] = -60.0
    trace = _trace(rssi)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = FAST[method](preprocessing=preprocessing).fit(trace)
    assert np.isfinite(model.latent_mean_).all()
    assert model.noise_variance_ > 0


def test_a_constant_ap_among_varying_ones_fits_as_without_it_carrying_signal():
    rng = np.random.default_rng(0)
    n = 30
    rssi = np.c_[np.full(n, -60.0), -60 + 10 * np.sin(np.arange(n) / 4.0)[:, None]
                 + rng.normal(size=(n, 3))]
    model = FAST["dglvm"]().fit(_trace(rssi))
    assert np.isfinite(model.latent_mean_).all()


def test_readings_that_the_preprocessing_makes_alike_are_a_clear_error():
    # every heard reading is -92 dBm, uw-classic's value for an AP not heard
    rssi = np.full((20, 3), np.nan)
    rssi[np.arange(20) % 2 == 0, 0] = -92.0
    rssi[np.arange(20) % 2 == 1, 1] = -92.0
    with pytest.raises(WifiSlamError, match="every reading is the same value.*make no difference"):
        FAST["gplvm"](preprocessing="uw-classic").fit(_trace(rssi))


def test_nothing_above_the_nan_floor_is_a_clear_error():
    rssi = np.full((20, 3), np.nan)
    rssi[np.arange(20) % 3 == 0, 0] = -90.0
    rssi[np.arange(20) % 3 != 0, 1] = -95.0
    with pytest.raises(WifiSlamError, match="at or below the sensitivity floor.*nothing to map"):
        FAST["gplvm"](preprocessing="nan-floor").fit(_trace(rssi))


def _one_informative_scan(n=30):
    rssi = np.full((n, 3), -70.0)
    rssi[n // 3] = [-50.0, -60.0, -80.0]
    return _trace(rssi, name="one-scan")


def test_a_map_collapsed_to_a_point_warns_and_is_recorded(tmp_path):
    from wifislam.models.persistence import load_model

    with pytest.warns(UserWarning, match="the map collapsed to a point: the scans carry no signal "
                                         r"differences \(.*\)"):
        model = FAST["gplvm"]().fit(_one_informative_scan())
    assert model.degenerate_.startswith("the map collapsed to a point")
    model.save(tmp_path)
    assert load_model(tmp_path).degenerate_ == model.degenerate_


def test_a_map_that_spreads_gives_no_collapse_warning():
    rng = np.random.default_rng(0)
    n = 30
    rssi = -60 + 10 * np.sin(np.arange(n)[:, None] / 4.0 + np.arange(3)) + rng.normal(size=(n, 3))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model = FAST["gplvm"]().fit(_trace(rssi))
    assert model.degenerate_ is None


def test_map_collapse_is_relative_to_the_start_for_a_latent_map_and_in_cm_for_metres():
    from wifislam.models.base import map_collapse

    rng = np.random.default_rng(1)
    spread = rng.normal(size=(50, 2))
    assert map_collapse(spread, in_metres=False) is None
    assert "collapsed to a point" in map_collapse(1e-8 * spread, in_metres=False)
    one_off = np.zeros((50, 2))
    one_off[7] = [3.0, 4.0]  # every scan but one in one spot
    assert "collapsed to a point" in map_collapse(one_off, in_metres=False)
    half = np.r_[np.zeros((25, 2)), spread[:25]]  # half the scans standing still: a map
    assert map_collapse(half, in_metres=False) is None
    assert map_collapse(1e-3 * spread, in_metres=False) is None  # small, but a latent map
    assert "collapsed to a point" in map_collapse(1e-3 * spread, in_metres=True)  # 1 mm
    assert map_collapse(0.5 * spread, in_metres=True) is None


def test_the_ate_of_a_map_of_one_point_is_undefined_not_an_error():
    from wifislam.evaluation.scoring import training_ate

    model = FAST["gplvm"]()
    model.latent_mean_ = np.zeros((10, 2))
    model.relevance_ = np.ones(2)
    model.train_positions_ = np.c_[np.arange(10.0), np.zeros(10)]
    assert training_ate(model) is None
