"""The GP mathematics, and the DGLVM objective as a composition of typed terms (DGLVM paper eq. 6).

    F = likelihood  -  KL(q(X) || p(X))  +  penalties

* :mod:`.objective`: :class:`Objective` (``likelihood``, ``latent_prior``, ``penalties``), its
  ``terms``, ``value``, and :func:`negative_objective` (the L-BFGS loss);
* :mod:`.likelihoods`: :class:`Gaussian`, :class:`Censored`, :class:`CensoredAugmented`,
  :class:`Predictive`;
* :mod:`.latent_priors`: :class:`StandardNormal`, :class:`Dynamics`, :class:`Odometry`,
  :class:`DiagonalNormal`;
* :mod:`.penalties`: :class:`Diversity`, :class:`Motion`, :class:`Closures` (on a minibatch
  :class:`MinibatchClosures`); :mod:`.walkable`: :class:`Walkable` (a floor plan's walkable
  space);
* :mod:`.terms`: the base :class:`Term` and the :func:`term` decorator (frozen dataclass + JAX
  pytree: arrays and weights as leaves, configuration as static aux data);
* :mod:`.parameters`: :data:`.parameters.PARAMS` (how each parameter is optimised) and
  :func:`unpack`, the constrained parameters every term reads.

The GP mathematics the terms are made of (functions of arrays, no estimator):

* :mod:`.kernels`: the ARD RBF kernel and its psi statistics under q(X);
* :mod:`.bound`: the collapsed sparse-GP bound (Titsias & Lawrence 2010) and the optimal q(U);
* :mod:`.uncollapsed`: the bound with q(U) explicit (Hensman, Fusi & Lawrence 2013), a sum over
  scans that minibatches estimate;
* :mod:`.not_heard`: an AP not heard as a censored reading (the censored likelihood and bounds);
* :mod:`.priors`: the KL terms of the latent priors and the motion penalty;
* :mod:`.diversity`: the diversity prior ``log det R`` (DGLVM paper eq. 13);
* :mod:`.predictive`: the expected log-likelihood of new scans under a fitted q(U);
* :mod:`.map_objective`: the MAP GPLVM's objective (exact GP marginal likelihood) and predictive.

Nothing here imports an estimator (:mod:`wifislam.models.dglvm` and the others) or a solver
(:mod:`wifislam.models.fit`): the estimators compose these terms, the solvers optimise them.

A new term is one new module defining a :func:`term` class and one line below exporting it;
:meth:`~wifislam.models.dglvm.DGLVM.build_objective` is where an estimator's settings become
terms (a subclass may add its own).
"""

from .latent_priors import DiagonalNormal, Dynamics, Odometry, StandardNormal
from .likelihoods import Censored, CensoredAugmented, Gaussian, Predictive
from .objective import Objective, negative_objective
from .parameters import unpack
from .penalties import Closures, Diversity, MinibatchClosures, Motion
from .terms import Term, static, term
from .walkable import Walkable

__all__ = ["Objective", "negative_objective", "unpack", "Term", "term", "static",
           "Gaussian", "Censored", "CensoredAugmented", "Predictive",
           "StandardNormal", "Dynamics", "Odometry", "DiagonalNormal",
           "Diversity", "Motion", "Closures", "MinibatchClosures", "Walkable"]
