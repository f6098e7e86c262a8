"""wifislam: label-free WiFi-SLAM with Gaussian-process latent variable models.

From unlabelled WiFi scans, recover the walk (a 2-D latent map), a signal map per access point
and a localizer for new scans. The core model is the Diversified Generative Latent Variable Model
(DGLVM): a sparse variational Bayesian GPLVM with a dynamics prior and a diversity prior.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .data import Preprocessing, ScanTrace, concatenate
from .errors import DataFormatError, FitError, ModelFileError, TraceValidationError, WifiSlamError

__all__ = [
    "__version__",
    "ScanTrace",
    "concatenate",
    "Preprocessing",
    "WifiSlamError",
    "DataFormatError",
    "TraceValidationError",
    "ModelFileError",
    "FitError",
]
