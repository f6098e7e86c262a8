"""Where a model placed the scans of a new trace (:class:`Localization`)."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["Localization"]


@dataclasses.dataclass
class Localization:
    """Where the scans of a new trace were placed.

    latent_mean, latent_var : (n, q) inferred q(x*)
    nearest_scan : (n,) index of the nearest training scan in latent space (-1: not placed)
    positions : (n, 2) estimate: ground truth of the nearest training scan when the model has
        training ground truth, else the 2-D map coordinates of the latent point
    positions_true : (n, 2) ground truth of the new scans, or None
    placed : (n,) bool; False for scans that share no AP with the model
    """

    latent_mean: np.ndarray
    latent_var: np.ndarray
    nearest_scan: np.ndarray
    positions: np.ndarray
    positions_true: np.ndarray | None
    placed: np.ndarray
    position_source: str

    @property
    def errors(self) -> np.ndarray | None:
        """(n,) metres between estimate and truth (NaN where not placed), or None."""
        if self.positions_true is None:
            return None
        return np.linalg.norm(self.positions - self.positions_true, axis=1)

    def subset(self, index) -> "Localization":
        """The placements of the scans at ``index`` (indices or a boolean mask)."""
        pick = lambda a: None if a is None else np.asarray(a)[index]  # noqa: E731
        return dataclasses.replace(
            self, latent_mean=pick(self.latent_mean), latent_var=pick(self.latent_var),
            nearest_scan=pick(self.nearest_scan), positions=pick(self.positions),
            positions_true=pick(self.positions_true), placed=pick(self.placed))
