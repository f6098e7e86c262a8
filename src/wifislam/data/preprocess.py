"""Preprocessing of RSSI (dBm) into the model's signal matrix ``Y``.

Every model records the :class:`Preprocessing` it was trained with (in its JSON metadata), so that
new scans get exactly the same treatment at localization time.

Methods
-------
``"uw-classic"``
    The convention of the UW robot data (GPy/pods ``robot_wireless``, GPmat): an AP not heard
    reads ``fill_dbm = -92`` dBm, then ``y = (rssi - offset) / scale`` with ``offset = -85``,
    ``scale = 15``. ``Y`` has no missing values.
``"nan-floor"``
    Readings at or below the sensitivity floor (``floor_dbm = -90``, as in GPmat ``mapLoadData``)
    count as missing, like APs not heard; the rest is scaled as above. ``Y`` keeps ``NaN`` and the
    models use their missing-data bound (each AP's likelihood over the scans that heard it).
``"missing"``
    An AP not heard is missing, and only that: every heard reading is kept, scaled as above.
    The stochastic solver's phone default (it has no censored term).
``"censored"``
    As ``"missing"`` (``Y`` keeps ``NaN``), and the DGLVM and Bayesian GPLVM read a ``NaN`` as a
    censored reading: below the phone's sensitivity, or missed by the scan
    (:mod:`wifislam.models.gp.not_heard`); other methods treat it as missing. The phone default of
    the odometry models (:class:`~wifislam.models.dglvm.DGLVM` with ``odometry=True``) on at
    most ``MISSING_MAX_APS`` = 500 APs.
``"standardize"``
    Absent readings filled with ``fill_dbm``, then each AP is centred and scaled by its mean and
    standard deviation on the training scans (learned at ``fit``; a constant AP gets std 1).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import WifiSlamError

__all__ = ["Preprocessing", "PREPROCESSING_METHODS"]

#: The preprocessing methods, in the order of the module docstring.
PREPROCESSING_METHODS = ("uw-classic", "nan-floor", "missing", "censored", "standardize")


@dataclasses.dataclass
class Preprocessing:
    """RSSI -> model signals. ``fit`` learns what it needs from training data, ``transform`` applies it.

    Parameters
    ----------
    method : {"uw-classic", "nan-floor", "missing", "censored", "standardize"}
    fill_dbm : float
        Value that stands for "not heard" (methods ``uw-classic`` and ``standardize``).
    floor_dbm : float
        Sensitivity floor; readings ``<= floor_dbm`` are missing (method ``nan-floor``).
    offset, scale : float
        ``y = (rssi - offset) / scale`` (every method but ``standardize``).
    """

    method: str = "uw-classic"
    fill_dbm: float = -92.0
    floor_dbm: float = -90.0
    offset: float = -85.0
    scale: float = 15.0
    mean_: list | None = None
    std_: list | None = None

    def __post_init__(self):
        if self.method not in PREPROCESSING_METHODS:
            raise WifiSlamError(
                f"unknown preprocessing '{self.method}'; choose one of {', '.join(PREPROCESSING_METHODS)}"
            )
        if not self.scale > 0:
            raise WifiSlamError(f"preprocessing scale must be positive, got {self.scale}")

    def fit(self, rssi: np.ndarray) -> "Preprocessing":
        """Learn per-AP statistics (``standardize`` only) from training RSSI (n, p) in dBm."""
        if self.method == "standardize":
            filled = np.where(np.isnan(rssi), self.fill_dbm, rssi)
            std = filled.std(axis=0)
            self.mean_ = filled.mean(axis=0).tolist()
            self.std_ = np.where(std > 1e-9, std, 1.0).tolist()
        return self

    def transform(self, rssi: np.ndarray) -> np.ndarray:
        """(n, p) dBm with NaN = not heard -> (n, p) model signals."""
        # one (n, p) result, computed in place (a building's readings can be GBs: no temporaries)
        rssi = np.asarray(rssi, dtype=np.float64)
        if self.method == "uw-classic":
            out = np.where(np.isnan(rssi), self.fill_dbm, rssi)
            out -= self.offset
            out /= self.scale
            return out
        if self.method in ("nan-floor", "missing", "censored"):
            out = np.array(rssi)
            if self.method == "nan-floor":
                out[out <= self.floor_dbm] = np.nan
            out -= self.offset
            out /= self.scale
            return out
        if self.mean_ is None:
            raise WifiSlamError("standardize preprocessing must be fitted before transform")
        if len(self.mean_) != rssi.shape[1]:
            raise WifiSlamError(
                f"standardize preprocessing was fitted on {len(self.mean_)} APs, got {rssi.shape[1]}"
            )
        out = np.where(np.isnan(rssi), self.fill_dbm, rssi)
        out -= np.asarray(self.mean_)
        out /= np.asarray(self.std_)
        return out

    def fit_transform(self, rssi: np.ndarray) -> np.ndarray:
        return self.fit(rssi).transform(rssi)

    def inverse_transform(self, y: np.ndarray) -> np.ndarray:
        """Model signals -> dBm (for signal maps)."""
        y = np.asarray(y, dtype=np.float64)
        if self.method == "standardize":
            return y * np.asarray(self.std_) + np.asarray(self.mean_)
        return y * self.scale + self.offset

    def dbm_scale(self) -> np.ndarray | float:
        """Multiplier from model-signal standard deviations to dB."""
        return np.asarray(self.std_) if self.method == "standardize" else self.scale

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "Preprocessing":
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise WifiSlamError(f"unknown preprocessing fields {sorted(unknown)}")
        return cls(**d)
