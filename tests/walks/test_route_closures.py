"""Walks that repeat one route get closures of more neighbours; a floor of walks that mostly
share no place keeps ``neighbors``."""

from __future__ import annotations

import numpy as np
import pytest

from wifislam.errors import WifiSlamError
from wifislam.walks.closures import ClosureConfig, repeats_one_route, wifi_closures


def test_repeats_one_route_needs_every_pair_of_three_or_more_walks_closed():
    seg = np.repeat([0, 1, 2], 4)
    every_pair = np.array([[0, 4], [1, 9], [5, 10]])  # walks 0-1, 0-2, 1-2
    assert repeats_one_route(every_pair, seg)
    assert not repeats_one_route(every_pair[:2], seg)  # walks 1 and 2 never closed
    assert not repeats_one_route(np.array([[0, 4]]), np.repeat([0, 1], 4))  # two walks
    assert not repeats_one_route(np.zeros((0, 2), int), seg)
    assert repeats_one_route(np.array([[0, 4], [1, 9], [5, 10]]), np.repeat([3, 7, 9], 4))


def _route(walks, rng, n=40, p=25):
    """``walks`` walks along one corridor past the same APs: every walk hears every place."""
    x = np.tile(np.linspace(0, 60, n), walks) + rng.normal(0, 0.5, n * walks)
    ap = np.linspace(0, 60, p)
    rssi = (-40 - 25 * np.log10(1 + np.abs(x[:, None] - ap[None, :]))
            + rng.normal(0, 2, (n * walks, p)))
    return np.where(rssi > -80, np.round(rssi), np.nan), np.repeat(np.arange(walks), n)


def test_a_repeated_route_takes_route_neighbors():
    rssi, seg = _route(4, np.random.default_rng(1))
    two, _ = wifi_closures(rssi, seg, neighbors=2)
    assert repeats_one_route(two, seg)
    got, _ = ClosureConfig().find(rssi, seg)
    np.testing.assert_array_equal(got, wifi_closures(rssi, seg, neighbors=3)[0])
    assert len(got) > len(two)
    np.testing.assert_array_equal(ClosureConfig(route_neighbors=None).find(rssi, seg)[0], two)
    np.testing.assert_array_equal(ClosureConfig(scope="walk_pairs").find(rssi, seg)[0],
                                  wifi_closures(rssi, seg, scope="walk_pairs")[0])


def test_walks_that_share_no_place_keep_neighbors():
    rng = np.random.default_rng(2)
    rssi, seg = _route(4, rng)
    far = rssi.copy()
    far[seg >= 2] = np.nan  # walks 2, 3 in another wing: other APs
    other = np.where(seg[:, None] >= 2, rssi[:, ::-1] - 3, np.nan)
    both = np.c_[far, other]
    two, _ = wifi_closures(both, seg, neighbors=2)
    assert not repeats_one_route(two, seg)
    np.testing.assert_array_equal(ClosureConfig().find(both, seg)[0], two)


def test_route_neighbors_is_validated():
    with pytest.raises(WifiSlamError, match="closures.route_neighbors"):
        ClosureConfig(route_neighbors=0).validate()


def test_the_closures_say_how_they_were_found():
    rssi, seg = _route(4, np.random.default_rng(1))
    config = ClosureConfig()
    pairs, _ = config.find(rssi, seg)
    assert config.neighbors_of(pairs, seg) == 3
    assert config.describe(pairs, seg) == (f"{len(pairs):,} closures (3 neighbours: the walks "
                                           "repeat one route)")
    two = ClosureConfig(route_neighbors=None)
    assert two.neighbors_of(pairs, seg) == 2 and two.describe(pairs, seg).endswith(" closures")
    apart = wifi_closures(rssi, seg, neighbors=2)[0]
    apart = apart[(seg[apart[:, 0]] + seg[apart[:, 1]]) != 1]  # walks 0 and 1 never closed
    assert config.neighbors_of(apart, seg) == 2
