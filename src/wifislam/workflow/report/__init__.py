"""A self-contained HTML report of one run directory.

:func:`write_report` reads what a run left in its folder and writes ``report.html`` beside it:
a single page with inline CSS and every figure embedded as a ``data:`` URI, so it opens offline
and can be mailed or archived as one file. A run folder of ``wifislam fit`` (``model.json``) or
of ``wifislam reproduce`` (``results.json``) is reported; each other piece is shown when present
and otherwise replaced by a one-line note.

==========================  ===============================================================
``model.json``              method, version, settings, AP list, preprocessing, fit summary
``model.npz``               checked to open as an npz archive holding the arrays model.json
                            names (not loaded); a corrupt one fails the report
``fit.json``                ELBO history, iterations, how the fit ended (in ``wifislam fit``'s
                            words), training-data summary and its inertial streams, the
                            scans fitted, the training map's ATE: latent and metric, or for
                            a map in metres rigid, with no alignment (anchors) and similarity
``evaluation*.json``        ``wifislam evaluate``: NN localization error and ATE (latent and
                            metric) on a trace, one row per file
``localization*.png``       ``wifislam evaluate``: localized scans against ground truth and
                            their error CDF, shown with the evaluation
``results.json``            ``wifislam reproduce``: method x (forward, reverse) mean ± std of
                            NN error, map ATE (latent, metric), corner angles, fit time; or,
                            for phone walks, per group method x joint-map ATE (similarity,
                            rigid), ratio to no-information, walks joined, walk shape ATE,
                            and each walk's shape ATE
``fig_<group>_maps.png``    the phone experiment's maps of a group, shown full width
``*.png``, ``maps/*.png``   figures, with a caption per known file name
==========================  ===============================================================

Every key read from these files is named once, in the readers of :mod:`.readers`
(:func:`read_model`, :func:`read_fit`, :func:`read_evaluation`, :func:`read_results`,
:data:`RESULT_COLUMNS` and :data:`PHONE_COLUMNS`). ``report.png`` (a screenshot of the report
itself, see ``benchmarks/render_report.py``) is never embedded.
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

from ... import __version__
from ...errors import WifiSlamError
from ...io import write_text
from .html import _CSS, _e
from .readers import (RESULT_COLUMNS, _check_model_arrays, _read_json, _read_model,
                      _trace_name, read_evaluation, read_fit, read_model, read_results)
from .sections import (_data_section, _figures_section, _fit_section, _metrics_section,
                       _settings_section, _summary)

__all__ = ["write_report", "render_report", "REPORT_NAME", "read_model", "read_fit",
           "read_evaluation", "read_results", "RESULT_COLUMNS"]

REPORT_NAME = "report.html"


def render_report(run_dir) -> str:
    """The report of ``run_dir`` as one HTML string (see :func:`write_report`)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise WifiSlamError(
            f"{run_dir}: not a directory (expected a run directory with model.json)"
        )
    model_json = _read_model(run_dir)
    model = read_model(model_json) if model_json is not None else None
    notes: list[str] = []
    if model is not None:
        _check_model_arrays(run_dir, model, notes)
    fit = _read_json(run_dir / "fit.json", notes)
    evaluations = []
    for p in sorted(run_dir.glob("evaluation*.json")):
        ev = read_evaluation(p.name, _read_json(p, notes))
        if ev is not None:
            evaluations.append(ev)
    results = read_results(_read_json(run_dir / "results.json", notes))
    if model is not None and fit is None and not (run_dir / "fit.json").exists():
        notes.append("fit.json not found: data summary and training ATE are left out.")

    info = read_fit(model_json, fit)
    if model is not None:
        method = info.method or "unknown method"
    else:
        phone = results.phone if results else None
        n = len(phone.labels) if phone else len(results.methods) if results else 0
        method = f"{'phone ' if phone else ''}reproduce, {n} method{'s' if n != 1 else ''}"
    name = _trace_name(model, info, results, run_dir)
    title = f"wifislam report \u2014 {name} ({method})"

    figures, localization, has_elbo_png = _figures_section(run_dir, info.method, model, notes,
                                                           metres=info.latent_units == "m")
    sections = [
        ("data", "Data", _data_section(model, info, results, name)),
        ("metrics", "Metrics", _metrics_section(info, evaluations, results, localization)),
        ("figures", "Figures", figures),
    ]
    if model is not None:
        sections += [("settings", "Settings", _settings_section(model)),
                     ("fit", "Fit", _fit_section(info, has_elbo_png))]
    notes_html = ""
    if notes:
        notes_html = '<section id="notes"><h2>Notes</h2><ul class="note">' + "".join(
            f"<li>{_e(n)}</li>" for n in notes
        ) + "</ul></section>"

    now = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")
    made_with = (model.version if model else None) or (results.version if results else None)
    footer = f"Generated by wifislam {__version__} on {now}"
    if made_with and made_with != __version__:
        footer += f"; {'model fitted' if model is not None else 'results made'} with wifislam " \
                  f"{made_with}"
    footer += f". Run directory: {run_dir.resolve()}"
    nav = "".join(f'<a href="#{a}">{t}</a>' for a, t, _ in sections)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>"
        f"<header><h1>{_e(title)}</h1>"
        f'<p class="summary">{_e(_summary(info, model, evaluations, results))}</p>'
        f"<nav>{nav}</nav></header>"
        + "".join(body for _, _, body in sections)
        + notes_html
        + f"</main><footer>{_e(footer)}</footer></body></html>\n"
    )


def write_report(run_dir) -> Path:
    """Write ``run_dir/report.html`` (atomically) and return its path.

    The page is self-contained (inline CSS, figures as ``data:image/png;base64`` URIs, no
    scripts, fonts or links to other sites). Raises :class:`~wifislam.errors.WifiSlamError`
    when ``run_dir`` has neither ``model.json`` nor ``results.json``, when ``model.json`` is not
    valid JSON, or when ``model.npz`` is corrupt (naming the file).
    """
    run_dir = Path(run_dir)
    text = render_report(run_dir)
    return write_text(run_dir / REPORT_NAME, text)
