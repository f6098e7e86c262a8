"""Fingerprint of the DGLVM objective: the numbers a refactor of the objective must not change.

For several configurations (UW robot floor, q = 2 recommended and q = 10 paper presets, dynamics
and motion prior on/off, diversity blocks, back constraints, a fixed time scale; an IPIN 2023
route of two phone walks with odometry, WiFi closures and censored readings; stochastic fits on
simulated data; ``transform`` of new scans) it records

* the loss and its gradient that every L-BFGS run of the fit (and of new-scan inference) is
  started with, at its starting parameters and after 5 L-BFGS iterations from there;
* the final objective, terms and latent means of a short fit, and what ``transform`` returns.

The losses are caught where the estimators hand them to :func:`wifislam.models.fit.lbfgs.minimize`,
so the script does not depend on how the objective is written. Usage::

    python benchmarks/objective_fingerprint.py record OUT.npz
    python benchmarks/objective_fingerprint.py compare BEFORE.npz AFTER.npz

``compare`` prints the largest relative difference per configuration (values and gradients:
relative to the largest magnitude of the array).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pathlib  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

import wifislam  # noqa: E402
from wifislam._jax import jnp  # noqa: E402
from wifislam.models.fit import lbfgs  # noqa: E402
from wifislam.models.dglvm import DGLVM

DATA = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data"
if not DATA.is_dir():
    DATA = pathlib.Path("/work/shared/data")
_ORIGINAL = lbfgs.minimize
_CALLS: list = []


def _recording(loss, params0, **kw):
    _CALLS.append((loss, params0, kw))
    return _ORIGINAL(loss, params0, **kw)


def _patch():
    for name, mod in list(sys.modules.items()):
        if name.startswith("wifislam.models") and getattr(mod, "minimize", None) is _ORIGINAL:
            mod.minimize = _recording


def _loss_points(out: dict, prefix: str, max_calls: int = 3):
    """The value and gradient of each recorded L-BFGS loss at its start and 5 iterations on."""
    for c, (loss, params0, kw) in enumerate(_CALLS[:max_calls]):
        args, static = kw.get("args", ()), kw.get("static")
        flat0, unravel, vg = lbfgs._flat_value_and_grad(loss, params0, static)
        v, g = vg(flat0, 1.0, *args)
        out[f"{prefix}/call{c}/value0"] = np.asarray(float(v))
        out[f"{prefix}/call{c}/grad0"] = np.asarray(g)
        res = _ORIGINAL(loss, params0, args=args, static=static, max_iter=5, tol=0.0,
                        fixed=kw.get("fixed"))
        x5 = lbfgs._flat_value_and_grad(loss, res.params, static)[0]
        v, g = vg(x5, 1.0, *args)
        out[f"{prefix}/call{c}/value5"] = np.asarray(float(v))
        out[f"{prefix}/call{c}/grad5"] = np.asarray(g)
    _CALLS.clear()


def _fit(out, name, trace, **settings):
    _CALLS.clear()
    model = DGLVM(**settings).fit(trace)
    _loss_points(out, name)
    out[f"{name}/elbo"] = np.asarray(model.elbo_)
    out[f"{name}/history"] = np.asarray(model.fit_result_.objective_history)
    out[f"{name}/mu"] = np.asarray(model.latent_mean_)
    out[f"{name}/S"] = np.asarray(model.latent_var_)
    for k, v in sorted(model.terms_.items()):
        out[f"{name}/terms/{k}"] = np.asarray(v)
    return model


def _transform(out, name, model, trace, joint=None):
    _CALLS.clear()
    mean, var = model.transform(trace, joint=joint)
    _loss_points(out, f"{name}/transform{'' if joint is None else joint}", max_calls=1)
    out[f"{name}/transform{'' if joint is None else joint}/mean"] = np.asarray(mean)
    out[f"{name}/transform{'' if joint is None else joint}/var"] = np.asarray(var)


def record(path):
    _patch()
    out: dict = {}
    uw = wifislam.load(DATA / "uw_robot_wireless" / "uw-floor.txt")
    train, test = uw.subset(np.arange(215)), uw.subset(np.arange(215, uw.n_scans))
    short = dict(max_iter=30, init_noise_iters=10, seed=0)
    rec = dict(latent_dim=2, motion_prior=1.0, **short)
    m = _fit(out, "uw_q2_recommended", train, **rec)
    _transform(out, "uw_q2_recommended", m, test)
    _transform(out, "uw_q2_recommended", m, test, joint=False)
    _fit(out, "uw_q2_no_dynamics", train, **dict(rec, dynamics=False))
    _fit(out, "uw_q2_no_motion", train, **dict(rec, motion_prior=0.0))
    _fit(out, "uw_q2_bgplvm", train, **dict(rec, diversity=0.0, dynamics=False,
                                                motion_prior=0.0))
    _fit(out, "uw_q2_blocks", uw, **dict(rec, diversity_block_size=128))
    _fit(out, "uw_q2_fixed_tau", train, **dict(rec, dynamics_timescale=30.0))
    m = _fit(out, "uw_q2_back_constraints", train, **dict(rec, back_constraints=True))
    _transform(out, "uw_q2_back_constraints", m, test, joint=False)
    m = _fit(out, "uw_q10_paper", train, latent_dim=10, num_inducing=50, diversity=0.01,
             dynamics=True, **short)
    _transform(out, "uw_q10_paper", m, test)

    from wifislam.data.formats import ipin

    files = [DATA / "ipin2023_track3" / "logfiles" /
             f"IPIN2023_T3_TrainingTrial05_repetition0{r}.txt.gz" for r in (1, 2, 3)]
    lm = ipin.read_landmarks(files[0])
    origin = ipin.default_origin(lm.lat[0], lm.lon[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        walks = [wifislam.load(p, origin=origin) for p in files]
        route = wifislam.concatenate(walks[:2])
        m = _fit(out, "ipin_odometry", route, latent_dim=2, motion_prior=1.0, odometry=True,
                 max_iter=30, seed=0)
        _transform(out, "ipin_odometry", m, walks[2])
        _transform(out, "ipin_odometry", m, walks[2], joint=False)
        _fit(out, "ipin_odometry_missing", route, latent_dim=2, motion_prior=1.0, odometry=True,
             preprocessing="missing", closure_weight=0.0, max_iter=30, seed=0)

    from wifislam.data.simulator import demo_trace, simulate

    demo = demo_trace(0)
    svi = dict(latent_dim=2, num_inducing=20, solver="svi", batch_size=64, max_iter=4, seed=0,
               init_noise_iters=2)
    _fit(out, "svi_dglvm", demo, **dict(svi, motion_prior=1.0))
    _fit(out, "svi_bgplvm_nan_floor", demo, **dict(svi, diversity=0.0, preprocessing="nan-floor"))
    _fit(out, "svi_no_dynamics", demo, **dict(svi, dynamics=False))
    two = simulate(seed=1, laps=1, n_traces=2, concatenate=True, imu=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _fit(out, "svi_odometry_no_closures", two, **dict(svi, odometry=True, closure_weight=0.0,
                                                          preprocessing="missing"))
        _fit(out, "svi_odometry_closures", two, **dict(svi, odometry=True,
                                                       preprocessing="missing"))
    np.savez(path, **out)
    print(f"{len(out)} arrays -> {path}")


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape:
        return float("inf")
    if a.size == 0:
        return 0.0
    scale = max(float(np.max(np.abs(b))), 1e-300)
    return float(np.max(np.abs(a - b)) / scale)


def compare(before, after):
    A, B = np.load(before), np.load(after)
    groups: dict = {}
    for k in sorted(set(A.files) | set(B.files)):
        cfg = k.split("/")[0]
        kind = "fit" if "/call" not in k else "loss"
        d = _rel(B[k], A[k]) if k in A.files and k in B.files else float("inf")
        if d == float("inf"):
            print(f"  missing or reshaped: {k}")
        worst = groups.setdefault((cfg, kind), (0.0, ""))
        if d >= worst[0]:
            groups[(cfg, kind)] = (d, k)
    for (cfg, kind), (d, k) in sorted(groups.items()):
        print(f"{cfg:32s} {kind:4s} max rel diff {d:.3e}  ({k})")


if __name__ == "__main__":
    if sys.argv[1] == "record":
        record(sys.argv[2])
    else:
        compare(sys.argv[2], sys.argv[3])
