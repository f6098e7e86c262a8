"""The objective as a composition of typed terms (wifislam.models.gp).

A term defined here, outside the package, is fitted by a DGLVM: adding a term is one class (in
the package: one new module and one export line in ``wifislam.models.gp``) and one line where an
estimator builds its objective (:meth:`DGLVM.build_objective`, here a subclass).
"""

import numpy as np
import pytest

from wifislam._jax import jax, jnp
from wifislam.data.simulator import demo_trace
from wifislam.errors import WifiSlamError
from wifislam.models import gp
from wifislam.models.dglvm import DGLVM


@gp.term
class Tether(gp.Term):
    """``- weight * |mean_i mu_i - centre|^2``: pulls the map's centroid to ``centre`` (q,)."""

    weight: object
    centre: object

    def terms(self, P, data):
        return {"tether": jnp.sum((jnp.mean(P["mu"], axis=0) - self.centre) ** 2)}

    def add_to(self, F, t):
        return F - self.weight * t["tether"]


CENTRE = np.array([5.0, -3.0])


class TetheredDGLVM(DGLVM):
    def build_objective(self, **kw):
        return super().build_objective(**kw).with_penalty(
            Tether(jnp.asarray(1e3), jnp.asarray(CENTRE)))


@pytest.fixture(scope="module")
def trace():
    return demo_trace(0)


@pytest.mark.parametrize("solver", ["lbfgs", "svi"])
def test_a_term_defined_outside_the_package_is_fitted(trace, solver):
    kw = dict(latent_dim=2, num_inducing=15, max_iter=40, init_noise_iters=5, seed=0,
              solver=solver, batch_size=64)
    plain = DGLVM(**kw).fit(trace)
    tethered = TetheredDGLVM(**kw).fit(trace)
    assert "tether" in tethered.terms_ and "tether" not in plain.terms_
    far = np.linalg.norm(plain.latent_mean_.mean(0) - CENTRE)
    near = np.linalg.norm(tethered.latent_mean_.mean(0) - CENTRE)
    # L-BFGS moves the whole map; SVI's Adam steps of ~0.05 per epoch move it a part of the way
    assert near < (0.05 if solver == "lbfgs" else 0.8) * far, (near, far)
    if solver == "lbfgs":  # the reported objective is the composition's sum of its terms
        t = tethered.terms_
        assert tethered.elbo_ == pytest.approx(
            t["data"] - t["kl"] + 0.01 * t["logdet_R"] - 1e3 * t["tether"], rel=1e-8)


def test_terms_are_pytrees_with_static_configuration():
    obj = gp.Objective(gp.Censored(1e-6, walk_offsets=True), gp.Odometry(centre_scale=False),
                       (gp.Diversity(0.01, 1e-6), gp.Motion(1.0)))
    leaves, treedef = jax.tree_util.tree_flatten(obj)
    assert len(leaves) == 4  # jitter, lambda, diversity jitter, gamma (blocks None)
    again = jax.tree_util.tree_unflatten(treedef, [2.0 * x for x in leaves])
    assert again.likelihood.walk_offsets and not again.latent_prior.centre_scale
    assert again.penalties[1].weight == 2.0 and again.likelihood.jitter == 2e-6
    assert obj.scaled_jitter(10.0).penalties[0].jitter == pytest.approx(1e-5)
    assert obj.scaled_jitter(10.0).penalties[1].weight == 1.0  # a weight is not a jitter
    other = gp.Objective(gp.Gaussian(1e-6, walk_offsets=True), gp.Odometry(centre_scale=False),
                         (gp.Diversity(0.01, 1e-6), gp.Motion(1.0)))
    assert jax.tree_util.tree_structure(other) != treedef  # the likelihood's type is static


def test_a_weight_change_reuses_the_compilation():
    traces = []

    @jax.jit
    def value(objective, P, data):
        traces.append(1)
        return objective.value(P, data)

    rng = np.random.default_rng(0)
    P = {"mu": jnp.asarray(rng.normal(size=(6, 2))), "S": jnp.full((6, 2), 0.1)}
    data = {"times": jnp.arange(6.0), "segment": jnp.zeros(6, int)}
    a = value(gp.Objective(_NoData(), gp.StandardNormal(), (gp.Motion(jnp.asarray(1.0)),)),
              P, data)
    b = value(gp.Objective(_NoData(), gp.StandardNormal(), (gp.Motion(jnp.asarray(3.0)),)),
              P, data)
    assert len(traces) == 1 and float(a) != float(b)


@gp.term
class _NoData(gp.Term):
    """A likelihood of nothing (0 nats), for the priors' tests."""

    def terms(self, P, data):
        return {"data": jnp.zeros(())}

    def add_to(self, F, t):
        return F + t["data"]


def test_the_stochastic_solver_names_the_terms_it_cannot_estimate():
    closures = gp.Closures(jnp.asarray([0]), jnp.asarray([1]), jnp.asarray(1.0))
    obj = gp.Objective(gp.Censored(1e-6), gp.StandardNormal(), (closures,))
    with pytest.raises(WifiSlamError, match="Censored: .*full-batch"):
        obj.check_minibatch()
    batch = gp.Objective(gp.Gaussian(1e-6), gp.Dynamics(), (gp.Motion(1.0), closures))
    assert isinstance(batch.for_minibatch(8).penalties[1], gp.MinibatchClosures)


def test_minibatch_value_scales_the_local_terms_only():
    obj = gp.Objective(_NoData(), gp.Odometry(), (gp.Motion(2.0),))
    t = {"kl": 3.0, "odometry_prior": 5.0, "motion": 7.0}
    assert float(obj.prior_value(t, 10.0)) == pytest.approx(-30.0 - 5.0 - 140.0)


def test_minibatch_closures_have_the_full_terms_gradient_on_the_batch_rows():
    rng = np.random.default_rng(1)
    mu = jnp.asarray(rng.normal(scale=3.0, size=(6, 2)))
    pairs = jnp.asarray([[0, 3], [1, 2], [4, 5], [2, 4]])
    full = gp.Closures(pairs[:, 0], pairs[:, 1], jnp.asarray(0.7))
    batch = full.for_minibatch(3)
    idx = jnp.asarray([1, 2, 4])

    def on_batch(rows):
        data = {"index": idx, "mu_all": mu}
        return batch.terms({"mu": rows}, data)["closures"]

    g_full = jax.grad(lambda m: full.terms({"mu": m}, {})["closures"])(mu)
    np.testing.assert_allclose(jax.grad(on_batch)(mu[idx]), g_full[idx], rtol=1e-12)
    # value: half of the closures' terms counted once per end in the batch (1,2: twice; 0,3: 0)
    rho = 0.7 * 0.5 * np.log1p(np.sum((np.asarray(mu)[pairs[:, 0]] - np.asarray(mu)[pairs[:, 1]])
                                      ** 2, axis=1) / 4.0)
    assert float(on_batch(mu[idx])) == pytest.approx(0.5 * (2 * rho[1] + rho[2] + 2 * rho[3]))
