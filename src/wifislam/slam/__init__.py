"""Localizers: labelled fingerprinting references (and, later, the label-free SLAM pipelines)."""

from .fingerprinting import GPRegressionFingerprinting, KNNFingerprinting

__all__ = ["KNNFingerprinting", "GPRegressionFingerprinting"]
