"""The path-loss model solved again from a fitted map: does its optimum depend on where it starts?

The start of a phone fit places the walks by the path-loss model solved from the walk pairs'
tree (:func:`wifislam.walks.placement.place_walks_for_fit`). For each floor's default fit
(``wifislam fit FOLDER --out RUN``, run once into ``--runs`` and reused, as
:mod:`group_replacement` does) this script solves the same model again, with the same settings,
from the fit's map (:func:`resolve`: the walks of the floor's main radio group free, each moved
rigidly about its fitted shape; the others where the fit has them) and prints

* ``ATE/nil``: the fit's map, after its best similarity (no mirror), over the no-information
  level; ``held``: the model's cost with every walk held where the fit has them;
* ``again``: the map after the solve, and ``cost`` its cost (to set beside the cost the
  start's own solve reached, ``benchmarks/README.md``).

The truth is used for scoring only. Run from the repository root::

    /work/venv/bin/python benchmarks/path_loss_again.py --runs /tmp/iso_runs

Measured: ``benchmarks/README.md``, "path_loss_again.py"; ``docs/decisions.md``, "The lead".
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from group_replacement import load_floor, ratio  # noqa: E402
from isolated_walks import add_run_arguments  # noqa: E402

from wifislam.walks.path_loss import place_by_path_loss  # noqa: E402
from wifislam.walks.radio_links import main_radio_group  # noqa: E402
from wifislam.walks.similarity import levelled_dbm  # noqa: E402


def resolve(rssi, seg, X):
    """``(map (n, 2), its path-loss cost, the cost of X with its walks held)``: the path-loss
    model solved from the map ``X`` (n, 2) with the start's settings, the walks of the main
    radio group free (moved rigidly), the others where ``X`` has them."""
    levelled = levelled_dbm(rssi, seg)[0]
    linked = main_radio_group(rssi, seg)[seg]
    _, sub = np.unique(seg[linked], return_inverse=True)
    free = place_by_path_loss(levelled[linked], X[linked], sub)
    held = place_by_path_loss(levelled[linked], X[linked], sub, rotation_sd=1e-4, start_sd=1e-3)
    Y = np.array(X, float, copy=True)
    Y[linked] = free.positions
    return Y, free.cost, held.cost


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    add_run_arguments(ap)
    args = ap.parse_args(argv)
    print("floor  ATE/nil        held  again         cost     s")
    for floor in [f.strip() for f in args.floors.split(",") if f.strip()]:
        rssi, seg, X, T = load_floor(floor, Path(args.runs) / f"{args.method}_{floor}",
                                     args.method)
        t0 = time.perf_counter()
        Y, cost, held = resolve(rssi, seg, X)
        print(f"{floor:5s}  {ratio(X, T):7.3f}  {held:10,.0f}  {ratio(Y, T):5.3f}  {cost:11,.0f}"
              f"  {time.perf_counter() - t0:4.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
