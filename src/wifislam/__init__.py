"""wifislam: label-free WiFi-SLAM with Gaussian-process latent variable models.

From unlabelled WiFi scans, recover the walk (a 2-D latent map), a signal map per access point
and a localizer for new scans. The core model is the Diversified Generative Latent Variable Model
(DGLVM): a sparse variational Bayesian GPLVM with a dynamics prior and a diversity prior.

>>> import wifislam
>>> trace = wifislam.load("uw-floor.txt")                           # doctest: +SKIP
>>> model = wifislam.DGLVM(latent_dim=2).fit(trace.train)           # doctest: +SKIP
>>> loc = model.localize(trace.test)                                # doctest: +SKIP
>>> wifislam.evaluate(model, trace.test).nn_error_m                 # doctest: +SKIP

The models (and JAX) are imported on first use, so that reading data stays fast.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .data import Preprocessing, ScanTrace, concatenate, format_info, load, load_many
from .errors import (
    DataFormatError,
    FetchError,
    FitError,
    ModelFileError,
    NotFittedError,
    TraceValidationError,
    WifiSlamError,
)

from .models.registry import exports as _model_exports

#: Names imported on first use (the models load JAX): every registered model class, and these.
_LAZY = {
    **_model_exports(),
    "load_model": "wifislam.models.persistence",
    "save_model": "wifislam.models.persistence",
    "evaluate": "wifislam.workflow.evaluate",
    "make_model": "wifislam.models.registry",
    "simulate": "wifislam.data.simulator",
    "demo_trace": "wifislam.data.simulator",
    "fetch": "wifislam.data.fetch",
}

__all__ = [
    "__version__",
    "ScanTrace",
    "concatenate",
    "Preprocessing",
    "load",
    "load_many",
    "format_info",
    "WifiSlamError",
    "DataFormatError",
    "TraceValidationError",
    "ModelFileError",
    "FitError",
    "NotFittedError",
    "FetchError",
    *_LAZY,
]


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'wifislam' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
