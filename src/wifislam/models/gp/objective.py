"""The DGLVM objective (DGLVM paper eq. 6) as a composition of typed terms.

    F = sum_j F_j(q(X))  -  KL(q(X) || p(X))  [- P(theta, s, omega)]  +  penalties(q(X))
        likelihood           latent prior                               e.g. + lambda log det R
                                                                             - gamma M(mu) - C(mu)

An :class:`Objective` holds one likelihood (:mod:`.likelihoods`), one latent prior
(:mod:`.latent_priors`) and any number of penalties (:mod:`.penalties`); each is a frozen
dataclass registered as a JAX pytree (:mod:`.terms`), so an Objective is itself a pytree: it
goes into jitted functions as an argument, its weights and arrays traced, its configuration
static. :meth:`Objective.terms` gives every term's value, :meth:`Objective.value` their sum,
:func:`negative_objective` the loss L-BFGS minimises (:class:`..dglvm.DGLVM`, new-scan
inference), and the stochastic solver (:mod:`..fit.svi`) evaluates the same composition on its
minibatches (:meth:`Objective.for_minibatch`, :meth:`Objective.prior_value`) with its own
estimate of the data term.

To add a term: a new module with a :func:`.terms.term` class (``terms``, ``add_to``; see
:class:`.terms.Term`) and its line in ``wifislam.models.gp``'s exports; an estimator adds it to
the Objective it builds (:meth:`..dglvm.DGLVM.build_objective`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._jax import jax, jnp
from ...errors import WifiSlamError
from .. import odometry
from .bound import bound_from_stats, signal_stats
from .parameters import unpack
from .terms import Term

__all__ = ["Objective", "negative_objective", "streamed_terms"]


@dataclasses.dataclass(frozen=True)
class Objective:
    """``likelihood + latent_prior + penalties``: a pytree whose children are the terms.

    likelihood : the data term (:class:`.likelihoods.Gaussian`, :class:`.likelihoods.Censored`,
        :class:`.likelihoods.Predictive`)
    latent_prior : p(X) (:class:`.latent_priors.StandardNormal`, ...)
    penalties : tuple of further terms (:class:`.penalties.Diversity`, ...), added in order
    """

    likelihood: Term
    latent_prior: Term
    penalties: tuple = ()

    @property
    def components(self) -> tuple:
        """Every term: the likelihood, the latent prior, then the penalties."""
        return (self.likelihood, self.latent_prior, *self.penalties)

    def with_penalty(self, penalty: Term) -> "Objective":
        """This objective with ``penalty`` added last."""
        return dataclasses.replace(self, penalties=(*self.penalties, penalty))

    def scaled_jitter(self, factor) -> "Objective":
        """Every term's jitter multiplied by ``factor`` (:func:`..fit.lbfgs.minimize`'s raises)."""
        return Objective(*(c.scaled_jitter(factor) for c in (self.likelihood, self.latent_prior)),
                         tuple(c.scaled_jitter(factor) for c in self.penalties))

    def terms(self, P: dict, data: dict) -> dict:
        """Every term's values at the constrained parameters ``P`` (:func:`.parameters.unpack`):
        ``{"data": sum_j F_j, "kl": KL(q(X) || p(X)), ...}`` (nats; each term documents its names
        and the arrays of ``data`` it reads)."""
        return {k: v for c in self.components for k, v in c.terms(P, data).items()}

    def prior_terms(self, P: dict, data: dict) -> dict:
        """:meth:`terms` without the likelihood's: functions of q(X) (and the walk parameters)
        alone, O(n q) in memory; ``data`` needs no signals."""
        return {k: v for c in self.components[1:] for k, v in c.terms(P, data).items()}

    def combine(self, t: dict):
        """The objective from the terms' values ``t``: each term adds its part, in order."""
        F = jnp.zeros(())
        for c in self.components:
            F = c.add_to(F, t)
        return F

    def value(self, P: dict, data: dict):
        """F at the constrained parameters ``P`` (a scalar, nats): the terms added in order."""
        return self.combine(self.terms(P, data))

    def grouped_value(self, P: dict, data: dict):
        """F as ``data term + (the rest)`` (:meth:`prior_value`): the same value as
        :meth:`value` up to rounding, summed as new-scan inference has always summed it."""
        t = self.terms(P, data)
        return t["data"] + self.prior_value(t)

    def check_minibatch(self) -> None:
        """Raise a :class:`~wifislam.errors.WifiSlamError` naming every term without a minibatch
        form (:attr:`.terms.Term.minibatch_unsupported`) and why."""
        reasons = [f"{type(c).__name__}: {c.minibatch_unsupported}" for c in self.components
                   if c.minibatch_unsupported]
        if reasons:
            raise WifiSlamError("the stochastic solver cannot fit this objective; "
                                + "; ".join(reasons))

    def for_minibatch(self, batch_size: int) -> "Objective":
        """The objective as a minibatch of ``batch_size`` scans evaluates it (each term's
        :meth:`.terms.Term.for_minibatch`); :meth:`check_minibatch` first."""
        self.check_minibatch()
        return Objective(*(c.for_minibatch(batch_size) for c in self.components[:2]),
                         tuple(c.for_minibatch(batch_size) for c in self.penalties))

    def prior_value(self, t: dict, ratio=1.0):
        """F less the data term, from the :meth:`prior_terms` ``t``; on a minibatch (ratio = n /
        b) the estimate of it: each value scaled by ``ratio`` but those a term counts once per
        batch (:attr:`.terms.Term.global_names`)."""
        once = {k for c in self.components for k in c.global_names}
        scaled = {k: (v if k in once else ratio * v) for k, v in t.items()}
        F = jnp.zeros(())
        for c in self.components[1:]:
            F = c.add_to(F, scaled)
        return F


jax.tree_util.register_dataclass(Objective, data_fields=["likelihood", "latent_prior",
                                                         "penalties"], meta_fields=[])


def negative_objective(params, jm, static, objective: Objective, data: dict, scale, fix_noise,
                       K_bc=None):
    """``-F / scale`` at the raw parameters ``params``, the loss :func:`..fit.lbfgs.minimize`
    minimises: ``jm`` multiplies every jitter, ``scale`` is n p, ``fix_noise`` (traced bool)
    holds the noise variance, ``K_bc`` (n, n) is the back constraint's kernel matrix or None;
    ``static`` is unused (the objective's configuration is its pytree structure)."""
    del static
    P = unpack(params, K_bc, fix_noise)
    return -objective.scaled_jitter(jm).value(P, data) / scale


#: compiled (each evaluated once after a fit; eager evaluation would compile every primitive)
prior_terms_jit = jax.jit(lambda objective, P, data: objective.prior_terms(P, data))
#: every term at the raw parameters (``unpack`` with the noise free)
terms_at = jax.jit(lambda objective, params, data, K_bc=None:
                   objective.terms(unpack(params, K_bc), data))

_bound_from_stats_jit = jax.jit(bound_from_stats)


def streamed_terms(objective: Objective, P: dict, Y, data: dict, heard=None) -> dict:
    """:meth:`Objective.terms` of a Gaussian likelihood without the (n, p) signals on the
    device: the data term (:func:`.bound.bound_from_stats`) from the statistics of ``Y`` (n, p),
    NaN where not heard, streamed over chunks of scans (:func:`.bound.signal_stats`; with the
    odometry's signal offsets where the likelihood takes them out (``walk_offsets``), on the readings ``heard`` (n, p)), the other
    terms from ``data``, the O(n) arrays (times, segment, odometry). ``P``: constrained."""
    terms = prior_terms_jit(objective, P, data)
    offset = None
    if objective.likelihood.walk_offsets and "odo_offset" in P:
        offset = np.asarray(odometry.signal_offsets(P))[np.asarray(data["odometry"]["walk"])]
    st = signal_stats(Y, P["mu"], P["S"], P["Z"], P["variance"], P["lengthscales"], offset, heard)
    terms["data"] = _bound_from_stats_jit(st, P["Z"], P["variance"], P["lengthscales"],
                                          P["noise"], objective.likelihood.jitter * P["variance"])
    return terms
