"""The constrained parameters of the GP models from the unconstrained ones L-BFGS sees.

:data:`PARAMS` says how each named parameter of the GP models is optimised (as it is, or through
softplus above a floor); :func:`constrain` and :func:`unconstrain` map a dict of them both ways.
:func:`unpack` is :func:`constrain` (softplus of the positive parameters) plus the
DGLVM's own: the latent means through the back constraint, a held noise variance, one length
scale broadcast to every latent dimension, and the odometry's raw per-walk parameters passed on
as they are. Every term of :mod:`.objective` reads this ``P``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..._jax import jax, jnp
from .. import odometry
from ..constants import NOISE_FLOOR, VAR_FLOOR
from ..transforms import inverse_positive, positive

__all__ = ["ParamSpec", "PARAMS", "constrain", "unconstrain", "latent_means", "unpack",
           "unpack_jit"]


@dataclasses.dataclass(frozen=True)
class ParamSpec:
    """How one parameter is optimised: as it is (``floor`` None) or as ``softplus(raw) + floor``."""

    floor: float | None = None

    def constrain(self, raw):
        return raw if self.floor is None else positive(raw, self.floor)

    def unconstrain(self, value):
        value = np.asarray(value, float)
        return value if self.floor is None else inverse_positive(value, self.floor)


_FREE, _POSITIVE = ParamSpec(), ParamSpec(0.0)

#: Every parameter of the GP models, by name.
PARAMS: dict[str, ParamSpec] = {
    "mu": _FREE,  # DGLVM: variational means of q(X)
    "X": _FREE,  # MAP GPLVM: the latent points
    "A": _FREE,  # back-constraint weights, instead of mu or X
    "S": ParamSpec(VAR_FLOOR),  # DGLVM: variational variances of q(X)
    "Z": _FREE,  # inducing inputs
    "variance": _POSITIVE,  # kernel signal variance
    "lengthscales": _POSITIVE,  # ARD length scales (q,)
    "noise": ParamSpec(NOISE_FLOOR),  # noise variance
    "timescale": _POSITIVE,  # DGLVM: learned OU time scales (q,) of the dynamics prior
    "miss_logit": _FREE,  # DGLVM "censored": logit of the rate a scan misses an AP (.not_heard)
}


def constrain(params: dict) -> dict:
    """The constrained values of unconstrained ``params`` (JAX-traceable)."""
    return {k: PARAMS[k].constrain(v) for k, v in params.items()}


def unconstrain(values: dict) -> dict:
    """The unconstrained parameters (numpy) of constrained ``values``: the inverse of
    :func:`constrain`, for starting points."""
    return {k: PARAMS[k].unconstrain(v) for k, v in values.items()}


def latent_means(params: dict, K_bc, name: str):
    """The latent means: ``params[name]``, or ``K_bc @ params["A"]`` under back constraints."""
    return params[name] if K_bc is None else K_bc @ params["A"]


def unpack(params: dict, K_bc=None, fix_noise=False) -> dict:
    """Constrained parameters ``P`` from the raw ``params``.

    params : raw parameters: ``mu`` (n, q) or back-constraint weights ``A`` (n, q), ``S`` (n, q),
        ``Z`` (m, q), ``variance`` (), ``lengthscales`` (q,) or (1,), ``noise`` (), optionally
        ``timescale`` (q,), the odometry's ``odo_*`` (W,) / (W, p) and the miss rate's logit
    K_bc : (n, n) the back constraint's kernel matrix, or None (means are ``mu``)
    fix_noise : traced bool (one compilation serves both stages of a fit): hold the noise
        variance (its gradient is zero)

    Returns ``P``: ``mu``, ``S`` (n, q), ``Z``, ``variance``, ``lengthscales`` (q,), ``noise``,
    ``timescale`` ((q,) or None) and the odometry's raw per-walk parameters.
    """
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


#: compiled (``fix_noise`` static here: evaluated once after a fit)
unpack_jit = jax.jit(unpack, static_argnums=(2,))
