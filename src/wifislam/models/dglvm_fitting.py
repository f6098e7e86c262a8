"""The DGLVM's solver glue: one fit from a seed, by L-BFGS or SVI, and its fitted attributes.

Module functions taking the model (:class:`.dglvm.DGLVM`), as :mod:`.dglvm_odometry`:

* :func:`restarts`: the fits from ``n_restarts`` seeds, the highest objective kept;
* :func:`fit_once`: the objective of :meth:`.dglvm.DGLVM.build_objective` fitted from one seed by
  :func:`.fit.lbfgs.fit_in_stages` (the collapsed bound, full batch) or :func:`fit_svi`;
* :func:`fit_svi`: the stochastic variational fit (:func:`.fit.svi.fit_svi`), signals in host
  memory;
* :func:`fitted_aux`, :func:`streamed_aux`: the objective's terms at the fitted parameters;
* :func:`set_fitted`: the fitted attributes of the model from the result;
* :func:`training_posterior`: the optimal q(U) given the fitted q(X).
"""

from __future__ import annotations

import time

import numpy as np

from .._jax import jax, jnp
from . import dglvm_odometry as odo_fit
from . import dglvm_setup as setup
from . import odometry as odo_prior
from .fit import lbfgs
from .fit.records import FitResult
from .gp.bound import SparsePosterior, posterior_from_stats, signal_stats
from .gp.objective import streamed_terms, terms_at
from .gp.parameters import unpack_jit

__all__ = ["restarts", "fit_once", "fit_svi", "fitted_aux", "streamed_aux", "set_fitted",
           "training_posterior"]

_posterior_from_stats_jit = jax.jit(posterior_from_stats)

def restarts(model, prep, K_bc, start, hooks, resume, odo, X_odo):
    """The fit of ``model`` from ``n_restarts`` seeds (``seed``, ``seed + 1``, ...; ``resume``
    continues the first, ``time_budget`` counts from ``start``): ``(result, aux, seed)`` of the
    highest objective."""
    best = None
    for r in range(max(1, int(model.n_restarts))):
        seed = int(model.seed) + r
        budget = (None if model.time_budget is None
                  else model.time_budget - (time.perf_counter() - start))
        res, aux = fit_once(model, prep, seed, K_bc, budget, hooks,
                            resume if r == 0 else None, odo=odo, X_odo=X_odo)
        if best is None or res.objective_history[-1] > best[0].objective_history[-1]:
            best = (res, aux, seed)
    return best


def fit_once(model, prep, seed, K_bc, budget, hooks: dict, resume=None, odo=None, X_odo=None):
    """One fit of ``model`` from ``seed`` by its solver: ``(result, aux)`` (:func:`fitted_aux`);
    ``hooks``: ``callback``, ``checkpoint``, ``should_stop`` (see :meth:`.dglvm.DGLVM.fit`)."""
    n, p = prep.Y.shape
    heard = None if odo is None else odo_prior.heard_mask(model.preprocessing_, prep.Y)
    blocks = setup.diversity_blocks(model, n, seed)
    fixed_tau = (None if model.dynamics_timescale is None or not model._dynamics_on
                 else jnp.full(int(model.latent_dim), float(model.dynamics_timescale)))
    objective = model.build_objective(
        odometry=odo, blocks=blocks, fixed_timescale=fixed_tau,
        censored=model._censored and bool(np.isnan(prep.Y).any()), n_aps=p,
        plan=getattr(model, "floor_plan_", None))
    if model._solver_for(n) == "svi":
        small = setup.latent_data(model, prep, odo)
        res = fit_svi(model, prep, small, odo, heard, seed, budget, hooks, resume, X_odo,
                      objective)
        return res, streamed_aux(res, prep, small, odo, heard, objective, fixed_tau)
    data = setup.full_data(model, prep, odo, heard)
    params0 = None if resume is not None else setup.initial_params(
        model, prep, seed, K_bc, X_odo, 0 if odo is None else odo.n_walks)
    # with odometry the latent points have their shape from the start: no fixed-noise stage
    # (docs/decisions.md, "The odometry model's settings")
    warm = 0 if odo is not None else min(int(model.init_noise_iters), int(model.max_iter))
    res = lbfgs.fit_in_stages(
        objective, data, params0, scale=float(n * p), max_iter=int(model.max_iter),
        warm_iters=warm, K_bc=K_bc, time_budget=budget, tol=model.tol,
        fixed=lambda P0: odo_fit.fixed_offsets(P0, odo, heard, model._censored), resume=resume,
        **hooks)
    return res, fitted_aux(res, data, objective, K_bc, fixed_tau, odo)


def fitted_aux(res, data, objective, K_bc, fixed_tau, odo) -> dict:
    """What :func:`set_fitted` needs besides the result: the terms of the objective at the
    fitted parameters (the collapsed bound, whichever solver fitted them)."""
    params = {k: jnp.asarray(v) for k, v in res.params.items()}
    terms = terms_at(objective.scaled_jitter(res.jitter_multiplier), params, data, K_bc)
    return {"terms": {k: float(v) for k, v in terms.items()}, "K_bc": K_bc,
            "fixed_tau": fixed_tau, "odometry": odo}


def streamed_aux(res, prep, small, odo, heard, objective, fixed_tau) -> dict:
    """:func:`fitted_aux` of a stochastic fit without the (n, p) signals on the device
    (:func:`.gp.objective.streamed_terms`); ``small``: :func:`.dglvm_setup.latent_data`."""
    P = unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, None)
    terms = streamed_terms(objective.scaled_jitter(res.jitter_multiplier), P, prep.Y, small,
                           heard)
    return {"terms": {k: float(v) for k, v in terms.items()}, "K_bc": None,
            "fixed_tau": fixed_tau, "odometry": odo}


def fit_svi(model, prep, small, odo, heard, seed, budget, hooks, resume, X_odo, objective):
    """The stochastic variational fit (:func:`.fit.svi.fit_svi`) from the same starting point as
    the L-BFGS fit; ``max_iter`` and ``init_noise_iters`` count epochs. The (n, p) signals
    (NaN where missing) and ``heard`` stay in host memory: only batches reach the device."""
    from .fit import svi

    params0 = setup.initial_params(model, prep, seed, None, X_odo,
                                   0 if odo is None else odo.n_walks)
    svi_data = {"Y": prep.Y, **small}  # small: latent_data
    if odo is not None:
        svi_data["heard"] = heard
    mu0 = np.asarray(params0["mu"])
    cfg = svi.SviConfig(
        batch_size=int(model.batch_size or svi.DEFAULT_BATCH_SIZE),
        latent_scale=float(np.sqrt(np.mean(mu0.var(0)))) or 1.0,
        warm_epochs=0 if X_odo is not None else min(int(model.init_noise_iters),
                                                     int(model.max_iter)))
    return svi.fit_svi(params0, svi_data, objective, cfg, max_epochs=int(model.max_iter),
                       seed=seed, time_budget=budget, resume=resume, **hooks)


def set_fitted(model, res: FitResult, aux: dict, seed: int) -> None:
    """Sets the fitted attributes of ``model`` from the result ``res`` of the fit from ``seed``
    and its ``aux`` (:func:`fitted_aux`)."""
    P = unpack_jit({k: jnp.asarray(v) for k, v in res.params.items()}, aux["K_bc"])
    model.params_ = {k: np.asarray(v) for k, v in res.params.items()}
    model.latent_mean_ = np.asarray(P["mu"])
    model.latent_var_ = np.asarray(P["S"])
    model.inducing_ = np.asarray(P["Z"])
    model.kernel_variance_ = float(P["variance"])
    model.lengthscales_ = np.asarray(P["lengthscales"])
    model.noise_variance_ = float(P["noise"])
    model.timescale_ = None
    if model._dynamics_on:
        tau = P["timescale"] if aux["fixed_tau"] is None else aux["fixed_tau"]
        model.timescale_ = np.asarray(tau)
    model.odometry_ = aux.get("odometry")
    vars(model).update(odo_fit.fitted_walks(P, model.odometry_))
    model.relevance_ = 1.0 / model.lengthscales_**2
    model.terms_ = aux["terms"]
    model.elbo_ = float(res.objective_history[-1])
    model.fit_result_ = res
    model.seed_used_ = seed
    model.effective_jitter_ = model.jitter * res.jitter_multiplier
    model._posterior = None


def training_posterior(model) -> SparsePosterior:
    """The optimal q(U) given the fitted q(X) of ``model``; with odometry, of the training
    signals less each walk's signal offset (``signal_offset_``). Streamed over chunks of scans:
    no (n, p) array on the device, whatever n is."""
    Y = model.train_signals_
    offset = heard = None
    if getattr(model, "signal_offset_", None) is not None:
        heard = odo_prior.heard_mask(model.preprocessing_, Y)
        offset = model.signal_offset_[model.train_segment_]
    st = signal_stats(Y, model.latent_mean_, model.latent_var_, jnp.asarray(model.inducing_),
                      model.kernel_variance_, jnp.asarray(model.lengthscales_), offset, heard)
    return _posterior_from_stats_jit(
        st, jnp.asarray(model.inducing_), model.kernel_variance_,
        jnp.asarray(model.lengthscales_), model.noise_variance_,
        model.effective_jitter_ * model.kernel_variance_)
