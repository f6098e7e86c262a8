"""GPLVMWiFiSLAM: the MAP GPLVM WiFi-SLAM of Ferris, Fox and Lawrence (2007)."""

import json

import numpy as np
import pytest

from wifislam.data import ScanTrace
from wifislam.evaluation.metrics import absolute_trajectory_error, error_stats
from wifislam.models.gp.map_objective import MapSettings, negative_map
from wifislam.models.map_gplvm import GPLVMWiFiSLAM
from wifislam._jax import jax, jnp


def synthetic_walk(n=60, p=12, seed=0, noise_db=1.0):
    """A robot loop (a rounded rectangle, 40 m x 20 m) and smooth random RSSI fields, in dBm."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pos = np.c_[20 * np.sign(np.cos(t)) * np.abs(np.cos(t)) ** 0.5,
                10 * np.sign(np.sin(t)) * np.abs(np.sin(t)) ** 0.5]
    W = rng.normal(scale=1 / 8.0, size=(2, p, 6))  # random Fourier features, ~8 m length scale
    b = rng.uniform(0, 2 * np.pi, (p, 6))
    f = np.cos(np.einsum("nd,dpk->npk", pos, W) + b).sum(-1) / np.sqrt(3)
    rssi = -60 + 10 * f + noise_db * rng.standard_normal((n, p))
    rssi = np.minimum(rssi, -20.0)
    return ScanTrace(rssi=rssi, times=2.0 * np.arange(n), ap_ids=[f"ap{j}" for j in range(p)],
                     positions=pos, name="synthetic")


def _flat_loss(model_kw, trace, seed=0):
    """The MAP loss of a tiny problem as a function of one flat vector, with its settings."""
    from jax.flatten_util import ravel_pytree

    from wifislam.models.back_constraints import KernelBackConstraint
    from wifislam.data.preprocess import Preprocessing

    Y = Preprocessing("uw-classic").fit(trace.rssi).transform(trace.rssi)
    Y = Y - Y.mean(0)
    n, q = Y.shape[0], 2
    rng = np.random.default_rng(seed)
    K_bc = jnp.asarray(KernelBackConstraint().fit(Y).features(Y))
    params = {"A": rng.normal(scale=0.3, size=(n, q)), "variance": np.array(0.3),
              "lengthscales": rng.normal(scale=0.2, size=q), "noise": np.array(-2.0)}
    sparse = model_kw.get("sparse", False)
    if sparse:
        params["Z"] = rng.normal(size=(7, q))
    params = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
    data = {"Y": jnp.asarray(Y), "times": jnp.asarray(trace.times), "segment": jnp.asarray(trace.segment)}
    settings = MapSettings(jnp.asarray(1e-6), jnp.asarray(float(Y.size)))
    flat, unravel = ravel_pytree(params)
    tau, tied = jnp.full(q, 30.0), model_kw.get("tied")

    def f(x):
        return negative_map(unravel(x), 1.0, (sparse, "dynamics"), data, settings, K_bc, tau, tied)

    return jax.jit(f), flat


@pytest.mark.parametrize("kw", [{}, {"sparse": True}, {"tied": 0.35}])
def test_gradient_matches_finite_differences(kw):
    trace = synthetic_walk(n=15, p=5, seed=3)
    f, x0 = _flat_loss(kw, trace)
    g = np.asarray(jax.grad(f)(x0))
    rng = np.random.default_rng(1)
    for _ in range(3):
        d = rng.standard_normal(x0.shape)
        d /= np.linalg.norm(d)
        h = 1e-5
        fd = (float(f(x0 + h * d)) - float(f(x0 - h * d))) / (2 * h)
        assert fd == pytest.approx(float(g @ d), rel=1e-5, abs=1e-9)


def test_fit_improves_objective_and_beats_random_placement():
    tr = synthetic_walk()
    m = GPLVMWiFiSLAM(max_iter=100, seed=0).fit(tr)
    hist = m.fit_result_.objective_history
    assert hist[-1] > hist[0]
    assert m.objective_ == pytest.approx(m.terms_["loglik"] + m.terms_["prior"], rel=1e-8)
    assert m.latent_mean_.shape == (60, 2) and np.all(m.latent_var_ == 0)
    assert m.relevance_.shape == (2,)
    ate = absolute_trajectory_error(m.latent_map(), tr.positions)["rmse"]
    rng = np.random.default_rng(0)
    random_ate = np.median([absolute_trajectory_error(rng.standard_normal((60, 2)), tr.positions)["rmse"]
                            for _ in range(5)])
    assert ate < 0.6 * random_ate
    json.dumps(m.settings_json())


def test_deterministic_with_seed():
    tr = synthetic_walk(seed=1)
    a = GPLVMWiFiSLAM(max_iter=30, seed=2).fit(tr)
    b = GPLVMWiFiSLAM(max_iter=30, seed=2).fit(tr)
    np.testing.assert_array_equal(a.latent_mean_, b.latent_mean_)
    assert a.objective_ == b.objective_


def test_inference_without_back_constraints_and_predict_signal():
    tr = synthetic_walk(seed=2)
    m = GPLVMWiFiSLAM(back_constraints=False, dynamics=False, max_iter=150).fit(tr)
    # training scans placed again land at (or next to) their own latent points
    loc = m.localize(tr)
    assert loc.latent_mean.shape == (60, 2)
    assert np.mean(np.abs(loc.nearest_scan - np.arange(60)) <= 1) > 0.8
    mean, std = m.predict_signal(m.latent_mean_[:5])
    assert mean.shape == (5, 12) and std.shape == (5, 12) and np.all(std > 0)
    assert np.abs(mean - tr.rssi[:5]).mean() < 3.0  # dBm; the fields vary by ~10 dB


def test_back_constrained_new_scans_placed_by_the_mapping():
    tr = synthetic_walk(seed=4)
    m = GPLVMWiFiSLAM(max_iter=30).fit(tr)
    X, V = m.transform(tr)
    np.testing.assert_allclose(X, m.latent_mean_, atol=1e-10)
    assert np.all(V == 0)


def test_sparse_path_runs():
    tr = synthetic_walk(seed=5)
    m = GPLVMWiFiSLAM(full_gp_max_n=30, num_inducing=15, max_iter=25).fit(tr)
    assert m.sparse_ and m.inducing_.shape == (15, 2)
    assert m.fit_result_.objective_history[-1] > m.fit_result_.objective_history[0]


def test_uw_floor(shared_data):
    from wifislam.data import load

    tr = load(shared_data / "uw_robot_wireless" / "uw-floor.txt")
    m = GPLVMWiFiSLAM().fit(tr.train)
    loc = m.localize(tr.test)
    e = error_stats(loc.errors)
    ate = absolute_trajectory_error(m.latent_map(), tr.train.positions)
    print(f"GPLVM UW: lap 2 mean {e['mean']:.2f} median {e['median']:.2f} p90 {e['p90']:.2f} m; "
          f"lap 1 ATE rmse {ate['rmse']:.2f} mean {ate['mean']:.2f} m; "
          f"fit {m.fit_result_.wall_time:.1f} s, {m.fit_result_.n_iter} iterations")
    assert e["mean"] < 6.0
    assert ate["rmse"] < 8.0
