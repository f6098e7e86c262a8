"""The censored "not heard" likelihood (wifislam.models.gp.not_heard, preprocessing "censored")."""

import numpy as np
import pytest
from scipy import integrate, stats

from wifislam._jax import jnp
from wifislam.models.gp import not_heard
from wifislam.models import odometry as odo
from wifislam.walks.odometry import Odometry
from wifislam.models import gp
from wifislam.models.gp.bound import bound_stats, posterior_from_stats, predict_f

from gradcheck import fd_check


def test_sensitivities_are_each_walks_weakest_reading():
    Y = np.array([[0.1, np.nan], [-0.4, 0.3], [np.nan, -0.2], [np.nan, np.nan], [0.5, -0.9]])
    seg = np.array([0, 0, 1, 2, 1])
    s = not_heard.sensitivities(Y, seg)
    # walk 2 heard nothing: the weakest reading of all
    np.testing.assert_allclose(s, [-0.4, -0.4, -0.9, -0.9, -0.9])


def test_censored_loglik_matches_numerical_integration():
    mean, var, t, noise, eps = 0.3, 0.2, -0.5, 0.04, 0.07

    def integrand(f):
        p = eps + (1 - eps) * stats.norm.cdf((t - f) / np.sqrt(noise))
        return np.log(p) * stats.norm.pdf(f, mean, np.sqrt(var))

    want, _ = integrate.quad(integrand, mean - 12 * np.sqrt(var), mean + 12 * np.sqrt(var))
    heard = jnp.asarray([[0.0, 1.0]])  # one not heard, one heard reading
    got = not_heard.censored_loglik(jnp.full((1, 2), mean), jnp.full((1, 2), var),
                                    jnp.full((1, 2), t), heard, noise, eps)
    assert float(got) == pytest.approx(want + np.log1p(-eps), rel=2e-4)


def test_censored_loglik_is_finite_far_in_the_tail_and_equals_the_log_cdf_form():
    from wifislam._jax import jax

    # f certain (var 0), an AP predicted 80 noise sds above the threshold, and a miss
    # rate that went to ~1e-18
    mean = jnp.asarray([[0.0, 0.0, 3.0]])
    var = jnp.asarray([[0.0, 0.3, 0.3]])
    t = jnp.asarray([[-0.5, -0.5, -5.0]])
    heard = jnp.zeros((1, 3))

    def both(mean, var, t, eps):
        got = not_heard.censored_loglik(mean, var, t, heard, 0.01, eps)
        x, w = np.polynomial.hermite.hermgauss(not_heard.GH_NODES)
        sd = jnp.sqrt(2 * jnp.maximum(var, not_heard.VAR_FLOOR))
        z = (t[..., None] - mean[..., None] - sd[..., None] * x) / 0.1
        e = jnp.maximum(eps, not_heard.MISS_RATE_FLOOR)
        logp = jnp.logaddexp(jnp.log(e), jnp.log1p(-e) + jax.scipy.special.log_ndtr(z))
        return got, jnp.sum(logp @ (w / np.sqrt(np.pi)))

    for eps in (0.05, 1e-18):
        got, want = both(mean, var, t, jnp.asarray(eps))
        assert np.isfinite(float(got)) and float(got) == pytest.approx(float(want), rel=1e-12)
        g = jax.grad(lambda a, b, c: both(a, b, c, jnp.asarray(eps))[0], argnums=(0, 1, 2))(
            mean, var, t)
        assert all(np.isfinite(np.asarray(x)).all() for x in g)


def test_f_moments_at_a_known_position_are_the_posterior_predictive():
    rng = np.random.default_rng(0)
    n, p, m = 30, 4, 6
    mu = rng.normal(size=(n, 2)) * 2
    Z = rng.normal(size=(m, 2)) * 2
    Y = rng.normal(size=(n, p))
    mask = jnp.asarray((rng.uniform(size=(n, p)) < 0.6).astype(float))
    S = np.full((n, 2), 1e-12)  # q(x_i) a point: the moments are the predictive ones
    args = (jnp.asarray(Z), 0.8, jnp.asarray([1.3, 0.9]))
    st = bound_stats(jnp.asarray(Y), jnp.asarray(mu), jnp.asarray(S), *args, mask)
    mean, var = not_heard.f_moments(st, jnp.asarray(mu), jnp.asarray(S), *args, 0.1, 1e-6)
    post = posterior_from_stats(st, *args, 0.1, 1e-6)
    pm, pv = predict_f(post, jnp.asarray(mu))
    np.testing.assert_allclose(mean, pm, atol=1e-9)
    np.testing.assert_allclose(var, pv, rtol=1e-6, atol=1e-9)
    # an uncertain position spreads f: its variance grows
    S2 = np.full((n, 2), 0.5)
    st2 = bound_stats(jnp.asarray(Y), jnp.asarray(mu), jnp.asarray(S2), *args, mask)
    _, var2 = not_heard.f_moments(st2, jnp.asarray(mu), jnp.asarray(S2), *args, 0.1, 1e-6)
    assert np.median(np.asarray(var2) - np.asarray(var)) > 0


def test_loss_with_censored_readings_gradient_matches_finite_differences():
    from jax.flatten_util import ravel_pytree

    rng = np.random.default_rng(4)
    n, p, m = 12, 4, 4
    seg = np.repeat([0, 1], 6)
    times = np.r_[np.arange(6.0), np.arange(6.0)]
    steps = rng.normal(size=(n, 2))
    steps[[0, 6]] = 0
    o = Odometry(steps, np.full(n, 0.1), times, seg)
    Y = rng.normal(size=(n, p))
    heard = rng.uniform(size=(n, p)) < 0.6
    data = {"Y": jnp.asarray(np.where(heard, Y, 0.0)), "mask": jnp.asarray(heard.astype(float)),
            "censor_s": jnp.asarray(not_heard.sensitivities(np.where(heard, Y, np.nan), seg)),
            "times": jnp.asarray(times), "segment": jnp.asarray(seg),
            "odometry": odo.odometry_arrays(o, heard=heard)}
    params = {"mu": o.positions() + 0.1 * rng.normal(size=(n, 2)),
              "S": np.log(np.full((n, 2), 0.05)), "Z": rng.normal(size=(m, 2)) * 2,
              "variance": np.array(0.3), "lengthscales": np.array([1.5]), "noise": np.array(-1.0),
              **odo.initial_walk_params(2, p), not_heard.PARAM: np.array(-2.0)}
    params["odo_offset"] = rng.normal(size=2) * 0.3
    params["odo_ap_offset"] = rng.normal(size=(2, p)) * 0.3
    flat, unravel = ravel_pytree({k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()})

    censored = gp.Objective(gp.Censored(1e-6, walk_offsets=True), gp.Odometry())

    def f(x):
        return -censored.value(gp.unpack(unravel(x)), data)

    g = fd_check(f, np.asarray(flat))
    grads = unravel(jnp.asarray(g))
    assert abs(float(grads[not_heard.PARAM])) > 0
    # the censored term is there: without it the data term is the heard readings' bound alone
    gaussian = gp.Objective(gp.Gaussian(1e-6, walk_offsets=True), gp.Odometry())
    t1 = censored.terms(gp.unpack(unravel(flat)), data)
    t0 = gaussian.terms(gp.unpack(unravel(flat)), data)
    assert float(t1["data"]) < float(t0["data"])  # log-probabilities of the not heard < 0


def test_censored_needs_the_full_batch_solver():
    from wifislam.data.simulator import simulate
    from wifislam.errors import WifiSlamError
    from wifislam.models.dglvm import DGLVM

    tr = simulate(seed=2, laps=0.3, n_traces=2, concatenate=True, imu=True)
    model = DGLVM(latent_dim=2, odometry=True, preprocessing="censored", solver="svi",
                  max_iter=1)
    with pytest.raises(WifiSlamError, match="censored.*full-batch"):
        model.fit(tr)


def test_new_scans_are_read_as_the_average_training_phone():
    from types import SimpleNamespace

    from wifislam.data import Preprocessing

    offsets = np.array([[-2.0, -1.0, 0.0], [-3.0, -2.0, 1.0]])  # (W, p)
    model = SimpleNamespace(preprocessing_=Preprocessing("censored"), signal_offset_=offsets,
                            params_={not_heard.PARAM: np.array(0.0)})
    np.testing.assert_allclose(not_heard.signal_level(model), [-2.5, -1.5, 0.5])
    Y = np.array([[0.2, np.nan, -0.1], [np.nan, 0.4, np.nan]])
    c = not_heard.new_scan_censoring(model, Y, np.array([0, 0]))
    # the new walk's weakest reading (-0.1) less the level, per AP; eps = sigmoid(0)
    np.testing.assert_allclose(np.asarray(c["threshold"]), [[2.4, 1.4, -0.6]] * 2)
    assert float(c["eps"]) == pytest.approx(0.5)
    other = SimpleNamespace(preprocessing_=Preprocessing("missing"), signal_offset_=offsets,
                            params_={})
    assert not_heard.signal_level(other) == 0.0 and not_heard.new_scan_censoring(
        other, Y, np.array([0, 0])) is None


def test_no_miss_rate_where_every_scan_heard_every_ap():
    import dataclasses

    from wifislam.data.simulator import simulate
    from wifislam.models.dglvm import DGLVM

    tr = simulate(seed=2, laps=0.3, n_traces=2, concatenate=True, imu=True)
    tr = dataclasses.replace(tr, rssi=np.where(np.isnan(tr.rssi), -85.0, tr.rssi))
    model = DGLVM(latent_dim=2, odometry=True, preprocessing="censored", num_inducing=10,
                  max_iter=3).fit(tr)
    assert model.preprocessing_.method == "censored"
    assert model.miss_rate_ is None and not_heard.PARAM not in model.params_
    assert not_heard.new_scan_censoring(model, tr.rssi, tr.segment) is None
    assert np.isfinite(model.latent_mean_).all()
