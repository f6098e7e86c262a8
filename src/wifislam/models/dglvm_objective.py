"""The DGLVM objective (DGLVM paper eq. 6) as pure JAX functions of the unconstrained parameters.

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  +  lambda * log det R(q(X))  [- gamma * M(mu)]
        [- P(theta, s, omega, b, c)]  [- C(mu)]

:func:`dglvm_terms` evaluates the four terms (five with odometry: p(X) is then the odometry
prior of :mod:`.odometry`, P the prior of its per-walk parameters and C the WiFi closures'
robust likelihood, :func:`.closures.closure_penalty`), :func:`_negative_objective`
is the loss L-BFGS minimises (its scalar settings in one :class:`ObjectiveSettings`); the estimator is
:class:`.bgplvm.DGLVM`.
"""

from __future__ import annotations

from typing import NamedTuple

from .._jax import jax, jnp
from . import closures, diversity, not_heard, odometry, priors
from .bound import MaskBlocks, bound_from_stats, bound_stats
from .gp_base import constrain, latent_means

__all__ = ["ObjectiveSettings", "dglvm_terms", "latent_terms"]


def _unpack(params, K_bc, fix_noise=False):
    """Constrained parameters (:func:`.gp_base.constrain`), the means through the back
    constraint. ``fix_noise`` (a traced bool, so one compilation serves both stages of a fit)
    holds the noise variance: its gradient is zero."""
    raw = dict(params)
    walk_raw = {k: raw.pop(k) for k in odometry.PARAM_NAMES if k in raw}  # free, per walk
    raw["noise"] = jnp.where(fix_noise, jax.lax.stop_gradient(raw["noise"]), raw["noise"])
    P = constrain(raw)
    P["mu"] = latent_means(P, K_bc, "mu")
    q = P["mu"].shape[1]
    if P["lengthscales"].shape != (q,):  # one length scale for every dimension (odometry)
        P["lengthscales"] = jnp.broadcast_to(P["lengthscales"], (q,))
    P.setdefault("timescale", None)
    P.update(walk_raw)
    return P


def dglvm_terms(params, data, *, jitter, diversity_jitter, dynamics, use_diversity, blocks=None,
                K_bc=None, fixed_timescale=None, fix_noise=False):
    """The terms of the DGLVM objective at ``params``.

    Returns ``{"data": sum_j F_j, "kl": KL(q||p), "logdet_R": log det R, "motion": M(mu)}``; the
    objective is ``data - kl + lambda * logdet_R - gamma * motion``. ``data`` holds Y, mask
    (optional), times, segment, and with odometry the arrays of :func:`.odometry.odometry_arrays`
    under ``"odometry"``: then ``kl`` is KL(q(X) || p_odometry(X | theta, s, omega)) (the
    ``dynamics`` flag is ignored) and the terms have ``"odometry_prior"`` = -log p(theta, s,
    omega) too, subtracted from the objective, and with WiFi closures (``closure_i`` in the
    odometry arrays) ``"closures"``, their negative log-likelihood
    (:func:`.closures.closure_penalty`), subtracted too.
    """
    P = _unpack(params, K_bc, fix_noise)
    Y = data["Y"]
    if "odometry" in data:  # per-walk offsets of the heard readings (phones differ)
        Y = odometry.offset_signals(Y, data["odometry"], P)
    kern = (P["Z"], P["variance"], P["lengthscales"])
    st = bound_stats(Y, P["mu"], P["S"], *kern, data.get("mask"))
    F = bound_from_stats(st, *kern, P["noise"], jitter * P["variance"])  # collapsed_bound
    if "censor_s" in data:  # "not heard" as a censored reading (preprocessing "censored")
        F = F + _censored_term(P, data, st, jitter)
    return {"data": F, **latent_terms(P, data, diversity_jitter=diversity_jitter,
                                      dynamics=dynamics, use_diversity=use_diversity,
                                      blocks=blocks, fixed_timescale=fixed_timescale)}


def _censored_term(P, data, st, jitter):
    """The not-heard readings' expected log-likelihood and the heard ones' ``log(1 - eps)``
    (:func:`.not_heard.censored_loglik`), at each walk's sensitivity less its signal offsets."""
    mask = data["mask"]
    heard = mask.mask if isinstance(mask, MaskBlocks) else mask
    threshold = jnp.broadcast_to(data["censor_s"][:, None], heard.shape)
    if "odometry" in data and "odo_offset" in P:
        threshold = threshold - odometry.signal_offsets(P)[data["odometry"]["walk"]]
    mean, var = not_heard.f_moments(st, P["mu"], P["S"], P["Z"], P["variance"],
                                    P["lengthscales"], P["noise"], jitter * P["variance"])
    return not_heard.censored_loglik(mean, var, threshold, heard, P["noise"],
                                     not_heard.miss_rate(P[not_heard.PARAM]))


def latent_terms(P, data, *, diversity_jitter, dynamics, use_diversity, blocks=None,
                 fixed_timescale=None):
    """The terms of :func:`dglvm_terms` other than the data term, from the constrained parameters
    ``P`` (:func:`_unpack`): functions of q(X) (and the odometry's walk parameters) alone, O(n q)
    in memory. ``data`` needs only times, segment and, with odometry, ``"odometry"``."""
    extra = {}
    if "odometry" in data:
        walk = odometry.walk_parameters(
            P, centre_scale=not odometry.frame_fixed(data["odometry"]))
        kl = odometry.kl_odometry(P["mu"], P["S"], data["odometry"], walk)
        extra["odometry_prior"] = odometry.neg_log_walk_prior(P, data["odometry"])
        if "closure_i" in data["odometry"]:  # WiFi loop closures, a robust likelihood term
            extra["closures"] = closures.closure_penalty(P["mu"], data["odometry"])
    elif dynamics:
        tau = P["timescale"] if fixed_timescale is None else fixed_timescale
        kl = priors.kl_dynamics(P["mu"], P["S"], data["times"], data["segment"], tau)
    else:
        kl = priors.kl_standard_normal(P["mu"], P["S"])
    if not use_diversity:
        ld = jnp.zeros(())
    elif blocks is None:
        ld = diversity.log_det_R(P["mu"], P["S"], diversity_jitter)
    else:
        ld = diversity.log_det_R_blocks(P["mu"], P["S"], blocks, diversity_jitter)
    motion = priors.motion_penalty(P["mu"], data["times"], data["segment"])
    return {"kl": kl, "logdet_R": ld, "motion": motion, **extra}


class ObjectiveSettings(NamedTuple):
    """The scalar settings of the DGLVM loss, passed traced (a JAX pytree), so that one
    compilation serves every value and both stages of a fit."""

    jitter: jnp.ndarray  # Kuu jitter relative to the kernel variance
    diversity_jitter: jnp.ndarray  # added to the unit diagonal of R
    diversity: jnp.ndarray  # lambda, the weight of log det R
    scale: jnp.ndarray  # n p: the loss is -objective / scale
    fix_noise: jnp.ndarray  # bool: hold the noise variance (the first stage of a fit)
    motion_prior: jnp.ndarray  # gamma, the weight of the motion prior

    @classmethod
    def of(cls, *, jitter, diversity_jitter, diversity, scale, fix_noise, motion_prior):
        return cls(jnp.asarray(float(jitter)), jnp.asarray(float(diversity_jitter)),
                   jnp.asarray(float(diversity)), jnp.asarray(float(scale)),
                   jnp.asarray(bool(fix_noise)), jnp.asarray(float(motion_prior)))


def _negative_objective(params, jm, static, data, settings: ObjectiveSettings, blocks, K_bc,
                        fixed_tau):
    """-(objective) / (n p), the loss L-BFGS minimises; ``jm`` multiplies both jitters.

    static = (dynamics, use_diversity).
    """
    dynamics, use_diversity = static
    t = dglvm_terms(params, data, jitter=settings.jitter * jm,
                    diversity_jitter=settings.diversity_jitter * jm, dynamics=dynamics,
                    use_diversity=use_diversity, blocks=blocks, K_bc=K_bc,
                    fixed_timescale=fixed_tau, fix_noise=settings.fix_noise)
    objective = (t["data"] - t["kl"] + settings.diversity * t["logdet_R"]
                 - settings.motion_prior * t["motion"])
    for name in ("odometry_prior", "closures"):
        if name in t:
            objective = objective - t[name]
    return -objective / settings.scale


#: compiled (each evaluated once after a fit; eager evaluation would compile every primitive
#: separately)
_terms_jit = jax.jit(dglvm_terms, static_argnames=("dynamics", "use_diversity"))
_latent_terms_jit = jax.jit(latent_terms, static_argnames=("dynamics", "use_diversity"))
_unpack_jit = jax.jit(_unpack, static_argnums=(2,))
