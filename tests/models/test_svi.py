"""Stochastic variational fitting (wifislam.models.fit.svi) and the ``solver`` setting of the DGLVM.

The bound tests are on small random problems; the fits on the demo floor (~150 scans, 24 APs)
with m = 20 and a few dozen epochs, shared through module-scoped fixtures.
"""

import numpy as np
import pytest

from wifislam._jax import jnp
from wifislam.data.simulator import demo_trace
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.models import gp
from wifislam.models.fit import svi
from wifislam.models.gp import uncollapsed
from wifislam.models.bgplvm import BayesianGPLVM
from wifislam.models import dglvm_setup
from wifislam.models.dglvm import DGLVM
from wifislam.models.gp.bound import collapsed_bound
from wifislam.models.fit.records import FitProgress

from gradcheck import fd_check

N, P, Q, M = 40, 6, 2, 8


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(3)
    return dict(Y=rng.standard_normal((N, P)), mu=rng.standard_normal((N, Q)),
                S=0.1 + rng.random((N, Q)), Z=rng.standard_normal((M, Q)), variance=1.3,
                lengthscales=jnp.array([0.9, 1.4]), noise=0.2, kuu_jitter=1.3e-6,
                mask=(rng.random((N, P)) < 0.6).astype(float))


def _args(pb):
    return (pb["Y"], pb["mu"], pb["S"], pb["Z"], pb["variance"], pb["lengthscales"], pb["noise"],
            pb["kuu_jitter"])


# ----------------------------------------------------------------------------- the bound


def test_uncollapsed_at_optimal_qu_equals_collapsed(problem):
    c = float(collapsed_bound(*_args(problem)))
    qm, qc = uncollapsed.optimal_qu(*_args(problem))
    u = float(uncollapsed.uncollapsed_bound(*_args(problem), qm, qc))
    assert u == pytest.approx(c, rel=1e-11, abs=1e-9)
    # any other q(U) is worse (the collapsed bound is the maximum over q(U))
    worse = float(uncollapsed.uncollapsed_bound(*_args(problem), qm + 0.05, qc * 1.1))
    assert worse < c


def test_masked_bound_equal_when_aps_share_the_mask_and_below_otherwise(problem):
    rows = np.ones((N, P))
    rows[np.random.default_rng(0).random(N) < 0.3] = 0.0  # whole scans missing: one pattern
    for mask, equal in ((rows, True), (problem["mask"], False)):
        Mj = jnp.asarray(mask)
        c = float(collapsed_bound(*_args(problem), Mj))
        qm, qc = uncollapsed.optimal_qu(*_args(problem), mask=Mj)
        u = float(uncollapsed.uncollapsed_bound(*_args(problem), qm, qc, Mj))
        if equal:
            assert u == pytest.approx(c, rel=1e-11)
        else:  # a shared covariance for APs with different masks: a looser bound
            assert u < c and u > c - 0.05 * abs(c)


def test_streaming_qu_matches_one_pass(problem):
    for mask in (None, jnp.asarray(problem["mask"])):
        a = uncollapsed.optimal_qu(*_args(problem), mask=mask)
        b = uncollapsed.streaming_qu(*_args(problem), mask=mask, chunk=13)  # 40 = 3 x 13 + a padded chunk
        for x, y in zip(a, b):
            np.testing.assert_allclose(np.asarray(y), np.asarray(x), rtol=1e-9, atol=1e-11)


@pytest.mark.parametrize("masked", [False, True])
def test_batch_bound_gradient_against_finite_differences(problem, masked):
    pb = problem
    qm, qc = uncollapsed.optimal_qu(*_args(pb))
    qm = np.asarray(qm) + 0.1
    qc = np.asarray(qc)
    mask = jnp.asarray(pb["mask"]) if masked else None
    sizes = [N * Q, N * Q, M * Q, M * P, M * M]

    def f(x):
        parts = jnp.split(x, np.cumsum(sizes)[:-1])
        mu, logS, Z, qa, qraw = (parts[0].reshape(N, Q), parts[1].reshape(N, Q),
                                 parts[2].reshape(M, Q), parts[3].reshape(M, P),
                                 parts[4].reshape(M, M))
        return uncollapsed.uncollapsed_bound(pb["Y"], mu, jnp.exp(logS), Z, pb["variance"],
                                     pb["lengthscales"], pb["noise"], pb["kuu_jitter"], qa,
                                     uncollapsed.qu_from_chol(qraw), mask)

    x0 = np.concatenate([np.ravel(pb["mu"]), np.log(np.ravel(pb["S"])), np.ravel(pb["Z"]),
                         qm.ravel(), np.asarray(uncollapsed.chol_to_raw(qc)).ravel()])
    fd_check(f, x0, rtol=1e-5)


def test_natural_step_of_one_on_the_full_batch_gives_the_optimal_qu(problem):
    """rho = 1 with the full batch's gradients lands on the optimum (Hensman et al. 2013)."""
    from wifislam._jax import jax

    pb = problem
    qm, qc = uncollapsed.optimal_qu(*_args(pb))
    a0 = jnp.zeros_like(qm)
    Sv0 = jnp.eye(M)
    ell = lambda a, Sv: uncollapsed.expected_loglik(*_args(pb), a, None, Sv=Sv)  # noqa: E731
    g_a, g_S = jax.grad(ell, argnums=(0, 1))(a0, Sv0)
    a1, prec1 = svi._natural_step(a0, jnp.eye(M), g_a, g_S, 1.0)
    np.testing.assert_allclose(np.asarray(a1), np.asarray(qm), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(np.linalg.inv(np.asarray(prec1)), np.asarray(qc @ qc.T),
                               rtol=1e-8, atol=1e-10)


# ----------------------------------------------------------------------------- minibatches


def test_epoch_batches_cover_every_scan_in_contiguous_stretches():
    n, b, s = 1000, 128, 32
    idx = svi.epoch_batches(n, b, s, seed=0, epoch=3)
    assert idx.shape[1] == b and idx.shape[0] == -(-(-(-n // s)) // (b // s))
    assert set(idx.ravel().tolist()) == set(range(n))
    stretches = idx.reshape(-1, s)
    steps = np.diff(stretches, axis=1) % n
    assert (steps == 1).all()  # each stretch is consecutive (wrapping at the end)
    np.testing.assert_array_equal(idx, svi.epoch_batches(n, b, s, seed=0, epoch=3))
    assert not np.array_equal(idx, svi.epoch_batches(n, b, s, seed=0, epoch=4))
    np.testing.assert_array_equal(svi.epoch_batches(50, 64, s, 0, 0), np.arange(50)[None])


def test_batch_links_break_at_walks_and_jumps():
    seg = jnp.asarray(np.r_[np.zeros(5, int), np.ones(5, int)])
    idx = jnp.asarray([2, 3, 4, 5, 6, 0, 1, 9])
    np.testing.assert_array_equal(np.asarray(svi.batch_links(idx, seg)),
                                  [False, True, True, False, True, False, True, False])


# ----------------------------------------------------------------------------- fits


@pytest.fixture(scope="module")
def floor():
    return demo_trace(seed=0)


def _svi(**kw):
    base = dict(latent_dim=2, num_inducing=20, dynamics=True, solver="svi", batch_size=64,
                max_iter=60, init_noise_iters=10, seed=0)
    base.update(kw)
    return BayesianGPLVM(**base)


@pytest.fixture(scope="module")
def svi_fit(floor):
    return _svi().fit(floor)


def test_svi_map_close_to_lbfgs(floor, svi_fit):
    lb = BayesianGPLVM(latent_dim=2, num_inducing=20, dynamics=True, solver="lbfgs",
                       max_iter=200, init_noise_iters=50, seed=0).fit(floor)
    ate = lambda m: absolute_trajectory_error(m.latent_map(metric=True),  # noqa: E731
                                              floor.positions)["rmse"]
    a_svi, a_lb = ate(svi_fit), ate(lb)
    assert a_svi < 1.5 * a_lb + 0.5, (a_svi, a_lb)
    # the fitted model works as any: finite, localizes, the collapsed terms were evaluated
    assert np.isfinite(svi_fit.latent_mean_).all() and np.isfinite(svi_fit.latent_var_).all()
    assert len(svi_fit.fit_result_.objective_history) == 61
    assert np.isfinite(svi_fit.terms_["data"])
    loc = svi_fit.localize(floor.test)
    assert np.isfinite(loc.positions).all()


def test_svi_deterministic_with_a_seed(floor, svi_fit):
    again = _svi().fit(floor)
    np.testing.assert_array_equal(again.latent_mean_, svi_fit.latent_mean_)
    np.testing.assert_array_equal(again.inducing_, svi_fit.inducing_)


def test_svi_resume_continues_exactly(floor):
    seen = []
    full = _svi(max_iter=6).fit(floor, checkpoint=seen.append)
    assert len(seen) == 6 and all(isinstance(p, FitProgress) for p in seen)
    assert "svi/qu_mean" in seen[2].params and seen[2].n_iter == 3
    resumed = _svi(max_iter=6).fit(floor, resume=seen[2])
    assert resumed.fit_result_.objective_history == pytest.approx(
        full.fit_result_.objective_history, rel=1e-10)
    np.testing.assert_allclose(resumed.latent_mean_, full.latent_mean_, rtol=1e-9, atol=1e-12)


def test_svi_should_stop_and_time_budget(floor):
    calls = []
    m = _svi(max_iter=50).fit(floor, should_stop=lambda: len(calls.append(1) or calls) >= 3)
    assert m.fit_result_.n_iter == 3 and "stopped" in m.fit_result_.message
    m = _svi(max_iter=50, time_budget=1e-6).fit(floor)
    assert m.fit_result_.n_iter == 1 and m.fit_result_.message == "time budget reached"


def test_svi_masked_nan_floor(floor):
    m = _svi(preprocessing="nan-floor", max_iter=8).fit(floor)
    assert np.isnan(m.train_signals_).any()
    assert np.isfinite(m.latent_mean_).all() and np.isfinite(m.elbo_)
    mean, std = m.predict_signal(m.latent_mean_[:3])
    assert np.isfinite(mean).all() and np.isfinite(std).all()


def test_svi_dglvm_with_diversity_and_motion(floor):
    m = DGLVM(latent_dim=2, num_inducing=20, motion_prior=1.0, solver="svi", batch_size=64,
              max_iter=5, seed=0).fit(floor)
    assert np.isfinite(m.latent_mean_).all() and np.isfinite(m.terms_["logdet_R"])


def test_non_finite_steps_end_at_the_last_good_point(floor):
    """Data that make every step non-finite: the jitter is raised, then the fit stops with the
    starting parameters (finite), never NaN."""
    m = _svi(max_iter=3)
    prep = m._fit_preprocessing(floor)
    params0 = dglvm_setup.initial_params(m, prep, 0, None)
    data = dglvm_setup.data_dict(m, prep)
    data["Y"] = data["Y"].at[5, 0].set(jnp.inf)  # (a NaN would be a missing reading)
    objective = gp.Objective(gp.Gaussian(1e-6), gp.Dynamics())
    res = svi.fit_svi(params0, data, objective, svi.SviConfig(batch_size=200), max_epochs=3)
    assert "non-finite" in res.message and res.jitter_multiplier == 1e4
    for k, v in res.params.items():
        np.testing.assert_array_equal(v, np.asarray(params0[k]))


def test_solver_setting_validated_and_auto_is_lbfgs_below_the_threshold(floor):
    with pytest.raises(WifiSlamError, match="solver"):
        BayesianGPLVM(solver="sgd").fit(floor)
    with pytest.raises(WifiSlamError, match="back constraints"):
        BayesianGPLVM(solver="svi", back_constraints=True).fit(floor)
    with pytest.raises(WifiSlamError, match="batch_size"):
        BayesianGPLVM(solver="svi", batch_size=1).fit(floor)
    m = BayesianGPLVM(latent_dim=2, num_inducing=10, max_iter=5)
    assert m.solver == "auto" and m._solver_for(floor.n_scans) == "lbfgs"
    assert m._solver_for(svi.AUTO_SVI_MIN_SCANS) == "svi"
    assert BayesianGPLVM(back_constraints=True)._solver_for(10**6) == "lbfgs"
    a = m.fit(floor)
    b = BayesianGPLVM(latent_dim=2, num_inducing=10, max_iter=5, solver="lbfgs").fit(floor)
    np.testing.assert_array_equal(a.latent_mean_, b.latent_mean_)


def test_nan_readings_are_missing_and_only_batches_reach_the_device(floor):
    """The signals stay in host memory: NaN in ``Y`` is a missing reading, the same fit as the
    zero-filled signals with their mask; a numpy ``Y`` is not copied (the host batch gathers
    its rows)."""
    m = _svi(max_iter=2, preprocessing="nan-floor")
    prep = m._fit_preprocessing(floor)
    assert np.isnan(prep.Y).any()
    params0 = dglvm_setup.initial_params(m, prep, 0, None)
    cfg = svi.SviConfig(batch_size=64)
    objective = gp.Objective(gp.Gaussian(1e-6), gp.Dynamics())
    base = {"times": prep.times, "segment": prep.segment}
    with_nan = svi.fit_svi(params0, {"Y": prep.Y, **base}, objective, cfg, max_epochs=2)
    mask = ~np.isnan(prep.Y)
    explicit = svi.fit_svi(params0, {"Y": np.where(mask, prep.Y, 0.0), "mask": mask, **base},
                           objective, cfg, max_epochs=2)
    for k, v in with_nan.params.items():
        np.testing.assert_array_equal(v, explicit.params[k])
    host, device = svi._host_and_device({"Y": prep.Y, **base})
    assert host["Y"] is prep.Y and "Y" not in device and host["mask"].dtype == bool
    batch = svi._host_batch(host, np.arange(5), True)
    assert batch["Y"].shape == (5, prep.Y.shape[1]) and np.isfinite(np.asarray(batch["Y"])).all()


@pytest.mark.parametrize("preprocessing", ["uw-classic", "nan-floor"])
def test_streamed_terms_equal_the_full_batch_terms(floor, preprocessing):
    """After an SVI fit the objective's terms come from the bound's statistics streamed over
    chunks of scans (no (n, p) array on the device): the same values as the full-batch terms at
    the fitted parameters, with and without missing readings."""
    from wifislam.models.gp.objective import terms_at

    m = DGLVM(latent_dim=2, num_inducing=20, solver="svi", batch_size=64, max_iter=3, seed=0,
              preprocessing=preprocessing).fit(floor)
    prep = m._prepare(floor)
    data = dglvm_setup.data_dict(m, prep)
    params = {k: jnp.asarray(v) for k, v in m.params_.items()}
    objective = m.build_objective().scaled_jitter(m.fit_result_.jitter_multiplier)
    full = terms_at(objective, params, data)
    assert set(full) == set(m.terms_) == {"data", "kl", "logdet_R", "motion"}
    for k, v in full.items():
        assert m.terms_[k] == pytest.approx(float(v), rel=1e-9, abs=1e-9), k
