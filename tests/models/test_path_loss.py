"""The path-loss placement of walks (wifislam.walks.path_loss)."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.data.simulator import simulate
from wifislam.errors import WifiSlamError
from wifislam.evaluation.metrics import absolute_trajectory_error
from wifislam.walks.path_loss import _Problem, place_by_path_loss


def _ate(X, T):
    return absolute_trajectory_error(X, T, allow_reflection=False)["rmse"]


def test_jacobian_matches_finite_differences():
    rng = np.random.default_rng(0)
    n, p = 30, 6
    seg = np.repeat([0, 1, 2], 10)
    X0 = rng.normal(size=(n, 2)) * 5
    R = rng.uniform(-90, -40, size=(n, p))
    R[rng.uniform(size=(n, p)) < 0.4] = np.nan
    prob = _Problem(R, X0, seg, 0, 3.0, 2.0, 1.0, 5.0, 0.2, 50.0, np.nonzero(np.isnan(R)))
    z = np.concatenate([rng.normal(size=3) * 0.1, (prob.c0 + rng.normal(size=(3, 2))).ravel(),
                        rng.normal(size=2 * p) * 5, rng.uniform(-40, -20, p), rng.uniform(2, 4, p),
                        rng.normal(size=3) * 4])
    J = prob.jacobian(z).toarray()
    eps = 1e-6
    num = np.stack([(prob.residuals(z + eps * e) - prob.residuals(z - eps * e)) / (2 * eps)
                    for e in np.eye(z.size)], axis=1)
    assert J.shape == num.shape
    np.testing.assert_allclose(J, num, atol=1e-5 * np.abs(num).max())


def test_misplaced_walks_are_moved_back():
    """Walks at their true shape but shifted by 10-15 m are moved back by the radio model."""
    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T = np.asarray(tr.positions)
    seg = np.asarray(tr.segment)
    rng = np.random.default_rng(1)
    shift = rng.uniform(10.0, 15.0, size=(4, 1)) * np.stack(
        [np.cos(a := rng.uniform(0, 2 * np.pi, 4)), np.sin(a)], 1)
    shift[np.bincount(seg).argmax()] = 0.0  # the reference walk stays: the gauge
    X0 = T + shift[seg]
    fit = place_by_path_loss(tr.rssi, X0, seg)
    assert np.isfinite(fit.positions).all()
    assert _ate(fit.positions, T) < 0.5 * _ate(X0, T)
    # rigid per walk: each walk's shape is kept
    for w in range(4):
        rows = seg == w
        d0 = np.linalg.norm(X0[rows][:, None] - X0[rows][None], axis=-1)
        d1 = np.linalg.norm(fit.positions[rows][:, None] - fit.positions[rows][None], axis=-1)
        np.testing.assert_allclose(d1, d0, atol=1e-8)
    assert fit.ap_positions.shape == (fit.ap_columns.size, 2)
    # deterministic
    np.testing.assert_array_equal(place_by_path_loss(tr.rssi, X0, seg).positions, fit.positions)


def test_a_second_solve_starts_from_the_first_ones_aps():
    """``radio=``: the APs and offsets of an earlier fit start the solve; from that fit's own
    map it starts at that fit's cost (to the round's set of missed readings, chosen anew) and
    stays there, where a solve from the APs' centroids starts far above; a fit of other APs is
    refused by name."""
    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    X0 = T + np.array([[0.0, 0.0], [8.0, -6.0], [-7.0, 5.0], [6.0, 9.0]])[seg]
    first = place_by_path_loss(tr.rssi, X0, seg, max_iter=25)
    again = place_by_path_loss(tr.rssi, first.positions, seg, radio=first, max_iter=5)
    cold = place_by_path_loss(tr.rssi, first.positions, seg, max_iter=5)
    assert abs(again.cost - first.cost) < 1e-3 * first.cost and again.cost < 0.9 * cold.cost
    assert _ate(again.positions, T) <= _ate(first.positions, T) + 0.01 < 0.1 * _ate(X0, T)
    fewer = np.asarray(tr.rssi, dtype=float).copy()
    fewer[:, first.ap_columns[0]] = np.nan  # an AP fewer: other unknowns
    with pytest.raises(WifiSlamError, match="radio is a fit of other APs"):
        place_by_path_loss(fewer, first.positions, seg, radio=first)


def test_walk_offsets_take_up_a_phone_gain():
    """A walk whose phone reads 8 dB louder than the others' (the readings not levelled) gets
    an offset ~8 dB above theirs, and is placed no worse than without the gain."""
    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    ref = np.bincount(seg).argmax()
    loud = (ref + 1) % 4
    X0 = T + np.where(seg[:, None] == ref, 0.0, 8.0)
    R = np.asarray(tr.rssi, float) + np.where(seg[:, None] == loud, 8.0, 0.0)
    fit = place_by_path_loss(R, X0, seg)
    others = np.delete(fit.walk_offset, loud)
    assert fit.walk_offset.shape == (4,)
    assert abs(fit.walk_offset[loud] - others.mean() - 8.0) < 2.5
    assert np.ptp(others) < 2.5
    plain = place_by_path_loss(tr.rssi, X0, seg)
    assert _ate(fit.positions, T) < 1.5 * _ate(plain.positions, T) + 0.5


def test_one_walk_or_no_shared_ap_is_left_as_it_is():
    tr = simulate(seed=0, laps=0.3, speed=1.0)
    X0 = np.asarray(tr.positions)
    fit = place_by_path_loss(tr.rssi, X0, tr.segment)
    np.testing.assert_array_equal(fit.positions, X0)
    assert fit.n_evaluations == 0


def test_bad_shapes():
    with pytest.raises(WifiSlamError, match="X0"):
        place_by_path_loss(np.zeros((5, 2)) - 50.0, np.zeros((4, 2)), np.zeros(5, int))
    for name in ("offset_sd", "rotation_sd", "start_sd"):
        with pytest.raises(WifiSlamError, match=name):
            place_by_path_loss(np.zeros((4, 2)) - 50.0, np.zeros((4, 2)), np.zeros(4, int),
                               **{name: 0.0})


# ----------------------------------------------------------------------------- placement


def test_placement_keeps_a_vote_that_joined_every_walk():
    """Walks that overlap (one component of closures) keep the similarity vote's map."""
    from wifislam.walks.vote import place_walks_with_rotations
    from wifislam.walks.placement import place_walks_for_fit, walk_groups

    tr = simulate(seed=3, laps=0.8, n_traces=3, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    firsts = np.r_[0, np.flatnonzero(np.diff(seg)) + 1]
    tracks = T - T[firsts][seg]  # each walk from (0, 0), as PDR gives them
    X_vote, a_vote = place_walks_with_rotations(tr.rssi, tracks, seg)
    assert walk_groups(tr.rssi, X_vote, seg).max() == 0
    X, angles, how = place_walks_for_fit(tr.rssi, tracks, seg)
    np.testing.assert_array_equal(X, X_vote)
    assert angles == a_vote and "joined every walk" in how
    # closures handed in (the odometry fit has them already) are the ones used: none join nothing
    from wifislam.walks.closures import wifi_closures

    pairs, _ = wifi_closures(tr.rssi, seg)
    assert walk_groups(tr.rssi, X_vote, seg, pairs=pairs).max() == 0
    assert walk_groups(tr.rssi, X_vote, seg, pairs=np.zeros((0, 2), int)).max() == 2
    with pytest.raises(WifiSlamError, match="placement"):
        place_walks_for_fit(tr.rssi, T, seg, "nearest")


def test_the_placement_is_refined_by_the_pose_graph():
    """The DGLVM's default placement ("pose_graph"): the pose graph of the WiFi closures refines
    the map the placement ends with, the vote's where it joined every walk (closer to the truth
    here, each walk's heading from the graph), else the path-loss model's; the vote alone
    ("place_walks") is not refined."""
    from wifislam.walks.graph import refine_placement
    from wifislam.walks.closures import wifi_closures
    from wifislam.walks.odometry import Odometry
    from wifislam.walks.vote import place_walks_with_rotations
    from wifislam.walks.placement import place_walks_for_fit

    tr = simulate(seed=3, laps=0.8, n_traces=3, speed=1.0, concatenate=True, imu=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    pairs, _ = wifi_closures(tr.rssi, seg)
    odo = Odometry.from_trace(tr).with_closures(pairs)
    tracks = odo.positions()
    X_vote, a_vote = place_walks_with_rotations(tr.rssi, tracks, seg)
    calls = []

    def refine(X, angles):
        calls.append(1)
        return refine_placement(odo, X, angles)

    X, angles, how = place_walks_for_fit(tr.rssi, tracks, seg, closures=pairs,
                                         refine=refine)
    assert calls == [1] and "joined every walk), then the pose graph of its" in how
    assert set(angles) == set(a_vote) and np.isfinite(X).all()
    assert _ate(X, T) < _ate(X_vote, T)
    # with anchors in the odometry the graph leaves them out (the start is moved onto them later)
    anchored = odo.with_anchors(np.array([0, 40]), T[[0, 40]])
    np.testing.assert_array_equal(refine_placement(anchored, X_vote, a_vote)[0],
                                  refine_placement(odo, X_vote, a_vote)[0])
    # the vote alone ("place_walks") is not refined; a vote that did not join every walk is,
    # after the path-loss model
    place_walks_for_fit(tr.rssi, tracks, seg, "place_walks", refine=refine)
    assert calls == [1]
    far = tracks + 300.0 * seg[:, None]
    _, _, how = place_walks_for_fit(tr.rssi, far, seg, closures=np.zeros((0, 2), int),
                                    refine=refine)
    assert calls == [1, 1]
    assert how.index("both again") < how.index("then the pose graph of its")


def test_the_odometry_fit_starts_from_the_pose_graph_by_default():
    from wifislam.models.dglvm import DGLVM

    tr = simulate(seed=3, laps=0.8, n_traces=3, speed=1.0, concatenate=True, imu=True)
    settings = dict(latent_dim=2, odometry=True, num_inducing=10, max_iter=2)
    assert "then the pose graph of its" in DGLVM(**settings).fit(tr).placement_
    assert "pose graph" not in DGLVM(odometry_placement="path_loss", **settings).fit(tr).placement_


def test_missed_readings_are_subsampled_above_the_cap(monkeypatch):
    """Above MAX_MISSES missed readings a fixed subset is used: finite, deterministic, still
    moving the walks back."""
    import wifislam.walks.path_loss as pl

    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    X0 = T + np.where(seg[:, None] == np.bincount(seg).argmax(), 0.0, 12.0)
    full = place_by_path_loss(tr.rssi, X0, seg)
    monkeypatch.setattr(pl, "MAX_MISSES", 200)
    a, b = place_by_path_loss(tr.rssi, X0, seg), place_by_path_loss(tr.rssi, X0, seg)
    np.testing.assert_array_equal(a.positions, b.positions)
    assert np.isfinite(a.positions).all()
    assert _ate(a.positions, T) < 0.7 * _ate(X0, T)
    assert not np.array_equal(a.positions, full.positions)


def test_placement_skips_the_radio_model_on_very_large_floors(monkeypatch):
    import wifislam.walks.placement as placement
    from wifislam.walks.vote import place_walks_with_rotations

    tr = simulate(seed=2, laps=0.3, n_traces=3, speed=1.0, concatenate=True)
    seg = np.asarray(tr.segment)
    tracks = np.asarray(tr.positions) + 30.0 * seg[:, None]  # far apart: the vote cannot join
    monkeypatch.setattr(placement, "PATH_LOSS_MAX_SCANS", 10)
    X, _, how = placement.place_walks_for_fit(tr.rssi, tracks, seg)
    np.testing.assert_array_equal(X, place_walks_with_rotations(tr.rssi, tracks, seg)[0])
    assert "skipped above 10 scans" in how


def test_placement_moves_walks_the_vote_could_not_join():
    """Six short walks on a large, noisy floor (graphslam_maps.py's noisy-mall scenario, seed
    0): the vote leaves two groups, and the path-loss model moves every walk rigidly, closer to
    the truth."""
    from wifislam.data.simulator.floor import make_floor
    from wifislam.walks.odometry import Odometry
    from wifislam.walks.vote import place_walks_with_rotations
    from wifislam.walks.placement import place_walks_for_fit, walk_groups

    floor = make_floor(layout="grid", width=120.0, height=80.0, grid_shape=(4, 3), n_aps=150)
    tr = simulate(floor, seed=0, laps=0.03, n_traces=6, concatenate=True, imu=True, speed=1.0,
                  shadowing_std=10.0, shadowing_length=6.0, noise_std=6.0)
    off = np.random.default_rng(100).uniform(-4.0, 4.0, tr.n_segments)  # phones differ
    rssi = np.minimum(tr.rssi + off[tr.segment][:, None], -1.0)
    seg, T = np.asarray(tr.segment), np.asarray(tr.positions)
    tracks = Odometry.from_trace(tr).positions()
    X_vote, _ = place_walks_with_rotations(rssi, tracks, seg)
    assert walk_groups(rssi, X_vote, seg).max() > 0
    X, angles, how = place_walks_for_fit(rssi, tracks, seg)
    assert "path-loss model" in how and len(angles) == 6
    for w in range(6):  # rigid per walk
        rows = seg == w
        np.testing.assert_allclose(
            np.linalg.norm(X[rows][:, None] - X[rows][None], axis=-1),
            np.linalg.norm(X_vote[rows][:, None] - X_vote[rows][None], axis=-1), atol=1e-8)
    assert _ate(X, T) < _ate(X_vote, T)


def test_bad_placement_settings_are_named():
    from wifislam.models.dglvm import DGLVM
    from wifislam.models.graphslam import GraphSLAM

    tr = simulate(seed=0, laps=0.3, speed=1.0, imu=True)
    with pytest.raises(WifiSlamError, match="odometry_placement.*pose_graph, path_loss"):
        DGLVM(latent_dim=2, odometry=True, odometry_placement="nearest").fit(tr)
    with pytest.raises(WifiSlamError, match="init must be one of path_loss, place_walks"):
        GraphSLAM(init="nearest").fit(tr)


def test_walks_that_share_no_strong_ap_are_left_out_of_the_radio_model(monkeypatch):
    """The noisy-mall floor with one walk heard only weakly (every reading at most -80 dBm): it
    shares no strong AP with the others (:mod:`wifislam.walks.radio_links`), so the path-loss
    model places the other five without it (both its solves), and the phrase says so."""
    import wifislam.walks.placement as placement
    from wifislam.data.simulator.floor import make_floor
    from wifislam.walks.odometry import Odometry
    from wifislam.walks.radio_links import radio_groups

    floor = make_floor(layout="grid", width=120.0, height=80.0, grid_shape=(4, 3), n_aps=150)
    tr = simulate(floor, seed=0, laps=0.03, n_traces=6, concatenate=True, imu=True, speed=1.0,
                  shadowing_std=10.0, shadowing_length=6.0, noise_std=6.0)
    seg = np.asarray(tr.segment)
    rssi = np.array(tr.rssi, dtype=float)
    rssi[seg == 2] = np.minimum(rssi[seg == 2], -80.0)
    assert np.flatnonzero(radio_groups(rssi, seg) != 0).tolist() == [2]
    tracks = Odometry.from_trace(tr).positions()
    given = []
    real = placement.place_by_path_loss

    def spy(levelled, X, segment, **kw):
        given.append((np.asarray(segment).copy(), kw.get("radio") is not None))
        return real(levelled, X, segment, **kw)

    searched, replaced = [], []
    real_search, real_replace = placement.search_on_model, placement.replace_walks

    def search_spy(fit, levelled, Y, **kw):
        searched.append((np.asarray(Y).copy(), real_search(fit, levelled, Y, **kw)))
        return searched[-1][1]

    monkeypatch.setattr(placement, "place_by_path_loss", spy)
    monkeypatch.setattr(placement, "search_on_model", search_spy)
    monkeypatch.setattr(placement, "replace_walks",
                        lambda X, *a, **k: replaced.append(np.array(X)) or real_replace(X, *a, **k))
    X, angles, how = placement.place_walks_for_fit(rssi, tracks, seg)
    assert "1 walk that shares no strong AP with the others left out of it, then searched" in how
    (sub, again_0), (sub_again, again_1) = given  # the model, then the model again
    assert not again_0 and again_1 and np.array_equal(sub, sub_again)
    assert sub.size == int(np.sum(seg != 2)) and sub.max() == 4  # five walks, renumbered
    assert np.isfinite(X).all() and len(angles) == 6
    # the walk apart, searched as one body on the fitted model, is re-placed from where the
    # search put it (its start moved by the search's translation); searched after the first
    # solve only
    (Y, t), = searched
    assert Y.shape[0] == int(np.sum(seg == 2)) and np.linalg.norm(t) > 0
    X_re, _ = replaced
    np.testing.assert_allclose(X_re[seg == 2], Y + t)


def test_a_floor_read_weakly_keeps_every_walk_in_the_radio_model(monkeypatch):
    """Every reading at most -80 dBm (a phone that reads low): no walk shares a strong AP with
    another, the groups say nothing (:data:`wifislam.walks.radio_links.MIN_SHARE`), and every
    walk stays in the path-loss model (both its solves)."""
    import wifislam.walks.placement as placement
    from wifislam.data.simulator.floor import make_floor
    from wifislam.walks.odometry import Odometry

    floor = make_floor(layout="grid", width=120.0, height=80.0, grid_shape=(4, 3), n_aps=150)
    tr = simulate(floor, seed=0, laps=0.03, n_traces=6, concatenate=True, imu=True, speed=1.0,
                  shadowing_std=10.0, shadowing_length=6.0, noise_std=6.0)
    seg = np.asarray(tr.segment)
    rssi = np.minimum(np.asarray(tr.rssi, float) - 25.0, -80.0)
    given = []
    real = placement.place_by_path_loss
    monkeypatch.setattr(placement, "place_by_path_loss",
                        lambda lv, X, s, **kw: given.append(np.asarray(s)) or real(lv, X, s, **kw))
    _, _, how = placement.place_walks_for_fit(rssi, Odometry.from_trace(tr).positions(), seg)
    assert len(given) == 2 and all(s.size == seg.size for s in given)
    assert "left out of it" not in how


def test_a_walk_left_out_is_found_on_the_fitted_model():
    """The radio model fitted on three walks at their truth; the fourth, its true shape moved
    40 m away, is searched as one body on that model and lands near its true place."""
    from wifislam.walks.path_loss import search_on_model

    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    rssi = np.asarray(tr.rssi, float)
    fitted = seg != 3
    fit = place_by_path_loss(rssi[fitted], T[fitted], seg[fitted], start_sd=1e-3,
                             rotation_sd=1e-3)
    used = rssi[fitted][:, fit.ap_columns]
    assert fit.tau == pytest.approx(float(np.percentile(used[np.isfinite(used)], 2.0)) + 5.0)
    Y = T[seg == 3] + np.array([40.0, -25.0])
    t = search_on_model(fit, rssi[seg == 3], Y)
    assert np.linalg.norm(Y.mean(0) + t - T[seg == 3].mean(0)) < 3.0
    assert np.linalg.norm(Y.mean(0) - T[seg == 3].mean(0)) > 40.0
    # with its costs: the same translation, its cost well below the cost where the body was
    t2, best, here = search_on_model(fit, rssi[seg == 3], Y, with_costs=True)
    assert np.array_equal(t2, t) and 0 <= best < 0.5 * here
    t0, best0, here0 = search_on_model(fit, rssi[seg == 3], T[seg == 3], with_costs=True)
    # at its true place it stays about where it is (the grid need not hold the place itself)
    assert np.linalg.norm(t0) < 3.0 and abs(best0 - here0) < 0.05 * here0
