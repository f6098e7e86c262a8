"""What the two GP latent models share: the parameter table, back constraints, signal prediction,
the saved GP state.

Both :class:`~.dglvm.DGLVM` (a Bayesian GPLVM: q(X) Gaussian) and
:class:`~.map_gplvm.GPLVMWiFiSLAM` (a MAP GPLVM: X a point) model every AP's signal as a GP over
the latent space with the RBF-ARD kernel (DGLVM paper eq. 3), and optimise unconstrained
parameters with L-BFGS. :data:`.gp.parameters.PARAMS` says how each named parameter is
constrained; a model's unpacking is :func:`.gp.parameters.constrain` plus what is its own
(back-constrained means, a held noise variance, tied length scales).

Fitted attributes of both: ``params_`` (the unconstrained optimum), ``kernel_variance_``,
``lengthscales_``, ``noise_variance_``, ``inducing_`` (None for the exact MAP GP),
``timescale_`` (None without the dynamics prior), ``back_constraint_`` (None without back
constraints), ``terms_``, ``effective_jitter_``.
"""

from __future__ import annotations

import numpy as np

from ..errors import WifiSlamError
from .back_constraints import KernelBackConstraint
from .base import LatentModel
from .constants import NOISE_FLOOR

__all__ = ["GPLatentModel", "params_to_arrays", "params_from_arrays", "initial_variances",
           "MIN_SIGNAL_SPREAD"]


#: a signal variance (model units) at or below this is a zero spread: constant signals, whose
#: computed variance is rounding error
MIN_SIGNAL_SPREAD = 1e-12


def initial_variances(spread: float, noise_of) -> tuple[float, float]:
    """The starting (kernel variance, noise variance) for signals of variance ``spread``.

    The kernel variance is ``spread``, or 1 (the preprocessing's unit) where ``spread`` is not
    finite or at most :data:`MIN_SIGNAL_SPREAD`; the noise variance is ``noise_of(variance)``
    (a model's own ratio), kept above twice :data:`~.constants.NOISE_FLOOR` so that its positive
    transform can be inverted. Neither bound moves a start computed from signals that vary.
    """
    spread = float(spread)
    variance = spread if np.isfinite(spread) and spread > MIN_SIGNAL_SPREAD else 1.0
    return variance, max(float(noise_of(variance)), 2.0 * NOISE_FLOOR)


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


class GPLatentModel(LatentModel):
    """Base of the GP latent models (see the module docstring)."""

    #: the scalar results saved in ``model.json``'s "model" block, in order: (name, type); each
    #: is the attribute ``name + "_"``
    _saved_results: tuple = ()

    def _validate_params(self):
        """The settings every GP latent model has: q and m at least 1."""
        super()._validate_params()
        if int(self.latent_dim) < 1:
            raise WifiSlamError(f"latent_dim must be >= 1, got {self.latent_dim}")
        if int(self.num_inducing) < 1:
            raise WifiSlamError(f"num_inducing must be >= 1, got {self.num_inducing}")

    # ------------------------------------------------------------------ fitting
    def _fit_back_constraint(self, Y) -> np.ndarray | None:
        """Set ``back_constraint_`` (None without back constraints); its features K (n, n)."""
        if not self.back_constraints:
            self.back_constraint_ = None
            return None
        self.back_constraint_ = KernelBackConstraint().fit(Y)
        return self.back_constraint_.features(Y)

    # ------------------------------------------------------------------ prediction
    def _predict_f(self, X) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - abstract
        """Predictive mean (k, p) and variance of the latent signal f (model units) at X."""
        raise NotImplementedError

    def predict_signal(self, X, dbm: bool = True):
        """Predictive mean and standard deviation of every AP's reading at latent points X (k, q).

        With ``dbm`` the values are in dBm (through the inverse preprocessing), else model units.
        The standard deviation includes the measurement noise.
        """
        self._check_fitted()
        X = np.asarray(X, float)
        if X.ndim != 2 or X.shape[1] != self.latent_dim_:
            raise WifiSlamError(f"X must be (k, {self.latent_dim_}), got {X.shape}")
        mean, var = self._predict_f(X)
        std = np.sqrt(np.asarray(var) + self.noise_variance_) * np.ones_like(mean)
        if dbm:
            mean = self.preprocessing_.inverse_transform(mean)
            std = std * self.preprocessing_.dbm_scale()
        return mean, std

    # ------------------------------------------------------------------ persistence
    def _save_state(self):
        arrays, meta = super()._save_state()
        arrays.update(params_to_arrays(self.params_))
        arrays["lengthscales"] = self.lengthscales_
        for name in ("inducing", "timescale"):
            if getattr(self, name + "_") is not None:
                arrays[name] = getattr(self, name + "_")
        bc = self.back_constraint_
        meta["model"] = {name: getattr(self, name + "_") for name, _ in self._saved_results}
        meta["model"]["back_constraint_width"] = None if bc is None else bc.width_
        return arrays, meta

    @classmethod
    def _load_state(cls, arrays, meta):
        model = super()._load_state(arrays, meta)
        m = meta["model"]
        model.params_ = params_from_arrays(arrays)
        model.lengthscales_ = np.asarray(arrays["lengthscales"], float)
        for name in ("inducing", "timescale"):
            setattr(model, name + "_",
                    np.asarray(arrays[name], float) if name in arrays else None)
        for name, kind in cls._saved_results:
            setattr(model, name + "_", kind(m[name]))
        model.back_constraint_ = None
        if m.get("back_constraint_width") is not None:
            model.back_constraint_ = KernelBackConstraint(
                width_=float(m["back_constraint_width"]), Y_train_=model.train_signals_)
        return model
