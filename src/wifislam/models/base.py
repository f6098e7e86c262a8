"""What every latent-variable WiFi-SLAM model shares: data preparation and localization.

A model is fitted on one :class:`~wifislam.data.ScanTrace` (several walks are segments of one
trace, see :func:`wifislam.concatenate`) without using its ground truth, and keeps:

* ``ap_ids_``: the APs it was trained on; ``preprocessing_``: how RSSI became signals;
* ``latent_mean_`` (n, q), ``latent_var_`` (n, q): the training scans' latent points;
* ``relevance_`` (q,): how much each latent dimension matters (ARD weight 1 / lengthscale^2 for
  GP models), the weight of its squared differences in the localization metric;
* ``map_relevance_`` (q,): how much each dimension spreads the training scans in that metric,
  ``relevance_ * var(latent_mean_[:, d])``; ``map_dims_``: the two dimensions with the largest, the
  2-D map. (An ARD weight alone can be large for a dimension the latent points hardly use: seen at
  q = 10 with the dynamics prior, where on one of two simulated floors the two largest ARD weights
  gave a map with twice the trajectory error, 13.2 vs 6.6 m.)
* ``train_signals_`` (n, p): the training scans' signals (preprocessed, in ``ap_ids_`` order);
* ``train_positions_``: the training scans' ground truth *for evaluation only* (None if absent);
* ``train_scan_hashes_`` (n,): each training scan's content hash (:func:`scan_hashes`), that
  tells a training scan in any file (:func:`wifislam.evaluation.overlap.training_overlap`); None
  for a model saved without them;
* ``degenerate_``: why the map is degenerate (:func:`map_collapse`: nearly every scan in one
  spot), or None; ``fit`` warns with it.

Every model follows scikit-learn's estimator contract (:class:`sklearn.base.BaseEstimator`): the
constructor only stores its arguments, ``get_params`` / ``set_params`` / ``clone`` / ``repr`` are
scikit-learn's, and ``fit(trace, *, anchors=None, checkpoint=None, should_stop=None,
resume=None, callback=None)`` returns self. ``fit`` works on a fresh copy of the model and only replaces the fitted attributes once the
new fit succeeded, so a failed refit leaves the previous fit as it was, and a successful one
leaves nothing of an earlier fit. A method that needs a fit raises
:class:`~wifislam.errors.NotFittedError` before it.

Localization follows the protocol of the DGLVM paper's section 5: a new scan's latent point is
matched to the nearest training latent point, and that training scan's position is the estimate.
Distances are measured in the model's own metric, ``d^2 = sum_d w_d (a_d - b_d)^2`` with the
weights of :meth:`LatentModel.metric_weights` (for the GP models ``w_d = 1 / lengthscale_d^2``, so
that irrelevant dimensions do not swamp the map ones); the search is
:func:`.neighbours.nearest_points`, whose ``metric_weights`` mean the same as those of
:func:`wifislam.evaluation.metrics.nearest_neighbour_positions`.
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np
from sklearn.base import BaseEstimator
from threadpoolctl import threadpool_limits

from ..data.preprocess import Preprocessing
from ..data.trace import ScanTrace
from ..errors import NotFittedError, WifiSlamError
from .collapse import COLLAPSE_METRES, COLLAPSE_RELATIVE, COLLAPSE_SHARE, map_collapse
from .localization import Localization
from .neighbours import nearest_points
from .prepared import PreparedData, check_signals_differ, scan_hashes

__all__ = ["LatentModel", "Localization", "PreparedData", "check_fitted", "map_collapse",
           "scan_hashes",
           "COLLAPSE_RELATIVE", "COLLAPSE_METRES", "COLLAPSE_SHARE"]

def check_fitted(model, attribute: str, what: str = "fit(trace)") -> None:
    """Raise :class:`~wifislam.errors.NotFittedError` unless ``model`` has ``attribute``."""
    if attribute not in vars(model):
        raise NotFittedError(f"this {type(model).__name__} is not fitted yet; call {what} first")


def _preprocessing(spec) -> Preprocessing:
    """A fresh Preprocessing from a method name, a dict (as saved) or a Preprocessing."""
    if isinstance(spec, str):
        return Preprocessing(spec)
    if isinstance(spec, dict):
        return Preprocessing.from_dict(spec)
    if isinstance(spec, Preprocessing):
        return Preprocessing(**spec.to_dict())
    raise WifiSlamError(f"preprocessing must be a method name or a Preprocessing, got {spec!r}")


class LatentModel(BaseEstimator):
    """Base class: settings in the constructor, ``fit(trace)`` returns self (scikit-learn style).

    Subclasses implement :meth:`_fit` (on a fresh instance: it may set attributes as it goes),
    :meth:`_infer`, and extend :meth:`_validate_params`, :meth:`_save_state` and
    :meth:`_load_state`.
    """

    method: str = "latent"
    #: whether ``fit(..., resume=progress)`` can continue an interrupted fit (a
    #: :class:`~.fit.records.FitProgress` from its ``checkpoint`` callback)
    supports_resume: bool = False
    #: whether :meth:`fit` calls its ``callback`` (the models fitted by an iterative solver)
    supports_callback: bool = False
    #: whether :meth:`fit` takes ``anchors`` (known positions in the building's frame), with
    #: settings that give a map in metres (:attr:`takes_anchors`)
    supports_anchors: bool = False
    #: the APs heard in fewer training scans than this are dropped before fitting
    min_ap_scans: int = 1

    # ------------------------------------------------------------------ settings
    @classmethod
    def _settings_order(cls) -> list[str]:
        """Constructor argument names in signature order (scikit-learn's are sorted)."""
        if cls.__init__ is object.__init__:
            return []
        return [p for p in inspect.signature(cls.__init__).parameters if p != "self"]

    def settings_json(self) -> dict:
        """The constructor settings in JSON form, as ``model.json`` records them: the
        preprocessing as its dict, an init array as nested lists."""
        out = {k: getattr(self, k) for k in self._settings_order()}
        if "preprocessing" in out and out["preprocessing"] != "auto":
            out["preprocessing"] = _preprocessing(out["preprocessing"]).to_dict()
        if "init" in out and not isinstance(out["init"], str):  # an array of starting points
            out["init"] = np.asarray(out["init"], dtype=float).tolist()
        if out.get("floor_plan") is not None:
            from ..walks.floor_plan import plan_path

            out["floor_plan"] = plan_path(out["floor_plan"])
        return out

    @classmethod
    def _settings_from_json(cls, settings: dict) -> dict:
        """The inverse of :meth:`settings_json`: constructor arguments (a preprocessing that is
        its method's default as the method name, an init array as an array)."""
        out = dict(settings)
        pre = out.get("preprocessing")
        if isinstance(pre, dict):
            spec = Preprocessing.from_dict(pre)
            out["preprocessing"] = spec.method if spec == Preprocessing(spec.method) else spec
        if "init" in out and not isinstance(out["init"], str):
            out["init"] = np.asarray(out["init"], dtype=float)
        return out

    def _validate_params(self) -> None:
        """Raise :class:`~wifislam.errors.WifiSlamError` for a bad setting (before any fitting)."""
        if "preprocessing" in self._get_param_names():
            _preprocessing(self._resolved_preprocessing())

    def _resolved_preprocessing(self, n_aps: int | None = None, n_scans: int | None = None):
        """The preprocessing a fit of ``n_aps`` APs and ``n_scans`` scans uses: the
        ``preprocessing`` setting, with
        ``"auto"`` (a model's choice by its other settings and the data) as "uw-classic" unless
        the model says otherwise."""
        spec = getattr(self, "preprocessing", "uw-classic")
        return "uw-classic" if isinstance(spec, str) and spec == "auto" else spec

    @property
    def map_in_metres(self) -> bool:
        """Whether these settings give a latent map that is the floor in metres: a model with
        ``odometry=True`` (the DGLVM / Bayesian GPLVM fused with PDR); the pose graph
        (:class:`~.graphslam.GraphSLAM`) always."""
        return bool(getattr(self, "odometry", False))

    @property
    def takes_anchors(self) -> bool:
        """Whether :meth:`fit` takes ``anchors`` with these settings: the model supports them
        (:attr:`supports_anchors`) and its map is in metres (:attr:`map_in_metres`)."""
        return bool(self.supports_anchors and self.map_in_metres)

    # ------------------------------------------------------------------ fitting
    def fit(self, trace: ScanTrace, *, anchors=None, checkpoint=None, should_stop=None,
            resume=None, callback=None):
        """Fit on the scans of ``trace`` (its ground truth is ignored). Returns self.

        anchors : optional :class:`~wifislam.data.anchors.Anchors`, a few known positions, for
            the models that take them with their settings (:attr:`takes_anchors`: the DGLVM /
            Bayesian GPLVM with ``odometry=True``, the pose graph ``graphslam``): each ties its
            scan's latent position to its building coordinates, so that the map comes out in the
            building's frame; others raise :class:`~wifislam.errors.WifiSlamError`

        checkpoint : called with a :class:`~.fit.records.FitProgress` after every iteration, by the
            models that iterate (ignored by closed-form ones)
        should_stop : polled after every iteration; True ends the fit early (not converged)
        callback : ``callback(iteration, objective)`` after every iteration (a progress bar), by
            the models with :attr:`supports_callback` (ignored by the others)
        resume : a :class:`~.fit.records.FitProgress` of an interrupted fit of the same data and
            settings, for the models with :attr:`supports_resume`; others raise
            :class:`~wifislam.errors.WifiSlamError`

        The settings and the trace are checked first; the fit itself runs on a fresh copy of
        the model, whose attributes replace this model's fitted ones only when it succeeded.
        """
        return self._fit_with(trace, {"anchors": anchors}, checkpoint=checkpoint,
                              should_stop=should_stop, resume=resume, callback=callback)

    def _fit_with(self, trace: ScanTrace, inputs: dict, *, checkpoint=None, should_stop=None,
                  resume=None, callback=None):
        """:meth:`fit` with its inputs besides the trace (``anchors``, and for the estimators that
        take more, e.g. the DGLVM's ``odometry``) as keyword arguments of :meth:`_fit`; an input
        that is None is not passed."""
        anchors = inputs.get("anchors")
        if resume is not None and not self.supports_resume:
            raise WifiSlamError(f"{type(self).__name__} cannot resume an interrupted fit; "
                                "fit it again without resume")
        if anchors is not None and not self.takes_anchors:
            raise WifiSlamError(f"{type(self).__name__} takes no anchors: they need a map in "
                                "metres (bgplvm or dglvm with odometry=True, or graphslam)")
        self._validate_params()
        if not isinstance(trace, ScanTrace):
            raise WifiSlamError(f"fit expects a ScanTrace, got {type(trace).__name__}")
        work = type(self)(**self.get_params(deep=False))
        extra = {k: v for k, v in inputs.items() if v is not None}  # only models that take them
        if callback is not None and self.supports_callback:
            extra["callback"] = callback
        with threadpool_limits(1):  # one BLAS thread: the same result whatever the machine's
            work._fit(trace, checkpoint=checkpoint, should_stop=should_stop, resume=resume,
                      **extra)
        #: why the fitted map is degenerate (:func:`map_collapse`), or None
        work.degenerate_ = map_collapse(work.latent_mean_, work.map_in_metres)
        if work.degenerate_:
            warnings.warn(f"{type(self).__name__} on '{trace.name}': {work.degenerate_}",
                          stacklevel=3)
        self._reset_fitted()
        params = set(self._get_param_names())
        vars(self).update({k: v for k, v in vars(work).items() if k not in params})
        return self

    def _fit(self, trace: ScanTrace, *, checkpoint, should_stop, resume) -> None:
        """Fit this (fresh) instance; set the fitted attributes."""
        raise NotImplementedError  # pragma: no cover

    def _reset_fitted(self) -> None:
        """Remove every fitted attribute (everything but the constructor settings)."""
        params = set(self._get_param_names())
        for k in [k for k in vars(self) if k not in params]:
            delattr(self, k)

    def __sklearn_is_fitted__(self) -> bool:
        return "latent_mean_" in vars(self)

    def _check_fitted(self) -> None:
        check_fitted(self, "latent_mean_")

    # ------------------------------------------------------------------ data
    def _fit_preprocessing(self, trace: ScanTrace) -> PreparedData:
        n_aps = trace.n_aps
        trace = trace.select_aps(min_scans=self.min_ap_scans)
        #: APs of the training trace dropped as heard in fewer than ``min_ap_scans`` scans
        self.n_aps_dropped_ = n_aps - trace.n_aps
        if self.n_aps_dropped_ and self.min_ap_scans > 1:
            warnings.warn(f"dropped {self.n_aps_dropped_:,} of {n_aps:,} APs heard in fewer than "
                          f"{self.min_ap_scans} training scans (min_ap_scans)", stacklevel=3)
        self.ap_ids_ = list(trace.ap_ids)
        self.preprocessing_ = _preprocessing(
            self._resolved_preprocessing(trace.n_aps, trace.n_scans)).fit(trace.rssi)
        self.train_positions_ = None if trace.positions is None else np.array(trace.positions)
        self.train_times_ = np.array(trace.times)
        self.train_segment_ = np.array(trace.segment)
        self.train_segment_names_ = list(trace.segment_names)
        self.train_name_ = trace.name
        self.train_scan_hashes_ = scan_hashes(trace.rssi, trace.times)  # in ap_ids_ order
        prep = self._prepare(trace)
        check_signals_differ(trace, prep.Y, self.preprocessing_)
        self.train_signals_ = prep.Y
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
            "train_signals": self.train_signals_,
        }
        if self.train_positions_ is not None:
            arrays["train_positions"] = self.train_positions_
        if getattr(self, "train_scan_hashes_", None) is not None:
            arrays["train_scan_hashes"] = np.asarray(self.train_scan_hashes_, np.int64)
        fr = self.fit_result_
        meta = {
            "settings": self.settings_json(),
            "ap_ids": list(self.ap_ids_),
            "preprocessing": self.preprocessing_.to_dict(),
            "train_name": self.train_name_,
            "train_segment_names": list(self.train_segment_names_),
            "degenerate": getattr(self, "degenerate_", None),
            "plan_registration": getattr(self, "plan_registration_", None),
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
        from .fit.records import FitResult

        model = cls(**cls._settings_from_json(meta["settings"]))
        model.ap_ids_ = list(meta["ap_ids"])
        model.preprocessing_ = Preprocessing.from_dict(meta["preprocessing"])
        model.train_name_ = meta.get("train_name", "")
        model.train_segment_names_ = list(meta.get("train_segment_names", []))
        model.degenerate_ = meta.get("degenerate")
        if meta.get("plan_registration") is not None:
            model.plan_registration_ = dict(meta["plan_registration"])
        model.latent_mean_ = np.asarray(arrays["latent_mean"], float)
        model.latent_var_ = np.asarray(arrays["latent_var"], float)
        model.relevance_ = np.asarray(arrays["relevance"], float)
        model.train_times_ = np.asarray(arrays["train_times"], float)
        model.train_segment_ = np.asarray(arrays["train_segment"], np.int64)
        model.train_signals_ = np.asarray(arrays["train_signals"], float)
        model.train_positions_ = (
            np.asarray(arrays["train_positions"], float) if "train_positions" in arrays else None
        )
        model.train_scan_hashes_ = (np.asarray(arrays["train_scan_hashes"], np.int64)
                                    if "train_scan_hashes" in arrays else None)
        f = meta["fit"]
        model.fit_result_ = FitResult(params={}, objective_history=list(f["objective_history"]),
                                      n_iter=f["n_iter"], wall_time=f["wall_time"],
                                      converged=f["converged"], message=f["message"],
                                      jitter_multiplier=f.get("jitter_multiplier", 1.0),
                                      noise_release=f.get("noise_release"))
        if model.latent_mean_.shape[0] != model.train_signals_.shape[0]:
            raise ValueError("latent points and training signals differ in length")
        if model.train_signals_.shape[1] != len(model.ap_ids_):
            raise ValueError("AP list and training signals differ in width")
        return model

    # ------------------------------------------------------------------ shared behaviour
    @property
    def latent_dim_(self) -> int:
        self._check_fitted()
        return self.latent_mean_.shape[1]

    @property
    def map_relevance_(self) -> np.ndarray:
        """(q,) variance of the training latent means in the model's metric, per dimension."""
        self._check_fitted()
        spread = np.var(np.asarray(self.latent_mean_, float), axis=0)
        return np.maximum(np.asarray(self.relevance_, float), 0.0) * spread

    @property
    def map_dims_(self) -> tuple[int, int]:
        """The two map dimensions: the largest :attr:`map_relevance_`, then the second largest; for
        a map in metres (:attr:`map_in_metres`: x, y of the floor, or of the building with
        anchors) always ``(0, 1)``, so that ``latent.csv``'s z1, z2 and every figure are x, y."""
        self._check_fitted()
        if self.map_in_metres and np.shape(self.latent_mean_)[1] >= 2:
            return (0, 1)
        order = self.relevance_order_
        return (int(order[0]), int(order[1])) if len(order) > 1 else (0, 0)

    @property
    def relevance_order_(self) -> np.ndarray:
        """Latent dimensions ordered by decreasing :attr:`map_relevance_` (ties: lower index)."""
        return np.argsort(-self.map_relevance_, kind="stable")

    @property
    def column_order_(self) -> np.ndarray:
        """The order of the latent dimensions in every output (``latent.csv``'s z1..zq, the
        localization CSV, the figures): the two map dimensions (:attr:`map_dims_`) first, then
        the others by decreasing relevance. For a latent map this is :attr:`relevance_order_`;
        for a map in metres it is x, y as the model holds them (swapping the two would mirror
        the map)."""
        i, j = self.map_dims_
        order = self.relevance_order_
        if i == j:
            return order
        return np.array([i, j] + [int(d) for d in order if d not in (i, j)], dtype=int)

    @property
    def allows_mirror(self) -> bool:
        """Whether the map may be scored after a reflection: True for a latent map (defined up to
        rotation and mirroring), False for a map in metres (:attr:`map_in_metres`), which has
        the floor's handedness."""
        return not self.map_in_metres

    @property
    def frame_source_(self) -> str | None:
        """What put the map in the building's frame ("anchors": known positions given to
        ``fit``; "floor plan": the fit registered it onto a floor plan, :attr:`plan_registration_`),
        or None."""
        if getattr(self, "plan_registration_", None) is not None:
            return "floor plan"
        odo = getattr(self, "odometry_", None)
        return "anchors" if odo is not None and odo.n_anchors else None

    @property
    def anchored_(self) -> bool:
        """True when the map is in the building's frame (:attr:`frame_source_`): its
        coordinates are then positions, with no alignment."""
        return bool(self.map_in_metres and self.frame_source_)

    def latent_map(self, latent=None, metric: bool = False) -> np.ndarray:
        """(n, 2) map coordinates: the two map dimensions (:attr:`map_dims_`) of ``latent`` (default:
        the training scans).

        By default the raw latent values. With ``metric`` each is multiplied by the square root
        of its metric weight (``1 / lengthscale`` for the GP models): the coordinates in which the
        kernel measures distance, so that the map's proportions are the model's own rather than
        the prior's (whose unit variance per dimension favours round maps).
        """
        self._check_fitted()
        latent = self.latent_mean_ if latent is None else np.asarray(latent)
        i, j = self.map_dims_
        out = latent[:, [i, j]]
        return out * np.sqrt(self.metric_weights())[[i, j]] if metric else out

    def metric_weights(self) -> np.ndarray:
        """(q,) weights of the squared differences in the localization metric,
        ``d^2 = sum_d w_d (a_d - b_d)^2`` (the meaning of ``metric_weights`` in
        :func:`~wifislam.evaluation.metrics.nearest_neighbour_positions`); default: the
        relevance, ``1 / lengthscale^2`` for the GP models (see :mod:`.neighbours`)."""
        self._check_fitted()
        return np.maximum(np.asarray(self.relevance_, float), 0.0)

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
        nearest = np.full(len(placed), -1, dtype=np.intp)
        if placed.any():
            nearest[placed] = nearest_points(self.latent_mean_, mean[placed],
                                             self.metric_weights())
        if self.anchored_:  # the map is in the building's frame already
            pos = self.latent_map(mean)
            source = f"map coordinates (the building's frame, by its {self.frame_source_})"
        elif self.train_positions_ is not None:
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
