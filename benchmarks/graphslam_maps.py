"""Joint maps of phone walks by the pose-graph baseline (``graphslam``, Huang et al. ICRA 2011).

For each data set all its walks are mapped jointly by :class:`wifislam.models.graphslam.GraphSLAM`
with its default settings (no labels), and the map is compared with the ground truth of the scans
that have it (the data sets of ``odometry_maps.py``, loaded by its :func:`load_datasets`):

* **IPIN02 ... IPIN26**: IPIN 2023 track 3, each of the 7 routes, its 4 repetitions jointly;
* **F4**, **F5**: ILC 2.0 site 2 floors, every walk of ``imu_wifi/``.

Columns: ATE after the best similarity and the best rigid transform (no mirroring), the
no-information level ``nil`` (RMS distance of the truth from its centroid), the ratio
ATE(similarity) / nil, the same for the starting placement (``init``:
:func:`wifislam.walks.vote.place_walks`), the closures found and the share accepted
(placed at most 2 closures.sd apart after the fit), the share of accepted closures that are true
(their scans' ground truth within 5 m: a diagnostic the fit never sees), and the share of walks
**joined** to the main map: the walks in the largest connected component (by scans) of the graph
whose edges are the walk pairs with >= 1 accepted closure (``GraphSLAM.joined_``).

``--simulated`` instead runs the settings check the defaults were chosen with (simulated floors
only, never the real traces above), phone walks by ``simulate(..., imu=True)`` at 1 m/s, each walk
with a device offset uniform in +-4 dB, 3 seeds per floor: scenario ``loops``, 6 walks of 0.6 laps
round the default loop and round the two-loop floor (walks overlap a lot); scenario ``mall``, 12
walks of 0.12 laps (~58 m) on a 60 x 40 m grid of 3 x 2 corridor loops with 60 APs (walks overlap
little); scenario ``noisy-mall``, 20 walks of 0.03 laps (~36 m) on a 120 x 80 m grid of 4 x 3 loops
with 150 APs and a harsher radio (shadowing 10 dB over 6 m, noise 6 dB): the closest the simulator
comes to the ILC floors (its best match in another walk is a median ~3 m away, against 6-8 m on
ILC); scenario ``revisits``, 4 walks of 1.3 laps round each loop floor, every walk coming back to
where it started (as the IPIN routes' out-and-back walks do). One line per setting varied from
the defaults; median ATE (similarity) over the floors. On ``revisits`` (defaults 1.56 m)
closures within a walk (``within_walk_gap_s`` 30 or 60 s) gave 1.58 m and 3 closure neighbours
1.54 m: the simulator does not show the gain these settings give on the IPIN logs (1.30 and
1.19 m against 1.55 m), so the defaults stay.

Measured (defaults: flexible walks, ``odometry_noise=1``; this repository's 2-core CPU; ATE in
metres, ratio = ATE(similarity) / nil; ``init``: the similarity vote alone,
:func:`wifislam.walks.vote.place_walks`; the fit starts from the path-loss placement,
:mod:`wifislam.walks.placement`, which keeps the vote where its closures joined every walk, as on
every IPIN route; ``rw``: ATE sim of the same fit with ``odometry_noise=None``, rigid walks, the
first stage alone)::

    data    walks  ATE sim  rigid   nil  ratio  init ratio  closures  accepted  true  joined     rw
    IPIN02      4     0.95   1.30  16.2   0.06   2.46  0.15       124      0.88  0.94    1.00   0.74
    IPIN03      4     1.50   1.50  16.6   0.09   6.06  0.37       139      0.91  1.00    1.00   1.99
    IPIN05      4     1.03   1.06   6.8   0.15   1.51  0.22       103      0.76  0.95    1.00   1.16
    IPIN22      4     1.57   1.57   6.6   0.24   1.81  0.27        94      0.69  0.97    1.00   1.73
    IPIN23      4     0.78   0.84   8.1   0.10   1.31  0.16        93      0.74  1.00    1.00   0.75
    IPIN25      4     1.00   1.02   7.1   0.14   1.89  0.27       146      0.84  0.98    1.00   1.55
    IPIN26      4     1.63   1.68   7.2   0.23   1.81  0.25       109      0.75  0.98    1.00   1.73
    F4         26    26.95  27.22  68.4   0.39  41.76  0.61        83      0.83  0.19    0.27  26.90
    F5         42    30.05  32.34  59.5   0.50  44.52  0.75       132      0.73  0.45    0.17  30.32

IPIN: median **1.03 m** after a similarity transform (ratio 0.14; the target is 1.5 m), 1.30 m
after a rigid one, against 1.55 / 1.57 m with rigid walks and 1.81 m for the starting placement.
The flexible walks help most on the routes whose walks come back along their way (03: 1.99 ->
1.50 m, 25: 1.55 -> 1.00 m) and cost a little on two (02: 0.74 -> 0.95 m, 23: 0.75 -> 0.78 m).
The step factors' geometric mean is held at 1 (the PDR's scale): free, the closures shrank every
walk to a median factor of 0.89 and the rigid ATE was 1.68 m. On the ILC floors few closures are
found (the most similar scan of another walk is a median 15 m away on F4), only 19 % (F4) and
45 % (F5) of those it accepts are true, and only 27 % / 17 % of the walks end up joined to the
main map: the maps, 0.39 and 0.505 of the no-information level, owe their gain over the vote
(0.61, 0.75) to the path-loss start (0.39, 0.49), not to the closures (the flexible walks change
them by hundredths); from the vote alone they were 0.58 and 0.69.

``--leave-one-out`` localizes held-out walks instead: on each IPIN route, each of its 4
repetitions in turn is left out, the pose graph is fitted on the other 3, and the left-out walk is
placed on that map (:meth:`GraphSLAM.transform`) twice: by WiFi alone (``localize_pdr=False``) and
by its own PDR track fitted to those WiFi placements (``localize_pdr=True``, the default). Scored
after the fit's own alignment to the truth (the best rigid transform of the training map onto the
training scans' truth, applied to the placements: no label of the new walk is used), mean and
median error per walk; also the package's protocol (``localize``: the nearest training scan's
truth), mean error per walk. Measured (defaults, 28 held-out walks; median over the walks of each
walk's mean error, metres)::

    error of the held-out walk                    WiFi only  PDR-assisted
    after the fit's rigid alignment                    3.26          1.72
    after the fit's similarity alignment               3.05          1.50
    per-walk median error, rigid alignment             2.64          1.50
    nearest training scan's truth (localize)           2.80          1.14

PDR-assisted is better on 23 of the 28 walks (rigid, mean error); per route (mean of its 4 walks,
rigid) 3.18 -> 1.29 m (IPIN05), 3.58 -> 1.46 (22), 3.44 -> 1.18 (23), 2.83 -> 1.61 (25), 3.54 ->
1.78 (26), 2.47 -> 2.04 (02), but 2.96 -> 4.10 (03), whose out-and-back walks the PDR places
worse than their WiFi scans. (With rigid walks and free step factors in the map, before the
flexible second stage: 3.23 -> 1.90 m after the rigid alignment, 3.20 -> 1.61 m after the
similarity one, localize 2.99 -> 0.89 m. With Weinberg step lengths alone, before the PDR's
cadence term: 3.45 -> 2.18 m after the rigid alignment.)

Run from the repository root::

    /work/venv/bin/python benchmarks/graphslam_maps.py                 # real data, ~70 s
    /work/venv/bin/python benchmarks/graphslam_maps.py --datasets IPIN --json out.json
    /work/venv/bin/python benchmarks/graphslam_maps.py --leave-one-out # IPIN, ~1 min
    /work/venv/bin/python benchmarks/graphslam_maps.py --simulated     # ~15 min (2-core CPU)
    /work/venv/bin/python benchmarks/graphslam_maps.py --simulated --scenarios noisy-mall \
        --variants '[{}, {"closures": {"scope": "walk_pairs"}}]'
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
import warnings
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from wifislam.evaluation.metrics import absolute_trajectory_error  # noqa: E402
from wifislam.walks.vote import place_walks  # noqa: E402
from wifislam.models.graphslam import GraphSLAM  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from odometry_maps import DATA, load_datasets  # noqa: E402

TRUE_CLOSURE_M = 5.0


def ate(X, T):
    """(similarity, rigid) ATE, no mirroring."""
    return (absolute_trajectory_error(X, T, allow_reflection=False)["rmse"],
            absolute_trajectory_error(X, T, allow_reflection=False, with_scale=False)["rmse"])


def no_information(T) -> float:
    return float(np.sqrt(np.mean(np.sum((T - T.mean(0)) ** 2, axis=1))))


def evaluate(name, trace, settings=None) -> dict:
    T = trace.positions
    ok = np.isfinite(T).all(axis=1)
    nil = no_information(T[ok])
    t0 = time.perf_counter()
    m = GraphSLAM(**(settings or {})).fit(trace)
    seconds = time.perf_counter() - t0
    sim, rigid = ate(m.latent_mean_[ok], T[ok])
    X0 = place_walks(trace.rssi, m.pdr_positions_, trace.segment)
    sim0, rigid0 = ate(X0[ok], T[ok])
    pairs, acc = m.closures_, m.closure_accepted_
    both = ok[pairs[:, 0]] & ok[pairs[:, 1]]
    d = np.linalg.norm(T[pairs[both, 0]] - T[pairs[both, 1]], axis=1)
    true_acc = (d[acc[both]] <= TRUE_CLOSURE_M).mean() if acc[both].any() else float("nan")
    return {"data": name, "scans": trace.n_scans, "walks": trace.n_segments,
            "ate_sim": sim, "ate_rigid": rigid, "nil": nil, "ratio": sim / nil,
            "init_sim": sim0, "init_rigid": rigid0, "init_ratio": sim0 / nil,
            "closures": int(len(pairs)), "accepted": float(acc.mean()) if len(acc) else 0.0,
            "true_accepted": float(true_acc), "joined": float(m.joined_.mean()),
            "step_scale": m.step_scale_.round(3).tolist(),
            "heading_offset_deg": np.degrees(m.heading_offset_).round(1).tolist(),
            "fit_s": seconds}


def fmt(v, digits=2):
    return "-" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def real(args):
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    traces = load_datasets(args.datasets)
    order = sorted(traces, key=lambda k: (not k.startswith("IPIN"), k))
    rows = []
    print(f"{'data':7s} {'scans':>5s} {'walks':>5s} {'ATE sim':>8s} {'rigid':>6s} {'nil':>6s} "
          f"{'ratio':>6s} {'init':>6s} {'i.ratio':>7s} {'clos':>5s} {'acc':>5s} {'true':>5s} "
          f"{'joined':>6s} {'fit s':>5s}")
    for name in order:
        r = evaluate(name, traces[name])
        rows.append(r)
        print(f"{name:7s} {r['scans']:5d} {r['walks']:5d} {fmt(r['ate_sim']):>8s} "
              f"{fmt(r['ate_rigid']):>6s} {fmt(r['nil'], 1):>6s} {fmt(r['ratio']):>6s} "
              f"{fmt(r['init_sim']):>6s} {fmt(r['init_ratio']):>7s} {r['closures']:5d} "
              f"{fmt(r['accepted']):>5s} {fmt(r['true_accepted']):>5s} {fmt(r['joined']):>6s} "
              f"{fmt(r['fit_s'], 1):>5s}", flush=True)
    ipin = [r for r in rows if r["data"].startswith("IPIN")]
    if ipin:
        print(f"\nIPIN median over {len(ipin)} routes: ATE sim "
              f"{np.median([r['ate_sim'] for r in ipin]):.2f} m, rigid "
              f"{np.median([r['ate_rigid'] for r in ipin]):.2f} m, ratio "
              f"{np.median([r['ratio'] for r in ipin]):.2f} (init "
              f"{np.median([r['init_sim'] for r in ipin]):.2f} m)")
    return rows


def leave_one_out(trace, name) -> list[dict]:
    """Each walk of ``trace`` left out in turn: the pose graph fitted on the others, the walk
    placed by WiFi alone and by its PDR track; errors after the fit's own rigid (and similarity)
    alignment to the training truth, and by ``localize``'s protocol (nearest training scan's
    truth). One row per left-out walk."""
    rows = []
    for w in range(trace.n_segments):
        train = trace.subset(np.flatnonzero(trace.segment != w))
        new = trace.subset(np.flatnonzero(trace.segment == w))
        T, Tn = train.positions, new.positions
        ok, okn = np.isfinite(T).all(axis=1), np.isfinite(Tn).all(axis=1)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the APs of the new walk the map never heard
            model = GraphSLAM().fit(train)
        align = {kind: absolute_trajectory_error(model.latent_mean_[ok], T[ok],
                                                 allow_reflection=False,
                                                 with_scale=kind == "sim")["transform"]
                 for kind in ("rigid", "sim")}
        row = {"data": name, "walk": new.segment_names[0], "scans": int(okn.sum())}
        for how, pdr in (("wifi", False), ("pdr", True)):
            model.set_params(localize_pdr=pdr)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                mean, _ = model.transform(new)
                loc = model.localize(new)
            for kind, tf in align.items():
                err = np.linalg.norm(tf.apply(mean[okn]) - Tn[okn], axis=1)
                row[f"{how}_{kind}_mean"] = float(np.mean(err))
                row[f"{how}_{kind}_median"] = float(np.median(err))
            row[f"{how}_nn_mean"] = float(np.nanmean(loc.errors[okn]))
        rows.append(row)
        print(f"{name:7s} {row['walk'][-28:]:28s} {row['scans']:4d}  rigid: WiFi "
              f"{row['wifi_rigid_mean']:5.2f} PDR {row['pdr_rigid_mean']:5.2f}   sim: WiFi "
              f"{row['wifi_sim_mean']:5.2f} PDR {row['pdr_sim_mean']:5.2f}   nearest scan: WiFi "
              f"{row['wifi_nn_mean']:5.2f} PDR {row['pdr_nn_mean']:5.2f}", flush=True)
    return rows


def held_out(args):
    if not DATA.exists():
        sys.exit(f"no data folder {DATA}")
    traces = load_datasets(["IPIN"])
    rows = []
    for name in sorted(traces):
        rows += leave_one_out(traces[name], name)
    print("\n| error of the held-out walk (m; median over walks of the per-walk mean) "
          "| WiFi only | PDR-assisted |\n|---|---|---|")
    for key, label in (("rigid_mean", "after the fit's rigid alignment"),
                       ("sim_mean", "after the fit's similarity alignment"),
                       ("rigid_median", "per-walk median error, rigid alignment"),
                       ("nn_mean", "nearest training scan's truth (localize)")):
        print(f"| {label} | {np.median([r['wifi_' + key] for r in rows]):.2f} | "
              f"{np.median([r['pdr_' + key] for r in rows]):.2f} |")
    better = sum(r["pdr_rigid_mean"] < r["wifi_rigid_mean"] for r in rows)
    print(f"PDR-assisted better on {better} of {len(rows)} held-out walks (rigid, mean error)")
    per_route = {}
    for r in rows:
        per_route.setdefault(r["data"], []).append(r)
    print("per route (mean over its 4 walks, rigid): " + ", ".join(
        f"{k} {np.mean([r['wifi_rigid_mean'] for r in v]):.2f} -> "
        f"{np.mean([r['pdr_rigid_mean'] for r in v]):.2f}" for k, v in per_route.items()))
    return rows


#: the simulated scenarios: floor (make_floor arguments), walks per floor, laps per walk, radio
#: (simulate arguments)
SCENARIOS = {
    "loops": [({"layout": "loop"}, 6, 0.6, {}), ({"layout": "two_loops"}, 6, 0.6, {})],
    "mall": [({"layout": "grid", "width": 60.0, "height": 40.0, "grid_shape": (3, 2),
               "n_aps": 60}, 12, 0.12, {})],
    "noisy-mall": [({"layout": "grid", "width": 120.0, "height": 80.0, "grid_shape": (4, 3),
                     "n_aps": 150}, 20, 0.03,
                    {"shadowing_std": 10.0, "shadowing_length": 6.0, "noise_std": 6.0})],
    # 4 walks of 1.3 laps each: every walk comes back to where it started (as the IPIN 2023
    # routes' out-and-back walks do), so loops can be closed within a walk too
    "revisits": [({"layout": "loop"}, 4, 1.3, {}), ({"layout": "two_loops"}, 4, 1.3, {})],
}


def phone_walks(floor: dict, seed, n_walks=6, laps=0.6, radio=None, offset_db=4.0,
                sensitivity_dbm=None):
    """Simulated phone walks of one floor, each with its own device offset (dB). With
    ``sensitivity_dbm`` a phone hears a reading only when its offset value is at least that (a
    less sensitive phone misses the weakest APs, as the IPIN 2023 phones do: the one reading
    ~5-7 dB lower hears 1-3 fewer APs per scan); without, the offset leaves the heard set as
    the simulator made it."""
    from wifislam.data.simulator import simulate
    from wifislam.data.simulator.floor import make_floor

    tr = simulate(make_floor(**floor), seed=seed, laps=laps, n_traces=n_walks, concatenate=True,
                  imu=True, speed=1.0, **(radio or {}))
    off = np.random.default_rng(seed + 100).uniform(-offset_db, offset_db, tr.n_segments)
    rssi = np.minimum(tr.rssi + off[tr.segment][:, None], -1.0)
    if sensitivity_dbm is not None:
        rssi = np.where(rssi >= sensitivity_dbm, rssi, np.nan)
    return dataclasses.replace(tr, rssi=rssi, splits={}, split_labels={}).select_aps(min_scans=1)


#: the settings varied one at a time from the defaults in --simulated
VARIANTS = [{}, {"closures": {"sd": 1.0}}, {"closures": {"sd": 3.0}}, {"closures": {"sd": 5.0}},
            {"closures": {"quantile": 0.5}}, {"closures": {"quantile": 0.8}},
            {"closures": {"neighbors": 1}}, {"closures": {"neighbors": 3}},
            {"closures": {"min_common_aps": 5}}, {"closures": {"loss": "soft_l1"}},
            {"closures": {"loss": "linear"}}, {"heading_drift": False}, {"step_scale": False},
            {"closures": {"within_walk_gap_s": 60.0}}, {"closures": {"scope": "walk_pairs"}},
            {"odometry_noise": None}, {"odometry_noise": 0.3}, {"odometry_noise": 4.0}]


def simulated(args):
    rows = []
    variants = json.loads(args.variants) if args.variants else VARIANTS
    for scenario in args.scenarios:
        specs = SCENARIOS[scenario]
        floors = {f"{spec['layout']}-s{seed}": phone_walks(spec, seed, n_walks, laps, radio)
                  for spec, n_walks, laps, radio in specs for seed in (0, 1, 2)}
        print(f"scenario {scenario}: {len(floors)} floors, "
              f"{np.mean([t.n_segments for t in floors.values()]):.0f} walks each")
        for variant in variants:
            res = [evaluate(name, tr, variant) for name, tr in floors.items()]
            row = {"scenario": scenario, "settings": variant,
                   "ate_sim": float(np.median([r["ate_sim"] for r in res])),
                   "ratio": float(np.median([r["ratio"] for r in res])),
                   "init_sim": float(np.median([r["init_sim"] for r in res])),
                   "true_accepted": float(np.nanmean([r["true_accepted"] for r in res])),
                   "joined": float(np.mean([r["joined"] for r in res])), "per_floor": res}
            rows.append(row)
            print(f"  {json.dumps(variant):34s} median ATE sim {row['ate_sim']:.2f} m "
                  f"(ratio {row['ratio']:.3f}; init {row['init_sim']:.2f} m), true accepted "
                  f"{row['true_accepted']:.2f}, joined {row['joined']:.2f}", flush=True)
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--datasets", nargs="+", default=["IPIN", "F4", "F5"],
                    choices=["F4", "F5", "IPIN"])
    ap.add_argument("--simulated", action="store_true",
                    help="the settings check on simulated floors instead of the real data")
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS), choices=list(SCENARIOS),
                    help="with --simulated: the scenarios (default all)")
    ap.add_argument("--variants", help="with --simulated: a JSON list of settings to try "
                    "(default: the built-in list, each varied from the defaults)")
    ap.add_argument("--leave-one-out", action="store_true",
                    help="IPIN: fit on 3 repetitions of a route, localize the 4th (WiFi only "
                         "and PDR-assisted)")
    ap.add_argument("--json", help="write the rows here")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    if args.leave_one_out:
        rows = held_out(args)
    else:
        rows = simulated(args) if args.simulated else real(args)
    print(f"total {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
