"""The Bayesian GPLVM (Titsias & Lawrence 2010): the DGLVM without its diversity prior.

The secondary model of the DGLVM paper (its baseline): the same estimator as
:class:`.dglvm.DGLVM` with ``diversity = 0`` and, by default, the N(0, I) prior in place of the
dynamics prior.
"""

from __future__ import annotations

import inspect

from .dglvm import DGLVM

__all__ = ["BayesianGPLVM"]


class BayesianGPLVM(DGLVM):
    """The Bayesian GPLVM: :class:`.dglvm.DGLVM` with ``diversity = 0``.

    The parameters of :class:`.dglvm.DGLVM`, as keywords, with the defaults of
    :data:`DEFAULTS` (``dynamics=True`` gives the dynamical variant). The constructor's
    signature is the DGLVM's with those defaults (scikit-learn reads an estimator's settings
    from it).
    """

    method = "bgplvm"
    #: the defaults that differ from the DGLVM's
    DEFAULTS = {"dynamics": False, "diversity": 0.0}

    def __init__(self, **settings):
        unknown = sorted(set(settings) - set(inspect.signature(DGLVM.__init__).parameters))
        if unknown:
            raise TypeError(f"BayesianGPLVM got unexpected setting(s) {', '.join(unknown)}")
        super().__init__(**{**self.DEFAULTS, **settings})


def _keyword_signature(init, defaults: dict) -> inspect.Signature:
    """``init``'s signature with its settings keyword-only and ``defaults`` in place."""
    sig = inspect.signature(init)
    return sig.replace(parameters=[
        p if p.name == "self" else p.replace(default=defaults.get(p.name, p.default),
                                             kind=inspect.Parameter.KEYWORD_ONLY)
        for p in sig.parameters.values()])


BayesianGPLVM.__init__.__signature__ = _keyword_signature(DGLVM.__init__, BayesianGPLVM.DEFAULTS)
