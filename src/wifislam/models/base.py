"""What every latent-variable WiFi-SLAM model shares: data preparation and localization.

A model is fitted on one :class:`~wifislam.data.ScanTrace` (several walks are segments of one
trace, see :func:`wifislam.concatenate`) without using its ground truth, and keeps:

* ``ap_ids_``: the APs it was trained on; ``preprocessing_``: how RSSI became signals;
* ``latent_mean_`` (n, q), ``latent_var_`` (n, q): the training scans' latent points;
* ``relevance_`` (q,): how much each latent dimension matters (ARD weight 1 / lengthscale^2 for
  GP models), whose square root weighs the localization metric;
* ``map_relevance_`` (q,): how much each dimension spreads the training scans in that metric,
  ``relevance_ * var(latent_mean_[:, d])``; ``map_dims_``: the two dimensions with the largest, the
  2-D map. (An ARD weight alone can be large for a dimension the latent points hardly use: seen at
  q = 10 with the dynamics prior, where on one of two simulated floors the two largest ARD weights
  gave a map with twice the trajectory error, 13.2 vs 6.6 m.)
* ``train_positions_``: the training scans' ground truth *for evaluation only* (None if absent).

Localization follows the paper's protocol (section 5): a new scan's latent point is matched to the
nearest training latent point, and that training scan's position is the estimate. Distances are
measured in the model's own metric (each dimension divided by its length scale, so that
irrelevant dimensions do not swamp the map ones).
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings

import numpy as np

from ..data.preprocess import Preprocessing
from ..data.trace import ScanTrace
from ..errors import WifiSlamError

__all__ = ["LatentModel", "Localization", "PreparedData"]


@dataclasses.dataclass
class PreparedData:
    """Signals of a trace in a model's AP order and preprocessing."""

    Y: np.ndarray  # (n, p) signals, NaN where missing (only with NaN-aware preprocessing)
    heard: np.ndarray  # (n, p) bool, heard in the raw scan
    times: np.ndarray
    segment: np.ndarray
    n_unknown_aps: int  # APs of the trace the model never saw
    no_overlap: np.ndarray  # (n,) bool: scans sharing no AP with the model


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


def params_to_arrays(params: dict) -> dict:
    """A model's unconstrained parameters as ``params/<name>`` arrays for its saved file."""
    return {f"params/{k}": np.asarray(v) for k, v in params.items()}


def params_from_arrays(arrays) -> dict:
    """The inverse of :func:`params_to_arrays`; non-finite parameters are an error."""
    params = {k.split("/", 1)[1]: np.asarray(v) for k, v in arrays.items()
              if k.startswith("params/")}
    if not all(np.isfinite(v).all() for v in params.values()):
        raise ValueError("non-finite parameters")
    return params


def _preprocessing(spec) -> Preprocessing:
    """A fresh Preprocessing from a method name, a dict (as saved) or a Preprocessing."""
    if isinstance(spec, str):
        return Preprocessing(spec)
    if isinstance(spec, dict):
        return Preprocessing.from_dict(spec)
    if isinstance(spec, Preprocessing):
        return Preprocessing(**spec.to_dict())
    raise WifiSlamError(f"preprocessing must be a method name or a Preprocessing, got {spec!r}")


class LatentModel:
    """Base class: settings in the constructor, ``fit(trace)`` returns self (scikit-learn style)."""

    method: str = "latent"
    #: the APs heard in fewer training scans than this are dropped before fitting
    min_ap_scans: int = 1

    # ------------------------------------------------------------------ settings
    @classmethod
    def _param_names(cls) -> list[str]:
        """Constructor argument names, following ``**kwargs`` up the class hierarchy."""
        names: list[str] = []
        for klass in cls.__mro__:
            init = klass.__dict__.get("__init__")
            if init is None:
                continue
            params = list(inspect.signature(init).parameters.values())[1:]
            names += [p.name for p in params
                      if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL) and p.name not in names]
            if not any(p.kind == p.VAR_KEYWORD for p in params):
                break
        return names

    def get_params(self) -> dict:
        """The constructor settings, JSON-serialisable (scikit-learn style; no callback)."""
        out = {k: getattr(self, k) for k in self._param_names() if k != "callback"}
        if "preprocessing" in out:
            out["preprocessing"] = _preprocessing(out["preprocessing"]).to_dict()
        if "init" in out and not isinstance(out["init"], str):  # an array of starting points
            out["init"] = np.asarray(out["init"], dtype=float).tolist()
        return out

    # ------------------------------------------------------------------ data
    def _fit_preprocessing(self, trace: ScanTrace) -> PreparedData:
        if not isinstance(trace, ScanTrace):
            raise WifiSlamError(f"fit expects a ScanTrace, got {type(trace).__name__}")
        trace = trace.select_aps(min_scans=self.min_ap_scans)
        self.ap_ids_ = list(trace.ap_ids)
        self.preprocessing_ = _preprocessing(self.preprocessing).fit(trace.rssi)
        self.train_positions_ = None if trace.positions is None else np.array(trace.positions)
        self.train_times_ = np.array(trace.times)
        self.train_segment_ = np.array(trace.segment)
        self.train_segment_names_ = list(trace.segment_names)
        self.train_name_ = trace.name
        prep = self._prepare(trace)
        self._train_signals = prep.Y
        return prep

    def _prepare(self, trace: ScanTrace, warn: bool = False) -> PreparedData:
        known = set(self.ap_ids_)
        unknown = sum(1 for a in trace.ap_ids if a not in known)
        aligned = trace.select_aps(self.ap_ids_)
        heard = aligned.heard
        no_overlap = ~heard.any(axis=1)
        if warn and unknown:
            warnings.warn(
                f"{unknown} of {trace.n_aps} APs in '{trace.name}' are unknown to the model and ignored",
                stacklevel=3,
            )
        if warn and no_overlap.any():
            warnings.warn(
                f"{int(no_overlap.sum())} scans of '{trace.name}' share no AP with the model; "
                "they are left unplaced",
                stacklevel=3,
            )
        Y = self.preprocessing_.transform(aligned.rssi)
        return PreparedData(Y, heard, np.array(trace.times), np.array(trace.segment), unknown, no_overlap)

    # ------------------------------------------------------------------ to override
    def fit(self, trace: ScanTrace) -> "LatentModel":  # pragma: no cover - abstract
        raise NotImplementedError

    def _infer(self, data: PreparedData) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        """Latent mean and variance (k, q) of new scans."""
        raise NotImplementedError

    # ------------------------------------------------------------------ persistence
    def save(self, path):
        """Save to ``path`` (folder or .npz/.json path); see :mod:`wifislam.models.persistence`."""
        from .persistence import save_model

        return save_model(self, path)

    def _save_state(self) -> tuple[dict, dict]:
        """(arrays, metadata) that :meth:`_load_state` turns back into this model."""
        arrays = {
            "latent_mean": self.latent_mean_,
            "latent_var": self.latent_var_,
            "relevance": np.asarray(self.relevance_, float),
            "train_times": self.train_times_,
            "train_segment": self.train_segment_,
            "train_signals": self._train_signals,
        }
        if self.train_positions_ is not None:
            arrays["train_positions"] = self.train_positions_
        fr = self.fit_result_
        meta = {
            "settings": self.get_params(),
            "ap_ids": list(self.ap_ids_),
            "preprocessing": self.preprocessing_.to_dict(),
            "train_name": self.train_name_,
            "train_segment_names": list(self.train_segment_names_),
            "fit": {
                "objective_history": [float(v) for v in fr.objective_history],
                "n_iter": int(fr.n_iter),
                "wall_time": float(fr.wall_time),
                "converged": bool(fr.converged),
                "message": str(fr.message),
                "jitter_multiplier": float(fr.jitter_multiplier),
                "noise_release": getattr(fr, "noise_release", None),
            },
        }
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays: dict, meta: dict):
        from .fitting import FitResult

        settings = dict(meta["settings"])
        model = cls(**settings)
        model.ap_ids_ = list(meta["ap_ids"])
        model.preprocessing_ = Preprocessing.from_dict(meta["preprocessing"])
        model.train_name_ = meta.get("train_name", "")
        model.train_segment_names_ = list(meta.get("train_segment_names", []))
        model.latent_mean_ = np.asarray(arrays["latent_mean"], float)
        model.latent_var_ = np.asarray(arrays["latent_var"], float)
        model.relevance_ = np.asarray(arrays["relevance"], float)
        model.train_times_ = np.asarray(arrays["train_times"], float)
        model.train_segment_ = np.asarray(arrays["train_segment"], np.int64)
        model._train_signals = np.asarray(arrays["train_signals"], float)
        model.train_positions_ = (
            np.asarray(arrays["train_positions"], float) if "train_positions" in arrays else None
        )
        f = meta["fit"]
        model.fit_result_ = FitResult(params={}, objective_history=list(f["objective_history"]),
                                      n_iter=f["n_iter"], wall_time=f["wall_time"],
                                      converged=f["converged"], message=f["message"],
                                      jitter_multiplier=f.get("jitter_multiplier", 1.0),
                                      noise_release=f.get("noise_release"))
        if model.latent_mean_.shape[0] != model._train_signals.shape[0]:
            raise ValueError("latent points and training signals differ in length")
        if model._train_signals.shape[1] != len(model.ap_ids_):
            raise ValueError("AP list and training signals differ in width")
        return model

    # ------------------------------------------------------------------ shared behaviour
    def _check_fitted(self):
        if not hasattr(self, "latent_mean_"):
            raise WifiSlamError(f"this {type(self).__name__} is not fitted yet; call fit(trace) first")

    @property
    def latent_dim_(self) -> int:
        return self.latent_mean_.shape[1]

    @property
    def map_relevance_(self) -> np.ndarray:
        """(q,) variance of the training latent means in the model's metric, per dimension."""
        spread = np.var(np.asarray(self.latent_mean_, float), axis=0)
        return np.maximum(np.asarray(self.relevance_, float), 0.0) * spread

    @property
    def map_dims_(self) -> tuple[int, int]:
        """The two map dimensions: the largest :attr:`map_relevance_`, then the second largest."""
        order = self.relevance_order_
        return (int(order[0]), int(order[1])) if len(order) > 1 else (0, 0)

    @property
    def relevance_order_(self) -> np.ndarray:
        """Latent dimensions ordered by decreasing :attr:`map_relevance_` (ties: lower index)."""
        return np.argsort(-self.map_relevance_, kind="stable")

    def latent_map(self, latent=None, metric: bool = False) -> np.ndarray:
        """(n, 2) map coordinates: the two map dimensions (:attr:`map_dims_`) of ``latent`` (default:
        the training scans).

        By default the raw latent values. With ``metric`` each is multiplied by its metric weight
        (``1 / lengthscale`` for the GP models): the coordinates in which the kernel measures
        distance, so that the map's proportions are the model's own rather than the prior's
        (whose unit variance per dimension favours round maps).
        """
        latent = self.latent_mean_ if latent is None else np.asarray(latent)
        i, j = self.map_dims_
        out = latent[:, [i, j]]
        return out * self.metric_weights()[[i, j]] if metric else out

    def metric_weights(self) -> np.ndarray:
        """Per-dimension weights of the localization metric (default: sqrt(relevance))."""
        return np.sqrt(np.maximum(np.asarray(self.relevance_, float), 0.0))

    def transform(self, trace: ScanTrace) -> tuple[np.ndarray, np.ndarray]:
        """Infer q(x*) for every scan of ``trace``: (mean (k, q), var (k, q))."""
        self._check_fitted()
        return self._infer(self._prepare(trace))

    def localize(self, trace: ScanTrace) -> Localization:
        """Place every scan of ``trace`` (see the module docstring for the protocol)."""
        self._check_fitted()
        data = self._prepare(trace, warn=True)
        mean, var = self._infer(data)
        placed = ~data.no_overlap
        w = self.metric_weights()
        d = (((mean[:, None, :] - self.latent_mean_[None, :, :]) * w) ** 2).sum(-1)
        nearest = np.where(placed, np.argmin(d, axis=1), -1)
        if self.train_positions_ is not None:
            pos = self.train_positions_[np.maximum(nearest, 0)]
            source = "nearest training scan's ground truth"
        else:
            pos = self.latent_map(mean)
            source = "latent map coordinates"
        pos = np.where(placed[:, None], pos, np.nan)
        mean = np.where(placed[:, None], mean, np.nan)
        var = np.where(placed[:, None], var, np.nan)
        return Localization(
            latent_mean=mean,
            latent_var=var,
            nearest_scan=nearest,
            positions=pos,
            positions_true=None if trace.positions is None else np.array(trace.positions),
            placed=placed,
            position_source=source,
        )
