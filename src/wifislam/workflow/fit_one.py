"""One ``wifislam fit``: the steps behind the command, shared by ``wifislam fit`` and the tasks
of ``wifislam fit-many`` (:mod:`.fit_many`), so that both fit and write a run folder the same way.

A fit is three steps, each a function of what the one before returned:

1. :func:`prepare_fit` checks the run folder, loads the inputs, picks the scans to fit
   (:func:`fit_selection`), checks the settings against the method (:func:`fit_settings`) and
   makes the model: a :class:`FitJob`;
2. :meth:`FitJob.run` fits it (an optional per-iteration callback draws a progress bar);
3. :meth:`FitJob.write` writes the run folder through a staging folder
   (:func:`~wifislam.workflow.run_folder.staged_run`): the model, ``latent.csv``, ``fit.json``,
   the figures and, on request, ``report.html``.

The options are read as attributes, by the names of ``wifislam fit``'s flags (``latent_dim``,
``inducing``, ``no_dynamics``, ...): the command line passes its ``argparse`` namespace, other
callers a :class:`FitOptions`. Messages and progress bars are the caller's: nothing here prints.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
import warnings
from pathlib import Path
from typing import Any

from ..defaults import DEFAULT_PRESET
from ..errors import WifiSlamError
from .settings import DEFAULT_METHOD, MODEL_FLAGS, model_values

__all__ = ["FitOptions", "FitJob", "DEFAULT_METHOD", "prepare_fit", "fit_run",
           "fit_selection", "fit_settings", "odometry_setting", "load_inputs", "take_split", "join"]


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """The options of ``wifislam fit PATH... --out DIR``, with the command's defaults (None = the
    preset's value). The same attribute names as the command's ``argparse`` namespace."""

    paths: tuple = ()
    out: str = ""
    method: str = DEFAULT_METHOD
    preset: str = DEFAULT_PRESET
    latent_dim: int | None = None
    inducing: int | None = None
    diversity: float | None = None
    no_dynamics: bool = False
    motion_prior: float | None = None
    init: str | None = None
    preprocessing: str | None = None
    seed: int | None = None
    max_iter: int | None = None
    time_budget: float | None = None
    #: bgplvm/dglvm: "auto", "lbfgs" or "svi" (:mod:`wifislam.models.fit.svi`); None = the model's
    solver: str | None = None
    batch_size: int | None = None
    split: str | None = None
    all_scans: bool = False
    resume: bool = False
    force: bool = False
    #: "auto" (PDR odometry when every walk has inertial streams and the model can take it),
    #: "pdr" or "none"
    odometry: str = "auto"
    #: an anchors CSV (``trace,time,x,y``: :mod:`wifislam.data.anchors`), or None
    anchors: str | None = None
    #: graphslam and the odometry DGLVM: a floor plan (GeoJSON,
    #: :func:`wifislam.walks.floor_plan.read_floor_plan`)
    floor_plan: str | None = None
    #: seconds between checkpoints of a running fit (for ``--resume`` after a kill); 0 = only
    #: when interrupted (SIGINT, SIGTERM)
    checkpoint_every: float = 60.0


# ----------------------------------------------------------------------------- the inputs
def load_inputs(paths, skipped: list | None = None):
    """``(traces, label)``: every trace of ``paths`` (a folder gives one per walk, in name order)
    and a short name for messages ("uw-floor", "wifi_waypoint_only/ (26 walks)"). Walks with
    too few WiFi scans: see :func:`wifislam.data.load_many` (``skipped``)."""
    from ..data import load_many

    traces = load_many(paths, skipped=skipped)
    if len(traces) == 1:
        label = traces[0].name
    elif len(paths) == 1:
        label = f"{Path(paths[0]).name}/ ({len(traces)} walks)"
    else:
        label = f"{len(traces)} walks from {len(paths)} paths"
    return traces, label


def take_split(traces, split: str):
    """Each trace's split ``split`` (``all``: the whole trace); an error naming the file when a
    trace has no such split."""
    if split == "all":
        return list(traces)
    out = []
    for t in traces:
        if split not in t.splits:
            known = ", ".join(sorted(t.splits)) or "none"
            raise WifiSlamError(f"{t.source or t.name}: no split '{split}' (its splits: {known}); "
                                "use --split all, or leave --split out")
        out.append(t.split(split))
    return out


def join(traces, label):
    """One trace of ``traces`` (each its own walk), named after ``label``."""
    from ..data import concatenate

    if len(traces) == 1:
        return traces[0]
    return concatenate(traces, name=label.split("/")[0] if "/" in label else label)


def fit_selection(traces, label, split: str | None):
    """The traces ``fit`` uses and the one-line description of them that it prints first.

    ``split`` None: each file's ``train`` split where its data set defines one (the UW paper
    file, the classic .slam files), else every scan; ``all``: every scan; a name: that split of
    every file (an error where a file has none). Returns ``(traces, description, fit_split)``.
    """
    n_all = sum(t.n_scans for t in traces)
    if split is None:
        split = "train" if any("train" in t.splits for t in traces) else "all"
        if split == "train" and not all("train" in t.splits for t in traces):
            parts = [t.split("train") if "train" in t.splits else t for t in traces]
            n = sum(t.n_scans for t in parts)
            return parts, (f"{label}: {n} of {n_all} scans (the 'train' split of the files that "
                           "have one, all scans of the others; --all-scans for all)"), "train"
    parts = take_split(traces, split)
    n = sum(t.n_scans for t in parts)
    if split == "all":
        return parts, f"{label}: all {n} scans", "all"
    if len(traces) == 1:
        desc = traces[0].describe_split(split) + ("; --all-scans for all" if split == "train" else "")
    else:
        desc = f"split '{split}' of {label}: {n} of {n_all} scans"
    return parts, desc, split


def fit_settings(opts, trace) -> dict:
    """The model settings the options give (None = the preset's), checked against the method."""
    from ..models.registry import accepts

    values = model_values(opts)
    for flag, key in MODEL_FLAGS:
        if values[key] is not None and not accepts(opts.method, key):
            raise WifiSlamError(f"{flag} does not apply to --method {opts.method}")
    odometry = odometry_setting(opts, trace)
    if odometry is not None:
        values["odometry"] = odometry
    if opts.inducing is not None and opts.inducing > trace.n_scans:
        warnings.warn(f"--inducing {opts.inducing} is more than the {trace.n_scans} scans: "
                      f"capped at {trace.n_scans}")
    return values


def odometry_setting(opts, trace) -> bool | None:
    """The model's ``odometry`` setting for ``--odometry`` (``opts.odometry``): None when the
    method has no such setting and the mode is not "pdr".

    ``auto``: on (PDR from the phone's accelerometer, gyroscope and orientation sensor fused with
    the WiFi map, the latent map in metres) when the method takes odometry (bgplvm, dglvm), its
    latent space is 2-D and every walk has inertial streams; off otherwise. ``pdr``: on, or an
    error saying why it cannot be. ``none``: off.
    """
    from ..data.inertial import walks_without_inertial
    from ..models.registry import accepts, preset_settings

    mode = getattr(opts, "odometry", None) or "auto"
    if mode not in ("auto", "pdr", "none"):
        raise WifiSlamError(f"--odometry must be auto, pdr or none, got {mode!r}")
    takes = accepts(opts.method, "odometry")
    q = opts.latent_dim or preset_settings(opts.method, opts.preset).get("latent_dim")
    missing = walks_without_inertial(trace)
    if mode == "none":
        return False if takes else None
    if mode == "pdr":
        if not takes:
            raise WifiSlamError(f"--odometry pdr applies to --method bgplvm or dglvm, not "
                                f"{opts.method}")
        if q != 2:
            raise WifiSlamError(f"--odometry pdr needs a 2-D latent space (a map in metres); "
                                f"got --latent-dim {q}")
        if missing:
            shown = ", ".join(missing[:5]) + (" ..." if len(missing) > 5 else "")
            raise WifiSlamError(f"--odometry pdr: {len(missing)} of {trace.n_segments} walk(s) "
                                f"have no inertial streams ({shown}); load files with their "
                                "accelerometer, gyroscope and orientation lines, or use "
                                "--odometry none")
        return True
    if not takes:
        return None
    if missing and q == 2 and len(missing) < trace.n_segments:  # some walks have them, not all
        shown = ", ".join(missing[:3]) + (" ..." if len(missing) > 3 else "")
        warnings.warn(f"odometry off: {len(missing)} of {trace.n_segments} walks have no inertial "
                      f"streams ({shown}), so the map is WiFi only (latent units, not metres); "
                      "fit the walks with inertial streams apart for a map in metres")
    return bool(q == 2 and not missing and trace.n_scans > 1)


def unconnected_walks(trace) -> list[list[str]]:
    """The walks of ``trace`` grouped by the access points they share: two walks are in one
    group when a chain of walks, each sharing an AP with the next, joins them. One group (or
    one walk) is the normal case; more mean walks that no signal can place relative to the
    others (e.g. files of different buildings fitted together)."""
    import numpy as np
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    heard = np.isfinite(np.asarray(trace.rssi, float))
    seg = np.asarray(trace.segment)
    walks = np.unique(seg)
    if len(walks) < 2:
        return [list(trace.segment_names)] if len(walks) else []
    index = {w: k for k, w in enumerate(walks)}
    rows, cols = np.nonzero(heard)
    # a bipartite graph of walks and APs: walks are joined through the APs they heard
    n_w = len(walks)
    graph = csr_matrix((np.ones(rows.size), ([index[w] for w in seg[rows]], n_w + cols)),
                       shape=(n_w + heard.shape[1],) * 2)
    _, label = connected_components(graph, directed=False)
    names = list(trace.segment_names)
    groups: dict[int, list[str]] = {}
    for w in walks:
        groups.setdefault(int(label[index[w]]), []).append(names[w] if w < len(names) else str(w))
    return sorted(groups.values(), key=len, reverse=True)


def _warn_unconnected(trace) -> None:
    groups = unconnected_walks(trace)
    if len(groups) > 1:
        sizes = ", ".join(str(len(g)) for g in groups[:5]) + (" ..." if len(groups) > 5 else "")
        example = f"'{groups[1][0]}' shares none with '{groups[0][0]}'"
        warnings.warn(f"the {trace.n_segments} walks fall into {len(groups)} groups that share no "
                      f"access point ({sizes} walks; {example}): no signal places one group "
                      "relative to another, so their parts of the map are unrelated; fit each "
                      "group (building, floor) apart")


def _warn_floors(trace) -> None:
    """Scans on several known floors (the files' floor fields): the map is 2-D, so a fit lays
    the floors over each other; say so, with the walks of each floor."""
    import numpy as np

    floors = trace.floors
    if len(floors) < 2:
        return
    seg = np.asarray(trace.segment)
    walks = [np.unique(seg[trace.floor == f]).size for f in floors]
    shown = ", ".join(f"floor {f}: {k} walk{'s' * (k != 1)}" for f, k in zip(floors, walks))
    warnings.warn(f"the scans are on {len(floors)} floors ({shown}): the map is 2-D and lays "
                  "them over each other; fit each floor apart (a folder or file list each; "
                  "`wifislam fit-many` for a site)")


# ----------------------------------------------------------------------------- the fit
@dataclasses.dataclass
class FitJob:
    """A model ready to fit on its trace, and where its run folder goes (:func:`prepare_fit`)."""

    options: Any
    #: the run folder (checked by :func:`~wifislam.workflow.run_folder.check_run_folder`)
    out: Path
    #: the scans fitted, joined into one trace (a segment per walk)
    trace: Any
    #: one line saying which scans are fitted ("lap 1 of uw-floor: 215 of 394 scans; ...")
    description: str
    #: the split recorded in fit.json: "train", "all" or the one asked for
    fit_split: str
    model: Any
    #: keyword arguments of ``model.fit`` (checkpoint hook, resume state)
    fit_kw: dict
    #: the iteration a resumed fit starts at (0 for a new fit)
    start_iteration: int = 0
    #: True once :meth:`write` has committed the run (an interrupt after that loses nothing)
    committed: bool = False
    #: where the placement of phone walks keeps its steps as it goes
    #: (:class:`~wifislam.workflow.placement_file.PlacementFile`), or None
    placement: Any = None
    _last: dict = dataclasses.field(default_factory=dict)
    #: holds the run folder's writer lock from :func:`prepare_fit` to :meth:`close`
    _stack: contextlib.ExitStack = dataclasses.field(default_factory=contextlib.ExitStack)
    _saved_at: float = dataclasses.field(default_factory=time.monotonic)

    def __enter__(self) -> "FitJob":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Release the run folder (its writer lock); :meth:`write` does it too."""
        self._stack.close()

    def _on_iteration(self, progress) -> None:
        """The fit's checkpoint hook: keep the last good state; save it every
        ``checkpoint_every`` seconds, so that a killed fit (SIGKILL, the OOM killer) can resume."""
        self._last["progress"] = progress
        every = float(getattr(self.options, "checkpoint_every", 0) or 0)
        if every > 0 and time.monotonic() - self._saved_at >= every:
            self.save_checkpoint()

    @property
    def last_progress(self):
        """The last good :class:`~wifislam.models.fit.records.FitProgress` of the fit (None before
        the first iteration, or for a method that cannot resume)."""
        return self._last.get("progress")

    def run(self, callback=None) -> None:
        """Fit the model; ``callback(iteration, objective)`` after each iteration, for the models
        that call one (:attr:`~wifislam.models.base.LatentModel.supports_callback`)."""
        from ..walks.steps import keeping_steps

        with keeping_steps(self.placement) if self.placement else contextlib.nullcontext():
            self.model.fit(self.trace, **self.fit_kw, callback=callback)

    def save_checkpoint(self) -> Path | None:
        """After an interrupted :meth:`run`: save the last good parameters into the run folder
        (for ``--resume``) and return the ``.npz`` path; None when there is nothing to save."""
        from .outputs import save_checkpoint

        from .outputs import CHECKPOINT_FILES
        from .run_folder import record_written

        progress = self.last_progress
        if progress is None:
            return None
        self.out.mkdir(parents=True, exist_ok=True)
        path = save_checkpoint(self.out, progress, self.model.settings_json(), self.trace.n_scans,
                               self.trace.ap_ids, self.options.method,
                               data_hash=data_fingerprint(self.trace))
        record_written(self.out, [self.out / n for n in CHECKPOINT_FILES])
        self._saved_at = time.monotonic()
        return path

    def write(self, report: bool = False, on_signal=None):
        """Write the run folder (staged: it replaces the old run only once complete) and return
        its :class:`~wifislam.workflow.records.FitSummary`. ``report``: ``report.html`` too.

        SIGINT and SIGTERM wait until the run is committed (``on_signal(signum)`` is called when
        one arrives, e.g. to say so), then act; :attr:`committed` tells the handler whether the
        run was written. Releases the run folder."""
        from .outputs import write_fit_outputs
        from .run_folder import staged_run
        from .signals import deferred_signals

        opts = self.options
        extra = {"input_files": [str(Path(p).resolve()) for p in opts.paths],
                 "fit_split": self.fit_split, "fit_scans": self.description,
                 "preset": opts.preset}
        if "anchors" in self.fit_kw:
            extra["anchors"] = {"file": str(Path(opts.anchors).resolve()),
                                "count": len(self.fit_kw["anchors"])}
        try:
            # a fitted model is not thrown away by a Ctrl-C or SIGTERM while the figures are
            # drawn: the signal acts once the run is committed
            with deferred_signals(on_signal):
                with staged_run(self.out) as stage:
                    self.model.save(stage)
                    summary = write_fit_outputs(stage, self.model, self.trace, extra)
                    if report:
                        from .report import write_report

                        write_report(stage)
                self.committed = True
        finally:
            self.close()
        return summary


def prepare_fit(opts) -> FitJob:
    """Everything before the fit itself: the run folder checked, the inputs loaded, the scans to
    fit chosen, the model made (and, with ``opts.resume``, its checkpoint read).

    Bad input raises :class:`~wifislam.errors.WifiSlamError` before JAX is imported.
    """
    from .run_folder import check_run_folder, writer_lock

    out = check_run_folder(opts.out, force=opts.force, resume=opts.resume)
    if opts.all_scans and opts.split not in (None, "all"):
        raise WifiSlamError("--all-scans and --split: give one of them")
    stack = contextlib.ExitStack()
    stack.enter_context(writer_lock(out))  # one writer per run folder, from here to the commit
    try:
        job = _prepare_locked(opts, out)
    except BaseException:
        stack.close()
        raise
    job._stack = stack
    return job


#: what a fit writes into its run folder (each must be wifislam's there, or absent)
FIT_FILES = ("model.npz", "model.json", "latent.csv", "fit.json", "walks.csv", "trajectory.png",
             "elbo.png", "checkpoint.npz", "checkpoint.json", "placement.npz")


def _prepare_locked(opts, out: Path) -> FitJob:
    """:func:`prepare_fit` once the run folder is this process's."""
    from .run_folder import check_may_write

    check_may_write(out, *FIT_FILES)  # before the fit: a file of the user's is never replaced
    split = "all" if opts.all_scans else opts.split
    traces, label = load_inputs(opts.paths)
    parts, desc, fit_split = fit_selection(traces, label, split)
    trace = join(parts, label)
    _warn_unconnected(trace)
    _warn_floors(trace)
    from ..models.registry import METHODS, make_model

    if METHODS[opts.method].jax:  # the pose graph needs no JAX: its fit does not load it
        from .._jax import enable_compilation_cache

        enable_compilation_cache()
    from .outputs import load_checkpoint

    settings = fit_settings(opts, trace)
    if settings.get("floor_plan") is not None:  # a bad plan fails here, before the fit
        from ..walks.floor_plan import read_floor_plan

        settings["floor_plan"] = str(Path(settings["floor_plan"]).resolve())
        read_floor_plan(settings["floor_plan"])
    model = make_model(opts.method, opts.preset, **settings)
    anchors = None
    if getattr(opts, "anchors", None):
        from ..data.anchors import read_anchors

        anchors = read_anchors(opts.anchors)
        if not model.takes_anchors:
            raise WifiSlamError("--anchors needs the odometry model (a map in metres): "
                                "--method bgplvm or dglvm on walks with inertial streams, "
                                "--odometry auto or pdr; or --method graphslam")
        anchors.match(trace)  # an anchor that matches no scan: its line, before the fit
    from .outputs import CHECKPOINT_FILES
    from .placement_file import PLACEMENT_FILE, PlacementFile

    # a fit interrupted while placing the walks resumes with its placement (any method);
    # one interrupted later, from its checkpoint (the methods that can resume)
    placed_only = opts.resume and (out / PLACEMENT_FILE).exists() and not all(
        (out / name).exists() for name in CHECKPOINT_FILES)
    if opts.resume and not model.supports_resume and not placed_only:
        raise WifiSlamError(f"method {opts.method} cannot resume an interrupted fit; "
                            "run it again without --resume")
    job = FitJob(opts, out, trace, desc, fit_split, model, {},
                 placement=PlacementFile(out, resume=opts.resume))
    if anchors is not None:
        job.fit_kw["anchors"] = anchors
    if model.supports_resume:
        job.fit_kw["checkpoint"] = job._on_iteration
        if opts.resume and not placed_only:
            resume = load_checkpoint(out, model.settings_json(), trace.n_scans, trace.ap_ids,
                                     opts.method, data_hash=data_fingerprint(trace))
            max_iter = getattr(model, "max_iter", None)
            if max_iter is not None and max_iter < resume.n_iter:
                raise WifiSlamError(f"--resume: the checkpoint in {out} is at iteration "
                                    f"{resume.n_iter}, past --max-iter {max_iter}; give "
                                    f"--max-iter above {resume.n_iter} (iterations in all)")
            job.fit_kw["resume"] = resume
            job.start_iteration = resume.n_iter
    return job


def data_fingerprint(trace) -> str:
    """sha256 of what a fit sees of ``trace``: its scan times, readings, AP ids and walks (not
    its ground truth). Two traces with the same fingerprint give the same fit."""
    import hashlib

    import numpy as np

    h = hashlib.sha256()
    for array in (trace.times, trace.rssi, trace.segment):
        a = np.ascontiguousarray(np.asarray(array, dtype=np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    for names in (trace.ap_ids, trace.segment_names):
        h.update("\x1f".join(map(str, names)).encode("utf-8", "surrogatepass") + b"\x1e")
    for walk in getattr(trace, "inertial", ()) or ():  # the steps and headings come from these
        for name, stream in (walk.present().items() if walk is not None else ()):
            h.update(name.encode())
            h.update(np.ascontiguousarray(stream.times).tobytes())
            h.update(np.ascontiguousarray(stream.values).tobytes())
    return h.hexdigest()


def fit_run(opts, report: bool = False):
    """:func:`prepare_fit`, :meth:`FitJob.run` and :meth:`FitJob.write` in one call, with no
    progress bar: what ``wifislam fit`` does, without its messages. Returns ``(job, summary)``."""
    with prepare_fit(opts) as job:
        job.run()
        return job, job.write(report=report)
