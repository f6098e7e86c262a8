"""The pose-graph baseline (wifislam.models.graphslam, method ``graphslam``).

Simulated phone walks (``simulate(..., imu=True)``, walkers at 1 m/s, a device offset per walk)
are mapped jointly; the map is scored against the truth after a similarity / rigid alignment,
against the no-information level (RMS distance of the truth from its centroid). One fit is shared
by a module-scoped fixture (~2 s).
"""

import dataclasses

import numpy as np
import pytest

from wifislam.data import concatenate
from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.models import odometry as odo
from wifislam.models.graphslam import (LOSSES, GraphSLAM, robust_factor, robust_loss,
                                       walk_components, wifi_closures)
from wifislam.models.persistence import load_model
from wifislam.models.registry import METHODS, make_model


def phone_walks(seed=0, n_walks=4, laps=0.6, offset_db=4.0):
    """``n_walks`` simulated phone walks round the default loop, each with its own device offset."""
    tr = simulate(seed=seed, laps=laps, n_traces=n_walks, concatenate=True, imu=True, speed=1.0)
    off = np.random.default_rng(seed + 100).uniform(-offset_db, offset_db, tr.n_segments)
    rssi = np.minimum(tr.rssi + off[tr.segment][:, None], -1.0)
    return dataclasses.replace(tr, rssi=rssi, splits={}, split_labels={}).select_aps(min_scans=1)


def nil(T):
    return float(np.sqrt(np.mean(np.sum((T - T.mean(0)) ** 2, axis=1))))


def ate(X, T, scale=True):
    return absolute_trajectory_error(X, T, allow_reflection=False, with_scale=scale)["rmse"]


@pytest.fixture(scope="module")
def walks():
    return phone_walks()


@pytest.fixture(scope="module")
def fitted(walks):
    return GraphSLAM().fit(walks)


def test_registered_and_made_by_name():
    info = METHODS["graphslam"]
    assert info.label_free and "Huang et al. 2011" in info.label
    assert info.model_class() is GraphSLAM
    assert make_model("graphslam").max_iter >= 1


def test_joint_map_is_well_within_the_no_information_level(walks, fitted):
    T = walks.positions
    X = fitted.latent_mean_
    assert X.shape == (walks.n_scans, 2) and X.dtype == np.float64
    level = nil(T)
    sim, rigid = ate(X, T), ate(X, T, scale=False)
    assert sim < 0.2 * level, (sim, level)
    assert rigid < 0.25 * level, (rigid, level)
    # no worse than the WiFi-similarity placement it starts from
    start = odo.place_walks(walks.rssi, fitted.pdr_positions_, walks.segment)
    assert sim <= ate(start, T) + 0.2
    # every walk closes onto the main map here; step factors stay near 1
    assert fitted.joined_.all()
    assert fitted.closure_accepted_.mean() > 0.8
    assert np.all(np.abs(fitted.step_scale_ - 1) < 0.3)
    assert fitted.fit_result_.n_iter >= 1 and np.isfinite(fitted.objective_)


def test_a_walk_without_inertial_streams_is_a_clear_error(walks):
    plain = simulate(seed=5, laps=0.3, speed=1.0)  # no imu
    mixed = concatenate([walks.subset(np.flatnonzero(walks.segment == 0)), plain])
    with pytest.raises(WifiSlamError, match=r"graphslam needs PDR .*inertial.* 1 of 2 walk"):
        GraphSLAM().fit(mixed)
    with pytest.raises(WifiSlamError, match="graphslam needs PDR"):
        GraphSLAM().fit(plain)


def test_deterministic(walks, fitted):
    again = GraphSLAM().fit(walks)
    np.testing.assert_array_equal(again.latent_mean_, fitted.latent_mean_)
    np.testing.assert_array_equal(again.closures_, fitted.closures_)
    np.testing.assert_array_equal(again.localize(walks).positions,
                                  fitted.localize(walks).positions)


def test_closures_are_offset_invariant_mutual_neighbours(walks):
    pairs, sim = wifi_closures(walks.rssi, walks.segment)
    assert pairs.shape[1] == 2 and len(pairs) == len(sim) > 0
    seg = walks.segment
    assert (seg[pairs[:, 0]] != seg[pairs[:, 1]]).all() and (pairs[:, 0] < pairs[:, 1]).all()
    shifted = walks.rssi + np.where(seg == 1, 6.0, 0.0)[:, None]  # another phone on walk 1
    again, _ = wifi_closures(shifted, seg)
    np.testing.assert_array_equal(again, pairs)
    # most closures are true: their scans are a few metres apart
    d = np.linalg.norm(walks.positions[pairs[:, 0]] - walks.positions[pairs[:, 1]], axis=1)
    assert np.median(d) < 3.0
    # within-walk closures (a walk of 1.3 laps passes its start again) need a time gap
    long = phone_walks(seed=1, n_walks=1, laps=1.3)
    within, _ = wifi_closures(long.rssi, long.segment, long.times, within_walk_gap_s=30.0)
    assert len(within) > 0
    assert (np.abs(long.times[within[:, 0]] - long.times[within[:, 1]]) >= 30.0).all()
    d = np.linalg.norm(long.positions[within[:, 0]] - long.positions[within[:, 1]], axis=1)
    assert np.median(d) < 3.0
    assert len(wifi_closures(long.rssi, long.segment)[0]) == 0  # one walk: none without


@pytest.mark.parametrize("loss", LOSSES)
def test_robust_factor_gives_the_loss_of_the_squared_distance(loss):
    q = np.array([0.0, 1e-12, 1e-6, 0.3, 1.0, 4.0, 50.0])
    rho, drho = robust_loss(q, loss)
    f, df = robust_factor(q, loss)
    np.testing.assert_allclose(f**2 * q, rho, rtol=1e-12, atol=1e-15)
    assert f[0] == 1.0 and rho[0] == 0.0 and drho[0] == 1.0
    h = 1e-6
    num = (robust_factor(q[3:] + h, loss)[0] - robust_factor(q[3:] - h, loss)[0]) / (2 * h)
    np.testing.assert_allclose(df[3:], num, rtol=1e-5, atol=1e-6)  # (huber: kink at q = 1)
    # the closed-form Jacobian of the pose graph agrees with finite differences
    from scipy.optimize._numdiff import approx_derivative

    from wifislam.models.graphslam import _Graph
    from wifislam.models.odometry import Odometry

    tr = phone_walks(n_walks=3, laps=0.3)
    pairs, _ = wifi_closures(tr.rssi, tr.segment)
    start = np.random.default_rng(0).normal(size=(3, 5)) * [0.3, 5, 5, 0.1, 0.002]
    g = _Graph(Odometry.from_trace(tr), pairs, 0, start, 2.0, True, True, loss)
    z = g.pack(start)
    J, Jn = g.jacobian(z), approx_derivative(g.residuals, z, method="3-point")
    assert np.abs(J - Jn).max() <= 1e-5 * np.abs(J).max()


def test_walk_components():
    seg = np.array([0, 0, 1, 1, 2, 2, 2, 3, 3])
    pairs = np.array([[0, 2], [4, 7], [1, 3]])
    comp = walk_components(pairs, [True, True, False], seg)
    assert comp.tolist() == [1, 1, 0, 0]  # walks 2+3: 5 scans, walks 0+1: 4
    comp = walk_components(pairs, [False, False, False], seg)
    assert comp.tolist() == [1, 2, 0, 3]  # alone: by size, ties by walk
    assert walk_components(pairs, [True, False, False], seg).tolist() == [0, 0, 1, 2]


def test_init_array_and_its_shape_check(walks):
    model = GraphSLAM(init=np.array(walks.positions)).fit(walks)
    assert ate(model.latent_mean_, walks.positions) < 0.2 * nil(walks.positions)
    with pytest.raises(WifiSlamError, match=r"init: expected a finite \(\d+, 2\) array"):
        GraphSLAM(init=np.zeros((3, 2))).fit(walks)
    with pytest.raises(WifiSlamError, match="init must be"):
        GraphSLAM(init="pca").fit(walks)
    with pytest.raises(WifiSlamError, match="closure_scope must be"):
        GraphSLAM(closure_scope="all").fit(walks)


@pytest.mark.parametrize("setting,value", [("closure_sd", 0.0), ("loss", "l3"),
                                           ("closure_quantile", 1.0), ("n_neighbors", 0)])
def test_bad_settings(walks, setting, value):
    with pytest.raises(WifiSlamError, match=setting if setting != "loss" else "unknown loss"):
        GraphSLAM(**{setting: value}).fit(walks)


def test_new_walk_is_placed_on_the_map(walks, fitted):
    new = phone_walks(seed=0, n_walks=5).subset(np.flatnonzero(
        phone_walks(seed=0, n_walks=5).segment == 4))  # walk 4 sees the same radio map
    loc = fitted.localize(new)
    assert loc.placed.all()
    assert np.nanmean(loc.errors) < 4.0  # nearest training scan's ground truth
    mean, var = fitted.transform(new)
    assert mean.shape == var.shape == (new.n_scans, 2) and (var > 0).all()


def test_save_load_round_trip(walks, fitted, tmp_path):
    fitted.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert type(again) is GraphSLAM and again.get_params() == fitted.get_params()
    np.testing.assert_array_equal(again.latent_mean_, fitted.latent_mean_)
    np.testing.assert_array_equal(again.closures_, fitted.closures_)
    np.testing.assert_array_equal(again.joined_, fitted.joined_)
    np.testing.assert_array_equal(again.localize(walks).positions,
                                  fitted.localize(walks).positions)


@pytest.mark.realdata
def test_ipin_route_joint_map(shared_data):
    """IPIN 2023 track 3, route 02: its 4 repetitions (two phone models) mapped jointly."""
    import warnings

    import wifislam
    from wifislam.data.formats import ipin

    files = sorted((shared_data / "ipin2023_track3" / "logfiles").glob(
        "IPIN2023_T3_TrainingTrial02_*"))
    if len(files) != 4:
        pytest.skip(f"IPIN route 02 needs 4 logfiles, found {len(files)}")
    lm = ipin.read_landmarks(files[0])
    origin = ipin.default_origin(lm.lat[0], lm.lon[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        trace = wifislam.concatenate([wifislam.load(p, origin=origin) for p in files])
    model = GraphSLAM().fit(trace)
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    level = nil(T[ok])
    sim = ate(model.latent_mean_[ok], T[ok])
    assert sim < 0.5 * level, (sim, level)
    assert sim < BOUND_IPIN02_M, sim
    assert model.joined_.all()


#: the bound of the IPIN route-02 test: benchmarks/graphslam_maps.py measured 0.68 m (similarity
#: alignment; no-information level 16.2 m), plus a margin
BOUND_IPIN02_M = 1.5
