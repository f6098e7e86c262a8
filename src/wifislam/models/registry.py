"""The one registry of methods: adding a method touches this table only.

Each :class:`MethodInfo` names a model class (by import path, so that reading the registry imports
no model and no JAX), the settings the paper gives it, the named presets on top of those, and
what the command line and the package need to know about it. The CLI's ``--method`` choices and
flags, :func:`~wifislam.models.persistence.load_model`, :func:`make_model`, the package's lazy
exports (``wifislam.DGLVM``) and ``wifislam reproduce`` all read it.

>>> from wifislam.models.registry import METHODS, make_model
>>> sorted(n for n, m in METHODS.items() if m.label_free)
['bgplvm', 'dglvm', 'gplvm', 'graphslam', 'isomap']
>>> make_model("dglvm", "recommended").latent_dim                      # doctest: +SKIP
2
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect

from ..defaults import DEFAULT_MAX_ITER, DEFAULT_PRESET
from ..errors import WifiSlamError

__all__ = ["MethodInfo", "METHODS", "PRESETS", "get", "model_class", "make_model",
           "preset_settings", "accepts", "exports", "DEFAULT_PRESET"]

#: The presets every method has (a method may leave a preset empty: then it is its paper one).
#: ``paper``: the model as published (what ``reproduce`` runs); ``recommended``: what gave the
#: best maps, measured by ``benchmarks/choose_defaults.py`` (README, "Defaults").
PRESETS = ("paper", "recommended")


@dataclasses.dataclass(frozen=True)
class MethodInfo:
    """One method of the package.

    name : the method's name on the command line and in saved models (``"dglvm"``)
    class_path : ``"module:Class"`` of its estimator
    label : a human name for tables and figures
    paper : the settings its paper gives (or the package's own where the paper is silent)
    presets : preset name -> settings on top of ``paper``
    label_free : False for the labelled fingerprinting references (they train on positions)
    objective : what its fit maximises, for messages and plots (``"ELBO"``, ``"objective"``)
    jax : whether its fit uses JAX
    gp : a GP latent-variable model (its likelihood takes missing readings, so ``reproduce
        --preprocessing`` sets its preprocessing; the others need filled signals)
    resume_settings : the settings that must agree between a checkpoint and the fit resuming
        from it (they fix the shapes and the meaning of the parameters); empty where the
        method cannot resume
    """

    name: str
    class_path: str
    label: str
    paper: dict = dataclasses.field(default_factory=dict)
    presets: dict = dataclasses.field(default_factory=dict)
    label_free: bool = True
    objective: str = "objective"
    #: False when its fit needs no JAX (the command line then does not set JAX up)
    jax: bool = True
    gp: bool = False
    resume_settings: tuple = ()

    @property
    def export(self) -> str:
        """The class's name in the ``wifislam`` namespace (``wifislam.DGLVM``)."""
        return self.class_path.split(":")[1]

    def model_class(self) -> type:
        module, name = self.class_path.split(":")
        return getattr(importlib.import_module(module), name)

    def settings(self, preset: str = "paper") -> dict:
        if preset not in PRESETS:
            raise WifiSlamError(f"unknown preset '{preset}'; choose one of {', '.join(PRESETS)}")
        return {**self.paper, **self.presets.get(preset, {})}

    def accepts(self, setting: str) -> bool:
        """Whether the estimator's constructor takes ``setting``."""
        cls = self.model_class()
        names = getattr(cls, "_get_param_names", None) or getattr(cls, "_param_names", None)
        if names is not None:
            return setting in names()
        return setting in inspect.signature(cls.__init__).parameters


_RECOMMENDED_GP = {"latent_dim": 2, "motion_prior": 1.0}
#: what fixes a Bayesian GPLVM's parameters: their shapes (q, m, APs kept, odometry's per-walk
#: parameters) and what they mean (priors, preprocessing)
_GP_RESUME = ("latent_dim", "num_inducing", "back_constraints", "dynamics", "dynamics_timescale",
              "diversity", "preprocessing", "min_ap_scans", "odometry", "floor_plan")

#: Every method, in the order the CLI lists them.
METHODS: dict[str, MethodInfo] = {m.name: m for m in (
    MethodInfo("dglvm", "wifislam.models.dglvm:DGLVM", "DGLVM",
               paper={"latent_dim": 10, "num_inducing": 50, "diversity": 0.01, "dynamics": True},
               presets={"recommended": _RECOMMENDED_GP}, objective="ELBO", gp=True,
               resume_settings=_GP_RESUME),
    MethodInfo("bgplvm", "wifislam.models.bgplvm:BayesianGPLVM", "Bayesian GPLVM",
               paper={"latent_dim": 10, "num_inducing": 50},
               presets={"recommended": {**_RECOMMENDED_GP, "dynamics": True}}, objective="ELBO",
               gp=True, resume_settings=_GP_RESUME),
    MethodInfo("gplvm", "wifislam.models.map_gplvm:GPLVMWiFiSLAM",
               "GPLVM WiFi-SLAM (Ferris et al.)", paper={"latent_dim": 2}, gp=True),
    MethodInfo("isomap", "wifislam.models.isomap:IsomapSLAM", "Isomap", paper={"latent_dim": 2}),
    MethodInfo("graphslam", "wifislam.models.graphslam:GraphSLAM",
               "Pose graph (WiFi GraphSLAM, Huang et al. 2011)", label_free=True, jax=False),
    MethodInfo("knn", "wifislam.models.fingerprinting:KNNFingerprinting", "kNN (labelled)",
               label_free=False),
    MethodInfo("gpr", "wifislam.models.fingerprinting:GPRegressionFingerprinting",
               "GP regression (labelled)", label_free=False),
)}


def get(method: str) -> MethodInfo:
    """The registry entry of ``method``; a clear error naming the known ones."""
    if method not in METHODS:
        raise WifiSlamError(f"unknown method '{method}'; choose one of {', '.join(METHODS)}")
    return METHODS[method]


def model_class(method: str) -> type:
    return get(method).model_class()


def preset_settings(method: str, preset: str = "paper") -> dict:
    """The settings of ``method`` under ``preset`` (``paper`` or ``recommended``)."""
    return get(method).settings(preset)


def accepts(method: str, setting: str) -> bool:
    """Whether ``method``'s constructor takes ``setting``."""
    return get(method).accepts(setting)


def make_model(method: str, preset: str = "paper", **settings):
    """A model of ``method`` with the settings of ``preset`` and
    :data:`~wifislam.defaults.DEFAULT_MAX_ITER` iterations, overridden by ``settings`` (None =
    the preset's value)."""
    info = get(method)
    kw = info.settings(preset)
    if info.accepts("max_iter"):
        kw["max_iter"] = DEFAULT_MAX_ITER
    kw.update({k: v for k, v in settings.items() if v is not None})
    unknown = sorted(k for k in kw if not info.accepts(k))
    if unknown:
        raise WifiSlamError(f"method '{method}' does not take the setting(s) {', '.join(unknown)}")
    return info.model_class()(**kw)


def exports() -> dict[str, str]:
    """Public class name -> module, for the package's lazy exports (``wifislam.DGLVM``)."""
    return {m.export: m.class_path.split(":")[0] for m in METHODS.values()}
