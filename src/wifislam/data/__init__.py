"""Scan traces, file formats, preprocessing and the building simulator."""

from .preprocess import Preprocessing
from .trace import ScanTrace, concatenate

__all__ = ["ScanTrace", "concatenate", "Preprocessing"]
