"""The sections of the report (data, metrics, figures, settings, fit) and its one-line
summary, each built from the views of :mod:`.readers` with the helpers of :mod:`.html`."""

from __future__ import annotations

import base64
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .html import (_DASH, _caption, _e, _is_number, _kv_table, _label, _metres, _note, _num,
                   _seconds, _section, _table, _value)
from .readers import (PHONE_COLUMNS, PHONE_JOINED_GRAPH, RESULT_COLUMNS, RESULT_DIRECTIONS,
                      Evaluation, FitInfo, ModelInfo, PhoneGroup, PhoneResults, Results, _get,
                      _label_free, _result_block, _result_label, _result_runs, _stat,
                      _walk_names, read_inertial)

_SCREENSHOT_NAME = "report.png"
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _splits(value: Any) -> str | None:
    """``{"train": 215, "test": 179}`` as "train 215, test 179"; None when there is none."""
    if not isinstance(value, Mapping) or not value:
        return None
    return ", ".join(f"{k} {_num(v)}" for k, v in value.items())


def _source(value: Any) -> str:
    """A trace's source; several files (joined by ';') as their number and folder."""
    if isinstance(value, str) and ";" in value:
        paths = [p for p in value.split(";") if p]
        try:
            common = os.path.commonpath(paths)
        except ValueError:
            common = ""
        where = f" in {common}" if common else ""
        return _e(f"{len(paths)} files{where}")
    return _value(value)


#: Rows of the data table: key of ScanTrace.summary() (fit.json / results.json ``data``)
#: -> (label, how to show it). Keys not listed are shown after these, by name.
_DATA_ROWS = {
    "name": ("Trace", _value),
    "source": ("Source", _source),
    "format": ("Format", _value),
    "scans": ("Scans", _value),
    "aps": ("Access points", _value),
    "segments": ("Walks", _value),
    "duration_s": ("Duration", _seconds),
    "scan_interval_s": ("Scan interval", _seconds),
    "mean_aps_per_scan": ("Mean APs per scan", lambda v: _e(_num(v, 2))),
    "rssi_min_dbm": ("RSSI min", lambda v: _e(f"{_num(v, 1)} dBm")),
    "rssi_max_dbm": ("RSSI max", lambda v: _e(f"{_num(v, 1)} dBm")),
    "ground_truth": ("Ground truth", _value),
    "interpolated_positions": ("Interpolated positions", _value),
    "splits": ("Splits", lambda v: _e(_splits(v))),
    "train_scans": ("Training scans", _value),
    "test_scans": ("Test scans", _value),
}
#: keys of the data summary shown as their own table, not as a row
_DATA_TABLES = ("inertial",)
#: names of the inertial streams (data/inertial.py) as the report shows them
_STREAMS = {"accel": "accelerometer", "gyro": "gyroscope", "magnet": "magnetometer"}


def _inertial_table(block: Any, walks: Any) -> str:
    """The training data's inertial streams: how many walks have them, each stream's median
    rate and, when recorded, its samples."""
    info = read_inertial(block)
    if info is None:
        return ""
    if _is_number(info.walks) and _is_number(walks):
        text = (f"{_num(info.walks)} of {_num(walks)} walk{'s' if walks != 1 else ''} "
                f"{'has' if info.walks == 1 else 'have'} inertial streams")
    elif _is_number(info.walks):
        text = f"{_num(info.walks)} walk{'s' if info.walks != 1 else ''} with inertial streams"
    else:
        text = "Walks with inertial streams"
    samples = any(n is not None for _, _, n in info.streams)
    rows = [[_e(_STREAMS.get(name, name)), _e(_num(rate, 1)) if rate is not None else _DASH]
            + ([_e(_num(n)) if _is_number(n) else _DASH] if samples else [])
            for name, rate, n in info.streams]
    head = ["Stream", "Median rate (Hz)"] + (["Samples"] if samples else [])
    return (f"<h3>Inertial streams</h3><p>{_e(text)}.</p>"
            + (_table(head, rows, "num") if rows else ""))


def _data_section(model: ModelInfo | None, info: FitInfo, results: Results | None,
                  name: str) -> str:
    data = info.data or (results.data if results else None)
    pairs: list[tuple[str, str]] = []
    if data is not None:
        many = _is_number(data.get("segments")) and data["segments"] > 1
        for key, val in list(_DATA_ROWS.items()) + [(k, None) for k in data if k not in _DATA_ROWS]:
            if key not in data or key in _DATA_TABLES:
                continue
            if key == "splits" and _splits(data[key]) is None:
                continue  # no split: no row
            if key == "segments" and not many:
                continue  # one walk: nothing to say
            if key == "name" and many:
                pairs.append(("Trace", _e(name)))  # not the walks' ids joined by '+'
                continue
            label, show = val if val is not None else (_label(key), _value)
            pairs.append((label, show(data[key])))
    if info.fit_scans is not None:
        pairs.insert(1 if pairs else 0, ("Fitted on", _value(info.fit_scans)))
    names = _walk_names(info)
    if names:
        more = f" \u2026 (+{len(names) - 6} more)" if len(names) > 6 else ""
        shown = ", ".join(names[:6]) + more
        pairs.append((f"Walks ({len(names)})", f"<code>{_e(shown)}</code>"))
    elif _is_number(info.walks) and not (data and "segments" in data):
        pairs.append(("Walks", _value(info.walks)))
    ap_ids = model.ap_ids if model else []
    if ap_ids:
        shown = ", ".join(str(a) for a in ap_ids[:8])
        more = f" \u2026 (+{len(ap_ids) - 8} more)" if len(ap_ids) > 8 else ""
        pairs.append((f"Model APs ({len(ap_ids)})", f"<code>{_e(shown + more)}</code>"))
    body = _kv_table(pairs) if pairs else ""
    if data is not None:
        body += _inertial_table(data.get("inertial"), data.get("segments"))
    if results is not None and results.phone is not None:
        body += _phone_data_table(results.phone)
    elif data is None:
        body += _note("No training-data summary (fit.json is missing or has no 'data').")
    return _section("Data", "data", body)


def _phone_data_table(phone: PhoneResults) -> str:
    """One row per group of the phone experiment: its walks, scans and APs."""
    rows = [[_e(g.name), _e(_num(g.walks)), _e(_num(g.scans)), _e(_num(g.scans_with_truth)),
             _e(_num(g.aps)), _metres(g.nil)] for g in phone.groups]
    body = _table(["Group", "Walks", "Scans", "Scans with ground truth", "Access points",
                   "No-information level (m)"], rows, "num")
    body += _note("Each group's walks are mapped jointly, without labels; every scan with "
                  "ground truth is scored. No-information level: the RMS distance of the "
                  "truth from its centroid (every scan put at the centre).")
    for s in phone.skipped:
        body += _note(f"Skipped: {s}")
    return body


_ATE_KEYS = ("rmse", "mean", "median", "p90")


def _ate_row(title: str, ate: Mapping) -> list[str]:
    row = [_e(title)] + [_metres(ate.get(k)) for k in _ATE_KEYS]
    mirrored = ate.get("reflected")
    row.append(_e("yes" if mirrored else "no") if isinstance(mirrored, bool) else _DASH)
    return row


def _evaluation_table(evaluations: Sequence[Evaluation], metres: bool = False) -> str:
    """One row per evaluation file; ``metres``: the map is in metres, so the kernel-metric
    columns (the same numbers again) are left out."""
    rows = []
    for ev in evaluations:
        scans = _num(ev.n_scans)
        if _is_number(ev.n_placed) and ev.n_placed != ev.n_scans:
            scans += f" ({_num(ev.n_placed)} placed)"
        dims = ev.map_dims
        dims_text = (", ".join(str(int(d) + 1) for d in dims)
                     if isinstance(dims, list) and all(_is_number(d) for d in dims) else _DASH)
        # a map in metres: the scans' error in the map's own frame, where the file has it
        err = ev.map_error if metres and ev.map_error else ev.nn
        rows.append([
            _value(ev.trace), _e(scans),
            _metres(_get(err, "mean")), _metres(_get(err, "median")),
            _metres(_get(err, "p90")),
            _metres(_get(ev.ate, "rmse")), _metres(_get(ev.ate_metric, "rmse")),
            _metres(_get(ev.ate, "median")), _metres(_get(ev.ate_metric, "median")),
            _e(dims_text), f'<span class="n">{_e(ev.file)}</span>',
        ])
    headers = ["Trace", "Scans", "NN mean", "NN median", "NN p90", "ATE RMSE", "ATE metric RMSE",
               "ATE median", "ATE metric median", "Latent dims of z1, z2", "File"]
    if metres:
        keep = [i for i, h in enumerate(headers) if "metric" not in h]
        headers = [headers[i] for i in keep]
        rows = [[row[i] for i in keep] for row in rows]
        if any(ev.map_error for ev in evaluations):
            headers = [h.replace("NN", "Position error (map frame)") for h in headers]
    html_ = _table(headers, rows, "num")
    for ev in evaluations:
        if ev.warning:
            html_ += _note(f"{ev.file}: {ev.warning}")
    return html_


def _cell(block: Any, digits: int) -> str:
    """``mean ± std`` of a results.json block (no ± for a spread of zero); a dash without one."""
    mean = _stat(block, "mean")
    if not _is_number(mean) or not math.isfinite(mean):
        return _DASH
    text = f"{float(mean):.{digits}f}"
    std = block.get("std") if isinstance(block, Mapping) else None
    if _is_number(std) and math.isfinite(std) and std > 0:
        text += f" \u00b1 {float(std):.{digits}f}"
    return _e(text)


def _results_tables(methods: Mapping) -> str:
    """One table per direction; the lowest mean of the label-free methods per column in bold."""
    parts = []
    for direction, heading in RESULT_DIRECTIONS:
        if not any(isinstance(_get(e, direction), Mapping) for e in methods.values()):
            continue
        best: dict[str, float] = {}
        for entry in methods.values():
            if not _label_free(entry):
                continue
            for col in RESULT_COLUMNS:
                m = _stat(_result_block(entry, direction, col.key))
                if _is_number(m) and math.isfinite(m):
                    best[col.key] = min(best.get(col.key, math.inf), float(m))
        rows = []
        for name, entry in methods.items():
            label = _result_label(name, entry)
            head = f"<b>{_e(label)}</b>"
            if label != name:
                head += f' <span class="n">{_e(name)}</span>'
            runs = _result_runs(entry, direction)
            row = [head, _e(str(runs)) if runs else _DASH]
            for col in RESULT_COLUMNS:
                block = _result_block(entry, direction, col.key)
                cell = _cell(block, col.digits)
                m = _stat(block)
                if (_label_free(entry) and len(methods) > 1 and _is_number(m)
                        and float(m) == best.get(col.key)):
                    cell = f'<span class="best">{cell}</span>'
                row.append(cell)
            rows.append(row)
        parts.append(f"<h4>{_e(heading)}</h4>")
        parts.append('<div class="scroll">'
                     + _table(["Method", "Runs"] + [c.label for c in RESULT_COLUMNS], rows, "num")
                     + "</div>")
    return "".join(parts)


def _in_metres(info: FitInfo) -> bool:
    """True for a map in metres (the odometry model, the pose graph): fit.json's
    ``latent_units`` is "m"."""
    return info.latent_units == "m"


def _walks_note(info: FitInfo) -> str:
    """Which walks the fit joined into one map and which it could not place (fit.json's
    ``walks_joined``, ``walks_not_joined``, ``walks_not_placed``, ``walks_placed_alone``); ""
    where not recorded."""
    if not _is_number(info.walks_joined) or not _is_number(info.walks):
        return ""
    lost = info.walks_not_placed or []
    alone = len(info.walks_placed_alone or [])
    tied = len(set(info.walks_not_joined or []) - set(lost)) - alone
    text = (f"Walks: {_num(info.walks_joined)} of {_num(info.walks)} joined into one map by "
            "WiFi closures the map agrees with")
    if info.walks_placed_alone is None and tied > 0:  # a run written before the tied walks
        text += f"; {tied} not joined, placed by the radio model"
    elif tied > 0:
        text += (f"; {tied} more tied to other walks by such closures, their groups placed by "
                 "the radio model")
    if alone:
        text += (f"; {alone} placed by the radio model alone, no closure the map agrees with "
                 "(their place the least sure)")
    if lost:
        shown = ", ".join(lost[:6]) + (" ..." if len(lost) > 6 else "")
        text += (f"; {len(lost)} not placed (they share no strong AP with the map's walks; "
                 f"drawn grey): {shown}")
    return _note(text + ". Per walk: walks.csv.")


def _training_ate(info: FitInfo) -> str:
    """The training map's ATE table. A map in metres: after the best rigid transform first
    (its headline), then with no alignment (anchors, a floor plan), then after a similarity; a map in latent
    units: after a similarity, as fitted and in the kernel's metric."""
    headers = ["Map"] + [_label(k) for k in _ATE_KEYS] + ["Mirrored"]
    if _in_metres(info):
        rows = [_ate_row(t, a) for t, a in (
            ("rigid (rotation, translation)", info.ate_rigid),
            (f"no alignment ({_get(info.ate_absolute, 'frame') or 'anchors'})",
             info.ate_absolute),
            ("similarity (rotation, translation, scale)", info.ate)) if a]
        if not rows:
            return ""
        text = ("The map is in metres (PDR odometry or the pose graph), so it is scored as "
                "it is: after the best rigid transform")
        if info.ate_absolute:
            text += (f"; with no alignment at all, as the "
                     f"{_get(info.ate_absolute, 'frame') or 'anchors'} placed it in the "
                     "building's frame")
        text += "; and after a similarity, which may also rescale it"
        count, file = _get(info.anchors, "count"), _get(info.anchors, "file")
        if _is_number(count):
            text += f". Anchors: {_num(count)}" + (f" from {file}" if file else "")
        return ("<h3>Training trajectory (ATE of the map in metres, m)</h3>"
                + _table(headers, rows, "num") + _note(text + ".") + _walks_note(info))
    rows = [_ate_row(t, a) for t, a in (("latent map", info.ate),
                                         ("metric map", info.ate_metric)) if a]
    if not rows:
        return ""
    text = "Latent map: the two map dimensions z1, z2 as fitted"
    if info.ate_metric:
        text += "; metric map: each divided by its kernel length scale"
    return ("<h3>Training trajectory (ATE after similarity alignment, m)</h3>"
            + _table(headers, rows, "num") + _note(text + "."))


def _phone_cell(block: Any, digits: int) -> str:
    """``mean ± sd`` of a phone summary block (± only over more than one seed)."""
    mean = _stat(block)
    if not _is_number(mean) or not math.isfinite(mean):
        return _DASH
    text = f"{float(mean):.{digits}f}"
    sd, n = _get(block, "sd"), _get(block, "n")
    if _is_number(sd) and _is_number(n) and n > 1 and math.isfinite(sd):
        text += f" \u00b1 {float(sd):.{digits}f}"
    return _e(text)


def _share(block: Any, walks: Any) -> str:
    """A share of walks (0..1) as "k of n" when it is a whole number of the group's walks,
    else as a percentage."""
    mean = _stat(block)
    if not _is_number(mean) or not math.isfinite(mean):
        return _DASH
    if _is_number(walks) and walks > 0:
        k = mean * walks
        if abs(k - round(k)) < 1e-6:
            return _e(f"{int(round(k))} of {_num(int(walks))}")
    return _e(f"{100 * mean:.0f} %")


def _phone_group(group: PhoneGroup, phone: PhoneResults) -> str:
    """A group's table (a row per method, the lowest joint map per column in bold) and its
    per-walk shape ATE."""
    keys = [k for k in phone.labels if k in group.methods] + [
        k for k in group.methods if k not in phone.labels]
    best: dict[str, float] = {}
    for k in keys:
        for col in PHONE_COLUMNS:
            m = _stat(_get(group.methods, k, col.key))
            if col.best and k in phone.joint and _is_number(m) and math.isfinite(m):
                best[col.key] = min(best.get(col.key, math.inf), float(m))
    columns = [c for c in PHONE_COLUMNS
               if any(_is_number(_stat(_get(group.methods, k, c.key))) for k in keys)]
    rows = []
    for k in keys:
        entry = group.methods.get(k)
        label = phone.labels.get(k, k)
        head = f"<b>{_e(label)}</b>" + (f' <span class="n">{_e(k)}</span>' if label != k else "")
        row = [head]
        for col in columns:
            block = _get(entry, col.key)
            if col.key == "joined":
                cell = _share(block, group.walks)
                graph = _get(entry, PHONE_JOINED_GRAPH)
                if graph is not None:
                    cell += f' <span class="n">(own: {_share(graph, group.walks)})</span>'
            else:
                cell = _phone_cell(block, col.digits)
                m = _stat(block)
                if (k in phone.joint and len(keys) > 1 and _is_number(m) and col.key in best
                        and f"{m:.{col.digits}f}" == f"{best[col.key]:.{col.digits}f}"):
                    cell = f'<span class="best">{cell}</span>'
            row.append(cell)
        rows.append(row)
    facts = [f"{_num(group.walks)} walks", f"{_num(group.scans)} scans"]
    if _is_number(group.scans_with_truth):
        facts[-1] += f" ({_num(group.scans_with_truth)} with ground truth)"
    facts.append(f"{_num(group.aps)} APs")
    if _is_number(group.nil):
        facts.append(f"no-information level {_num(float(group.nil), 2)} m")
    parts = [f"<h4>{_e(group.name)}</h4>", _note("; ".join(facts) + "."),
             '<div class="scroll">' + _table(["Method"] + [c.label for c in columns],
                                               rows, "num") + "</div>"]
    walks = list(dict.fromkeys(str(_get(w, "walk")) for k in keys
                               for w in group.per_walk.get(k, ())))
    if walks:
        cols = [k for k in keys if group.per_walk.get(k)]
        by = {k: {str(_get(w, "walk")): w for w in group.per_walk[k]} for k in cols}
        wrows = []
        for w in walks:
            cells = [_e(w)]
            for k in cols:
                entry = by[k].get(w)
                cell = _metres(_get(entry, "shape_m"))
                if _get(entry, "joined") is False:
                    cell += ' <span class="n">(not joined)</span>'
                cells.append(cell)
            wrows.append(cells)
        parts.append("<p>Shape ATE of each walk (m; first seed): its part of the map rigidly "
                     "aligned to its own truth.</p>" + '<div class="scroll">'
                     + _table(["Walk"] + [phone.labels.get(k, k) for k in cols], wrows, "num")
                     + "</div>")
    return "".join(parts)


def _phone_tables(results: Results) -> str:
    phone = results.phone
    parts = ["<h3>Joint maps of phone walks (results.json): mean \u00b1 sd over seeds</h3>"]
    if results.quick:
        parts.append(_note("Quick mode (few iterations): a smoke test, not the real numbers."))
    parts.extend(_phone_group(g, phone) for g in phone.groups)
    rule = f" ({phone.joined_rule})" if isinstance(phone.joined_rule, str) else ""
    parts.append(_note(
        "Joint map ATE: RMS error of each group's one map of all walks after the best "
        "similarity transform (mirroring allowed only for the WiFi-only maps, in latent "
        "units), and after the best rigid transform (maps in metres only). Ratio: similarity "
        "ATE over the no-information level (1 = no better than every scan at the centre). "
        f"Walks joined: walks that sit on the main map{rule}; the pose graph's own count in "
        "brackets. Walk shape ATE: median over walks of each walk's part of the map rigidly "
        "aligned to its own truth (how much the method bent the walks). PDR, each walk aligned "
        "to its truth, is the shape limit, not a joint map. Bold: the best joint map."))
    if results.settings:
        parts.append("<details><summary>Experiment settings</summary>"
                     + _kv_table([(str(k), _value(v)) for k, v in results.settings.items()])
                     + "</details>")
    return "".join(parts)


def _metrics_section(info: FitInfo, evaluations: list[Evaluation], results: Results | None,
                     localization: list[str]) -> str:
    parts: list[str] = []

    parts.append(_training_ate(info))

    if evaluations:
        parts.append("<h3>Evaluation (errors in metres)</h3>")
        parts.append('<div class="scroll">' + _evaluation_table(evaluations, _in_metres(info))
                     + "</div>")
    elif results is None:
        parts.append(_note("No evaluation*.json in this run (run `wifislam evaluate`)."))
    if localization:
        parts.append("<h3>Localized test scans against ground truth, and their error CDF</h3>")
        parts.extend(localization)

    if results is not None and results.phone is not None:
        parts.append(_phone_tables(results))
    elif results is not None and results.methods:
        parts.append("<h3>Reproduction (results.json): mean \u00b1 std over runs</h3>")
        if results.quick:
            parts.append(_note("Quick mode (few iterations): a smoke test, not the real numbers."))
        parts.append(_results_tables(results.methods))
        parts.append(_note("NN: the paper's protocol (each test scan takes the ground truth of "
                           "the nearest training latent point). Map ATE: the training map after "
                           "similarity alignment (metric: in the kernel's metric). Test ATE: the "
                           "other lap's inferred trajectory. Corners: mean error of the turn "
                           "angles at the true corners. Bold: the best label-free method."))
        if results.settings:
            parts.append(
                "<details><summary>Reproduction settings</summary>"
                + _kv_table([(str(k), _value(v)) for k, v in results.settings.items()])
                + "</details>"
            )
    elif results is not None:
        parts.append(_note("results.json has no 'methods' table."))
    return _section("Metrics", "metrics", "".join(parts))


def _png_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) in pixels from a PNG's IHDR chunk, or None."""
    if len(data) < 24 or data[12:16] != b"IHDR":
        return None
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return (w, h) if w > 0 and h > 0 else None


#: Captions of the figures the wifislam commands write, in the order they are shown.
CAPTIONS = {
    "trajectory.png": "Latent trajectory of the training scans (z1, z2), and the same "
                      "trajectory aligned to the ground truth",
    "elbo.png": "ELBO per iteration",
    "localization.png": "Localized scans against ground truth, and their error CDF",
    "fig1_signal_map.png": "Fig. 1: GP signal map of one access point over the floor "
                           "(predictive mean and std), with the walked path",
    "fig2_latent_priors.png": "Fig. 2: latent points of lap 1 under each prior setting, "
                              "coloured by time",
    "fig3_trajectories.png": "Fig. 3: each method's map of lap 1 aligned to the ground truth",
    "fig3_trajectories_metric.png": "Fig. 3, metric: the maps in the kernel's metric, aligned "
                                    "to the ground truth",
    "fig4_errors.png": "Fig. 4: mean localization error per method (lap 1 \u2192 lap 2)",
    "fig_error_cdf.png": "Localization error CDF per method (lap 1 \u2192 lap 2, seed 0)",
}
_NON_BAYESIAN_OBJECTIVE = "Objective per iteration"


_METRES_TRAJECTORY = ("The map of the training scans in metres (z1, z2 are x, y), and the same "
                      "map aligned to the ground truth")


def _caption_of(rel: str, method: str | None, ap_names: Mapping[str, str],
                metres: bool = False) -> str:
    """The caption of the figure at ``rel`` (a path relative to the run folder); ``metres``:
    the run's map is in metres."""
    name = rel.rsplit("/", 1)[-1]
    if rel == "elbo.png" and method is not None and _registry_objective(method) != "ELBO":
        return _NON_BAYESIAN_OBJECTIVE
    if rel == "trajectory.png" and metres:
        return _METRES_TRAJECTORY
    if rel in CAPTIONS:
        return CAPTIONS[rel]
    if rel.startswith("maps/") and name.startswith("map_"):
        stem = name[len("map_"):-len(".png")] if name.endswith(".png") else name[len("map_"):]
        return f"Signal map of AP {ap_names.get(stem, stem)} (predictive mean and std over z1, z2)"
    if name.startswith("localization"):
        return CAPTIONS["localization.png"]
    if _is_group_maps(rel):
        group = name[len("fig_"):-len("_maps.png")]
        return (f"Joint maps of {group}: each method's map of all walks after the joint "
                "similarity alignment, each walk its own colour over the grey ground truth")
    return _caption(Path(name))


def _safe_name(ap: str) -> str:
    """The file-name form of an AP id used by ``wifislam map`` (``map_<safe>.png``)."""
    return "".join(c if c.isalnum() else "-" for c in ap)


def _figure_html(run_dir: Path, path: Path, caption: str, notes: list[str]) -> str | None:
    """A ``<figure>`` with the PNG embedded, or None (with a note) when it cannot be shown."""
    rel = path.relative_to(run_dir).as_posix()
    try:
        data = path.read_bytes()
    except OSError as exc:
        notes.append(f"{rel} could not be read ({exc}).")
        return None
    if not data.startswith(_PNG_MAGIC):
        notes.append(f"{rel} is not a PNG file; it is left out.")
        return None
    b64 = base64.b64encode(data).decode("ascii")
    size = _png_size(data)
    wide = (size is not None and size[0] > 1.6 * size[1]) or _is_group_maps(rel)
    dims = f' width="{size[0]}" height="{size[1]}"' if size else ""
    fig_cls = ' class="wide"' if wide else ""
    return (
        f"<figure{fig_cls}>"
        f'<img src="data:image/png;base64,{b64}" alt="{_e(caption)}"{dims}>'
        f'<figcaption>{_e(caption)} <span class="n">{_e(rel)}</span></figcaption></figure>'
    )


def _is_group_maps(rel: str) -> bool:
    """True for a figure of the phone experiment: ``fig_<group>_maps.png``, a panel per method."""
    return "/" not in rel and rel.startswith("fig_") and rel.endswith("_maps.png")


def _is_localization(path: Path, run_dir: Path) -> bool:
    return path.parent == run_dir and path.name.startswith("localization")


def _ordered(paths: list[Path]) -> list[Path]:
    """Known figures in the order of :data:`CAPTIONS`, then the others by name."""
    rank = {name: i for i, name in enumerate(CAPTIONS)}
    return sorted(paths, key=lambda p: (rank.get(p.name, len(rank)), p.name))


def _figures_section(run_dir: Path, method: str | None, model: ModelInfo | None,
                     notes: list[str], metres: bool = False) -> tuple[str, list[str], bool]:
    """The Figures section, the localization figures (shown with the metrics), and whether
    ``elbo.png`` was embedded; ``metres``: the run's map is in metres."""
    ap_names = {_safe_name(a): a for a in model.ap_ids} if model else {}
    top = [p for p in _ordered(list(run_dir.glob("*.png"))) if p.name != _SCREENSHOT_NAME]
    groups = [("", [p for p in top if not _is_localization(p, run_dir)]),
              ("Signal maps", sorted((run_dir / "maps").glob("*.png")))]
    localization = []
    for p in (p for p in top if _is_localization(p, run_dir)):
        fig = _figure_html(run_dir, p, _caption_of(p.name, method, ap_names), notes)
        if fig:
            localization.append(f'<div class="grid">{fig}</div>')
    parts: list[str] = []
    count, elbo = 0, False
    for title, paths in groups:
        cells = []
        for p in paths:
            rel = p.relative_to(run_dir).as_posix()
            fig = _figure_html(run_dir, p, _caption_of(rel, method, ap_names, metres), notes)
            if fig:
                cells.append(fig)
                elbo = elbo or rel == "elbo.png"
        if cells:
            if title:
                parts.append(f"<h3>{_e(title)}</h3>")
            grid_cls = "grid maps" if title else "grid"
            parts.append(f'<div class="{grid_cls}">{"".join(cells)}</div>')
            count += len(cells)
    if not count:
        parts.append(_note("No figures (*.png) in this run directory." if not localization
                           else "No other figures (*.png) in this run directory."))
    return _section("Figures", "figures", "".join(parts)), localization, elbo


def _settings_section(model: ModelInfo) -> str:
    parts = []
    for block, title in ((model.settings, "Model settings"),
                         (model.preprocessing, "Preprocessing")):
        if block:
            parts.append(f"<h3>{_e(title)}</h3>")
            parts.append(_kv_table([(str(k), _value(v)) for k, v in block.items()]))
        else:
            parts.append(_note(f"No {title.lower()} recorded in model.json."))
    return _section("Settings", "settings", "".join(parts))


def _sparkline(values: Sequence[Any], width: int = 640, height: int = 140) -> str:
    """An inline SVG line of an objective history (no external resources)."""
    ys = [float(v) for v in values if _is_number(v) and math.isfinite(v)]
    if len(ys) < 2:
        return ""
    lo, hi = min(ys), max(ys)
    span = hi - lo or 1.0
    pad = 6
    n = len(ys)
    pts = " ".join(
        f"{pad + (width - 2 * pad) * i / (n - 1):.1f},"
        f"{height - pad - (height - 2 * pad) * (y - lo) / span:.1f}"
        for i, y in enumerate(ys)
    )
    return (
        f'<figure class="spark"><svg viewBox="0 0 {width} {height}" width="100%" '
        f'preserveAspectRatio="none" role="img" aria-label="objective history">'
        f'<rect x="0" y="0" width="{width}" height="{height}" fill="#f7f8fa"/>'
        f'<polyline fill="none" stroke="#2b6cb0" stroke-width="2" points="{pts}"/></svg>'
        f"<figcaption>Objective per iteration: first {_e(_num(ys[0]))}, "
        f"last {_e(_num(ys[-1]))}, range [{_e(_num(lo))}, {_e(_num(hi))}]</figcaption></figure>"
    )



def _registry_objective(method) -> str:
    """What ``method``'s fit maximises (the registry's ``objective``; "objective" when unknown)."""
    from ...models.registry import METHODS

    info = METHODS.get(method) if isinstance(method, str) else None
    return "objective" if info is None else info.objective


def _fit_section(info: FitInfo, has_elbo_png: bool) -> str:
    hist = info.history
    finite = [float(v) for v in hist if _is_number(v) and math.isfinite(v)]
    name = ("Final ELBO (nats)" if _registry_objective(info.method) == "ELBO"
            else "Final objective")
    pairs = [
        ("Iterations", _value(info.n_iter)),
        ("Wall time", _seconds(info.wall_time)),
        ("How it ended", _e(info.stop_note) if info.stop_note else _value(info.converged)),
        ("Message", _value(info.message) if info.message is not None else _DASH),
        (name, _e(_num(finite[-1])) if finite else _DASH),
    ]
    optional = (
        ("Iteration limit", info.max_iter, _value),
        ("Preset", info.preset, _value),
        ("Noise variance released at iteration", info.noise_release, _value),
        ("Relative change over the last 50 iterations", info.relative_change,
         lambda v: _e(_num(v, 2))),
        ("Map axes", info.latent_columns,
         lambda v: _e(", ".join(f"{k} = {d}" for k, d in v.items()))),
    )
    pairs += [(label, show(v)) for label, v, show in optional if v is not None]
    body = _kv_table(pairs)
    if has_elbo_png:
        body += _note("The objective per iteration is drawn in elbo.png (Figures).")
    else:
        body += _sparkline(hist)
    if not hist:
        body += _note("No objective history recorded.")
    return _section("Fit", "fit", body)


def _first_clause(note: str) -> str:
    """The start of a stop note, up to its first ';' or '(' ("stopped at the iteration limit")."""
    cut = min((i for i in (note.find(";"), note.find(" (")) if i > 0), default=len(note))
    return note[:cut]


def _training_headline(info: FitInfo) -> str | None:
    """The training map's ATE in a few words: rigid (and absolute) for a map in metres,
    after a similarity for a latent one."""
    rigid, absolute, sim = (_get(info.ate_rigid, "rmse"), _get(info.ate_absolute, "rmse"),
                            _get(info.ate, "rmse"))
    if _in_metres(info) and _is_number(rigid):
        text = f"training map ATE {_num(rigid, 2)} m after a rigid transform"
        if _is_number(absolute):
            text += (f", {_num(absolute, 2)} m with no alignment "
                     f"({_get(info.ate_absolute, 'frame') or 'anchors'})")
        return text + (f", {_num(sim, 2)} m after a similarity" if _is_number(sim) else "")
    if _is_number(sim):
        metric = _get(info.ate_metric, "rmse")
        return (f"training map ATE {_num(sim, 2)} m after a similarity"
                + (f" ({_num(metric, 2)} m in the kernel metric)" if _is_number(metric) else ""))
    return None


def _phone_summary(results: Results) -> str:
    """The phone experiment in a line: groups, walks and the best joint map of each group."""
    phone = results.phone
    walks = sum(int(g.walks) for g in phone.groups if _is_number(g.walks))
    text = (f"joint maps of {walks} phone walks in {len(phone.groups)} "
            f"group{'s' if len(phone.groups) != 1 else ''} by {len(phone.labels)} methods")
    if _is_number(results.total_time):
        text += f" in {_seconds(results.total_time)}"
    bests = []
    for g in phone.groups:
        ates = {k: _stat(_get(g.methods, k, "ate_sim_m")) for k in g.methods if k in phone.joint}
        ates = {k: a for k, a in ates.items() if _is_number(a) and math.isfinite(a)}
        if ates:
            k = min(ates, key=ates.get)
            bests.append(f"{g.name}: {phone.labels.get(k, k)}, {ates[k]:.2f} m")
    if bests:
        text += "; best joint map ATE (similarity): " + ", ".join(bests)
    return text


def _summary(info: FitInfo, model: ModelInfo | None, evaluations: list[Evaluation],
             results: Results | None) -> str:
    bits = []
    data = info.data or (results.data if results else None)
    scans = _get(data, "scans")
    aps = _get(data, "aps")
    if aps is None and model and model.ap_ids:
        aps = len(model.ap_ids)
    if scans is not None or aps is not None:
        bits.append(f"{_num(scans)} scans, {_num(aps)} APs")
    if info.fit_scans is not None:
        bits.append(f"fitted on {info.fit_scans}")
    if info.n_iter is not None:
        state = f", {_first_clause(info.stop_note)}" if info.stop_note else ""
        bits.append(f"{_num(info.n_iter)} iterations in {_seconds(info.wall_time)}{state}")
    headline = _training_headline(info)
    if headline:
        bits.append(headline)
    for ev in evaluations[:1]:
        nn, ate, ate_m = _get(ev.nn, "mean"), _get(ev.ate, "rmse"), _get(ev.ate_metric, "rmse")
        pos = _get(ev.map_error, "mean")
        if _is_number(pos):  # a map in metres: where its scans were placed, in its frame
            bits.append(f"on {ev.trace}: position error mean {_num(pos, 2)} m in the map's frame")
        elif _is_number(nn) or _is_number(ate):
            text = f"on {ev.trace}: NN error mean {_num(nn, 2)} m, ATE RMSE {_num(ate, 2)} m"
            if _is_number(ate_m) and not _in_metres(info):
                text += f" (metric map {_num(ate_m, 2)} m)"
            bits.append(text)
    if results is not None and results.phone is not None:
        bits.append(_phone_summary(results))
    methods = results.methods if results else {}
    if methods:
        text = f"reproduction of {len(methods)} method{'s' if len(methods) != 1 else ''}"
        free = {n: _stat(_result_block(e, "forward", "nn_error_m")) for n, e in methods.items()
                if _label_free(e)}
        free = {n: m for n, m in free.items() if _is_number(m) and math.isfinite(m)}
        if _is_number(results.total_time):
            text += f" in {_seconds(results.total_time)}"
        if free:
            best = min(free, key=free.get)
            text += (f"; best label-free NN error (forward): {_result_label(best, methods[best])} "
                     f"{free[best]:.2f} m")
        bits.append(text)
    return "; ".join(bits) + "." if bits else "No fit summary available."
