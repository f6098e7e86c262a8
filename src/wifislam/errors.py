"""Exceptions raised by wifislam.

Every problem with user input is raised as a subclass of :class:`WifiSlamError`, so callers (and
the CLI) can catch one type and show a one-line reason. Messages name the file, the line and the
field where that is known.
"""

from __future__ import annotations

__all__ = [
    "WifiSlamError",
    "DataFormatError",
    "ShortWalkError",
    "TraceValidationError",
    "ModelFileError",
    "FitError",
    "FetchError",
    "NotFittedError",
]


class WifiSlamError(Exception):
    """Base class of every error wifislam raises on purpose."""


class DataFormatError(WifiSlamError, ValueError):
    """A scan file cannot be read: unknown format, malformed line, bad field value.

    Parameters
    ----------
    message:
        What is wrong, in words.
    path:
        The file, when known.
    line:
        1-based line number, when known.
    field:
        Name of the offending field (column), when known.
    """

    def __init__(self, message: str, path=None, line: int | None = None, field: str | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field
        self.reason = message
        where = []
        if self.path is not None:
            where.append(self.path)
        if line is not None:
            where.append(f"line {line}")
        if field is not None:
            where.append(f"field '{field}'")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)


class ShortWalkError(DataFormatError):
    """A walk's file holds too few WiFi scans to be a trace (none at all: ``n_scans`` 0).

    A folder of walks skips such a file and says so once for the folder
    (:func:`wifislam.data.load`); ``inertial`` keeps the walk's inertial streams (or None), which
    dead reckoning can use without any scan.
    """

    def __init__(self, message: str, path=None, *, n_scans: int = 0, min_scans: int = 3,
                 inertial=None, name=None):
        super().__init__(message, path=path)
        self.n_scans = int(n_scans)
        self.min_scans = int(min_scans)
        self.inertial = inertial
        self.name = name

    @property
    def kind(self) -> str:
        """The reason in a few words, the same for every walk skipped for it."""
        return "no WiFi scan" if self.n_scans == 0 else f"fewer than {self.min_scans} scans"


class TraceValidationError(WifiSlamError, ValueError):
    """A :class:`~wifislam.data.trace.ScanTrace` was built from inconsistent arrays."""


class ModelFileError(WifiSlamError, ValueError):
    """A saved model is corrupt, from another schema version, or not a wifislam model."""


class FitError(WifiSlamError, RuntimeError):
    """A fit could not produce finite parameters (e.g. Cholesky failed at every jitter level)."""


class FetchError(WifiSlamError, RuntimeError):
    """A data download failed or did not match its checksum."""


class NotFittedError(WifiSlamError, ValueError, AttributeError):
    """A method that needs a fitted model (``localize``, ``transform``, ``predict_signal``,
    ``latent_map``, ``save``, ``predict``...) was called before ``fit``.

    Like scikit-learn's ``sklearn.exceptions.NotFittedError`` it is both a ``ValueError`` and an
    ``AttributeError`` (so ``hasattr(model, "latent_dim_")`` is False on an unfitted model), but it
    is not a subclass of scikit-learn's class: this module is imported when the command line
    starts, and importing ``sklearn.exceptions`` costs ~0.9 s (it imports scikit-learn). Catch it
    as :class:`WifiSlamError`, ``ValueError`` or ``AttributeError``; scikit-learn's own
    ``check_is_fitted(model)`` works on every wifislam estimator (through
    ``__sklearn_is_fitted__``) and raises scikit-learn's class.
    """
