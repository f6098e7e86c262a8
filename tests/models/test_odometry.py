"""The odometry prior (wifislam.models.odometry) and the DGLVM / Bayesian GPLVM with odometry=True.

Fits are short (two simulated walks of one lap, ~400 scans, m = 20, <= 200 iterations) and shared
through module-scoped fixtures. Synthetic odometry: each walk's true steps rotated by a per-walk
heading bias, scaled by a per-walk step factor, plus noise of a known variance.
"""

import dataclasses
import inspect
import math

import numpy as np
import pytest

from wifislam._jax import jnp
from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.models import gp
from wifislam.models import odometry as odo
from wifislam.walks.odometry import Odometry, START_SD
from wifislam.walks.vote import align_to_anchors, place_walks_with_rotations
from wifislam.models.inference import infer_latents_odometry
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models.dglvm import DGLVM
from wifislam.models.constants import LOG2PI

from gradcheck import fd_check

BIAS_DEG = (8.0, -10.0)  # heading bias of each walk's synthetic odometry
SCALE = (1.0, 1.12)  # step factor of each walk's synthetic odometry


def _rot(phi):
    c, s = math.cos(phi), math.sin(phi)
    return np.array([[c, -s], [s, c]])


def synthetic_odometry(trace, seed=0, length_sd=0.1, heading_sd=0.05):
    """Each walk's true displacements, rotated by its bias, scaled by its factor, plus noise."""
    rng = np.random.default_rng(seed)
    T, seg = trace.positions, trace.segment
    d = np.zeros_like(T)
    v = np.full(len(T), 0.01)
    for i in range(1, len(T)):
        if seg[i] != seg[i - 1]:
            continue
        w = seg[i]
        step = T[i] - T[i - 1]
        L2 = float(step @ step)
        v[i] = 0.5 * (length_sd**2 + heading_sd**2) * L2 + 0.01
        d[i] = SCALE[w] * _rot(math.radians(BIAS_DEG[w])) @ step + rng.normal(0, math.sqrt(v[i]), 2)
    return Odometry(d, v, trace.times, seg)


def metric_ate(X, T, scale=True):
    return absolute_trajectory_error(X, T, allow_reflection=False, with_scale=scale)["rmse"]


@pytest.fixture(scope="module")
def walks():
    return simulate(seed=1, laps=1, n_traces=3, concatenate=True)


@pytest.fixture(scope="module")
def floor(walks):
    tr = walks.subset(np.flatnonzero(walks.segment < 2))  # walks 0 and 1; 2 is a new walk
    return tr, synthetic_odometry(tr)


@pytest.fixture(scope="module")
def fitted(floor):
    tr, o = floor
    # the synthetic variances are the true ones: no need to shrink them (odometry_noise)
    return DGLVM(latent_dim=2, num_inducing=20, max_iter=200, seed=0, odometry=True,
                 odometry_noise=1.0).fit_with_odometry(tr, o)


@pytest.fixture(scope="module")
def wifi_only(floor):
    return DGLVM(latent_dim=2, num_inducing=20, max_iter=200, seed=0).fit(floor[0])


# ---------------------------------------------------------------------- the prior itself
def _small(n_walks=2, n=7, seed=0):
    rng = np.random.default_rng(seed)
    seg = np.repeat(np.arange(n_walks), n)
    t = np.concatenate([np.cumsum(rng.uniform(1, 3, n)) for _ in range(n_walks)])
    d = rng.normal(size=(n * n_walks, 2))
    v = rng.uniform(0.1, 0.5, n * n_walks)
    o = Odometry(d, v, t, seg)
    mu = rng.normal(size=(n * n_walks, 2)) * 3
    S = rng.uniform(0.05, 0.3, (n * n_walks, 2))
    raw = {"odo_heading": rng.normal(size=n_walks), "odo_log_scale": rng.normal(size=n_walks),
           "odo_drift": rng.normal(size=n_walks), "odo_offset": rng.normal(size=n_walks)}
    return o, mu, S, raw


def test_expected_log_prior_matches_the_dense_gaussian():
    # E_q[-log p(X)] from the prior written as one dense Gaussian (precision D^T V^-1 D)
    o, mu, S, raw = _small()
    arrays = odo.odometry_arrays(o, noise=1.7)
    walk = {k: np.asarray(v) for k, v in odo.walk_parameters(raw).items()}
    n = o.n_scans
    prev = np.asarray(arrays["prev"])
    step = np.asarray(arrays["step"]) > 0
    v = np.where(step, 1.7 * o.variances, START_SD**2)
    D = np.eye(n)
    c = np.zeros((n, 2))
    for i in range(n):
        if step[i]:
            D[i, prev[i]] = -1.0
            w = o.segment[i]
            phi = walk["heading_offset"][w] + walk["heading_drift"][w] * float(arrays["tau"][i])
            c[i] = walk["step_scale"][w] * _rot(phi) @ o.displacements[i]
    Lam = D.T @ np.diag(1 / v) @ D
    mean = np.linalg.solve(D, c)
    total = 0.0
    for k in range(2):
        r = mu[:, k] - mean[:, k]
        total += 0.5 * (np.trace(Lam @ np.diag(S[:, k])) + r @ Lam @ r + n * LOG2PI
                        - np.linalg.slogdet(Lam)[1])
    got = float(odo.expected_neg_log_prior(jnp.asarray(mu), jnp.asarray(S), arrays,
                                           odo.walk_parameters(raw)))
    assert got == pytest.approx(total, rel=1e-12)
    kl = float(odo.kl_odometry(jnp.asarray(mu), jnp.asarray(S), arrays, odo.walk_parameters(raw)))
    assert kl == pytest.approx(total - 0.5 * np.sum(LOG2PI + 1 + np.log(S)), rel=1e-12)
    # the step factors have geometric mean 1; the tau of an interval is its midpoint
    assert np.exp(np.mean(np.log(walk["step_scale"]))) == pytest.approx(1.0, abs=1e-12)
    t0 = o.times[:7]
    assert float(arrays["tau"][1]) == pytest.approx(0.5 * (t0[0] + t0[1]) - 0.5 * (t0[0] + t0[-1]))


def test_odometry_terms_gradient_matches_finite_differences():
    from jax.flatten_util import ravel_pytree

    o, mu, S, raw = _small()
    arrays = odo.odometry_arrays(o)
    params = {"mu": mu, "S": S, **raw}
    flat, unravel = ravel_pytree({k: jnp.asarray(v) for k, v in params.items()})

    def f(x):
        p = unravel(x)
        return (odo.kl_odometry(p["mu"], p["S"], arrays, odo.walk_parameters(p))
                + odo.neg_log_walk_prior(p))

    g = fd_check(f, np.asarray(flat))
    for name, gg in unravel(jnp.asarray(g)).items():
        if name != "odo_offset":  # the signal offsets act on the data term only
            assert np.abs(np.asarray(gg)).max() > 0, name


def test_full_loss_with_odometry_gradient_matches_finite_differences():
    from jax.flatten_util import ravel_pytree

    rng = np.random.default_rng(3)
    o, mu, S, raw = _small(n=6)
    n, p, m = o.n_scans, 5, 4
    Y = rng.normal(size=(n, p))
    heard = rng.uniform(size=(n, p)) < 0.7
    # closures between the walks, one of them false (far apart): the Cauchy term's gradient too
    o = o.with_closures([[1, 8], [3, 10], [0, 11]])
    data = {"Y": jnp.asarray(Y), "times": jnp.asarray(o.times), "segment": jnp.asarray(o.segment),
            "odometry": odo.odometry_arrays(o, heard=heard)}
    params = {"mu": mu, "S": np.log(S), "Z": rng.normal(size=(m, 2)) * 3,
              "variance": np.array(0.3), "lengthscales": np.array([1.2]),
              "noise": np.array(-1.0), **raw, "odo_ap_offset": rng.normal(size=(2, p))}
    flat, unravel = ravel_pytree({k: jnp.asarray(v) for k, v in params.items()})

    objective = gp.Objective(gp.Gaussian(1e-6, walk_offsets=True), gp.Odometry(),
                             (gp.Closures.of(o, 0.7),))

    def f(x):
        t = objective.terms(gp.unpack(unravel(x)), data)
        assert set(t) == {"data", "kl", "odometry_prior", "closures"}
        return -(t["data"] - t["kl"] - t["odometry_prior"] - t["closures"])

    g = fd_check(f, np.asarray(flat))
    for name, gg in unravel(jnp.asarray(g)).items():
        assert np.abs(np.asarray(gg)).max() > 0, name


def test_place_walks_recovers_a_translation_and_a_rotation():
    # two walks over the same straight-then-turning path, the second one's track rotated by 30
    # degrees and starting elsewhere; the signals are those of the true positions
    s = np.linspace(0, 30, 40)
    path = np.c_[np.minimum(s, 15), np.maximum(s - 15, 0)]
    aps = np.array([[0, 5], [10, -5], [20, 5], [15, 20], [5, 10], [25, 15]], float)
    rssi = -40 - 20 * np.log10(1 + np.linalg.norm(path[:, None] - aps[None], axis=2))
    true = np.vstack([path, path[3:-3]])
    rssi = np.vstack([rssi, rssi[3:-3]])
    seg = np.repeat([0, 1], [40, 34])
    tracks = true.copy()
    tracks[:40] -= tracks[0]
    tracks[40:] = (true[40:] - true[40]) @ _rot(math.radians(30)).T
    X, angles = place_walks_with_rotations(rssi, tracks, seg)
    # (the 5-degree grid and the votes of neighbouring scans leave a few degrees)
    assert angles[0] == 0.0 and angles[1] == pytest.approx(math.radians(-30), abs=math.radians(6))
    err = np.linalg.norm((X[40:] - X[0]) - (true[40:] - true[0]), axis=1)
    assert np.sqrt(np.mean(err**2)) < 1.0
    X0, angles0 = place_walks_with_rotations(rssi, tracks, seg, max_rotation=0.0)
    assert angles0[1] == 0.0  # translation only
    err0 = np.linalg.norm((X0[40:] - X0[0]) - (true[40:] - true[0]), axis=1)
    assert np.sqrt(np.mean(err0**2)) > 3.0
    # the first walk (the longest) stays where it was
    np.testing.assert_allclose(X[:40], tracks[:40])


def test_odometry_record_checks_and_positions():
    o, *_ = _small()
    P = o.positions()
    np.testing.assert_allclose(P[1] - P[0], o.displacements[1])
    assert (P[[0, 7]] == 0).all() and o.n_walks == 2
    with pytest.raises(WifiSlamError, match="variances must be positive"):
        Odometry(o.displacements, np.where(np.arange(14) == 3, np.inf, o.variances), o.times,
                     o.segment)
    with pytest.raises(WifiSlamError, match=r"\(n, 2\)"):
        Odometry(np.zeros((14, 3)), o.variances, o.times, o.segment)


# ---------------------------------------------------------------------- fits
def test_odometry_fit_recovers_the_two_walk_floor(floor, fitted, wifi_only):
    tr, o = floor
    T = tr.positions
    ate_odo = metric_ate(fitted.latent_mean_, T)
    ate_wifi = absolute_trajectory_error(wifi_only.latent_mean_, T)["rmse"]
    ate_pdr = metric_ate(o.positions(), T)  # both walks from (0, 0), unplaced
    assert ate_odo < 1.0 and ate_odo < 0.3 * ate_wifi and ate_odo < 0.3 * ate_pdr
    # in metres: the rigid ATE is close (the step factors' geometric mean is the PDR's, here 1.06)
    assert metric_ate(fitted.latent_mean_, T, scale=False) < 2.5
    # each walk's shape is the truth's up to its rotation and step factor
    for w in (0, 1):
        k = tr.segment == w
        assert metric_ate(fitted.latent_mean_[k], T[k]) < 1.0
    # the walk parameters: relative heading offset and step factor of walk 1 against walk 0
    rel = fitted.heading_offset_[1] - fitted.heading_offset_[0]
    assert math.degrees(rel) == pytest.approx(BIAS_DEG[0] - BIAS_DEG[1], abs=6.0)
    assert fitted.step_scale_[0] / fitted.step_scale_[1] == pytest.approx(SCALE[1], abs=0.06)
    # a signal offset per walk and AP
    assert fitted.heading_drift_.shape == (2,) and fitted.signal_offset_.shape == (2, tr.n_aps)
    # the odometry given, with the WiFi closures between the two walks found by the fit
    assert np.array_equal(fitted.odometry_.displacements, o.displacements)
    assert fitted.timescale_ is None
    pairs = fitted.odometry_.closures
    assert len(pairs) > 10 and (tr.segment[pairs[:, 0]] != tr.segment[pairs[:, 1]]).all()
    assert fitted.preprocessing_.method == "censored"  # "auto" with odometry
    assert 0.0 < fitted.miss_rate_ < 0.5 and wifi_only.miss_rate_ is None
    assert "WiFi loop closures in the objective" in fitted.placement_  # what the CLI prints
    assert "censored reading" in fitted.placement_
    assert np.allclose(fitted.lengthscales_[0], fitted.lengthscales_[1])  # one length scale
    assert set(fitted.terms_) == {"data", "kl", "logdet_R", "motion", "odometry_prior",
                                  "closures"}
    assert fitted.elbo_ == pytest.approx(
        fitted.terms_["data"] - fitted.terms_["kl"] + 0.01 * fitted.terms_["logdet_R"]
        - fitted.terms_["odometry_prior"] - fitted.terms_["closures"], rel=1e-8)


def test_closure_term_is_the_pose_graphs_cauchy_edge():
    from wifislam.walks.closures import CLOSURE_SD
    from wifislam.walks.factors import Between

    o, mu, _, _ = _small()
    pairs = np.array([[0, 7], [2, 9], [5, 13]])
    term = gp.Closures.of(o.with_closures(pairs), 2.0)
    got = float(term.terms({"mu": jnp.asarray(mu)}, {})["closures"])
    q = np.sum((mu[pairs[:, 0]] - mu[pairs[:, 1]]) ** 2, axis=1) / CLOSURE_SD**2
    assert got == pytest.approx(2.0 * 0.5 * np.sum(np.log1p(q)), rel=1e-12)
    # the pose graph's robust closure residuals have the same squared length, rho(q)
    r, _ = Between(pairs[:, 0], pairs[:, 1], CLOSURE_SD, loss="cauchy").terms(mu)
    assert got == pytest.approx(2.0 * 0.5 * np.sum(r**2), rel=1e-10)
    # weight 0, or no closures: no term
    assert gp.Closures.of(o.with_closures(pairs), 0.0) is None
    assert gp.Closures.of(o, 1.0) is None
    with pytest.raises(WifiSlamError, match="closure scan indices"):
        o.with_closures([[0, 99]])


def test_signal_offsets_per_walk_and_ap():
    raw = {"odo_offset": jnp.asarray([1.0, -2.0]),
           "odo_ap_offset": jnp.asarray([[0.0, 1.0, 0.0], [0.5, 0.0, 0.0]])}
    table = np.asarray(odo.signal_offsets(raw))
    np.testing.assert_allclose(table, odo.OFFSET_SD * np.array([[1.0], [-2.0]])
                               + odo.AP_OFFSET_SD * np.asarray(raw["odo_ap_offset"]))
    # a model saved before the per-AP offsets: one offset per walk
    assert np.asarray(odo.signal_offsets({"odo_offset": raw["odo_offset"]})).shape == (2, 1)
    Y = jnp.ones((3, 3))
    arrays = {"walk": jnp.asarray([0, 1, 1]), "heard": jnp.asarray(np.eye(3))}
    out = np.asarray(odo.offset_signals(Y, arrays, raw))
    np.testing.assert_allclose(out, 1.0 - np.eye(3) * table[[0, 1, 1]])  # heard readings only
    init = odo.initial_walk_params(4, 7)
    assert init["odo_ap_offset"].shape == (4, 7) and init["odo_heading"].shape == (4,)


def test_auto_preprocessing_censors_missed_aps_on_few_aps():
    from wifislam.models.dglvm import MISSING_MAX_APS
    from wifislam.models.fit.svi import AUTO_SVI_MIN_SCANS

    model = DGLVM(latent_dim=2, odometry=True)
    assert model._resolved_preprocessing(MISSING_MAX_APS) == "censored"
    assert model._resolved_preprocessing(MISSING_MAX_APS, 500) == "censored"
    # the stochastic solver has no censored term
    assert model._resolved_preprocessing(MISSING_MAX_APS, AUTO_SVI_MIN_SCANS) == "missing"
    assert model._resolved_preprocessing(MISSING_MAX_APS + 1) == "uw-classic"  # the cost
    assert DGLVM(latent_dim=2)._resolved_preprocessing(10) == "uw-classic"
    assert DGLVM(latent_dim=2, odometry=True,
                 preprocessing="nan-floor")._resolved_preprocessing(10) == "nan-floor"
    # "missing" keeps every heard reading (nan-floor drops those at or below its floor)
    from wifislam.data import Preprocessing

    rssi = np.array([[-60.0, -95.0, np.nan]])
    np.testing.assert_allclose(Preprocessing("missing").transform(rssi),
                               [[25.0 / 15, -10.0 / 15, np.nan]])
    assert np.isnan(Preprocessing("nan-floor").transform(rssi)[0, 1:]).all()


def test_without_odometry_nothing_changes(wifi_only):
    assert wifi_only.preprocessing_.method == "uw-classic"  # "auto" without odometry
    assert wifi_only.heading_offset_ is None and wifi_only.odometry_ is None
    assert set(wifi_only.terms_) == {"data", "kl", "logdet_R", "motion"}
    assert "odo_heading" not in wifi_only.params_
    assert wifi_only.params_["lengthscales"].shape == (2,)
    for cls in (DGLVM, BayesianGPLVM):
        sig = inspect.signature(cls.__init__).parameters
        assert sig["odometry"].default is False and sig["odometry_noise"].default == 0.05
        # chosen together on the development data (docs/decisions.md)
        assert sig["closure_weight"].default == 10.0


def test_odometry_settings_and_data_errors(floor):
    tr, o = floor
    with pytest.raises(WifiSlamError, match="latent_dim=2"):
        DGLVM(latent_dim=3, odometry=True).fit_with_odometry(tr, o)
    with pytest.raises(WifiSlamError, match="odometry_noise"):
        BayesianGPLVM(latent_dim=2, odometry=True, odometry_noise=0.0).fit_with_odometry(tr, o)
    with pytest.raises(WifiSlamError, match="odometry=True"):
        DGLVM(latent_dim=2).fit_with_odometry(tr, o)
    with pytest.raises(WifiSlamError, match="no.*inertial|inertial streams"):
        DGLVM(latent_dim=2, odometry=True, max_iter=2).fit(tr)  # the simulation has no IMU here
    short = tr.subset(np.arange(tr.n_scans - 5))
    with pytest.raises(WifiSlamError, match="same scans"):
        DGLVM(latent_dim=2, odometry=True, max_iter=2).fit_with_odometry(short, o)


def test_save_load_and_new_scans(fitted, floor, tmp_path):
    from wifislam.models.persistence import load_model

    tr, o = floor
    fitted.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.odometry and again.odometry_noise == 1.0
    for name in ("heading_offset_", "step_scale_", "heading_drift_", "signal_offset_",
                 "latent_mean_"):
        np.testing.assert_array_equal(getattr(again, name), getattr(fitted, name))
    np.testing.assert_array_equal(again.odometry_.displacements, o.displacements)
    # new scans of walk 1 (no inertial streams): placed scan by scan near where they belong
    idx = np.flatnonzero(tr.segment == 1)[::4]
    mean, var = again.transform(tr.subset(idx))
    np.testing.assert_allclose(mean, fitted.transform(tr.subset(idx))[0], atol=1e-8)
    assert np.median(np.linalg.norm(mean - fitted.latent_mean_[idx], axis=1)) < 2.0
    assert (var > 0).all()


def test_new_walk_inferred_jointly_with_its_own_odometry(fitted, floor, walks):
    # a third walk of the floor: its own odometry, rotated by 20 degrees and 10 % longer steps
    idx = np.flatnonzero(walks.segment == 2)
    tr3 = walks.subset(idx[: int(0.6 * idx.size)])
    T = tr3.positions
    d = np.zeros_like(T)
    d[1:] = 1.1 * (np.diff(T, axis=0) @ _rot(math.radians(20)).T)
    v = np.full(len(T), 0.02)
    o3 = Odometry(d, v, tr3.times, tr3.segment)
    data = fitted._prepare(tr3)
    joint, _ = infer_latents_odometry(fitted, data, o3)
    alone, _ = infer_latents_odometry(fitted, data, None)
    # into the map's frame: the map's similarity transform to the truth of the training scans
    tf = absolute_trajectory_error(fitted.latent_mean_, floor[0].positions,
                                   allow_reflection=False)["transform"]
    err_joint = np.linalg.norm(tf.apply(joint) - T, axis=1)
    err_alone = np.linalg.norm(tf.apply(alone) - T, axis=1)
    assert np.sqrt(np.mean(err_joint**2)) < 1.0  # 0.76 m measured
    assert np.sqrt(np.mean(err_joint**2)) < 0.8 * np.sqrt(np.mean(err_alone**2))  # 1.06 m


def test_fit_from_the_simulated_imu():
    if "imu" not in inspect.signature(simulate).parameters:
        pytest.skip("the simulator has no IMU")
    tr = simulate(seed=2, laps=1, n_traces=2, concatenate=True, imu=True, speed=1.0,
                  scan_interval=2.0)
    model = DGLVM(latent_dim=2, num_inducing=20, max_iter=200, seed=0, odometry=True).fit(tr)
    X, T = model.latent_mean_, tr.positions
    pdr = model.odometry_.positions()
    per_walk = max(metric_ate(pdr[tr.segment == w], T[tr.segment == w], scale=False)
                   for w in (0, 1))
    assert len(model.odometry_.tracks) == 2
    assert metric_ate(X, T) < 1.5 and metric_ate(X, T) < per_walk
    # localize a held-out stretch with its own IMU: joint inference under its odometry
    loc = model.localize(tr.subset(np.flatnonzero(tr.segment == 1)[10:40]))
    assert np.isfinite(loc.latent_mean).all()


# ---------------------------------------------------------------------- anchors
def _anchors_at(trace, rows):
    from wifislam.data.anchors import Anchors

    names = [trace.segment_names[s] for s in trace.segment[rows]]
    return Anchors(tuple(names), trace.times[rows], trace.positions[rows])


def test_align_to_anchors_moves_the_start_into_the_anchors_frame():
    rng = np.random.default_rng(3)
    T = rng.normal(size=(30, 2)) * 5
    phi = math.radians(70.0)
    X = (T - 2.0) @ _rot(-phi).T  # the map, turned and shifted away from the building frame
    o = Odometry(np.zeros((30, 2)), np.ones(30), np.arange(30.0), np.zeros(30, int))
    moved, angles = align_to_anchors(X, np.zeros(1), o.with_anchors([0, 10, 20], T[[0, 10, 20]]))
    assert np.allclose(moved, T, atol=1e-9) and math.degrees(angles[0]) == pytest.approx(70.0)
    one, _ = align_to_anchors(X, np.zeros(1), o.with_anchors([5], T[[5]]))
    assert np.allclose(one[5], T[5]) and np.allclose(one - one[5], X - X[5])
    with pytest.raises(WifiSlamError, match="anchor scan indices"):
        o.with_anchors([30], [[0.0, 0.0]])


def test_anchors_put_the_map_in_the_building_frame(floor, fitted):
    tr, o = floor
    T = tr.positions

    def absolute(X):
        return float(np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))))

    rows = np.array([0, int(np.flatnonzero(tr.segment == 1)[40]), 150])
    model = DGLVM(latent_dim=2, num_inducing=20, max_iter=150, seed=0, odometry=True,
                  odometry_noise=1.0)
    model.fit_with_odometry(tr, o, anchors=_anchors_at(tr, rows))
    # with no alignment at all, about as good as the anchor-free map after its best rigid
    # alignment (1.85 against 1.53 m with the per-AP signal offsets and the closures)
    assert absolute(model.latent_mean_) < 1.3 * metric_ate(fitted.latent_mean_, T, scale=False)
    # without anchors the map is in the PDR's frame, metres from the building's (4.6 m since
    # the pose-graph placement, 5+ m before)
    assert absolute(model.latent_mean_) < 2.0 < 4.0 < absolute(fitted.latent_mean_)
    assert model.odometry_.n_anchors == 3
    # the anchors set the frame, not the scale: the step factors' geometric mean stays 1
    assert np.exp(np.mean(np.log(model.step_scale_))) == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(WifiSlamError, match="odometry=True"):
        DGLVM(latent_dim=2).fit(tr, anchors=_anchors_at(tr, rows))


def test_anchors_with_the_stochastic_solver(floor):
    tr, o = floor
    T = tr.positions
    rows = np.array([0, int(np.flatnonzero(tr.segment == 1)[40]), 150])
    model = DGLVM(latent_dim=2, num_inducing=20, max_iter=40, seed=0, odometry=True,
                  odometry_noise=1.0, solver="svi", batch_size=128)
    model.fit_with_odometry(tr, o, anchors=_anchors_at(tr, rows))
    assert np.isfinite(model.latent_mean_).all()
    absolute = float(np.sqrt(np.mean(np.sum((model.latent_mean_ - T) ** 2, axis=1))))
    assert absolute < 3.0  # in the building's frame without alignment


def test_a_map_in_metres_keeps_x_then_y(fitted, monkeypatch):
    """The odometry model's latent map is the floor's x, y in metres: the map dimensions (the
    columns of latent.csv and the figures) stay in that order whatever the length scales say."""
    model = fitted
    assert model.map_in_metres and model.map_dims_ == (0, 1)
    monkeypatch.setattr(type(model), "relevance_order_", property(lambda self: np.array([1, 0])))
    assert model.map_dims_ == (0, 1)
    np.testing.assert_array_equal(model.latent_map(), model.latent_mean_[:, :2])


def test_offsets_of_aps_a_walk_never_heard_are_not_carried_and_change_nothing(floor,
                                                                              monkeypatch):
    tr, o = floor
    rssi = np.array(tr.rssi, dtype=float)
    rssi[tr.segment == 1, 0] = np.nan  # walk 1 never hears AP 0
    tr = dataclasses.replace(tr, rssi=rssi)
    unheard = odo.unheard_ap_offsets(np.isfinite(rssi), tr.segment, 2)
    want = np.stack([np.isnan(rssi[tr.segment == w]).all(axis=0) for w in (0, 1)])
    np.testing.assert_array_equal(unheard, want)
    assert unheard[1, 0] and not unheard[0, 0]

    def fit():  # a few iterations: L-BFGS on fewer numbers rounds differently, and over
        # long fits such rounding grows (~1e-2 after 30 iterations, as from any reordered sum)
        return DGLVM(latent_dim=2, num_inducing=20, max_iter=8, seed=0, odometry=True,
                     preprocessing="uw-classic").fit_with_odometry(tr, o)

    import wifislam.models.fit.lbfgs as lbfgs

    seen, minimize = [], lbfgs.minimize

    def spy(*a, fixed=None, **k):  # what the fit handed L-BFGS as fixed
        seen.append(None if fixed is None else int(np.asarray(fixed["odo_ap_offset"]).sum()))
        return minimize(*a, fixed=fixed, **k)

    monkeypatch.setattr(lbfgs, "minimize", spy)
    carried = fit()
    assert seen == [int(unheard.sum())]
    monkeypatch.setattr(odo, "unheard_ap_offsets", lambda h, w, n: np.zeros((n, h.shape[1]), bool))
    every = fit()
    assert seen[-1] == 0
    np.testing.assert_allclose(carried.params_["odo_ap_offset"][1, 0], 0.0, atol=0)
    np.testing.assert_allclose(carried.latent_mean_, every.latent_mean_, atol=1e-6)
    np.testing.assert_allclose(carried.signal_offset_, every.signal_offset_, atol=1e-8)


def test_a_resumed_fit_does_not_place_the_walks_again(monkeypatch):
    """--resume of a phone fit starts where it stopped: the walks' placement (minutes on a
    floor of a hundred walks) is not run again, and the fit goes on from the checkpoint."""
    import wifislam.models.dglvm_odometry as dglvm_odometry

    tr = simulate(seed=2, laps=1, n_traces=2, concatenate=True, imu=True, speed=1.0,
                  scan_interval=2.0)
    saved = []
    settings = dict(latent_dim=2, num_inducing=10, seed=0, odometry=True)
    first = DGLVM(max_iter=4, **settings).fit(tr, checkpoint=saved.append)
    assert "placed" in first.placement_ and "not placed again" not in first.placement_

    def placed_again(*args, **kwargs):
        raise AssertionError("the walks were placed again")

    monkeypatch.setattr(dglvm_odometry, "prepare_walks", placed_again)
    resumed = DGLVM(max_iter=7, **settings).fit(tr, resume=saved[-1])
    assert "not placed again" in resumed.placement_
    assert len(resumed.fit_result_.objective_history) > len(saved[-1].objective_history)
    assert np.isfinite(resumed.latent_mean_).all()
