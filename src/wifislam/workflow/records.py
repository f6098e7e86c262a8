"""Typed records of what the package writes as JSON, written and read from this one place.

============================  =====================================================================
record                        file, and who writes it
============================  =====================================================================
:class:`FitSummary`           ``fit.json``: :func:`wifislam.workflow.outputs.write_fit_outputs`
:class:`Evaluation`           ``evaluation.json``: :func:`wifislam.workflow.evaluate.evaluate`
:class:`ExperimentResults`    ``results.json``: :func:`wifislam.workflow.experiment.run_experiment`
============================  =====================================================================

Each record has ``to_dict()`` (the JSON object, key for key as written), ``from_dict(d)``
(tolerant: a key that is absent, e.g. in a file of an older version, reads as its default; keys
the record does not know are kept in ``extra``), ``write(path)`` (atomic) and ``read(path)``.
The HTML report reads these records, so a key renamed here is renamed for writer and reader alike.

Error blocks (``nn_error_m``, ``ate_m``, ...) stay small dictionaries: ``{"rmse", "mean",
"median", "p90", ...}`` in metres, as :func:`wifislam.evaluation.error_stats` gives them.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, ClassVar

from ..errors import WifiSlamError
from ..io import write_json

__all__ = ["FitSummary", "Evaluation", "ExperimentResults", "Record", "SETTLED_CHANGE"]

#: a relative objective change over the last 50 iterations below this counts as settled
SETTLED_CHANGE = 1e-4


class Record:
    """Shared JSON behaviour of the records (a mixin for dataclasses)."""

    #: the file name the record is usually written to
    FILE: ClassVar[str] = ""

    def to_dict(self) -> dict:
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "extra"}
        return {**out, **self.extra}

    @classmethod
    def from_dict(cls, data: Any):
        """The record of a parsed JSON object; missing keys take their defaults."""
        if not isinstance(data, dict):
            raise WifiSlamError(f"{cls.FILE or cls.__name__}: expected a JSON object, got "
                                f"{type(data).__name__}")
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
        known = {k: v for k, v in data.items() if k in names}
        extra = {k: v for k, v in data.items() if k not in names}
        return cls(**known, extra=extra)

    def write(self, path) -> Path:
        return write_json(path, self.to_dict())

    @classmethod
    def read(cls, path):
        """The record in the JSON file at ``path``; a :class:`WifiSlamError` naming the file when
        it cannot be read."""
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise WifiSlamError(f"{path}: cannot be read ({exc})") from None
        try:
            return cls.from_dict(data)
        except WifiSlamError as exc:
            raise WifiSlamError(f"{path}: {exc}") from None


@dataclasses.dataclass
class FitSummary(Record):
    """What a fit did, and the map it made (``fit.json``)."""

    FILE: ClassVar[str] = "fit.json"

    method: str | None = None
    settings: dict = dataclasses.field(default_factory=dict)
    #: the objective (ELBO for the Bayesian models) before the first iteration and after each
    elbo_history: list = dataclasses.field(default_factory=list)
    iterations: int | None = None
    #: the solver of a bgplvm/dglvm fit, "lbfgs" or "svi" (then ``iterations`` count epochs)
    solver: str | None = None
    max_iter: int | None = None
    wall_time_s: float | None = None
    converged: bool | None = None
    message: str | None = None
    #: |f_end - f_(end-50)| / max(|f_end|, 1): how much the objective still moved
    relative_change_last_50: float | None = None
    #: iteration at which a two-stage fit released the noise variance
    noise_release_iteration: int | None = None
    objective: float | None = None
    #: ScanTrace.summary() of the fitted scans
    data: dict = dataclasses.field(default_factory=dict)
    #: the model dimensions drawn as the map (0-based), and which one each latent.csv column is
    map_dims: list = dataclasses.field(default_factory=list)
    latent_columns: dict = dataclasses.field(default_factory=dict)
    #: ATE of the training map after similarity alignment: latent coordinates, kernel metric
    ate_m: dict | None = None
    ate_metric_m: dict | None = None
    #: "m" when the map is in metres (the odometry model), else None (latent units)
    latent_units: str | None = None
    #: a map in metres: its ATE after the best rigid transform, and with no alignment when
    #: anchors put it in the building's frame
    ate_rigid_m: dict | None = None
    ate_absolute_m: dict | None = None
    #: ``{"file", "count"}`` of the anchors the fit used
    anchors: dict | None = None
    #: walks joined into the main map by closures the map agrees with, the names of those
    #: not joined, of those not placed at all (sharing no strong AP with the map) and of those
    #: placed by the radio model alone (no closure the map agrees with ties them to another
    #: walk) (a map in metres of several walks; :mod:`~wifislam.evaluation.diagnosis`)
    walks_joined: int | None = None
    walks_not_joined: list | None = None
    walks_not_placed: list | None = None
    walks_placed_alone: list | None = None
    #: why the fitted map is degenerate (every scan in one spot), or None
    #: (:func:`~wifislam.models.base.map_collapse`)
    degenerate: str | None = None
    input_files: list = dataclasses.field(default_factory=list)
    fit_split: str | None = None
    #: e.g. "lap 1 of uw-floor: 215 of 394 scans"
    fit_scans: str | None = None
    preset: str | None = None
    walks: int | None = None
    extra: dict = dataclasses.field(default_factory=dict)

    def stop_note(self) -> str:
        """How the fit ended, in the words ``wifislam fit`` prints and the report shows.

        "converged" when the solver's test passed; for a stochastic (``svi``) fit, its message
        and why there is no convergence test; "not converged (message)" when too few
        iterations ran to measure the change; otherwise "stopped at the iteration limit" (or "at
        the time budget") with the objective's relative change over the last 50 iterations (or
        all of them, when fewer ran), called settled below
        :data:`SETTLED_CHANGE`, and otherwise the note that longer fits are available
        (``--max-iter``) but did not give better maps on the benchmark floors (README,
        "Defaults").
        """
        if self.converged:
            return "converged"
        change = self.relative_change_last_50
        msg = self.message
        if self.solver == "svi":  # an estimate per epoch, from minibatches: no convergence test
            return (f"{msg} (stochastic fit: the objective is a minibatch estimate per epoch; "
                    "--max-iter N runs N epochs)")
        if change is None or not (change == change):  # NaN: too few iterations to say
            return f"not converged ({msg})"
        span = min(50, len(self.elbo_history) - 1) if self.elbo_history else 50
        how = (f"the objective moved by {change:.1e} (relative) over the last "
               + (f"{span} iterations" if span != 1 else "iteration"))
        if "time budget" in str(msg):
            limit, more = "the time budget (--time-budget)", "--time-budget S runs longer"
        else:
            limit, more = "the iteration limit", "--max-iter N runs longer"
        if change < SETTLED_CHANGE:
            return f"stopped at {limit}; {how}: settled, more iterations change little"
        return (f"stopped at {limit}; {how}. Longer fits raise the ELBO further, but gave no "
                f"better maps on the benchmark floors (README, 'Defaults'); {more}")


@dataclasses.dataclass
class Evaluation(Record):
    """A fitted model's errors on a trace with ground truth (``evaluation.json``)."""

    FILE: ClassVar[str] = "evaluation.json"

    trace: str | None = None
    method: str | None = None
    n_scans: int | None = None
    n_placed: int | None = None
    #: scans of the trace that were training scans, left out of every metric
    n_training_scans_left_out: int = 0
    #: the paper's protocol: nearest training latent point's ground truth (None without it)
    nn_error_m: dict | None = None
    #: the trace's inferred 2-D latent trajectory after similarity alignment, and in the metric
    ate_m: dict | None = None
    ate_metric_m: dict | None = None
    train_ate_m: dict | None = None
    train_ate_metric_m: dict | None = None
    #: a map in metres: the localized scans' error in the map's own frame, and that frame
    #: (:func:`~wifislam.evaluation.scoring.map_position_error`)
    map_error_m: dict | None = None
    map_frame: str | None = None
    map_dims: list = dataclasses.field(default_factory=list)
    map_note: str | None = None
    warning: str | None = None
    extra: dict = dataclasses.field(default_factory=dict)

    def to_dict(self) -> dict:
        out = super().to_dict()
        if out.get("warning") is None:  # written only when there is one
            out.pop("warning", None)
        return out


@dataclasses.dataclass
class ExperimentResults(Record):
    """``wifislam reproduce``'s comparison (``results.json``).

    ``methods``: method key -> ``{"label", "label_free", "deterministic", "forward": {...},
    "reverse": {...}}``; each direction holds ``{"mean", "std", "runs"}`` blocks over the seeds
    (``nn_error_m``, ``nn_median_m``, ``nn_p90_m``, ``ate_train_m``, ``ate_train_metric_m``,
    ``ate_test_m``, ``corners_train_deg``, ``fit_time_s``, ...) and ``per_run``.
    """

    FILE: ClassVar[str] = "results.json"

    data: dict = dataclasses.field(default_factory=dict)
    settings: dict = dataclasses.field(default_factory=dict)
    methods: dict = dataclasses.field(default_factory=dict)
    total_time_s: float | None = None
    wifislam_version: str | None = None
    machine: dict = dataclasses.field(default_factory=dict)
    extra: dict = dataclasses.field(default_factory=dict)
