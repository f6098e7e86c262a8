"""benchmarks/isolated_walks.py's grouping: the walks that share no place with the main group."""

import importlib.util
from pathlib import Path

import numpy as np

_PATH = Path(__file__).resolve().parents[1] / "benchmarks" / "isolated_walks.py"


def _module():
    spec = importlib.util.spec_from_file_location("isolated_walks", _PATH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_walks_outside_the_main_group():
    iw = _module()
    line = np.c_[np.arange(10.0), np.zeros(10)]
    G = np.concatenate([line, line + [0.0, 2.0],  # a and b walk side by side
                        line + [100.0, 0.0],  # c alone, far off
                        np.full((2, 2), np.nan)])  # scans without truth
    names = ["a"] * 10 + ["b"] * 10 + ["c"] * 10 + ["a", "c"]
    rows = iw.walk_rows(names)
    assert sorted(rows) == ["a", "b", "c"] and rows["a"].size == 11
    assert iw.isolated(G, rows, radius=5.0) == {"c"}
    assert iw.isolated(G, rows, radius=200.0) == set()
