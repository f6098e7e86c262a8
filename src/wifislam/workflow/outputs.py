"""The steps behind the command line: fit a run folder, localize, evaluate, draw maps.

A *run folder* (``wifislam fit --out DIR``) holds:

============================  ================================================================
``model.npz``, ``model.json``  the fitted model (:mod:`wifislam.models.persistence`)
``latent.csv``                 one row per training scan: ``trace,scan,time,z1..zq,v1..vq``
                               (dimensions by decreasing relevance) and ``x_true,y_true``
``fit.json``                   ELBO history, iterations, wall time, converged, data summary
``trajectory.png``             latent trajectory coloured by time (+ aligned over the truth)
``elbo.png``                   the objective per iteration
``checkpoint.npz/.json``       last good parameters of an interrupted fit (``--resume``)
``evaluation.json``            written by ``wifislam evaluate``
``maps/``                      written by ``wifislam map``
``report.html``                written by ``wifislam report``
============================  ================================================================
"""

from __future__ import annotations

import io
import json
import warnings
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..data.trace import ScanTrace
from ..errors import WifiSlamError
from ..evaluation.metrics import absolute_trajectory_error
from ..evaluation.scoring import training_ate, training_ate_in_metres
from ..io import atomic_open, write_json, write_text
from ..models.fit.records import relative_change
from .records import FitSummary

if TYPE_CHECKING:
    from ..evaluation.diagnosis import WalkDiagnosis

__all__ = [
    "write_latent_csv",
    "write_localization_csv",
    "write_walks_csv",
    "write_fit_outputs",
    "save_checkpoint",
    "load_checkpoint",
    "remove_checkpoint",
    "default_map_ap",
    "default_split",
    "signal_map_grid",
    "draw_signal_maps",
]


def _num(v) -> str:
    return "" if v is None or not np.isfinite(v) else f"{v:.6g}"


def write_latent_csv(path, model, trace: ScanTrace) -> None:
    """``latent.csv`` of a fitted model (dimensions in :attr:`column_order_`: the map's two
    first; x, y for a map in metres)."""
    order = model.column_order_
    q = len(order)
    cols = ["trace", "scan", "time"] + [f"z{k + 1}" for k in range(q)] + [f"v{k + 1}" for k in range(q)]
    gt = trace.positions is not None
    if gt:
        cols += ["x_true", "y_true"]
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    mean, var = model.latent_mean_[:, order], model.latent_var_[:, order]
    names = model.train_segment_names_
    scan_in_seg = _scan_numbers(trace.segment)
    for i in range(trace.n_scans):
        row = [names[trace.segment[i]], str(scan_in_seg[i]), f"{trace.times[i]:.6f}"]
        row += [_num(v) for v in mean[i]] + [_num(v) for v in var[i]]
        if gt:
            row += [_num(trace.positions[i, 0]), _num(trace.positions[i, 1])]
        buf.write(",".join(row) + "\n")
    write_text(path, buf.getvalue())


def _scan_numbers(segment) -> np.ndarray:
    """0-based scan index within each walk."""
    out = np.zeros(len(segment), dtype=int)
    for s in np.unique(segment):
        idx = np.flatnonzero(segment == s)
        out[idx] = np.arange(len(idx))
    return out


def write_localization_csv(path, model, trace: ScanTrace, loc) -> None:
    """``trace,scan,time,z1..zq,nearest_scan,x,y[,x_true,y_true]``; unplaced scans: empty cells.
    z1..zq in the model's :attr:`column_order_` (as ``latent.csv``)."""
    order = model.column_order_
    q = len(order)
    cols = ["trace", "scan", "time"] + [f"z{k + 1}" for k in range(q)] + ["nearest_scan", "x", "y"]
    gt = trace.positions is not None
    if gt:
        cols += ["x_true", "y_true"]
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    scan_in_seg = _scan_numbers(trace.segment)
    mean = loc.latent_mean[:, order]
    for i in range(trace.n_scans):
        row = [trace.segment_names[trace.segment[i]], str(scan_in_seg[i]), f"{trace.times[i]:.6f}"]
        if loc.placed[i]:
            row += [_num(v) for v in mean[i]] + [str(int(loc.nearest_scan[i]))]
            row += [_num(loc.positions[i, 0]), _num(loc.positions[i, 1])]
        else:
            row += [""] * (q + 3)
        if gt:
            row += [_num(trace.positions[i, 0]), _num(trace.positions[i, 1])]
        buf.write(",".join(row) + "\n")
    write_text(path, buf.getvalue())


def write_walks_csv(path, diagnosis: WalkDiagnosis, model, trace: ScanTrace) -> None:
    """``walks.csv``: ``walk,scans,group,joined,tied,placed[,shape_ate_m]`` (``diagnosis``:
    :func:`~wifislam.evaluation.diagnosis.walk_diagnosis` of ``model`` on its fitted ``trace``;
    ``tied`` 1: a closure the map agrees with ties the walk to another walk (placed 1, joined 0
    and tied 0: placed by the radio model alone); ``placed`` 0: the walk shares no strong AP
    with the map, its place a guess; ``shape_ate_m``:
    the walk's own rigid ATE against its ground truth, when the trace has it: its shape, not its
    place)."""
    seg = np.asarray(trace.segment).reshape(-1)
    X = np.asarray(model.latent_mean_[:, :2], float)
    truth = None if trace.positions is None else np.asarray(trace.positions, float)
    cols = (["walk", "scans", "group", "joined", "tied", "placed"]
            + (["shape_ate_m"] if truth is not None else []))
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    for w, name in enumerate(diagnosis.names):
        row = [name, str(int(diagnosis.scans[w])), str(int(diagnosis.group[w])),
               "1" if diagnosis.joined[w] else "0", "1" if diagnosis.tied[w] else "0",
               "1" if diagnosis.placed[w] else "0"]
        if truth is not None:
            k = (seg == w) & np.isfinite(truth).all(1)
            ate = (absolute_trajectory_error(X[k], truth[k], allow_reflection=False,
                                             with_scale=False)["rmse"] if k.sum() >= 3 else None)
            row.append("" if ate is None else f"{ate:.3f}")
        buf.write(",".join(row) + "\n")
    write_text(path, buf.getvalue())


def write_fit_outputs(out: Path, model, trace: ScanTrace, extra: dict | None = None) -> FitSummary:
    """Everything ``wifislam fit`` writes besides the model files. Returns the fit summary.

    ``extra`` is merged into ``fit.json`` (the CLI records the input files and the split used,
    see :func:`default_split`).
    """
    from ..evaluation.diagnosis import walk_diagnosis

    out = Path(out)
    write_latent_csv(out / "latent.csv", model, trace)
    joined = walk_diagnosis(model, trace)  # which walks are joined into one map
    if joined is not None:
        write_walks_csv(out / "walks.csv", joined, model, trace)
    fr = model.fit_result_
    history = [float(v) for v in fr.objective_history]
    change = relative_change(history, 50)
    i, j = model.map_dims_
    metres = training_ate_in_metres(model)
    summary = FitSummary.from_dict({
        "method": model.method,
        "settings": model.settings_json(),
        "elbo_history": history,
        "iterations": int(fr.n_iter),
        "solver": getattr(model, "solver_used_", None),
        "max_iter": getattr(model, "max_iter", None),
        "wall_time_s": float(fr.wall_time),
        "converged": bool(fr.converged),
        "message": str(fr.message),
        "relative_change_last_50": change if np.isfinite(change) else None,
        "noise_release_iteration": getattr(fr, "noise_release", None),
        "objective": history[-1] if history else None,
        "data": trace.summary(),
        "map_dims": [int(i), int(j)],
        "latent_columns": latent_column_names(model),
        "ate_m": training_ate(model),
        "ate_metric_m": training_ate(model, metric=True),
        "latent_units": "m" if getattr(model, "map_in_metres", False) else None,
        "ate_rigid_m": metres.get("rigid"),
        "ate_absolute_m": metres.get("absolute"),
        "walks": int(trace.n_segments),
        "degenerate": getattr(model, "degenerate_", None),
        "walks_joined": None if joined is None else int(joined.joined.sum()),
        "walks_not_joined": None if joined is None else joined.not_joined,
        "walks_not_placed": None if joined is None else joined.not_placed,
        "walks_placed_alone": None if joined is None else joined.placed_alone,
        **(extra or {}),
    })
    summary.write(out / FitSummary.FILE)
    draw_fit_figures(out, model, trace, summary, joined)
    return summary



def axis_labels(model) -> tuple[str, str]:
    """The names of the two map axes in every figure: ``z1``, ``z2`` (and, for q > 2, the model
    dimensions they are; in metres for the odometry model), the first two columns of
    ``latent.csv``."""
    if getattr(model, "map_in_metres", False):
        return ("z1 (m)", "z2 (m)")
    if model.latent_dim_ <= 2:
        return ("z1", "z2")
    i, j = model.map_dims_
    return (f"z1 (latent dim {i + 1})", f"z2 (latent dim {j + 1})")


def latent_column_names(model) -> dict:
    """``{"z1": "latent dim 3", ...}``: which model dimension each column of ``latent.csv`` is."""
    return {f"z{k + 1}": f"latent dim {int(d) + 1}" for k, d in enumerate(model.column_order_)}



def _objective_name(method: str) -> str:
    """What ``method``'s fit maximises, for titles (the registry's ``objective``: "ELBO", ...)."""
    from ..models.registry import METHODS

    info = METHODS.get(method)
    return "objective" if info is None else info.objective


def _plan_rings(model):
    """The rings of the floor plan the model was fitted on (``floor_plan``), or None."""
    path = getattr(model, "floor_plan", None)
    if path is None:
        return None
    from ..walks.floor_plan import as_floor_plan

    plan = as_floor_plan(path)
    return [ring for polygons in (plan.floor, plan.obstacles) for rings in polygons
            for ring in rings]


def draw_fit_figures(out: Path, model, trace: ScanTrace, summary: FitSummary,
                     diagnosis=None) -> None:
    """``trajectory.png`` (the training map, aligned over the truth when known, with the fit's
    anchors when it had any: ``odometry_.anchor_index``, ``anchor_xy``) and ``elbo.png``."""
    from . import figures

    latent = model.latent_map()
    walks = trace.n_segments
    what = f"{trace.name} ({walks} walks)" if walks > 1 and "walks" not in trace.name else trace.name
    title = f"{model.method}: map of {what}"
    aligned, ate = None, None
    if trace.positions is not None:
        from ..evaluation.metrics import align_trajectory

        # The aligned panel shows the map in the kernel's metric (each dimension divided by its
        # length scale), the geometry the GP sees, when that fits the truth better than the raw
        # latent coordinates (its ATE is then the one in the title).
        metric = False
        raw, scaled = summary.ate_m, summary.ate_metric_m
        in_metres = getattr(model, "map_in_metres", False)  # the kernel metric is not the map's
        if not in_metres and raw and scaled and scaled["rmse"] < raw["rmse"]:
            metric = True
            title += " (aligned panel: the map in the kernel metric)"
        # align on the scans with a known position (phone logs have none before the first
        # landmark); the others stay NaN in the aligned panel
        ok = np.isfinite(trace.positions).all(axis=1)
        aligned = np.full((trace.n_scans, 2), np.nan)
        if ok.sum() >= 3:  # a map in metres: its rigid alignment, the headline (no scale)
            aligned[ok] = align_trajectory(model.latent_map(metric=metric)[ok],
                                           trace.positions[ok],
                                           allow_reflection=model.allows_mirror,
                                           with_scale=not in_metres)[0]
        block = summary.ate_rigid_m if in_metres else (scaled if metric else raw)
        ate = block["rmse"] if block else None
    odo = getattr(model, "odometry_", None)  # anchors, when the fit had known positions
    anchors = (odo.anchor_index, odo.anchor_xy) if odo is not None and odo.n_anchors else None
    fig = figures.plot_trajectory(latent, _time_in_walk(trace), trace.positions, aligned,
                                  title=title, segment=trace.segment,
                                  segment_names=list(trace.segment_names),
                                  axis_labels=axis_labels(model), ate=ate, anchors=anchors,
                                  floor=getattr(trace, "floor", None), plan=_plan_rings(model),
                                  alone=() if diagnosis is None else
                                  np.flatnonzero(diagnosis.alone).tolist(),
                                  unplaced=() if diagnosis is None else
                                  np.flatnonzero(~diagnosis.placed).tolist(),
                                  **(dict(map_label="map (metres)",
                                          alignment="after the best rigid transform, no mirror")
                                     if getattr(model, "map_in_metres", False) else {}))
    figures.save_figure(fig, out / "trajectory.png")
    history = summary.elbo_history
    if len(history) > 1:
        step = "epoch" if summary.solver == "svi" else "iteration"
        fig = figures.plot_objective_history(
            history, title=f"{model.method}: {_objective_name(model.method)} per {step}"
                           + (" (minibatch estimate)" if step == "epoch" else ""),
            ylabel="ELBO (nats)" if _objective_name(model.method) == "ELBO" else "objective",
            noise_release=summary.noise_release_iteration, xlabel=step)
        figures.save_figure(fig, out / "elbo.png")


def _time_in_walk(trace: ScanTrace) -> np.ndarray:
    """Seconds since the start of each scan's own walk."""
    t = np.array(trace.times, dtype=float)
    for s in np.unique(trace.segment):
        idx = trace.segment == s
        t[idx] -= t[idx].min()
    return t


CHECKPOINT_FILES = ("checkpoint.npz", "checkpoint.json")


def save_checkpoint(out: Path, progress, settings: dict, n_scans: int,
                    ap_ids=None, method: str | None = None, data_hash: str | None = None) -> Path:
    """The state of an unfinished fit (a :class:`~wifislam.models.fit.records.FitProgress`), for
    ``--resume``. Returns the ``.npz`` path.

    Both files are written atomically. The ``.npz`` holds the parameters and the objective
    history (``__history__``); the ``.json`` (written last) records the iterations done, the time
    spent, the settings, the number of scans, the AP list and ``data_hash`` (the fitted data's
    fingerprint, :func:`~wifislam.workflow.fit_one.data_fingerprint`), so that
    :func:`load_checkpoint` can refuse other data.
    """
    out = Path(out)
    buf = io.BytesIO()
    arrays = {k: np.asarray(v) for k, v in progress.params.items()}
    arrays["__history__"] = np.asarray(progress.objective_history, dtype=np.float64)
    np.savez(buf, **arrays)
    with atomic_open(out / "checkpoint.npz", "wb") as fh:
        fh.write(buf.getvalue())
    meta = {"method": method, "settings": settings, "n_scans": int(n_scans),
            "iterations": int(progress.n_iter), "wall_time_s": float(progress.wall_time),
            "ap_ids": None if ap_ids is None else [str(a) for a in ap_ids],
            "data_sha256": data_hash}
    write_json(out / "checkpoint.json", meta)
    return out / "checkpoint.npz"


#: settings a checkpoint of an older wifislam does not record, with the value it was made with
#: (``floor_plan``: those versions had no plan)
SETTINGS_ADDED_LATER = {"floor_plan": None}


def load_checkpoint(out: Path, settings: dict, n_scans: int, ap_ids=None,
                    method: str | None = None, data_hash: str | None = None):
    """The :class:`~wifislam.models.fit.records.FitProgress` saved by :func:`save_checkpoint`, after
    checking it fits this data (its fingerprint ``data_hash``, where both have one) and model.

    Raises :class:`~wifislam.errors.WifiSlamError` when there is no checkpoint, it is unreadable,
    or it was made with other data or settings.
    """
    from ..models.fit.records import FitProgress

    out = Path(out)
    npz, meta = out / "checkpoint.npz", out / "checkpoint.json"
    if not npz.exists() or not meta.exists():
        raise WifiSlamError(f"{out}: no checkpoint to resume from (checkpoint.npz/.json); "
                            "run without --resume")
    try:
        info = json.loads(meta.read_text(encoding="utf-8"))
        with np.load(npz, allow_pickle=False) as z:
            params = {k: z[k] for k in z.files}
    except (OSError, ValueError, UnicodeDecodeError, zipfile.BadZipFile, EOFError) as exc:
        raise WifiSlamError(f"{out}: unreadable checkpoint ({exc})") from None
    if not isinstance(info, dict) or not isinstance(info.get("settings"), dict):
        raise WifiSlamError(f"{meta}: not a wifislam checkpoint")
    if method is not None and info.get("method") not in (None, method):
        raise WifiSlamError(f"{meta}: the checkpoint is of method {info.get('method')!r}, not "
                            f"{method!r}; resume with the same --method")
    if info.get("n_scans") != n_scans:
        raise WifiSlamError(
            f"{meta}: the checkpoint was made on {info.get('n_scans')} scans, these traces have "
            f"{n_scans}; resume with the same data"
        )
    if ap_ids is not None and info.get("ap_ids") is not None \
            and list(info["ap_ids"]) != [str(a) for a in ap_ids]:
        raise WifiSlamError(f"{meta}: the checkpoint was made with other access points; "
                            "resume with the same data")
    saved_hash = info.get("data_sha256")
    if data_hash is not None and saved_hash is not None and saved_hash != data_hash:
        raise WifiSlamError(f"{meta}: the checkpoint was made on other data (the scans' times "
                            "or readings differ, sha256 "
                            f"{str(saved_hash)[:12]}... against {data_hash[:12]}...); resume "
                            "with the same files")
    from ..models.registry import METHODS

    must_agree = METHODS[method].resume_settings if method in METHODS else ()
    for k in must_agree:
        if k not in info["settings"] and k not in SETTINGS_ADDED_LATER:
            continue
        saved = info["settings"].get(k, SETTINGS_ADDED_LATER.get(k))
        if saved != settings.get(k):
            raise WifiSlamError(f"{meta}: checkpoint made with {k}={saved!r}, "
                                f"now {settings.get(k)!r}; resume with the same settings")
    history = params.pop("__history__", None)
    bad = [k for k, v in params.items() if not np.isfinite(v).all()]
    if bad or not params:
        raise WifiSlamError(f"{npz}: the checkpoint holds no finite parameters")
    if history is None or history.ndim != 1 or history.size < 1:
        raise WifiSlamError(f"{npz}: the checkpoint has no objective history (written by an "
                            "older wifislam?); run without --resume")
    return FitProgress(params, [float(v) for v in history],
                       float(info.get("wall_time_s") or 0.0))


def remove_checkpoint(out: Path) -> None:
    """Delete the checkpoint files of a run folder (after a fit completed)."""
    for name in CHECKPOINT_FILES:
        (Path(out) / name).unlink(missing_ok=True)


def default_split(run_dir, path) -> str:
    """The split of ``path`` that ``localize``/``evaluate`` use by default.

    ``"test"`` (the held-out part) when ``path`` is a file the run was fitted on with its
    ``train`` split, else ``"all"``: a new trace is localized in full. The run's ``fit.json``
    records the fitted files (``input_files``, resolved paths) and ``fit_split``.
    """
    try:
        fit = FitSummary.read(Path(run_dir) / FitSummary.FILE)
    except WifiSlamError:  # no (readable) fit.json: nothing known about the fitted files
        return "all"
    if fit.fit_split != "train":
        return "all"
    try:
        here = str(Path(path).resolve())
    except OSError:
        return "all"
    return "test" if here in set(fit.input_files or []) else "all"


def default_map_ap(model) -> str:
    """The AP ``wifislam map`` draws by default: the strongest mean training signal."""
    Y = np.asarray(model.train_signals_, float)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an AP with no finite value
        mean = np.nanmean(Y, axis=0)
    heard = np.isfinite(Y).sum(0)
    score = np.where(heard > 0, np.nan_to_num(mean, nan=-np.inf), -np.inf) + 1e-9 * heard
    return model.ap_ids_[int(np.argmax(score))]


def signal_map_grid(model, resolution: int = 60, margin: float = 0.1):
    """A grid over the 2-D map plane: (gx, gy, X (gy*gx, q)). Other dimensions at their mean."""
    lat = model.latent_map(metric=False)
    lo, hi = lat.min(0), lat.max(0)
    pad = margin * (hi - lo + 1e-9)
    gx = np.linspace(lo[0] - pad[0], hi[0] + pad[0], resolution)
    gy = np.linspace(lo[1] - pad[1], hi[1] + pad[1], resolution)
    XX, YY = np.meshgrid(gx, gy)
    X = np.tile(model.latent_mean_.mean(0), (XX.size, 1))
    i, j = model.map_dims_
    X[:, i], X[:, j] = XX.ravel(), YY.ravel()
    return gx, gy, X


def draw_signal_maps(model, aps, out_dir: Path, resolution: int = 60) -> list[Path]:
    """PNG signal maps (predictive mean and std, dBm) of the given AP ids over the latent plane.

    The training walks are drawn one line each (``train_segment_``). Where the scans explain
    less than half of the signal's prior variance (the latent function's predictive variance is
    above half the kernel variance: predictive sd above ``sqrt(noise + kernel / 2)`` in dB),
    the maps are faded and the figure says so; models without a kernel variance fade nothing.
    """
    from . import figures

    if not hasattr(model, "predict_signal"):
        raise WifiSlamError(f"method '{model.method}' has no signal model to map")
    gx, gy, X = signal_map_grid(model, resolution)
    mean, std = model.predict_signal(X)
    kernel, noise = (getattr(model, name, None) for name in ("kernel_variance_", "noise_variance_"))
    limits = None
    if kernel is not None and noise is not None:  # model units, then dB per AP
        scale = np.broadcast_to(np.asarray(model.preprocessing_.dbm_scale(), float),
                                (len(model.ap_ids_),))
        limits = np.sqrt(noise + 0.5 * kernel) * scale
        prior = np.sqrt(noise + kernel) * scale
    segment = getattr(model, "train_segment_", None)
    paths = []
    for ap in aps:
        if ap not in model.ap_ids_:
            raise WifiSlamError(f"AP '{ap}' is not in the model (it has {len(model.ap_ids_)} APs)")
        k = model.ap_ids_.index(ap)
        xlabel, ylabel = axis_labels(model)
        fade = {}
        if limits is not None and np.isfinite(limits[k]) and limits[k] > 0:
            fade = {"fade_above": float(limits[k]),
                    "fade_note": f"half the prior variance unexplained; prior sd "
                                 f"{prior[k]:.1f} dB"}
        fig = figures.plot_signal_map(
            gx, gy, mean[:, k].reshape(len(gy), len(gx)), std[:, k].reshape(len(gy), len(gx)),
            model.latent_map(metric=False), title="signal map", ap_label=ap,
            xlabel=xlabel, ylabel=ylabel, segment=segment, **fade,
        )
        safe = "".join(c if c.isalnum() else "-" for c in ap)
        path = Path(out_dir) / f"map_{safe}.png"
        figures.save_figure(fig, path)
        paths.append(path)
    return paths
