"""Time wifislam's Bayesian GPLVM / DGLVM objective against GPy's BayesianGPLVM, side by side.

Usage::

    python benchmarks/bench_models.py [--sizes 215,1000,4000] [--q 2,10] [--m 30,50,100]
                                      [--repeats 7] [--fit-iters 50] [--fit-iters-large 20]
                                      [--fit-repeats 3] [--gpy-max-n N] [--no-gpy] [--no-fit]
                                      [--quick] [--out FILE.md] [--json FILE.json]

For every (n, q, m) it measures, on the same synthetic data (the package's simulator, p = 30 APs,
``uw-classic`` preprocessing) and from the same initial parameters (the estimator's own PCA
initialisation: means, variances 0.5, k-means inducing inputs, kernel and noise variances):

* **value + gradient** of one evaluation (what L-BFGS calls), median over ``--repeats`` runs:
  ours is the jitted flat function the estimator builds (``lbfgs._flat_value_and_grad`` on
  ``wifislam.models.gp.negative_objective`` of the model's ``build_objective()``), called with a
  numpy vector and converted back to numpy as ``lbfgs.minimize`` does; "bound" is the objective
  without diversity (lambda = 0, the Bayesian GPLVM), "DGLVM" adds ``lambda log det R``
  (lambda = 0.01; exact log det while n <= 600, else the estimator's minibatch estimate with
  blocks of 256 scans). GPy's is
  ``model._objective_grads(x)`` (sets the parameters, recomputes the bound and its gradient).
  The timers run round-robin (ours bound, ours DGLVM, GPy, ours bound, ...), so that a load change
  on the machine hits all of them alike; each repeat loops a call enough times to last >= 50 ms.
* **a fit** of ``--fit-iters`` L-BFGS iterations (``--fit-iters-large`` for n > 2000): ours through
  ``lbfgs.minimize`` with the estimator's objects (what ``dglvm_fitting.fit_once`` runs with
  ``init_noise_iters = 0``) and ``tol = gtol = 0`` so that it runs all iterations; GPy's through
  scipy's L-BFGS-B on ``model._objective_grads`` with the same options (``maxcor = 20``, ``ftol =
  gtol = 0``). (``model.optimize('lbfgsb', max_iters=K)`` passes ``maxfun = K`` as well, so it stops
  after K *evaluations*, fewer iterations.) Reported as ms per iteration (median of
  ``--fit-repeats``), with the iterations and evaluations done. Compilation is excluded: the
  value-and-gradient timing compiles the very function the fit uses.

It also checks that both compute the same objective: our bound (data term - KL) at GPy's
parameters with GPy's jitter (1e-8, absolute, on Kuu) against ``model.log_likelihood()``, and the
gradients with respect to the latent means and inducing inputs. The values must agree to 1e-6
relative, or to ``10 cond(Kuu) eps`` where Kuu is so ill-conditioned (many inducing points in a
small 2-D space) that two float64 computations through ``Kuu^-1`` cannot agree better.

Targets (the issue): GPy / ours (bound) >= 3 at every size; GPy's bound / our full DGLVM >= 1 at
n <= 215 and >= 0.5 (within 2x) above (the issue states 215 and 4000; 1000 is held to the 2x one).

Threads are pinned before numpy and JAX are imported (BLAS 1 thread, XLA one intra-op thread;
``setdefault``, so the environment can override them) and GPy runs under
``threadpoolctl.threadpool_limits(1)``: on a loaded 2-core machine two BLAS threads can be 13x
slower than one.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
import scipy.optimize  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from wifislam._jax import jax, jnp  # noqa: E402
from wifislam.data.simulator import simulate  # noqa: E402
from wifislam.models.fit import lbfgs  # noqa: E402
from wifislam.models import dglvm_setup  # noqa: E402
from wifislam.models.dglvm import DGLVM  # noqa: E402
from wifislam.models import gp  # noqa: E402

GPY_JITTER = 1e-8  # GPy's VarDTC.const_jitter, added to Kuu's diagonal
SCANS_PER_LAP = 190  # a little under the default floor's ~197, so that enough laps are simulated
DIVERSITY = 0.01
MIN_REPEAT_S = 0.05


def _ints(text):
    return [int(t) for t in str(text).split(",") if t.strip()]


def _load():
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:  # pragma: no cover
        return "n/a"


# ---------------------------------------------------------------------------- data and models
def make_trace(n_max, seed=0):
    laps = math.ceil(n_max / SCANS_PER_LAP) + 1
    trace = simulate(laps=laps, seed=seed, name="bench")
    if trace.n_scans < n_max:
        raise SystemExit(f"the simulation gave {trace.n_scans} scans, fewer than {n_max}")
    return trace


class Ours:
    """The objects ``dglvm_fitting.fit_once`` builds, for one (n, q, m) and diversity."""

    def __init__(self, trace, q, m, diversity, seed=0):
        self.model = DGLVM(latent_dim=q, num_inducing=m, diversity=diversity, dynamics=False,
                           init_noise_iters=0, seed=seed)
        self.prep = self.model._fit_preprocessing(trace)
        n, p = self.prep.Y.shape
        self.n, self.p = n, p
        self.params0 = dglvm_setup.initial_params(self.model, self.prep, seed, None)
        self.data = dglvm_setup.data_dict(self.model, self.prep)
        self.blocks = dglvm_setup.diversity_blocks(self.model, n, seed)
        self.static = None
        self.logdet = "none" if diversity <= 0 else (
            "exact" if self.blocks is None
            else f"minibatch, {self.blocks.shape[0]} blocks of {self.blocks.shape[1]}")
        self.scale = float(n * p)
        self.objective = self.model.build_objective(blocks=self.blocks)
        self.args = (self.objective, self.data, jnp.asarray(self.scale), jnp.asarray(False), None)
        flat0, self.unravel, self.vg = lbfgs._flat_value_and_grad(
            gp.negative_objective, self.params0, self.static)
        self.x0 = np.asarray(flat0, dtype=np.float64)

    def evaluate(self, x, objective=None):
        """One value-and-gradient as ``lbfgs.minimize`` does it (numpy in, numpy out), of the
        model's objective or of ``objective`` (a :class:`wifislam.models.gp.Objective`)."""
        args = self.args if objective is None else (objective,) + self.args[1:]
        v, g = self.vg(x, 1.0, *args)
        return float(v), np.asarray(g, dtype=np.float64)

    def constrained(self):
        return {k: (None if v is None else np.asarray(v))
                for k, v in jax.jit(gp.unpack)(self.params0).items()}

    def fit(self, iters):
        """``lbfgs.minimize`` for ``iters`` iterations; (FitResult, evaluations)."""
        key = next(k for k, f in lbfgs._COMPILED.items() if f is self.vg)
        count = [0]

        def counting(*a):
            count[0] += 1
            return self.vg(*a)

        lbfgs._COMPILED[key] = counting
        try:
            res = lbfgs.minimize(gp.negative_objective, self.params0, args=self.args,
                                   static=self.static, max_iter=iters, tol=0.0, gtol=0.0,
                                   scale=self.scale)
        finally:
            lbfgs._COMPILED[key] = self.vg
        return res, count[0]


def gpy_model(GPy, ours: Ours):
    """GPy's BayesianGPLVM at our initial parameters (same Y, X, S, Z, kernel and noise)."""
    P = ours.constrained()
    Y = np.asarray(ours.prep.Y, dtype=np.float64)
    q = P["mu"].shape[1]
    kern = GPy.kern.RBF(q, variance=float(P["variance"]), lengthscale=P["lengthscales"].copy(),
                        ARD=True)
    model = GPy.models.BayesianGPLVM(Y, q, X=P["mu"].copy(), X_variance=P["S"].copy(),
                                     num_inducing=P["Z"].shape[0], Z=P["Z"].copy(), kernel=kern)
    model.likelihood.variance = float(P["noise"])
    return model


def same_objective_check(ours_bound: Ours, model):
    """Our bound with GPy's jitter against GPy's log likelihood, and two gradient blocks."""
    P = ours_bound.constrained()
    bound = gp.Objective(gp.Gaussian(jnp.asarray(GPY_JITTER / float(P["variance"]))),
                         gp.StandardNormal())
    v, g = ours_bound.evaluate(ours_bound.x0, bound)
    ours_value = -v * ours_bound.scale
    gpy_value = float(np.asarray(model.log_likelihood()).reshape(-1)[0])
    grads = ours_bound.unravel(jnp.asarray(-g * ours_bound.scale))
    model._objective_grads(model.optimizer_array.copy())  # make sure gradients are current

    def rel(a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))

    Z, ls = np.asarray(P["Z"], float), np.asarray(P["lengthscales"], float)
    d2 = np.sum(((Z[:, None, :] - Z[None, :, :]) / ls) ** 2, axis=-1)
    Kuu = float(P["variance"]) * np.exp(-0.5 * d2) + GPY_JITTER * np.eye(Z.shape[0])
    cond = float(np.linalg.cond(Kuu))
    return {
        "ours": ours_value,
        "gpy": gpy_value,
        "cond_kuu": cond,
        # two float64 computations of a bound through Kuu^-1 can differ by ~cond(Kuu) * eps
        "tolerance": max(1e-6, 10.0 * cond * np.finfo(float).eps),
        "rel_value": abs(ours_value - gpy_value) / abs(gpy_value),
        "rel_grad_mu": rel(grads["mu"], model.X.mean.gradient),
        "rel_grad_Z": rel(grads["Z"], model.Z.gradient),
    }


# ---------------------------------------------------------------------------- timing
def time_round_robin(calls: dict, repeats: int, max_seconds: float):
    """Median seconds per call of each callable, timed in turn.

    ``repeats`` rounds, fewer (at least 3) when the slowest call would take the rounds over
    ``max_seconds``. Returns (medians, all times, rounds done)."""
    loops, slowest = {}, 0.0
    for name, f in calls.items():
        t0 = time.perf_counter()
        f()  # warm-up (ours is compiled already), and the length of one call
        one = max(time.perf_counter() - t0, 1e-6)
        slowest = max(slowest, one)
        loops[name] = max(1, min(1000, int(MIN_REPEAT_S / one)))
    repeats = max(min(repeats, 3), min(repeats, int(max_seconds / slowest)))
    times = {name: [] for name in calls}
    for _ in range(repeats):
        for name, f in calls.items():
            k = loops[name]
            t0 = time.perf_counter()
            for _ in range(k):
                f()
            times[name].append((time.perf_counter() - t0) / k)
    return {name: statistics.median(t) for name, t in times.items()}, times, repeats


def alternating(f, x0):
    """A call of ``f`` on ``x0`` and, every other time, a copy nudged by 1e-12 (no cache hits)."""
    xs = [x0.copy(), x0 * (1.0 + 1e-12)]
    state = [0]

    def call():
        state[0] ^= 1
        return f(xs[state[0]])

    return call


def gpy_fit(model, x0, iters):
    t0 = time.perf_counter()
    res = scipy.optimize.minimize(
        model._objective_grads, x0.copy(), jac=True, method="L-BFGS-B",
        options={"maxiter": iters, "maxfun": 50 * iters, "ftol": 0.0, "gtol": 0.0, "maxcor": 20})
    return time.perf_counter() - t0, int(res.nit), int(res.nfev), -float(res.fun)


# ---------------------------------------------------------------------------- one configuration
def run_config(trace, n, q, m, args, GPy):
    sub = trace.subset(np.arange(n))
    bound = Ours(sub, q, m, 0.0)
    dglvm = Ours(sub, q, m, DIVERSITY)
    row = {"n": n, "q": q, "m": min(m, n), "p": bound.p, "logdet": dglvm.logdet}

    first = {}
    for name, est in (("bound", bound), ("dglvm", dglvm)):
        t0 = time.perf_counter()
        est.evaluate(est.x0)  # compiles
        first[name] = time.perf_counter() - t0
    row["compile_s"] = first  # first call: compilation + one evaluation

    model = None
    use_gpy = GPy is not None and (args.gpy_max_n is None or n <= args.gpy_max_n)
    if use_gpy:
        model = gpy_model(GPy, bound)
        xg = model.optimizer_array.copy()
        row["check"] = same_objective_check(bound, model)
        model._objective_grads(xg)
    calls = {"bound": alternating(bound.evaluate, bound.x0),
             "dglvm": alternating(dglvm.evaluate, dglvm.x0)}
    if model is not None:
        calls["gpy"] = alternating(model._objective_grads, xg)
    med, all_times, row["vg_repeats"] = time_round_robin(calls, args.repeats, args.vg_seconds)
    row["vg_ms"] = {k: 1e3 * v for k, v in med.items()}
    row["vg_runs_ms"] = {k: [1e3 * t for t in v] for k, v in all_times.items()}
    row["vg_min_ms"] = {k: 1e3 * min(v) for k, v in all_times.items()}
    if model is not None:
        row["ratio_bound"] = med["gpy"] / med["bound"]
        row["ratio_dglvm"] = med["gpy"] / med["dglvm"]
        row["target_bound"] = 3.0
        row["target_dglvm"] = 1.0 if n <= 215 else 0.5
        row["pass_bound"] = row["ratio_bound"] >= row["target_bound"]
        row["pass_dglvm"] = row["ratio_dglvm"] >= row["target_dglvm"]

    if not args.no_fit:
        iters = args.fit_iters if n <= 2000 else min(args.fit_iters, args.fit_iters_large)
        row["fit_iters"] = iters
        fits = {"bound": [], "dglvm": [], "gpy": []}
        bound.fit(1)  # warm-up of the fit path (compilation is already done)
        dglvm.fit(1)
        t_fits = time.perf_counter()
        for k in range(args.fit_repeats):
            if k > 0 and time.perf_counter() - t_fits > args.fit_seconds:
                break
            row["fit_repeats"] = k + 1
            for name, est in (("bound", bound), ("dglvm", dglvm)):
                res, nfev = est.fit(iters)
                fits[name].append((res.wall_time, res.n_iter, nfev, float(res.objective_history[-1])))
            if model is not None:
                fits["gpy"].append(gpy_fit(model, xg, iters))
        row["fit"] = {}
        for name, runs in fits.items():
            if not runs:
                continue
            per_iter = [1e3 * w / max(it, 1) for w, it, _, _ in runs]
            row["fit"][name] = {
                "ms_per_iter": statistics.median(per_iter),
                "ms_per_iter_runs": per_iter,
                "iters": runs[-1][1],
                "evals": runs[-1][2],
                "objective": runs[-1][3],
            }
        if "gpy" in row["fit"]:
            row["fit_ratio_bound"] = row["fit"]["gpy"]["ms_per_iter"] / row["fit"]["bound"]["ms_per_iter"]
            row["fit_ratio_dglvm"] = row["fit"]["gpy"]["ms_per_iter"] / row["fit"]["dglvm"]["ms_per_iter"]
    return row


# ---------------------------------------------------------------------------- output
def _f(x, nd=2):
    return "-" if x is None else f"{x:.{nd}f}"


def _ratio(row, key, pass_key, target_key):
    if key not in row:
        return "-"
    return f"{row[key]:.2f} (>= {row[target_key]:g}) {'PASS' if row[pass_key] else 'FAIL'}"


def _fitcell(row, name):
    f = row.get("fit", {}).get(name)
    if f is None:
        return "-"
    return f"{f['ms_per_iter']:.2f} ({f['iters']}/{f['evals']})"


def render(rows, meta):
    out = ["# wifislam vs GPy: Bayesian GPLVM / DGLVM objective timings", ""]
    out.append(", ".join(f"{k}: {v}" for k, v in meta.items() if k != "checks"))
    out.append("")
    if meta.get("checks"):
        out.extend(f"- {line}" for line in meta["checks"])
        out.append("")
    out.append("| n | q | m | p | ours bound v+g ms | ours DGLVM v+g ms (log det) | GPy v+g ms "
               "| GPy / ours bound | GPy bound / ours DGLVM "
               "| fit ms/iter ours bound | fit ms/iter ours DGLVM | fit ms/iter GPy "
               "| fit GPy / ours bound | fit GPy / ours DGLVM | repeats v+g/fit |")
    out.append("|" + "---|" * 15)
    for r in rows:
        vg = r["vg_ms"]
        out.append(
            f"| {r['n']} | {r['q']} | {r['m']} | {r['p']} | {_f(vg['bound'])} "
            f"| {_f(vg['dglvm'])} ({r['logdet']}) | {_f(vg.get('gpy'))} "
            f"| {_ratio(r, 'ratio_bound', 'pass_bound', 'target_bound')} "
            f"| {_ratio(r, 'ratio_dglvm', 'pass_dglvm', 'target_dglvm')} "
            f"| {_fitcell(r, 'bound')} | {_fitcell(r, 'dglvm')} | {_fitcell(r, 'gpy')} "
            f"| {_f(r.get('fit_ratio_bound'))} | {_f(r.get('fit_ratio_dglvm'))} "
            f"| {r['vg_repeats']}/{r.get('fit_repeats', '-')} |")
    out.append("")
    out.append("v+g: one value-and-gradient evaluation, median of the repeats, timed round-robin. "
               "Fit: ms per L-BFGS iteration, median of the fit repeats, (iterations/evaluations) "
               "of the last run; compilation excluded. Ratios > 1: ours is faster.")
    judged = [r for r in rows if "pass_bound" in r]
    if judged:
        nb = sum(r["pass_bound"] for r in judged)
        nd = sum(r["pass_dglvm"] for r in judged)
        out.append("")
        out.append(f"Targets met: bound {nb}/{len(judged)}, DGLVM {nd}/{len(judged)}.")
    return "\n".join(out) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=_ints, default=[215, 1000, 4000])
    ap.add_argument("--q", type=_ints, default=[2, 10])
    ap.add_argument("--m", type=_ints, default=[30, 50, 100])
    ap.add_argument("--repeats", type=int, default=7, help="value-and-gradient repeats")
    ap.add_argument("--fit-iters", type=int, default=50)
    ap.add_argument("--fit-iters-large", type=int, default=10,
                    help="fit iterations for n > 2000 (at most --fit-iters)")
    ap.add_argument("--vg-seconds", type=float, default=20.0,
                    help="fewer value-and-gradient repeats (at least 3) for a configuration whose "
                         "repeats would take longer than this")
    ap.add_argument("--fit-repeats", type=int, default=3)
    ap.add_argument("--fit-seconds", type=float, default=20.0,
                    help="no further fit repeat of a configuration once its fits took this long")
    ap.add_argument("--gpy-max-n", type=int, default=None, help="skip GPy above this n")
    ap.add_argument("--no-gpy", action="store_true", help="time ours only")
    ap.add_argument("--no-fit", action="store_true", help="value-and-gradient only")
    ap.add_argument("--quick", action="store_true",
                    help="smoke run: n = 215, m = 30, 3 repeats, 20 fit iterations, 1 fit repeat")
    ap.add_argument("--out", default=None, help="write the markdown table here too")
    ap.add_argument("--json", default=None, help="write all measurements as JSON")
    args = ap.parse_args(argv)
    if args.quick:
        args.sizes, args.m = [215], [30]
        args.repeats, args.fit_iters, args.fit_repeats = 3, 20, 1

    GPy, gpy_version = None, "not used (--no-gpy)"
    if not args.no_gpy:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                import GPy  # noqa: F401
            gpy_version = GPy.__version__
        except ImportError:
            gpy_version = "not installed"
            print("GPy not installed: skipped (pip install GPy to compare)", file=sys.stderr)

    meta = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                   f"load {_load()} at start",
        "python": platform.python_version(),
        "numpy": np.__version__,
        "jax": jax.__version__,
        "GPy": gpy_version,
        "threads": f"OMP/OPENBLAS/MKL={os.environ.get('OPENBLAS_NUM_THREADS')}, "
                   f"XLA_FLAGS='{os.environ.get('XLA_FLAGS')}'",
        "repeats": f"{args.repeats} (fewer, at least 3, where they would take over "
                   f"{args.vg_seconds:g} s)",
        "fit": "off" if args.no_fit else (
            f"{args.fit_iters} iters ({min(args.fit_iters, args.fit_iters_large)} for n > 2000) "
            f"x {args.fit_repeats} (no further repeat after {args.fit_seconds:g} s)"),
    }
    t_start = time.perf_counter()
    trace = make_trace(max(args.sizes))
    rows, checks = [], []
    with threadpool_limits(1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for n in args.sizes:
            for q in args.q:
                for m in args.m:
                    t0 = time.perf_counter()
                    row = run_config(trace, n, q, m, args, GPy)
                    rows.append(row)
                    vg = row["vg_ms"]
                    msg = (f"n={n} q={q} m={row['m']}: bound {vg['bound']:.2f} ms, DGLVM "
                           f"{vg['dglvm']:.2f} ms ({row['logdet']}); compile "
                           f"{row['compile_s']['bound']:.1f} / {row['compile_s']['dglvm']:.1f} s")
                    if "gpy" in vg:
                        msg += f", GPy {vg['gpy']:.2f} ms, ratio {row['ratio_bound']:.2f}"
                    if "check" in row:
                        c = row["check"]
                        line = (f"same objective (n={n}, q={q}, m={row['m']}, GPy jitter "
                                f"{GPY_JITTER:g}): ours {c['ours']:.9f}, GPy {c['gpy']:.9f}, "
                                f"relative difference {c['rel_value']:.1e} "
                                f"({'OK' if c['rel_value'] < c['tolerance'] else 'MISMATCH'} at "
                                f"{c['tolerance']:.0e}, cond(Kuu) {c['cond_kuu']:.1e}); "
                                f"gradients: means {c['rel_grad_mu']:.1e}, Z {c['rel_grad_Z']:.1e}")
                        checks.append(line)
                    print(f"  {msg}  [{time.perf_counter() - t0:.1f} s]", file=sys.stderr,
                          flush=True)
    meta["total"] = f"{time.perf_counter() - t_start:.0f} s, load {_load()} at end"
    meta["checks"] = checks
    text = render(rows, meta)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"meta": meta, "rows": rows}, fh, indent=1, default=float)
    return 0


if __name__ == "__main__":
    with contextlib.suppress(BrokenPipeError):
        raise SystemExit(main())
