"""The latent priors p(X) of the DGLVM objective: the ``- KL(q(X) || p(X))`` of DGLVM paper eq. 6.

q(X) = prod_i N(mu_i, diag S_i) (``P["mu"]``, ``P["S"]``, each (n, q)). Each prior's
``terms`` gives ``{"kl": KL(q(X) || p(X))}`` (nats), subtracted from the objective:

* :class:`StandardNormal`: p(X) = N(0, I) (DGLVM paper eq. 22; :func:`.priors.kl_standard_normal`);
* :class:`Dynamics`: the Ornstein-Uhlenbeck prior over the scan times of each walk, time scales
  learned (``P["timescale"]``) or fixed (:func:`.priors.kl_dynamics`);
* :class:`Odometry`: each walk's positions (metres) follow its dead reckoning, rotated, scaled
  and drifting by the walk's parameters (:func:`..odometry.kl_odometry`); also
  ``"odometry_prior"`` = ``-log p(theta, s, omega)`` of those parameters
  (:func:`..odometry.neg_log_walk_prior`), subtracted too, once per minibatch;
* :class:`DiagonalNormal`: N(centre, diag var) scan by scan (new scans of an odometry model
  without their own odometry: the training map's mean and spread).
"""

from __future__ import annotations

from ..._jax import jnp
from .. import odometry
from . import priors
from .terms import Term, static, term

__all__ = ["StandardNormal", "Dynamics", "Odometry", "DiagonalNormal"]


class _KL(Term):
    """A prior whose only term is ``"kl"``."""

    def add_to(self, F, t):
        return F - t["kl"]


@term
class StandardNormal(_KL):
    """p(X) = N(0, I). Reads nothing from ``data``."""

    def terms(self, P, data):
        return {"kl": priors.kl_standard_normal(P["mu"], P["S"])}


@term
class Dynamics(_KL):
    """The OU dynamics prior over scan times (:func:`.priors.kl_dynamics`).

    timescale : (q,) fixed time scales in seconds, or None for the learned ``P["timescale"]``

    Reads ``data``: ``times`` (n,) seconds, ``segment`` (n,) walk ids (a chain per walk; in a
    minibatch, per run of linked scans, :func:`..fit.svi.batch_links`).
    """

    timescale: object = None

    def terms(self, P, data):
        tau = P["timescale"] if self.timescale is None else self.timescale
        return {"kl": priors.kl_dynamics(P["mu"], P["S"], data["times"], data["segment"], tau)}


@term
class Odometry(Term):
    """The odometry prior (:mod:`..odometry`): KL against each walk's dead-reckoning random walk
    and the prior of the walks' heading offsets, step factors and drifts.

    centre_scale : centre the log step factors on 0 (the map's scale is the PDR's, anchors or
        not; False for new walks placed on a fitted map, whose scale the map fixes)
    free_rotation : centre the heading offsets' prior on their mean (two or more anchors, or a
        floor plan: the map is in the building's frame, turned any way from magnetic north)

    Reads ``data["odometry"]`` (:func:`..odometry.odometry_arrays`: ``d``, ``v``, ``prev``,
    ``step``, ``walk``, ``tau``, optional anchors). ``terms`` -> ``{"kl", "odometry_prior"}``.
    """

    centre_scale: bool = static(True)
    free_rotation: bool = static(False)
    global_names = ("odometry_prior",)

    def terms(self, P, data):
        walk = odometry.walk_parameters(P, centre_scale=self.centre_scale)
        return {"kl": odometry.kl_odometry(P["mu"], P["S"], data["odometry"], walk),
                "odometry_prior": odometry.neg_log_walk_prior(
                    P, free_rotation=self.free_rotation)}

    def add_to(self, F, t):
        return F - t["kl"] - t["odometry_prior"]


@term
class DiagonalNormal(_KL):
    """p(x_i) = N(centre, diag var) for every scan.

    centre, var : (q,) the mean and variances. Reads nothing from ``data``.
    """

    centre: object
    var: object

    def terms(self, P, data):
        mu, S, c, v = P["mu"], P["S"], self.centre, self.var
        return {"kl": 0.5 * jnp.sum((S + (mu - c) ** 2) / v - 1.0 - jnp.log(S / v))}
