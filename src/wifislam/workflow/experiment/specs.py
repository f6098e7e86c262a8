"""The methods of ``wifislam reproduce``: one :class:`MethodSpec` per row of the table.

Each label-free row names a method of the registry (:mod:`wifislam.models.registry`) and the
settings of that row; the labelled references (kNN, GP regression) train on positions.
"""

from __future__ import annotations

import dataclasses

from ...defaults import DEFAULT_MAX_ITER
from ...models.registry import METHODS as REGISTRY

__all__ = ["MethodSpec", "METHODS", "FIG2", "FIG3", "GP_METHODS", "REPRODUCE_MAX_ITER"]


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One row of the comparison."""

    label: str
    kind: str  # "model" (label-free latent model) or "knn" / "gpr" (labelled references)
    method: str = ""
    settings: tuple = ()
    deterministic: bool = False

    @property
    def label_free(self) -> bool:
        return self.kind == "model"


def _s(**kw):
    return tuple(sorted(kw.items()))


#: The methods of the comparison, in table order. Settings the paper gives are kept (DGLVM:
#: q = 10, lambda = 0.01); the rest are the package defaults, chosen on training or simulated data.
METHODS = {
    "knn1": MethodSpec("kNN k=1 (labelled)", "knn", settings=_s(k=1), deterministic=True),
    "knn5": MethodSpec("kNN k=5 (labelled)", "knn", settings=_s(k=5), deterministic=True),
    "gpr": MethodSpec("GP regression (labelled)", "gpr", deterministic=True),
    "isomap": MethodSpec("Isomap", "model", "isomap", deterministic=True),
    "gplvm": MethodSpec("GPLVM WiFi-SLAM (Ferris et al.)", "model", "gplvm"),
    "bgplvm": MethodSpec("Bayesian GPLVM q=10", "model", "bgplvm",
                         _s(latent_dim=10, dynamics=False)),
    "bgplvm-dyn": MethodSpec("Bayesian GPLVM + dynamics q=10", "model", "bgplvm",
                             _s(latent_dim=10, dynamics=True)),
    "dglvm": MethodSpec("DGLVM q=10 (paper)", "model", "dglvm",
                        _s(latent_dim=10, diversity=0.01, dynamics=True)),
    "bgplvm-q2": MethodSpec("Bayesian GPLVM q=2", "model", "bgplvm",
                            _s(latent_dim=2, dynamics=False)),
    "bgplvm-dyn-q2": MethodSpec("Bayesian GPLVM + dynamics q=2", "model", "bgplvm",
                                _s(latent_dim=2, dynamics=True)),
    "dglvm-q2": MethodSpec("DGLVM q=2", "model", "dglvm",
                           _s(latent_dim=2, diversity=0.01, dynamics=True)),
    "dglvm-q2-motion": MethodSpec("DGLVM q=2 + motion prior", "model", "dglvm",
                                  _s(latent_dim=2, diversity=0.01, dynamics=True,
                                     motion_prior=1.0)),
}

#: fig. 2 (the priors): without priors, with dynamics only, with dynamics and diversity
FIG2 = (("bgplvm-q2", "(a) no dynamics, no diversity"), ("bgplvm-dyn-q2", "(b) dynamics prior"),
        ("dglvm-q2", "(c) dynamics + diversity"))
#: fig. 3: aligned trajectories
FIG3 = ("isomap", "gplvm", "dglvm", "dglvm-q2", "dglvm-q2-motion")


#: the methods whose preprocessing ``reproduce --preprocessing`` sets (the GP latent models of
#: the registry, :attr:`~wifislam.models.registry.MethodInfo.gp`; the labelled references and
#: Isomap need filled signals and keep theirs)
GP_METHODS = tuple(name for name, info in REGISTRY.items() if info.gp)


#: L-BFGS iterations per fit in the experiment: the package's default, the same as ``wifislam
#: fit`` (``wifislam.defaults.DEFAULT_MAX_ITER``).
REPRODUCE_MAX_ITER = DEFAULT_MAX_ITER
