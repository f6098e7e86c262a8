"""Benchmark scripts' own logic: benchmarks/isolated_walks.py's grouping (the walks that share no
place with the main group), benchmarks/group_replacement.py's closure groups (their share of a
map's error, a group re-placed on the radio model of the other walks) and
benchmarks/path_loss_again.py's solve of the path-loss model from a map."""

import importlib.util
from pathlib import Path

import numpy as np

_DIR = Path(__file__).resolve().parents[1] / "benchmarks"


def _module(name: str):
    spec = importlib.util.spec_from_file_location(name, _DIR / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_walks_outside_the_main_group():
    iw = _module("isolated_walks")
    line = np.c_[np.arange(10.0), np.zeros(10)]
    G = np.concatenate([line, line + [0.0, 2.0],  # a and b walk side by side
                        line + [100.0, 0.0],  # c alone, far off
                        np.full((2, 2), np.nan)])  # scans without truth
    names = ["a"] * 10 + ["b"] * 10 + ["c"] * 10 + ["a", "c"]
    rows = iw.walk_rows(names)
    assert sorted(rows) == ["a", "b", "c"] and rows["a"].size == 11
    assert iw.isolated(G, rows, radius=5.0) == {"c"}
    assert iw.isolated(G, rows, radius=200.0) == set()


def test_a_group_moved_rigidly_is_all_offset():
    gr = _module("group_replacement")
    rng = np.random.default_rng(0)
    T = rng.uniform(0, 50, size=(60, 2))
    group = np.repeat([0, 1, 2], 20)
    X = T.copy()
    X[group == 2] += [15.0, -5.0]
    # the best similarity takes up part of the shift, as a rotation and scale of every group
    assert gr.offset_share(X, T, group) > 0.8
    assert gr.ratio(T, T) < 1e-12 and gr.ratio(X, T) > 0.05
    X = T + rng.normal(0, 1.0, size=T.shape)  # noise only: the groups' offsets are small
    assert gr.offset_share(X, T, group) < 0.2


def test_a_walk_displaced_is_moved_back_and_a_high_gate_moves_nothing():
    from wifislam.data.simulator import simulate

    gr = _module("group_replacement")
    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    rssi = np.asarray(tr.rssi, float)
    X = T.copy()
    X[seg == 3] += [40.0, -25.0]
    group = seg.copy()  # each walk its own group; walk 0 the largest or as large
    group[seg == 0] = 0
    Y, moved, tried = gr.replace_groups(rssi, seg, X, group, folds=1, gate=0.99)
    assert moved == 0 and np.array_equal(Y, X) and tried == 3
    Y, moved, _ = gr.replace_groups(rssi, seg, X, group, folds=3, gate=0.0)
    err = np.linalg.norm(Y[seg == 3].mean(0) - T[seg == 3].mean(0))
    assert moved >= 1 and err < 5.0


def test_the_path_loss_model_solved_again_from_a_map():
    """benchmarks/path_loss_again.py: from a map near the truth, the solve moves the walks
    rigidly (their shapes kept), lowers the cost below the map's held as it is, and stays near
    the truth."""
    from wifislam.data.simulator import simulate

    pa = _module("path_loss_again")
    tr = simulate(seed=2, laps=1.0, n_traces=4, speed=1.0, concatenate=True)
    T, seg = np.asarray(tr.positions), np.asarray(tr.segment)
    rng = np.random.default_rng(0)
    X = T + rng.normal(0, 2.0, size=(seg.max() + 1, 2))[seg]  # each walk shifted a little
    Y, cost, held = pa.resolve(np.asarray(tr.rssi, float), seg, X)
    assert Y.shape == X.shape and np.isfinite(Y).all() and cost < held
    for w in range(seg.max() + 1):  # rigid: each walk's distances between its scans kept
        a, b = X[seg == w], Y[seg == w]
        assert np.allclose(np.linalg.norm(a - a[0], axis=1), np.linalg.norm(b - b[0], axis=1))
    assert np.sqrt(np.mean(np.sum((Y - T) ** 2, 1))) < 10.0
