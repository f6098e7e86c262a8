"""Scan traces, file formats, preprocessing and the building simulator."""

from .info import format_folder_info, format_info
from .loaders import load, load_many
from .preprocess import Preprocessing
from .trace import ScanTrace, concatenate

__all__ = ["ScanTrace", "concatenate", "Preprocessing", "load", "load_many", "format_info",
           "format_folder_info"]
