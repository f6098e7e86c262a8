"""The DGLVM with odometry on a floor plan: the walkable space as a term of the objective
(:class:`wifislam.models.gp.Walkable`) and the map in the plan's frame."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wifislam._jax import jax, jnp
from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.models.dglvm import DGLVM
from wifislam.models.gp import Walkable
from wifislam.models.gp.walkable import distance_to_walkable
from wifislam.walks.floor_plan import FloorPlan



def phone_walks(seed=0, n_walks=4, offset_db=4.0):
    """Simulated phone walks round the default loop, each with its own device offset."""
    tr = simulate(seed=seed, laps=0.6, n_traces=n_walks, concatenate=True, imu=True, speed=1.0)
    off = np.random.default_rng(seed + 100).uniform(-offset_db, offset_db, tr.n_segments)
    rssi = np.minimum(tr.rssi + off[tr.segment][:, None], -1.0)
    return dataclasses.replace(tr, rssi=rssi, splits={}, split_labels={}).select_aps(min_scans=1)


def ate(X, T):
    return absolute_trajectory_error(X, T, allow_reflection=False, with_scale=True)["rmse"]


def _square(a, b):
    return np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]], [a[0], a[1]]],
                    float)


def corridor_plan(T):
    """The simulated loop's corridor as a plan: walkable within 3 m of the truth's bounding box
    edge (6 m wide)."""
    lo, hi = T.min(0), T.max(0)
    return FloorPlan(floor=((_square(lo - 3, hi + 3),),), obstacles=((_square(lo + 3, hi - 3),),),
                     width=float(hi[0] + 5), height=float(hi[1] + 5))


@pytest.fixture(scope="module")
def walks():
    return phone_walks()


def test_the_term_is_the_pose_graphs_walkable_cost_with_its_gradient(walks):
    """Value: half the sum of the squared :meth:`FloorPlan.penalty` residuals (the graph's
    factor), times the weight; its gradient that of :meth:`FloorPlan.distance` through the
    robust form, beyond the raster too."""
    plan = corridor_plan(np.asarray(walks.positions))
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-60, plan.width + 60, 300), rng.uniform(-60, plan.height + 60, 300)]
    term = Walkable.of(plan, cap=3.0, weight=2.0)
    d_np, g_np = plan.distance(X)
    d = distance_to_walkable(term.field, term.origin, term.resolution, jnp.asarray(X))
    assert np.allclose(np.asarray(d), d_np, rtol=0, atol=1e-12)
    r, dr = plan.penalty(X, 3.0)
    value = lambda mu: term.terms({"mu": mu}, {})["walkable"]  # noqa: E731
    assert float(value(jnp.asarray(X))) == pytest.approx(np.sum(r**2), rel=1e-12)
    grad = np.asarray(jax.grad(value)(jnp.asarray(X)))
    assert np.allclose(grad, 2.0 * r[:, None] * dr, rtol=1e-9, atol=1e-12)
    assert np.isfinite(grad).all()  # no NaN on walkable space or at the raster's edge


def test_a_floor_plan_puts_the_odometry_map_in_its_frame(walks):
    T = np.asarray(walks.positions)
    plan = corridor_plan(T)
    settings = dict(latent_dim=2, num_inducing=20, max_iter=60, seed=0, odometry=True)
    plain = DGLVM(**settings).fit(walks)
    on_plan = DGLVM(**settings, floor_plan=plan).fit(walks)
    rms = lambda X: float(np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))))  # noqa: E731
    assert rms(on_plan.latent_mean_) < 3.0 < 10.0 < rms(plain.latent_mean_)
    assert ate(on_plan.latent_mean_, T) < ate(plain.latent_mean_, T) + 0.3
    assert "put on the floor plan" in on_plan.placement_
    assert "walkable" in on_plan.terms_
    assert on_plan.anchored_ and on_plan.frame_source_ == "floor plan"
    assert not plain.anchored_
    # 0.90 with these 4 walks' 3-neighbour closures (a repeated route), 0.99 with 2; seeds 1-3:
    # 0.97-0.99 either way
    assert plan.walkable(on_plan.latent_mean_).mean() > 0.85


def test_a_floor_plan_needs_the_odometry_model_and_no_anchors(walks):
    plan = corridor_plan(np.asarray(walks.positions))
    with pytest.raises(WifiSlamError, match="a floor plan needs the odometry model"):
        DGLVM(latent_dim=2, floor_plan=plan).fit(walks)
    from wifislam.data.anchors import Anchors

    with pytest.raises(WifiSlamError, match="anchors and a floor plan"):
        DGLVM(latent_dim=2, odometry=True, max_iter=2, floor_plan=plan).fit(
            walks, anchors=Anchors((walks.segment_names[0],), walks.times[:1], np.zeros((1, 2))))


def test_a_plan_fit_saves_its_frame_and_a_plan_in_memory_is_refused_by_name(walks, tmp_path):
    """The map's frame is what the fit did (``plan_registration_``, saved with the model), not
    the setting; the settings record the plan's file as an absolute path, and a plan built in
    memory (no file) is refused with a clear error when the model is saved."""
    import dataclasses as dc

    from wifislam.models.persistence import load_model

    settings = dict(latent_dim=2, num_inducing=10, max_iter=5, seed=0, odometry=True)
    memory = corridor_plan(np.asarray(walks.positions))
    with pytest.raises(WifiSlamError, match="built in memory cannot be recorded"):
        DGLVM(**settings, floor_plan=memory).fit(walks).save(tmp_path / "m")
    (tmp_path / "plan.json").write_text("{}")
    filed = dc.replace(memory, source=str(tmp_path / "plan.json"))
    model = DGLVM(**settings, floor_plan=filed).fit(walks)
    assert set(model.plan_registration_) == {"angle", "scale"}
    model.save(tmp_path / "run")
    loaded = load_model(tmp_path / "run")
    assert loaded.floor_plan == str((tmp_path / "plan.json").resolve())
    assert loaded.frame_source_ == "floor plan" and loaded.plan_registration_ == \
        model.plan_registration_
    assert np.array_equal(loaded.transform(walks)[0], model.transform(walks)[0])
    unfitted_plan = DGLVM(**settings).fit(walks).set_params(floor_plan=filed)
    assert unfitted_plan.frame_source_ is None  # the setting alone does not move the map


def test_a_bad_floor_plan_setting_is_refused_before_the_fit(walks):
    with pytest.raises(WifiSlamError, match="floor_plan must be a GeoJSON file's path"):
        DGLVM(latent_dim=2, odometry=True, floor_plan=3).fit(walks)
    with pytest.raises(WifiSlamError, match="floor_plan: no such file or folder"):
        DGLVM(latent_dim=2, odometry=True, floor_plan="/no/such/plan.json").fit(walks)
