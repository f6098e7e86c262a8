"""The constrained parameters of the DGLVM objective from the unconstrained ones L-BFGS sees.

:func:`unpack` is :func:`..gp_base.constrain` (softplus of the positive parameters) plus the
DGLVM's own: the latent means through the back constraint, a held noise variance, one length
scale broadcast to every latent dimension, and the odometry's raw per-walk parameters passed on
as they are. Every term of :mod:`.objective` reads this ``P``.
"""

from __future__ import annotations

from ..._jax import jax, jnp
from .. import odometry
from ..gp_base import constrain, latent_means

__all__ = ["unpack", "unpack_jit"]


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
