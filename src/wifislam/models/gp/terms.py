"""The base of every term of the objective: a small frozen dataclass that is a JAX pytree.

A term's arrays and weights (jitters, the weight of a penalty, the indices of the loop closures)
are pytree *leaves*, traced under ``jit``: one compilation serves every value of a weight and
both stages of a fit. Its configuration (which form of a term, a flag) is pytree *aux data*,
static: a change recompiles. Declare a configuration field with :func:`static`; every other
field is a leaf. :func:`term` makes a class both a frozen dataclass and a registered pytree.

Every term has

* ``terms(P, data) -> dict``: its named values at the constrained parameters ``P``
  (:func:`.parameters.unpack`) and the fit's arrays ``data`` (``times``, ``segment`` (n,), ``Y``
  (n, p), ...: what each term documents it reads);
* ``add_to(F, t) -> F``: the running objective ``F`` with the term's part of ``t`` (the dict of
  every term's values) added, with its sign and weight: ``F + lambda * t["logdet_R"]``;
* ``scaled_jitter(factor)``: the term with its jitter (if it has one) multiplied by ``factor``
  (the jitter recovery of :func:`..fit.lbfgs.minimize`);
* ``for_minibatch(b)``: the term as a stochastic fit (:mod:`..fit.svi`) evaluates it on a batch of
  ``b`` scans, whose ``data`` are the batch's rows; the values named in ``global_names`` are
  counted once per batch, the others are scaled by ``n / b``
  (:meth:`.objective.Objective.prior_value`). A term that has no such form sets
  ``minibatch_unsupported`` to the reason, which :meth:`.objective.Objective.check_minibatch`
  raises.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

from ..._jax import jax

__all__ = ["Term", "term", "static"]


def static(default=dataclasses.MISSING):
    """A configuration field of a term: pytree aux data (hashable; a change recompiles)."""
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata={"static": True})
    return dataclasses.field(default=default, metadata={"static": True})


def term(cls):
    """Make ``cls`` a frozen dataclass registered as a JAX pytree (fields made with
    :func:`static` are aux data, the others leaves).

    The aux data holds the class too: two terms with the same fields (:class:`.likelihoods.Gaussian`
    and :class:`.likelihoods.Censored`) are different tree structures (those of
    ``jax.tree_util.register_dataclass`` compare equal)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    meta = tuple(f.name for f in fields if f.metadata.get("static"))
    data = tuple(f.name for f in fields if not f.metadata.get("static"))

    def flatten(obj):
        return [getattr(obj, n) for n in data], (cls, *(getattr(obj, n) for n in meta))

    def unflatten(aux, children):
        return aux[0](**dict(zip(data, children)), **dict(zip(meta, aux[1:])))

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls


class Term:
    """What every likelihood, latent prior and penalty provides (module docstring)."""

    #: values of :meth:`terms` counted once per minibatch (the others are scaled by n / b)
    global_names: ClassVar[tuple] = ()
    #: why the term has no minibatch form (None: it has one)
    minibatch_unsupported: ClassVar[str | None] = None

    def terms(self, P: dict, data: dict) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError

    def add_to(self, F, t: dict):  # pragma: no cover - abstract
        raise NotImplementedError

    def scaled_jitter(self, factor) -> "Term":
        if "jitter" not in {f.name for f in dataclasses.fields(self)}:
            return self
        return dataclasses.replace(self, jitter=self.jitter * factor)

    def for_minibatch(self, batch_size: int) -> "Term":
        return self
