"""Which settings should ``wifislam fit FILE`` use with no flags? Measured on training data only.

The project's rule: defaults are chosen on TRAINING or SIMULATED data, never on a test trace. This
script fits five candidate settings at two L-BFGS budgets and scores the map of the data each was
fitted on:

* A: ``DGLVM(latent_dim=10, num_inducing=50, diversity=0.01, dynamics=True)`` (the paper's model,
  the CLI default before this measurement);
* B: the same with ``latent_dim=2``;
* C: B with the motion prior (``motion_prior=1.0``);
* D: ``BayesianGPLVM(latent_dim=2, num_inducing=50, dynamics=True)``;
* E: D with ``motion_prior=1.0``;

each at ``max_iter`` 400 and 1000, on

1. simulated floors (``wifislam.data.simulator``, default UW-like radio and walk settings; layouts
   ``loop`` and ``two_loops``, simulator seeds 10, 11, 12 for both the floor and the walk: not the
   seeds 0-5 on which the motion prior's gamma = 1 was chosen), fitted on the ``train`` split
   (lap 1);
2. the UW robot trace, lap 1 (``load(uw-floor.txt).train``, the classic training split).

Scores of every fit (ground truth is used only here, never by a fit):

* ``ATE metric`` / ``ATE latent``: RMS absolute trajectory error (m) of the training map after the
  best similarity transform (the package's ``training_ate``, ``metric=True``: the map in
  the kernel's metric, ``metric=False``: the latent coordinates);
* ``corners``: mean absolute corner-angle error (degrees) of the aligned training map
  (``wifislam.evaluation.corners.corner_angles``, as ``wifislam reproduce`` computes it);
* on the simulator only, the NN localization error (m, the paper's protocol) of the simulated test
  split (lap 2; ``wifislam.evaluate``); UW lap 2 is a test trace and is not touched;
* convergence: whether L-BFGS met its tolerance, the iterations used, the relative change of the
  objective over the last 50 iterations ``|f_end - f_(end-50)| / |f_end|``, and the fit's wall time
  (after a 2-iteration warm-up fit of the same shapes, so that the time excludes JAX compilation).

Usage (from the repository root, one process, BLAS pinned to one thread)::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 /work/venv/bin/python benchmarks/choose_defaults.py \\
        [--data ../shared/data/uw_robot_wireless/uw-floor.txt] [--model-seeds 0,1] \\
        [--sim-seeds 10,11,12] [--layouts loop,two_loops] [--iters 400,1000] [--short-baselines] \\
        [--out FILE.md] [--json FILE.json] [--quick]

``--short-baselines`` drops the 1000-iteration runs of A, B and D (the way to fit a tighter time
budget). ``--quick``: a smoke run (one tiny simulated floor, 30 and 60 iterations, one model seed,
no UW fit; ~10 s once JAX's compilations are in the package's on-disk cache, ~20 s on a first run
on a quiet machine, which is mostly compilation). The markdown goes to stdout and to ``--out``;
progress goes to stderr. Compilations are kept in the package's cache (as the CLI does;
``WIFISLAM_JAX_CACHE=0`` turns that off); the timed fits come after a warm-up fit either way.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
import warnings

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # before numpy loads
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import wifislam  # noqa: E402
from wifislam import BayesianGPLVM, DGLVM, evaluate, load  # noqa: E402
from wifislam._jax import enable_compilation_cache  # noqa: E402
from wifislam.data.simulator import make_floor, simulate  # noqa: E402
from wifislam.evaluation.comparison import paired_verdict  # noqa: E402
from wifislam.evaluation.corners import corner_angles  # noqa: E402
from wifislam.evaluation.metrics import align_trajectory  # noqa: E402
from wifislam.evaluation.scoring import training_ate  # noqa: E402

#: key -> (label, model class, settings). The classes are built directly with every setting that
#: matters given explicitly, so that a change of the package's defaults or presets does not change
#: what is measured (the rest are the classes' own defaults).
_COMMON = dict(num_inducing=50, dynamics=True)
CANDIDATES = {
    "A": ("DGLVM q=10 (paper)", DGLVM,
          dict(latent_dim=10, diversity=0.01, motion_prior=0.0, **_COMMON)),
    "B": ("DGLVM q=2", DGLVM, dict(latent_dim=2, diversity=0.01, motion_prior=0.0, **_COMMON)),
    "C": ("DGLVM q=2 + motion prior", DGLVM,
          dict(latent_dim=2, diversity=0.01, motion_prior=1.0, **_COMMON)),
    "D": ("Bayesian GPLVM q=2 + dynamics", BayesianGPLVM,
          dict(latent_dim=2, diversity=0.0, motion_prior=0.0, **_COMMON)),
    "E": ("Bayesian GPLVM q=2 + dynamics + motion prior", BayesianGPLVM,
          dict(latent_dim=2, diversity=0.0, motion_prior=1.0, **_COMMON)),
}
#: the candidates whose long run ``--short-baselines`` drops
BASELINES = ("A", "B", "D")
#: the candidate the paired comparisons are made against (at the smallest max_iter)
REFERENCE = "C"

DEFAULT_DATA = "../shared/data/uw_robot_wireless/uw-floor.txt"


# ---------------------------------------------------------------------------- data
def simulated_cases(layouts, seeds, quick=False):
    """(name, train, test) of each simulated floor (floor and walk from the same seed)."""
    if quick:
        floor = make_floor("loop", width=10.0, height=16.0, n_aps=12, seed=0, name="tiny")
        trace = simulate(floor, seed=0, speed=1.0)
        return [("sim-tiny-s0", trace.train, trace.test)]
    out = []
    for layout in layouts:
        for s in seeds:
            trace = simulate(make_floor(layout, seed=s), seed=s)
            out.append((f"sim-{layout}-s{s}", trace.train, trace.test))
    return out


# ---------------------------------------------------------------------------- scoring
def corner_error(latent, truth):
    """Mean absolute corner-angle error (degrees) of the aligned map; NaN when no corner."""
    ok = np.isfinite(latent).all(1) & np.isfinite(truth).all(1)
    aligned = align_trajectory(latent[ok], truth[ok])[0]
    c = corner_angles(aligned, truth[ok])
    return float(c["mean_abs_error_deg"]) if c["n_corners"] else float("nan")


def relative_change_50(history):
    """|f_end - f_(end-50)| / |f_end| of the objective history (NaN with < 2 values)."""
    h = [float(v) for v in history if np.isfinite(v)]
    if len(h) < 2 or h[-1] == 0:
        return float("nan")
    k = min(50, len(h) - 1)
    return abs(h[-1] - h[-1 - k]) / abs(h[-1])


def fit_and_score(key, train, test, seed, max_iter):
    """Fit candidate ``key`` on ``train``; score its training map (and ``test``, if given)."""
    _, cls, settings = CANDIDATES[key]
    model = cls(seed=seed, max_iter=max_iter, **settings)
    t0 = time.perf_counter()
    model.fit(train)
    fit_s = time.perf_counter() - t0
    res = model.fit_result_
    truth = np.asarray(train.positions, float)
    rec = {
        "max_iter": max_iter,
        "converged": bool(res.converged),
        "n_iter": int(res.n_iter),
        "message": str(res.message),
        "rel_change_50": relative_change_50(res.objective_history),
        "objective": float(res.objective_history[-1]),
        "fit_s": fit_s,
        "ate_metric_m": training_ate(model, metric=True)["rmse"],
        "ate_latent_m": training_ate(model, metric=False)["rmse"],
        "corners_metric_deg": corner_error(model.latent_map(metric=True), truth),
        "corners_latent_deg": corner_error(model.latent_map(), truth),
        "map_dims": [int(d) for d in model.map_dims_],
    }
    if test is not None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ev = evaluate(model, test)
        rec["nn_test_m"] = ev["nn_error_m"]["mean"] if ev["nn_error_m"] else float("nan")
    return rec


def warm_up(key, train, test):
    """A 2-iteration fit (and localization) of the same shapes: compiles what the timed fits use."""
    _, cls, settings = CANDIDATES[key]
    model = cls(seed=0, max_iter=2, **settings).fit(train)
    if test is not None:
        model.localize(test)


# ---------------------------------------------------------------------------- table
def _fmt(v, digits=2):
    return "—" if v is None or not np.isfinite(v) else f"{v:.{digits}f}"


def _med(values):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    return float(np.median(v)) if v.size else float("nan")


def _med_range(values, digits=2):
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if not v.size:
        return "—"
    if v.size == 1:
        return _fmt(v[0], digits)
    return f"{_fmt(np.median(v), digits)} [{_fmt(v.min(), digits)}–{_fmt(v.max(), digits)}]"


def _rows(records, group):
    """{(key, max_iter): [records]} of one group, each list in (case, seed) order."""
    out = {}
    for r in records:
        if r["group"] == group:
            out.setdefault((r["key"], r["max_iter"]), []).append(r)
    for v in out.values():
        v.sort(key=lambda r: (r["case"], r["model_seed"]))
    return out


def _paired(a, b, field):
    """paired_verdict on the runs (case, seed) that a and b share."""
    ib = {(r["case"], r["model_seed"]): r[field] for r in b}
    pairs = [(r[field], ib[(r["case"], r["model_seed"])]) for r in a
             if (r["case"], r["model_seed"]) in ib]
    if not pairs:
        return "**not compared**"
    x, y = zip(*pairs)
    return paired_verdict(x, y)


def group_table(records, group, title):
    rows = _rows(records, group)
    if not rows:
        return []
    sim = group == "sim"
    n_cases = len({r["case"] for r in records if r["group"] == group})
    n_seeds = len({r["model_seed"] for r in records if r["group"] == group})
    head = ("| setting | iters | map ATE metric, m | map ATE latent, m | corners ° metric | "
            "corners ° latent | " + ("NN test, m | " if sim else "")
            + "converged | iterations used | rel. Δf last 50 | fit s |")
    lines = [f"### {title}", "",
             f"{n_cases} case(s) x {n_seeds} model seed(s); median [min–max] over them.", "",
             head, "|" + "---|" * (head.count("|") - 1)]
    for (key, it) in sorted(rows, key=lambda k: (k[0], k[1])):
        rs = rows[(key, it)]
        cells = [f"{key}: {CANDIDATES[key][0]}", str(it),
                 _med_range([r["ate_metric_m"] for r in rs]),
                 _med_range([r["ate_latent_m"] for r in rs]),
                 _med_range([r["corners_metric_deg"] for r in rs], 0),
                 _med_range([r["corners_latent_deg"] for r in rs], 0)]
        if sim:
            cells.append(_med_range([r["nn_test_m"] for r in rs]))
        cells += [f"{sum(r['converged'] for r in rs)}/{len(rs)}",
                  f"{_med([r['n_iter'] for r in rs]):.0f}",
                  f"{_med([r['rel_change_50'] for r in rs]):.1e}",
                  _fmt(_med([r["fit_s"] for r in rs]), 1)]
        lines.append("| " + " | ".join(cells) + " |")
    rk, ri = REFERENCE, min(it for _, it in rows)
    ref = rows.get((rk, ri))
    if ref:
        lines += ["", f"Paired over (case, seed), map ATE metric; {rk} at {ri} iterations against "
                      f"each other setting (negative = {rk} lower):", ""]
        for (key, it) in sorted(rows):
            if (key, it) == (rk, ri):
                continue
            lines.append(f"- vs {key} at {it}: {_paired(ref, rows[(key, it)], 'ate_metric_m')}; "
                         f"latent: {_paired(ref, rows[(key, it)], 'ate_latent_m')}")
    iters = sorted({it for _, it in rows})
    if len(iters) == 2:
        lo, hi = iters
        lines += ["", f"{hi} against {lo} iterations, same setting, paired "
                      f"(negative = {hi} lower):", ""]
        for key in CANDIDATES:
            if (key, lo) in rows and (key, hi) in rows:
                lines.append(f"- {key}: ATE metric "
                             f"{_paired(rows[(key, hi)], rows[(key, lo)], 'ate_metric_m')}; "
                             f"latent {_paired(rows[(key, hi)], rows[(key, lo)], 'ate_latent_m')}")
    return lines + [""]


def _loadavg():
    try:
        return "/".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "n/a"


def _commit():
    """``git describe`` of the checkout that the imported wifislam comes from."""
    try:
        root = os.path.dirname(os.path.abspath(wifislam.__file__))
        out = subprocess.run(["git", "-C", root, "describe", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "n/a"
    except Exception:  # noqa: BLE001  (no git: nothing to record)
        return "n/a"


def markdown(records, meta):
    cmd = meta["command"]
    lines = [
        "# Choosing `wifislam fit` defaults (training and simulated data only)", "",
        f"Rerun: `{cmd}`", "",
        f"wifislam {meta['version']} ({meta['source']}, repository {meta['commit']}); "
        f"{meta['total_s']:.0f} s wall on {meta['cpus']} CPUs, {meta['n_fits']} timed fits, "
        f"load average {meta['load_start']} at start, {meta['load_end']} at end; "
        f"numbers are medians [min–max] over cases and model seeds {meta['model_seeds']}."
        + (" QUICK MODE: a tiny floor and few iterations, not the real numbers." if meta["quick"]
           else "")
        + (f" The {max(meta['iters'])}-iteration runs of {', '.join(BASELINES)} were dropped "
           "(--short-baselines)." if meta["short_baselines"] else ""),
        "",
        "Scores of the TRAINING map (ground truth used only to score): **ATE** = RMS absolute "
        "trajectory error after the best similarity transform (`training_ate`; metric = the map "
        "in the kernel's metric, latent = the latent coordinates); **corners** = mean absolute "
        "corner-angle error of the aligned map (`corner_angles`); **NN test** (simulator only) = "
        "mean NN localization error of the simulated lap 2. **converged** = L-BFGS met its "
        "tolerance; **rel. Δf last 50** = |f_end - f_(end-50)| / |f_end| of the objective; "
        "**fit s** = wall time of `fit` after a warm-up fit (no compilation).", "",
    ]
    lines += group_table(records, "sim", "Simulated floors: " + ", ".join(meta["sim_cases"]))
    lines += group_table(records, "uw",
                         f"UW robot lap 1 (training split, {meta['uw_scans']} scans)")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", default=DEFAULT_DATA, help="the UW trace (its train split is fitted)")
    ap.add_argument("--model-seeds", default="0,1")
    ap.add_argument("--sim-seeds", default="10,11,12")
    ap.add_argument("--layouts", default="loop,two_loops")
    ap.add_argument("--iters", default="400,1000", help="max_iter values")
    ap.add_argument("--candidates", default=",".join(CANDIDATES))
    ap.add_argument("--short-baselines", action="store_true",
                    help=f"drop the longest max_iter for {', '.join(BASELINES)}")
    ap.add_argument("--no-uw", action="store_true", help="simulated floors only")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: tiny floor, 30/60 iterations, one seed, no UW (~20 s)")
    ap.add_argument("--out", help="also write the markdown here")
    ap.add_argument("--json", help="write every run's record here")
    args = ap.parse_args(argv)

    enable_compilation_cache()
    t_start = time.perf_counter()
    load_start = _loadavg()
    seeds = [int(s) for s in args.model_seeds.split(",")]
    iters = [int(i) for i in args.iters.split(",")]
    keys = [k.strip() for k in args.candidates.split(",")]
    bad = [k for k in keys if k not in CANDIDATES]
    if bad:
        sys.exit(f"unknown candidates {bad}; choose from {', '.join(CANDIDATES)}")
    if args.quick:
        seeds, iters = seeds[:1], [30, 60]
    cases = [("sim", name, tr, te) for name, tr, te in simulated_cases(
        args.layouts.split(","), [int(s) for s in args.sim_seeds.split(",")], args.quick)]
    uw_scans = None
    if not (args.quick or args.no_uw):
        uw = load(args.data).train
        uw_scans = uw.n_scans
        cases.append(("uw", "uw-lap1", uw, None))

    plan = [(k, it) for k in keys for it in iters
            if not (args.short_baselines and k in BASELINES and it == max(iters))]
    n_fits = len(cases) * len(seeds) * len(plan)
    print(f"{len(cases)} cases x {len(seeds)} seeds x {len(plan)} settings = {n_fits} fits",
          file=sys.stderr, flush=True)
    records, done = [], 0
    for group, name, train, test in cases:
        for key in keys:
            if not any(k == key for k, _ in plan):
                continue
            warm_up(key, train, test)
            for seed in seeds:
                for k, it in plan:
                    if k != key:
                        continue
                    rec = fit_and_score(key, train, test, seed, it)
                    rec |= {"group": group, "case": name, "n_scans": int(train.n_scans),
                            "key": key, "model_seed": seed}
                    records.append(rec)
                    done += 1
                    print(f"[{done}/{n_fits} {time.perf_counter() - t_start:5.0f} s] {name} {key} "
                          f"seed {seed} iters {it}: ATE metric {rec['ate_metric_m']:.2f} latent "
                          f"{rec['ate_latent_m']:.2f} m, "
                          f"corners {rec['corners_metric_deg']:.0f}°, "
                          f"{rec['n_iter']} it, conv {rec['converged']}, "
                          f"dF {rec['rel_change_50']:.1e}, {rec['fit_s']:.1f} s",
                          file=sys.stderr, flush=True)

    rerun = "OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/choose_defaults.py" + (
        " " + " ".join(argv if argv is not None else sys.argv[1:])).rstrip()
    meta = {
        "command": rerun, "version": wifislam.__version__,
        "source": os.path.dirname(os.path.abspath(wifislam.__file__)), "commit": _commit(),
        "total_s": time.perf_counter() - t_start, "cpus": os.cpu_count(), "n_fits": n_fits,
        "load_start": load_start, "load_end": _loadavg(), "model_seeds": seeds, "iters": iters,
        "quick": args.quick, "short_baselines": args.short_baselines,
        "sim_cases": sorted({r["case"] for r in records if r["group"] == "sim"}),
        "uw_scans": uw_scans, "platform": platform.platform(),
    }
    text = markdown(records, meta) + "\n"
    sys.stdout.write(text)
    for path, content in ((args.out, text),
                          (args.json, json.dumps({"meta": meta, "runs": records}, indent=1))):
        if path:
            os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
            tmp = path + ".tmp"
            with open(tmp, "w") as f:
                f.write(content)
            os.replace(tmp, path)
    print(f"done in {meta['total_s']:.0f} s", file=sys.stderr)


if __name__ == "__main__":
    main()
