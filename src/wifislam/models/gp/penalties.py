"""The penalties of the DGLVM objective: the terms of DGLVM paper eq. 6 besides the data term and
the KL, each a function of q(X) alone.

* :class:`Diversity`: ``+ lambda * log det R(q(X))``, the diversity prior (DGLVM paper eq. 13;
  :func:`.diversity.log_det_R`, or its block estimate :func:`.diversity.log_det_R_blocks`);
* :class:`Motion`: ``- gamma * M(mu)``, the motion prior on the mean walk (not in the paper:
  few sharp turns, steady pace; :func:`.priors.motion_penalty`);
* :class:`Closures`: ``- C(mu)``, the WiFi loop closures' robust negative log-likelihood at the
  latent means (metres; the pose graph's closure factor, :mod:`wifislam.walks.graph`); on a minibatch
  :class:`MinibatchClosures`.
"""

from __future__ import annotations

import numpy as np

from ..._jax import jax, jnp
from ...walks import closures
from . import diversity, priors
from .terms import Term, term

__all__ = ["Diversity", "Motion", "Closures", "MinibatchClosures"]

#: the largest block of the diversity estimate within a minibatch
MINIBATCH_BLOCK = 256


@term
class Diversity(Term):
    """``lambda * log det R``, R the (n, n) correlation matrix of the scans' q(x_i).

    weight : lambda (the paper: 0.01)
    jitter : added to the unit diagonal of R before its Cholesky
    blocks : None (exact, O(n^3)) or (k, b) scan indices of random blocks, -1 padding
        (:func:`.diversity.block_partition`): the block estimate

    ``terms`` -> ``{"logdet_R": log det R}``. On a minibatch of b scans: blocks of at most
    :data:`MINIBATCH_BLOCK` of its scans (contiguous stretches), scaled by n / b.
    """

    weight: object
    jitter: object = diversity.DIVERSITY_JITTER
    blocks: object = None

    def terms(self, P, data):
        if self.blocks is None:
            return {"logdet_R": diversity.log_det_R(P["mu"], P["S"], self.jitter)}
        return {"logdet_R": diversity.log_det_R_blocks(P["mu"], P["S"], self.blocks,
                                                       self.jitter)}

    def add_to(self, F, t):
        return F + self.weight * t["logdet_R"]

    def for_minibatch(self, batch_size):
        b = int(batch_size)
        nb = -(-b // MINIBATCH_BLOCK)
        size = -(-b // nb)
        blocks = -np.ones(nb * size, dtype=np.int64)
        blocks[:b] = np.arange(b)
        return Diversity(self.weight, self.jitter, jnp.asarray(blocks.reshape(nb, size)))


@term
class Motion(Term):
    """``gamma * M(mu)``: ``M = total turning / mean step + sum (step / mean step - 1)^2`` of
    each walk's mean path (:func:`.priors.motion_penalty`).

    weight : gamma (0 keeps the term reported but out of the objective)

    Reads ``data``: ``times``, ``segment`` (n,). ``terms`` -> ``{"motion": M}``.
    """

    weight: object

    def terms(self, P, data):
        return {"motion": priors.motion_penalty(P["mu"], data["times"], data["segment"])}

    def add_to(self, F, t):
        return F - self.weight * t["motion"]


@term
class Closures(Term):
    """``C = w * 0.5 * sum_k log(1 + |mu_i - mu_j|^2 / sd^2)`` over the closures (i, j): the
    pose graph's Cauchy edge (:class:`wifislam.walks.factors.Between`, the same sd
    :data:`wifislam.walks.closures.CLOSURE_SD`): a true closure's scans are at most a few metres
    apart, a false one costs only logarithmically. O(k).

    i, j : (k,) scan indices of the closures' ends; weight : w

    ``terms`` -> ``{"closures": C}`` (the weight included), subtracted from the objective.
    On a minibatch: :class:`MinibatchClosures`.
    """

    i: object
    j: object
    weight: object = 1.0

    @classmethod
    def of(cls, odo, weight: float) -> "Closures | None":
        """The closures of an :class:`wifislam.walks.odometry.Odometry` (None without any, or weight 0)."""
        pairs = odo.closures
        if pairs is None or not pairs.shape[0] or not float(weight) > 0:
            return None
        return cls(jnp.asarray(pairs[:, 0]), jnp.asarray(pairs[:, 1]), jnp.asarray(float(weight)))

    def terms(self, P, data):
        delta = P["mu"][self.i] - P["mu"][self.j]
        q = jnp.sum(delta**2, axis=1) / closures.CLOSURE_SD**2
        return {"closures": self.weight * 0.5 * jnp.sum(jnp.log1p(q))}

    def add_to(self, F, t):
        return F - t["closures"]

    def for_minibatch(self, batch_size):
        return MinibatchClosures(self.i, self.j, self.weight)


def _cauchy(a, b):
    """(k,) ``0.5 log(1 + |a - b|^2 / sd^2)`` of rows a, b (k, q)."""
    return 0.5 * jnp.log1p(jnp.sum((a - b) ** 2, axis=1) / closures.CLOSURE_SD**2)


@term
class MinibatchClosures(Term):
    """:class:`Closures` on a minibatch: a closure ties two scans that are rarely in the same
    batch, so every closure with an end in the batch counts, its other end held where the fit
    has it (no gradient). Per batch end: ``w * 0.5 log(1 + |mu_i - mu_j|^2 / sd^2)``, with the
    gradient of the full term with respect to that end's mean; the value is half of that sum
    (each closure has two ends, each in a batch of b of n scans with probability b / n: scaled
    by n / b, as the other local terms, the value estimates C without bias).

    Reads ``data``: ``index`` (b,) the batch's scans, ``mu_all`` (n, q) every scan's mean (no
    gradient). ``terms`` -> ``{"closures": estimate}``.
    """

    i: object
    j: object
    weight: object = 1.0

    def terms(self, P, data):
        idx, fixed = data["index"], jax.lax.stop_gradient(data["mu_all"])
        pos = jnp.full(fixed.shape[0], -1).at[idx].set(jnp.arange(idx.shape[0]))
        pi, pj = pos[self.i], pos[self.j]
        hi, hj = pi >= 0, pj >= 0
        mi = jnp.where(hi[:, None], P["mu"][jnp.maximum(pi, 0)], fixed[self.i])
        mj = jnp.where(hj[:, None], P["mu"][jnp.maximum(pj, 0)], fixed[self.j])
        sg = jax.lax.stop_gradient
        ends = self.weight * jnp.sum(hi * _cauchy(mi, sg(mj)) + hj * _cauchy(sg(mi), mj))
        return {"closures": ends - 0.5 * sg(ends)}

    def add_to(self, F, t):
        return F - t["closures"]
