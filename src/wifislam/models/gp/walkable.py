"""A floor plan's walkable space as a penalty on the latent means (a map in metres, in the
plan's frame).

``W = weight * 0.5 * sum_i d_i^2 / (d_i^2 + cap^2)``, ``d_i`` the distance (metres) of the latent
mean ``mu_i`` to the plan's walkable space: bilinear in its distance raster, growing with the
distance to the raster beyond it (:meth:`wifislam.walks.floor_plan.FloorPlan.distance`, here in
JAX so that the objective's gradient is exact). Each scan's cost is the square of the pose
graph's :class:`wifislam.walks.factors.Walkable` residual: 0 on walkable space, ``(d / cap)^2 / 2``
near it, at most ``weight / 2`` far off (a plan is coarse, and a scan may be where it draws a
shop).
"""

from __future__ import annotations

from ..._jax import jnp
from .terms import Term, static, term

__all__ = ["Walkable", "distance_to_walkable"]


def distance_to_walkable(field, origin, resolution: float, X):
    """(n,) metres from the points ``X`` (n, 2) to walkable space: ``field`` (ny, nx) the
    distances of the raster's cell centres ``origin + (j + 0.5, i + 0.5) * resolution``,
    interpolated bilinearly, plus the distance to the raster for a point beyond it."""
    ny, nx = field.shape
    u = (X[:, 0] - origin[0]) / resolution - 0.5
    v = (X[:, 1] - origin[1]) / resolution - 0.5
    uc = jnp.clip(u, 0.0, nx - 1.0)
    vc = jnp.clip(v, 0.0, ny - 1.0)
    j0 = jnp.minimum(jnp.floor(uc).astype(jnp.int32), nx - 2)
    i0 = jnp.minimum(jnp.floor(vc).astype(jnp.int32), ny - 2)
    fu, fv = uc - j0, vc - i0
    d = ((1 - fv) * ((1 - fu) * field[i0, j0] + fu * field[i0, j0 + 1])
         + fv * ((1 - fu) * field[i0 + 1, j0] + fu * field[i0 + 1, j0 + 1]))
    out2 = ((u - uc) ** 2 + (v - vc) ** 2) * resolution**2
    far = out2 > 0
    return d + jnp.where(far, jnp.sqrt(jnp.where(far, out2, 1.0)), 0.0)  # no NaN gradient at 0


@term
class Walkable(Term):
    """``weight * 0.5 * sum_i d_i^2 / (d_i^2 + cap^2)`` (module docstring), subtracted.

    field (ny, nx), origin (2,) : the plan's distance raster (metres; its cell centres at
        ``origin + (index + 0.5) * resolution``, :meth:`~wifislam.walks.floor_plan.FloorPlan.distance_raster`)
    resolution, cap : metres; weight : the penalty's weight

    ``terms`` -> ``{"walkable": W}`` (the weight included). Per scan: on a minibatch the sum
    over its scans, scaled as the other local terms.
    """

    field: object
    origin: object
    resolution: float = static(0.5)
    cap: float = static(3.0)
    weight: object = 1.0

    @classmethod
    def of(cls, plan, cap: float, weight: float) -> "Walkable":
        """The term of a :class:`~wifislam.walks.floor_plan.FloorPlan`."""
        origin, field = plan.distance_raster()
        return cls(jnp.asarray(field), jnp.asarray(origin), float(plan.resolution), float(cap),
                   jnp.asarray(float(weight)))

    def terms(self, P, data):
        d = distance_to_walkable(self.field, self.origin, self.resolution, P["mu"])
        return {"walkable": self.weight * 0.5 * jnp.sum(d**2 / (d**2 + self.cap**2))}

    def add_to(self, F, t):
        return F - t["walkable"]
