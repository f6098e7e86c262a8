"""The pose-graph baseline (wifislam.models.graphslam, method ``graphslam``).

Simulated phone walks (``simulate(..., imu=True)``, walkers at 1 m/s, a device offset per walk)
are mapped jointly; the map is scored against the truth after a similarity / rigid alignment,
against the no-information level (RMS distance of the truth from its centroid). One fit is shared
by a module-scoped fixture (~2 s).
"""

import copy
import dataclasses

import numpy as np
import pytest

from wifislam.data import concatenate
from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.walks.vote import place_walks
from wifislam.walks.factors import LOSSES, robust_factor, robust_loss
from wifislam.models.graphslam import GraphSLAM
from wifislam.walks.closures import ClosureConfig, walk_components, wifi_closures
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
    start = place_walks(walks.rssi, fitted.pdr_positions_, walks.segment)
    assert sim <= ate(start, T) + 0.2
    # every walk closes onto the main map here; step factors stay near 1
    assert fitted.joined_.all()
    assert fitted.closure_accepted_.mean() > 0.8
    assert np.all(np.abs(fitted.step_scale_ - 1) < 0.3)
    # without anchors the map has the PDR's scale: the step factors' geometric mean is 1
    assert np.exp(np.mean(np.log(fitted.step_scale_))) == pytest.approx(1.0, abs=1e-9)
    assert fitted.fit_result_.n_iter >= 1 and np.isfinite(fitted.objective_)


def test_flexible_walks_against_rigid_ones(walks, fitted):
    """The second stage (every scan its own pose, odometry edges: walks/pose_graph.py) bends
    the walks a little and brings the map closer to the truth than the rigid walks alone."""
    from wifislam.walks.graph import ODOMETRY_NOISE

    assert fitted.odometry_noise == ODOMETRY_NOISE == 1.0
    rigid = GraphSLAM(odometry_noise=None).fit(walks)
    T = walks.positions
    assert len(fitted.fit_result_.objective_history) == 3
    assert len(rigid.fit_result_.objective_history) == 2
    assert np.abs(fitted.latent_mean_ - rigid.latent_mean_).max() > 0.1
    assert ate(fitted.latent_mean_, T) < ate(rigid.latent_mean_, T)
    # the walk parameters are the first stage's: the same in both
    assert np.allclose(fitted.step_scale_, rigid.step_scale_)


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

    from wifislam.walks.graph import WalkGraph
    from wifislam.walks.odometry import Odometry

    tr = phone_walks(n_walks=3, laps=0.3)
    pairs, _ = wifi_closures(tr.rssi, tr.segment)
    start = np.random.default_rng(0).normal(size=(3, 5)) * [0.3, 5, 5, 0.1, 0.002]
    g = WalkGraph(Odometry.from_trace(tr), pairs, 0, start, 2.0, True, True, loss)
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
    with pytest.raises(WifiSlamError, match=r"unknown closures\.scope 'all'"):
        GraphSLAM(closures=ClosureConfig(scope="all")).fit(walks)


@pytest.mark.parametrize("setting,value,message", [
    ("closures", ClosureConfig(sd=0.0), r"closures\.sd must be positive"),
    ("closures", ClosureConfig(loss="l3"), r"unknown closures\.loss 'l3'"),
    ("closures", ClosureConfig(quantile=1.0), r"closures\.quantile must be in \[0, 1\)"),
    ("closures", ClosureConfig(neighbors=0), r"closures\.neighbors must be >= 1"),
    ("closures", {"sdd": 1.0}, "closures: .*sdd.*the fields are neighbors"),
    ("closures", 2.0, "closures must be a ClosureConfig"),
    ("n_neighbors", 0, "n_neighbors must be >= 1"),
    ("odometry_noise", 0.0, "odometry_noise must be positive"),
    ("odometry_noise", -1.0, "odometry_noise must be positive")])
def test_bad_settings(walks, setting, value, message):
    with pytest.raises(WifiSlamError, match=message):
        GraphSLAM(**{setting: value}).fit(walks)


def test_closure_settings_as_a_dict_and_from_a_model_saved_one_by_one(walks):
    """``closures`` takes a dict of its fields; a model.json that holds the closure settings one
    by one (as saved before they were grouped) reads them into the ClosureConfig."""
    assert GraphSLAM(closures={"sd": 3.0}).closure_config == ClosureConfig(sd=3.0)
    old = {"closure_neighbors": 3, "closure_sd": 1.5, "loss": "linear", "closure_scope":
           "walk_pairs", "max_iter": 7}
    settings = GraphSLAM._settings_from_json(old)
    assert settings == {"max_iter": 7, "closures": ClosureConfig(
        neighbors=3, sd=1.5, loss="linear", scope="walk_pairs")}
    saved = GraphSLAM(closures=ClosureConfig(quantile=0.5)).settings_json()
    assert saved["closures"]["quantile"] == 0.5
    assert GraphSLAM._settings_from_json(saved)["closures"] == ClosureConfig(quantile=0.5)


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


# ---------------------------------------------------------------------- anchors
def anchors_at(trace, rows):
    from wifislam.data.anchors import Anchors

    rows = np.asarray(rows)
    names = tuple(trace.segment_names[s] for s in trace.segment[rows])
    return Anchors(names, trace.times[rows], trace.positions[rows], "test-anchors",
                   tuple(range(2, 2 + len(rows))))


def absolute(X, T):
    return float(np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))))


def test_anchors_put_the_map_in_the_building_frame(walks, fitted):
    T = walks.positions
    far = int(np.flatnonzero(walks.segment == 1)[40])  # another walk, ~20 m from scan 0
    rigid0 = ate(fitted.latent_mean_, T, scale=False)
    assert absolute(fitted.latent_mean_, T) > nil(T)  # no anchor: the PDR's own frame (38.9 m)
    assert fitted.odometry_.n_anchors == 0 and fitted.supports_anchors and fitted.takes_anchors
    one = GraphSLAM().fit(walks, anchors=anchors_at(walks, [0]))
    two = GraphSLAM().fit(walks, anchors=anchors_at(walks, [0, far]))
    three = GraphSLAM().fit(walks, anchors=anchors_at(walks, [0, far, 150]))
    assert one.odometry_.n_anchors == 1 and three.odometry_.n_anchors == 3
    # one anchor fixes the translation (the anchored scan is where it was put); the rotation
    # stays the PDR's, so the error with no alignment is still metres
    assert np.linalg.norm(one.latent_mean_[0] - T[0]) < 1.0
    assert absolute(one.latent_mean_, T) < absolute(fitted.latent_mean_, T) / 3
    # two or more: the building's frame, with no alignment about as good as the anchor-free map
    # after its best rigid alignment (measured 1.39 and 1.21 m against 0.77 m; nil 16 m)
    for model in (two, three):
        err = absolute(model.latent_mean_, T)
        assert err < 2.5 * rigid0 and err < 0.12 * nil(T), (err, rigid0)
        assert ate(model.latent_mean_, T, scale=False) < 1.5 * rigid0  # the shape is kept
    assert absolute(three.latent_mean_, T) <= absolute(two.latent_mean_, T) + 0.2
    # anchors or not, the map keeps the PDR's scale (geometric mean of the step factors 1): the
    # anchors place and turn it, and the closures cannot shrink the walks
    geo = lambda m: float(np.exp(np.mean(np.log(m.step_scale_))))  # noqa: E731
    for model in (one, two, three):
        assert geo(model) == pytest.approx(1.0, abs=1e-9)
    assert np.ptp(two.step_scale_) > 1e-3  # the walks' factors still differ


def test_anchors_jacobian_and_gauge():
    from scipy.optimize._numdiff import approx_derivative

    from wifislam.walks.graph import WalkGraph
    from wifislam.walks.odometry import Odometry

    tr = phone_walks(n_walks=3, laps=0.3)
    pairs, _ = wifi_closures(tr.rssi, tr.segment)
    start = np.random.default_rng(1).normal(size=(3, 5)) * [0.3, 5, 5, 0.1, 0.002]
    o = Odometry.from_trace(tr)
    rows = [3, int(np.flatnonzero(tr.segment == 2)[10])]
    for k, gauge in ((0, [True] * 3), (1, [True, False, False]), (2, [False] * 3)):
        oa = o.with_anchors(rows[:k], tr.positions[rows[:k]]) if k else o
        g = WalkGraph(oa, pairs, 0, start, 2.0, True, True, "cauchy")
        assert g.gauge.tolist() == gauge
        z = g.pack(start)
        r = g.residuals(z)
        assert r.shape[0] == 2 * len(pairs) + 2 * k + 3 * 5 + sum(gauge)
        J, Jn = g.jacobian(z), approx_derivative(g.residuals, z, method="3-point")
        assert J.shape == Jn.shape and np.abs(J - Jn).max() <= 1e-5 * np.abs(J).max()
        terms = g.cost_terms(z)
        assert terms["anchors"] > 0 if k else terms["anchors"] == 0
        assert sum(terms.values()) == pytest.approx(0.5 * float(r @ r))


def test_bad_anchors_are_clear_errors(walks):
    import dataclasses as dc

    from wifislam.data.anchors import Anchors

    good = anchors_at(walks, [0, 60])
    bad_name = dc.replace(good, traces=("nowhere", good.traces[1]))
    with pytest.raises(WifiSlamError, match="test-anchors, line 2.*no walk named 'nowhere'"):
        GraphSLAM().fit(walks, anchors=bad_name)
    late = dc.replace(good, times=good.times + np.array([0.0, 1e4]))
    with pytest.raises(WifiSlamError, match="line 3.*no scan of .* within 5 s"):
        GraphSLAM().fit(walks, anchors=late)
    same = Anchors(good.traces[:1] * 2, np.r_[good.times[:1], good.times[:1] + 0.1],
                   good.xy, "test-anchors")
    with pytest.raises(WifiSlamError, match="two anchors fall on the same scan"):
        GraphSLAM().fit(walks, anchors=same)
    with pytest.raises(WifiSlamError, match="anchors must be an Anchors"):
        GraphSLAM().fit(walks, anchors=[(0.0, 0.0)])


def test_anchored_fit_saves_and_loads_its_anchors(walks, tmp_path):
    model = GraphSLAM().fit(walks, anchors=anchors_at(walks, [0, 60]))
    model.save(tmp_path / "m")
    again = load_model(tmp_path / "m")
    assert again.odometry_.n_anchors == 2
    np.testing.assert_array_equal(again.odometry_.anchor_index, model.odometry_.anchor_index)
    np.testing.assert_array_equal(again.latent_mean_, model.latent_mean_)
    from wifislam.evaluation.scoring import training_ate_in_metres

    scores = training_ate_in_metres(again)
    assert scores["absolute"]["rmse"] == pytest.approx(absolute(model.latent_mean_,
                                                                walks.positions))


# ---------------------------------------------------------------------- new walks by their PDR
def test_place_track_recovers_a_rigid_scaled_track_despite_outliers():
    from wifislam.walks.tracks import place_track

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, 60)
    P = np.c_[30 * t, 8 * np.sin(4 * t)]  # the PDR track
    c, s = np.cos(0.7), np.sin(0.7)
    truth = 1.1 * P @ np.array([[c, -s], [s, c]]).T + [5.0, -3.0]
    X = truth + rng.normal(scale=0.7, size=truth.shape)
    X[::10] += 25.0  # a few WiFi placements far off
    var = np.full_like(X, 0.5)
    placed, v = place_track(P, X, var, scale=1.0)
    assert np.abs(placed - truth).max() < 0.6
    assert v.shape == X.shape and (v > 0).all() and v[0, 0] < 2.0
    fixed, _ = place_track(P, X, var, scale=1.1, scale_sd=None)  # the step factor given
    assert np.abs(fixed - truth).max() < 0.6
    with pytest.raises(WifiSlamError, match="at least 2"):
        place_track(P, X, var, use=np.arange(60) == 0)


def test_a_new_walk_is_placed_by_its_own_pdr(walks, fitted):
    five = phone_walks(seed=0, n_walks=5)
    new = five.subset(np.flatnonzero(five.segment == 4))
    align = absolute_trajectory_error(fitted.latent_mean_, walks.positions, allow_reflection=False,
                                      with_scale=False)["transform"]  # the fit's own alignment
    wifi = copy.deepcopy(fitted).set_params(localize_pdr=False)  # the same fit, WiFi only
    err = {}
    for name, model in (("pdr", fitted), ("wifi", wifi)):
        mean, var = model.transform(new)
        assert mean.shape == var.shape == (new.n_scans, 2) and (var > 0).all()
        err[name] = float(np.mean(np.linalg.norm(align.apply(mean) - new.positions, axis=1)))
    # measured 0.66 m against 0.93 m (the PDR track keeps the walk's shape)
    assert err["pdr"] < 0.85 * err["wifi"], err
    # a walk with its PDR: a smooth track, steps as long as the PDR's
    mean = fitted.transform(new)[0]
    steps = np.linalg.norm(np.diff(mean, axis=0), axis=1)
    assert np.percentile(steps, 95) < 3.0
    # no inertial streams, or too few scans: the WiFi placement, as with localize_pdr=False
    plain = dataclasses.replace(new, inertial=())
    np.testing.assert_array_equal(fitted.transform(plain)[0], wifi.transform(new)[0])
    short = new.subset(np.arange(4))
    np.testing.assert_array_equal(fitted.transform(short)[0], wifi.transform(short)[0])
    loc = fitted.localize(new)
    assert loc.placed.all() and np.isfinite(loc.latent_mean).all()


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


#: the bound of the IPIN route-02 test: benchmarks/graphslam_maps.py measured 0.95 m (similarity
#: alignment; no-information level 16.2 m; 0.74 m with rigid walks), plus a margin
BOUND_IPIN02_M = 1.5


def test_a_floor_plan_puts_the_map_in_its_frame(walks):
    """With the floor plan (here the simulated loop's corridor, 6 m wide) the map comes out in
    the plan's frame: near the truth with no alignment, its shape as good as without."""
    from wifislam.walks.floor_plan import FloorPlan

    T = np.asarray(walks.positions)
    lo, hi = T.min(0), T.max(0)
    sq = lambda a, b: np.array([[a[0], a[1]], [b[0], a[1]], [b[0], b[1]], [a[0], b[1]],  # noqa
                                [a[0], a[1]]], float)
    plan = FloorPlan(floor=((sq(lo - 3, hi + 3),),), obstacles=((sq(lo + 3, hi - 3),),),
                     width=float(hi[0] + 5), height=float(hi[1] + 5))
    plain = GraphSLAM().fit(walks)
    on_plan = GraphSLAM(floor_plan=plan).fit(walks)
    rms = lambda X: float(np.sqrt(np.mean(np.sum((X - T) ** 2, axis=1))))  # noqa: E731
    assert rms(on_plan.latent_mean_) < 3.0 < 10.0 < rms(plain.latent_mean_)
    assert ate(on_plan.latent_mean_, T) < ate(plain.latent_mean_, T) + 0.3
    assert "put on the floor plan" in on_plan.placement_
    # in the building's frame: scored with no alignment, and said so
    from wifislam.evaluation.scoring import training_ate_in_metres

    assert on_plan.anchored_ and on_plan.frame_source_ == "floor plan"
    assert not plain.anchored_ and plain.frame_source_ is None
    absolute = training_ate_in_metres(on_plan)["absolute"]
    assert absolute["frame"] == "floor plan" and absolute["rmse"] == pytest.approx(
        rms(on_plan.latent_mean_), rel=1e-9)
    assert plan.walkable(on_plan.latent_mean_).mean() > 0.9
    with pytest.raises(WifiSlamError, match="anchors and a floor plan"):
        from wifislam.data.anchors import Anchors

        GraphSLAM(floor_plan=plan).fit(walks, anchors=Anchors(
            (walks.segment_names[0],), walks.times[:1], np.zeros((1, 2))))
