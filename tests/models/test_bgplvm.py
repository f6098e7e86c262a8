"""Bayesian GPLVM and DGLVM fits on simulated walks (wifislam.models.dglvm).

Fits are short (q = 2, m = 20-30, <= 300 L-BFGS iterations on one ~200-scan lap) and shared
across tests through module-scoped fixtures.
"""

import numpy as np
import pytest
from sklearn.decomposition import PCA

from wifislam._jax import jax, jnp
from wifislam.data.simulator import simulate
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.errors import WifiSlamError
from wifislam.models import gp
from wifislam.models.gp import diversity
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models.dglvm import DGLVM


def _monotone(h, rtol=1e-8):
    h = np.asarray(h, float)
    return bool(np.all(np.diff(h) >= -rtol * np.maximum(np.abs(h[:-1]), 1.0)))


@pytest.fixture(scope="module")
def walk():
    tr = simulate(seed=1, laps=2)  # ~380 scans; train = lap 1 (~198), test = lap 2
    return tr.train, tr.test


@pytest.fixture(scope="module")
def bgplvm_static(walk):
    return BayesianGPLVM(latent_dim=2, num_inducing=20, max_iter=150, init_noise_iters=50,
                         seed=0).fit(walk[0])


@pytest.fixture(scope="module")
def bgplvm_dyn(walk):
    return BayesianGPLVM(latent_dim=2, num_inducing=30, dynamics=True, max_iter=300,
                         seed=0).fit(walk[0])


@pytest.fixture(scope="module")
def dglvm(walk):
    return DGLVM(latent_dim=2, num_inducing=30, diversity=0.01, dynamics=True, max_iter=300,
                 seed=0).fit(walk[0])


def _pca_ate(model, trace):
    Y = np.asarray(model.train_signals_, float)
    Y = np.where(np.isnan(Y), np.nanmean(Y, 0), Y)
    return absolute_trajectory_error(PCA(2).fit_transform(Y), trace.positions)["rmse"]


def _params_finite(model):
    return all(np.isfinite(np.asarray(v)).all() for v in model.params_.values())


# ---------------------------------------------------------------------- fits
def test_bgplvm_raises_elbo_monotonically(bgplvm_static):
    m = bgplvm_static
    h = m.fit_result_.objective_history
    assert len(h) == m.fit_result_.n_iter + 1
    assert _monotone(h)
    assert h[-1] > h[0]
    assert m.elbo_ == h[-1]
    assert _params_finite(m)
    assert np.isfinite(m.latent_mean_).all() and (m.latent_var_ > 0).all()
    assert m.latent_mean_.shape == (m.train_signals_.shape[0], 2)
    assert m.lengthscales_.shape == (2,) and (m.lengthscales_ > 0).all()
    assert m.diversity == 0.0 and not m.dynamics


def test_dynamic_bgplvm_recovers_walk_better_than_pca(walk, bgplvm_dyn):
    # measured (sim seeds 0/1): dynamic BGPLVM ATE 4.4/4.0 m against PCA 5.1/5.3 m. The static
    # BGPLVM at q = 2 does not reliably beat PCA here (5.9/5.2 m after convergence), so the
    # comparison is made with the dynamics prior on.
    m = bgplvm_dyn
    assert _monotone(m.fit_result_.objective_history)
    ate = absolute_trajectory_error(m.latent_map(), walk[0].positions)["rmse"]
    assert ate < _pca_ate(m, walk[0])
    assert _params_finite(m) and (m.timescale_ > 0).all()


def test_dglvm_fit(walk, dglvm):
    m = dglvm
    h = m.fit_result_.objective_history
    assert _monotone(h) and h[-1] > h[0]
    assert _params_finite(m)
    ate = absolute_trajectory_error(m.latent_map(), walk[0].positions)["rmse"]
    assert ate < _pca_ate(m, walk[0])
    # the reported ELBO is the objective of eq. 6: data - KL + lambda log det R
    t = m.terms_
    assert m.elbo_ == pytest.approx(t["data"] - t["kl"] + 0.01 * t["logdet_R"], rel=1e-9)
    assert np.isfinite(t["logdet_R"]) and t["logdet_R"] <= 1e-6 * len(m.latent_mean_)


def test_same_seed_same_result_different_seed_differs(walk):
    kw = dict(latent_dim=2, num_inducing=30, diversity=0.01, dynamics=True, max_iter=30,
              init_noise_iters=10)
    a = DGLVM(seed=0, **kw).fit(walk[0])
    b = DGLVM(seed=0, **kw).fit(walk[0])
    c = DGLVM(seed=1, **kw).fit(walk[0])
    np.testing.assert_allclose(a.latent_mean_, b.latent_mean_, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.latent_var_, b.latent_var_, rtol=0, atol=1e-12)
    assert a.elbo_ == pytest.approx(b.elbo_, rel=1e-12)
    assert np.abs(a.latent_mean_ - c.latent_mean_).max() > 1e-6


# ---------------------------------------------------------------------- new scans
def test_transform_and_localize_held_out_scans(walk, dglvm):
    train, test = walk
    mean, var = dglvm.transform(test)
    assert mean.shape == (test.n_scans, 2) and var.shape == (test.n_scans, 2)
    assert np.isfinite(mean).all() and np.isfinite(var).all() and (var > 0).all()
    loc = dglvm.localize(test)
    assert loc.placed.all()
    assert np.isfinite(loc.positions).all() and np.isfinite(loc.latent_mean).all()
    err = loc.errors
    assert np.isfinite(err).all()
    rng = np.random.default_rng(0)
    random_err = np.mean([np.linalg.norm(train.positions[rng.integers(0, train.n_scans, test.n_scans)]
                                         - test.positions, axis=1).mean() for _ in range(20)])
    assert err.mean() < 0.5 * random_err  # measured: ~0.7 m against ~20 m


def test_predict_signal(dglvm):
    X = dglvm.latent_mean_[:5]
    mean, std = dglvm.predict_signal(X)
    p = len(dglvm.ap_ids_)
    assert mean.shape == (5, p) and std.shape == (5, p)
    assert np.isfinite(mean).all() and (std > 0).all()
    mu, sd = dglvm.predict_signal(X, dbm=False)
    # model-unit predictions near the training signals they were fitted to
    assert np.sqrt(np.mean((mu - dglvm.train_signals_[:5]) ** 2)) < 0.5


# ---------------------------------------------------------------------- the full loss
def _small_problem(seed=0, n=12, m=5, q=2, p=4, masked=True):
    rng = np.random.default_rng(seed)
    times = np.r_[np.cumsum(rng.uniform(0.5, 2.0, 7)), 50 + np.cumsum(rng.uniform(0.5, 2.0, n - 7))]
    data = {
        "Y": jnp.asarray(rng.normal(size=(n, p))),
        "times": jnp.asarray(times),
        "segment": jnp.asarray(np.r_[np.zeros(7, int), np.ones(n - 7, int)]),
    }
    if masked:
        mask = (rng.uniform(size=(n, p)) < 0.7).astype(float)
        mask[:2] = 1
        data["mask"] = jnp.asarray(mask)
    params = {
        "mu": rng.normal(size=(n, q)),
        "S": rng.normal(scale=0.3, size=(n, q)) - 1.0,
        "Z": rng.normal(size=(m, q)),
        "variance": np.array(0.4),
        "lengthscales": rng.normal(scale=0.2, size=q),
        "noise": np.array(-1.5),
        "timescale": rng.normal(scale=0.2, size=q) + 1.0,
    }
    return {k: jnp.asarray(v) for k, v in params.items()}, data


@pytest.mark.parametrize("blocks", [False, True])
def test_full_dglvm_loss_gradient_matches_finite_differences(blocks):
    from jax.flatten_util import ravel_pytree

    params, data = _small_problem()
    n = data["Y"].shape[0]
    B = jnp.asarray(diversity.block_partition(n, 5, seed=0)) if blocks else None
    lam = 0.5  # a large lambda to weigh log det R
    flat0, unravel = ravel_pytree(params)

    objective = gp.Objective(gp.Gaussian(1e-6), gp.Dynamics(),
                             (gp.Diversity(lam, 1e-6, B),))

    def f(x):  # the DGLVM loss (negative objective of eq. 6) in the unconstrained parameters
        return -objective.value(gp.unpack(unravel(x)), data)

    vg = jax.jit(jax.value_and_grad(f))  # one compilation serves values and gradient
    g = np.asarray(vg(flat0)[1])
    fj = lambda x: vg(x)[0]  # noqa: E731
    x0 = np.asarray(flat0)
    fd = np.empty_like(x0)
    for k in range(x0.size):
        e = np.zeros_like(x0)
        h = 1e-6 * max(1.0, abs(x0[k]))
        e[k] = h
        fd[k] = (float(fj(jnp.asarray(x0 + e))) - float(fj(jnp.asarray(x0 - e)))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5 * np.abs(g).max())
    # every parameter group matters (timescale included)
    for name, gg in unravel(jnp.asarray(g)).items():
        assert np.abs(np.asarray(gg)).max() > 0, name


def test_dglvm_terms_decomposition():
    params, data = _small_problem(masked=False)
    terms = jax.jit(lambda objective, params: objective.terms(gp.unpack(params), data))
    full = gp.Objective(gp.Gaussian(1e-6), gp.Dynamics(), (gp.Diversity(0.01, 1e-6),))
    t = terms(full, params)
    t0 = terms(gp.Objective(gp.Gaussian(1e-6), gp.StandardNormal()), params)
    assert set(t0) == {"data", "kl"} and set(t) == {"data", "kl", "logdet_R"}
    assert float(full.combine(t)) == pytest.approx(
        float(t["data"] - t["kl"] + 0.01 * t["logdet_R"]), rel=1e-14)
    assert float(t0["data"]) == pytest.approx(float(t["data"]), rel=1e-14)
    S = np.log1p(np.exp(np.asarray(params["S"]))) + 1e-8  # softplus + floor, as documented
    assert float(t0["kl"]) == pytest.approx(float(0.5 * np.sum(np.asarray(params["mu"]) ** 2 + S - np.log(S) - 1)),
                                            rel=1e-6)
    assert float(t["logdet_R"]) == pytest.approx(float(jax.jit(diversity.log_det_R)(params["mu"], S, 1e-6)),
                                                 rel=1e-6)


def test_time_budget_spent_by_the_first_stage_is_reported_as_such(walk, monkeypatch):
    # the budget runs out exactly when the fixed-noise stage ends: the fit must say "time budget",
    # not the first stage's own iteration limit
    import wifislam.models.fit.lbfgs as mod  # the solver of the two stages

    real = mod.minimize
    calls = []

    def first_stage_spends_the_budget(*a, **kw):
        res = real(*a, **kw)
        calls.append(kw.get("max_iter"))
        if len(calls) == 1:
            clock = mod.time.perf_counter() + 1e6
            monkeypatch.setattr(mod.time, "perf_counter", lambda: clock)
        return res

    monkeypatch.setattr(mod, "minimize", first_stage_spends_the_budget)
    model = DGLVM(latent_dim=2, num_inducing=10, diversity=0.0, dynamics=False, max_iter=50,
                  init_noise_iters=5, time_budget=100.0).fit(walk[0])
    assert calls == [5]  # the second stage never ran
    assert model.fit_result_.message == "time budget reached" and not model.fit_result_.converged


def test_motion_prior_straightens_the_walk(walk, dglvm, tmp_path):
    from wifislam.models.gp import priors
    from wifislam.models.persistence import load_model, save_model

    model = DGLVM(latent_dim=2, num_inducing=30, diversity=0.01, dynamics=True, max_iter=300,
                  motion_prior=1.0, seed=0).fit(walk[0])
    assert _params_finite(model)
    t, seg = walk[0].times, np.zeros(walk[0].n_scans, int)

    def motion(m):
        return float(priors.motion_penalty(m.latent_mean_, t, seg))

    assert motion(model) < 0.7 * motion(dglvm)
    assert model.terms_["motion"] == pytest.approx(motion(model), rel=1e-6)
    ate = absolute_trajectory_error(model.latent_map(metric=True), walk[0].positions)["rmse"]
    assert ate < _pca_ate(model, walk[0])
    # the setting survives save / load, and joint inference of the other lap uses it
    save_model(model, tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.motion_prior == 1.0
    joint = model.transform(walk[1])[0]
    np.testing.assert_allclose(again.transform(walk[1])[0], joint, atol=1e-8)
    again.motion_prior = 0.0
    assert np.abs(again.transform(walk[1])[0] - joint).max() > 1e-3
    with pytest.raises(WifiSlamError, match="motion_prior"):
        DGLVM(latent_dim=2, motion_prior=-1.0).fit(walk[0])


def test_the_bayesian_gplvm_still_resolves_from_the_dglvm_module():
    """``wifislam.models.dglvm.BayesianGPLVM``, its place before :mod:`wifislam.models.bgplvm`,
    is the same class; another missing name is still an AttributeError."""
    import wifislam.models.dglvm as dglvm_module

    assert dglvm_module.BayesianGPLVM is BayesianGPLVM
    with pytest.raises(AttributeError, match="no attribute 'Nothing'"):
        dglvm_module.Nothing  # noqa: B018
