"""Many independent fits (one per floor or building), fanned out with Dask (``wifislam fit-many``).

A *manifest* is a CSV file with a header and one row per floor::

    name,paths,max_iter,seed
    floor-a,a/walk1.csv;a/walk2.csv,400,0
    floor-b,b/,,

* ``name`` (required): the floor's id and the name of its sub-folder of the output folder; unique
  (also ignoring case) and a safe folder name (letters, digits, ``.``, ``_``, ``-``; not
  starting with ``.`` or ``-``);
* ``paths`` (required): one or more scan files or folders separated by ``;``; a relative path is
  read from the manifest's folder;
* optional settings, one column per option of ``wifislam fit`` (:data:`SETTING_COLUMNS`, the
  fields of :class:`~wifislam.workflow.fit_one.FitOptions`): ``method``, ``preset``,
  ``latent_dim``, ``inducing``, ``seed``, ``max_iter``, ``time_budget``, ``split``,
  ``all_scans``, ... (``-`` may stand for ``_``: ``max-iter``). An empty cell is the command's
  default; a file (``anchors``) is read from the manifest's folder when relative.

Blank lines and lines starting with ``#`` are skipped. A bad manifest raises
:class:`ManifestError`, naming the file, the line and the field, before anything is fitted.

Each row is one task, :func:`fit_floor`: a pure function of its row that runs ``wifislam fit``'s
code path (:mod:`.fit_one`) into ``OUT/<name>/`` and also writes that floor's ``report.html``.
The run folder is staged, so ``OUT/<name>/fit.json`` (with ``model.json`` and ``model.npz``)
appears only once the floor is complete: that is the floor's "done" record. A floor that fails
gets ``OUT/<name>/error.txt`` (its reason; the traceback too for an unexpected error) and a
``failed`` row in the summary; the other floors go on. A rerun skips the floors that are done
(``force=True`` refits all). :func:`write_summary` writes ``OUT/summary.csv``,
``OUT/summary.md`` and ``OUT/index.html`` (one page linking each floor's report, with its
trajectory figure as a thumbnail).

:func:`fit_many` runs the tasks on a Dask client: an in-process ``LocalCluster`` of ``workers``
single-threaded worker processes by default, or the scheduler at ``scheduler`` (whose workers
must have wifislam installed and see the same files, by the same absolute paths). Each task sets
up JAX itself (float64, one XLA thread unless ``XLA_FLAGS`` says otherwise) and runs with BLAS
limited to one thread, so W workers use W cores.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import html
import io
import os
import re
import time
import traceback
import uuid
import warnings
from pathlib import Path
from typing import Callable, Iterator, Sequence

from ..errors import DataFormatError, WifiSlamError
from ..io import write_text
from .fit_one import FIT_FLAGS, FitOptions

__all__ = ["ManifestError", "FloorSpec", "FloorResult", "SETTING_COLUMNS", "read_manifest",
           "fit_floor", "fit_many", "check_out", "run_complete", "open_client", "default_workers",
           "write_summary", "ERROR_FILE", "SUMMARY_FILES"]

#: a failed floor's reason, in its sub-folder
ERROR_FILE = "error.txt"
#: what :func:`write_summary` writes into the output folder (no floor may have these names)
SUMMARY_FILES = ("summary.csv", "summary.md", "index.html")
#: the most workers the default (the CPU count) gives
MAX_DEFAULT_WORKERS = 16

_SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,99}$")
_BOOL = {"": False, "0": False, "false": False, "no": False, "n": False,
         "1": True, "true": True, "yes": True, "y": True}


#: names a floor cannot have: the files written beside the floors' folders
_RESERVED = frozenset(SUMMARY_FILES)


class ManifestError(DataFormatError):
    """A manifest cannot be used: unknown column, missing or duplicate name, bad value."""


# ----------------------------------------------------------------------------- the manifest
def _int_at_least(lo: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise ValueError(f"expected a whole number, got {text!r}") from None
        if v < lo:
            raise ValueError(f"must be at least {lo}, got {v}")
        return v
    return parse


def _float_above(lo: float, inclusive: bool):
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"expected a number, got {text!r}") from None
        if not ((v >= lo if inclusive else v > lo) and v != float("inf")):  # NaN fails both
            raise ValueError(f"must be {'at least' if inclusive else 'more than'} {lo:g}, "
                             f"got {text}")
        return v
    return parse


def _choice(options):
    options = tuple(options)

    def parse(text: str) -> str:
        if text not in options:
            raise ValueError(f"expected one of {', '.join(options)}, got {text!r}")
        return text
    return parse


def _boolean(text: str) -> bool:
    try:
        return _BOOL[text.lower()]
    except KeyError:
        raise ValueError(f"expected true or false (or 1/0, yes/no), got {text!r}") from None


def _setting_columns() -> dict:
    """Column -> parser of each setting, named as :class:`FitOptions` fields (the columns a
    manifest takes are the fields FitOptions has: :data:`SETTING_COLUMNS`). A parser returns the
    option's value or raises ValueError; a path (``anchors``) is resolved later, against the
    manifest's folder."""
    from ..data.preprocess import PREPROCESSING_METHODS
    from ..models.registry import METHODS, PRESETS

    return {
        "method": _choice(m for m, info in METHODS.items() if info.label_free),
        "preset": _choice(sorted(PRESETS)),
        "latent_dim": _int_at_least(1), "inducing": _int_at_least(1),
        "diversity": _float_above(0.0, True), "no_dynamics": _boolean,
        "motion_prior": _float_above(0.0, True), "init": _choice(("pca", "isomap")),
        "preprocessing": _choice(PREPROCESSING_METHODS), "seed": _int_at_least(-2**63),
        "max_iter": _int_at_least(1), "time_budget": _float_above(0.0, False),
        "split": str, "all_scans": _boolean,
        "solver": _choice(("auto", "lbfgs", "svi")), "batch_size": _int_at_least(1),
        "odometry": _choice(("auto", "pdr", "none")), "anchors": str,
    }


#: the columns that name a file (read from the manifest's folder when relative)
_PATH_COLUMNS = ("anchors",)


#: the optional columns of a manifest: the options of ``wifislam fit`` (:class:`FitOptions`)
SETTING_COLUMNS = tuple(f.name for f in dataclasses.fields(FitOptions)
                        if f.name not in ("paths", "out", "resume", "force"))
#: the model setting each column sets (``--latent-dim`` -> latent_dim -> ``latent_dim``), to check
#: that it applies to the row's method
_MODEL_SETTING = {flag[2:].replace("-", "_"): key for flag, key in FIT_FLAGS}


@dataclasses.dataclass(frozen=True)
class FloorSpec:
    """One row of a manifest: the floor's name, its line, and the ``wifislam fit`` options it
    gives (``paths`` absolute; ``out`` is set by the task)."""

    name: str
    line: int
    options: FitOptions


def read_manifest(path) -> list[FloorSpec]:
    """The floors of the manifest CSV at ``path``, in file order.

    Raises :class:`ManifestError` (file, line, field) for an unknown or repeated column, a row
    without a name or paths, a name that is repeated or not a safe folder name, a value that does
    not parse, a setting that does not apply to the row's method, or a manifest with no rows.
    """
    from ..models.registry import accepts

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ManifestError(f"not UTF-8 text ({exc.reason})", path) from None
    base = path.resolve().parent
    reader = csv.reader(io.StringIO(text, newline=""))
    header, header_line = None, 0
    parsers = _setting_columns()
    floors: list[FloorSpec] = []
    seen: dict[str, tuple[str, int]] = {}
    for row in reader:
        line = reader.line_num
        if not any(c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, header_line = _read_header(row, path, line), line
            continue
        if len(row) > len(header):
            raise ManifestError(f"{len(row)} fields, the header has {len(header)}", path, line)
        cells = {col: (row[k].strip() if k < len(row) else "") for k, col in enumerate(header)}
        name = cells["name"]
        if not name:
            raise ManifestError("no name (every row needs one: its sub-folder)", path, line, "name")
        if not _SAFE_NAME.match(name):
            raise ManifestError(f"{name!r} is not a safe folder name (letters, digits, '.', '_', "
                                "'-'; at most 100 characters; not starting with '.' or '-')",
                                path, line, "name")
        if name.lower() in _RESERVED:
            raise ManifestError(f"{name!r} is the name of a file fit-many writes beside the "
                                "floors' folders; choose another", path, line, "name")
        if name.lower() in seen:
            other, other_line = seen[name.lower()]
            raise ManifestError(f"{name!r} is already the name of line {other_line}"
                                + (f" ({other!r})" if other != name else ""), path, line, "name")
        seen[name.lower()] = (name, line)
        paths = [p.strip() for p in cells["paths"].split(";") if p.strip()]
        if not paths:
            raise ManifestError("no paths (one or more scan files or folders, separated by ';')",
                                path, line, "paths")
        resolved = tuple(str(base / Path(p).expanduser()) for p in paths)
        values = {}
        for col in SETTING_COLUMNS:
            cell = cells.get(col, "")
            if not cell:
                continue
            try:
                values[col] = parsers[col](cell)
            except ValueError as exc:
                raise ManifestError(str(exc), path, line, col) from None
            if col in _PATH_COLUMNS:
                values[col] = str(base / Path(values[col]).expanduser())
        options = FitOptions(paths=resolved, **values)
        for col, key in _MODEL_SETTING.items():
            given = values.get(col) is not None and values.get(col) is not False
            if given and not accepts(options.method, key):
                raise ManifestError(f"does not apply to method {options.method}", path, line, col)
        if options.all_scans and options.split not in (None, "all"):
            raise ManifestError("all_scans and split: give one of them", path, line, "split")
        floors.append(FloorSpec(name, line, options))
    if header is None:
        raise ManifestError("empty: expected a header (name,paths,...) and a row per floor", path)
    if not floors:
        raise ManifestError("no floors: only the header", path, header_line)
    return floors


def _read_header(row, path, line) -> list[str]:
    """The column names of the header line (lower case, ``-`` read as ``_``), checked."""
    header = [c.strip().lower().replace("-", "_") for c in row]
    known = ("name", "paths") + SETTING_COLUMNS
    for k, col in enumerate(header):
        if not col:
            raise ManifestError(f"column {k + 1} has no name (known: {', '.join(known)})",
                                path, line)
        if col not in known:
            raise ManifestError(f"unknown column {row[k].strip()!r} (known: {', '.join(known)})",
                                path, line, row[k].strip())
        if header.index(col) != k:
            raise ManifestError(f"column {col!r} appears twice", path, line, col)
    for col in ("name", "paths"):
        if col not in header:
            raise ManifestError(f"no {col!r} column (the header needs name and paths)", path, line)
    return header


# ----------------------------------------------------------------------------- one floor
@dataclasses.dataclass(frozen=True)
class FloorResult:
    """What became of one floor: ``status`` is ``done`` (fitted now), ``skipped`` (done by an
    earlier run), ``failed`` (``error`` says why) or ``not run`` (the run was stopped, e.g. by
    Ctrl-C, before the floor finished)."""

    name: str
    status: str
    scans: int | None = None
    aps: int | None = None
    walks: int | None = None
    iterations: int | None = None
    #: the optimiser's time (fit.json) and the whole task's (loading, fit, outputs, report)
    fit_time_s: float | None = None
    wall_time_s: float | None = None
    objective: float | None = None
    #: RMSE of the training map's ATE after similarity alignment (None without ground truth)
    map_ate_m: float | None = None
    map_ate_metric_m: float | None = None
    error: str | None = None
    warnings: tuple = ()

    @classmethod
    def from_summary(cls, name: str, status: str, summary, **kw) -> "FloorResult":
        """The row of a floor whose run folder has this :class:`FitSummary`."""
        data = summary.data or {}

        def rmse(block):
            return block.get("rmse") if isinstance(block, dict) else None

        return cls(name, status, scans=data.get("scans"), aps=data.get("aps"),
                   walks=summary.walks, iterations=summary.iterations,
                   fit_time_s=summary.wall_time_s, objective=summary.objective,
                   map_ate_m=rmse(summary.ate_m), map_ate_metric_m=rmse(summary.ate_metric_m),
                   **kw)


def run_complete(folder) -> bool:
    """True when ``folder`` holds a complete run: a readable ``fit.json`` and the model files,
    and no ``error.txt`` (the last attempt at the floor failed: it is fitted again)."""
    from .records import FitSummary

    folder = Path(folder)
    if (folder / ERROR_FILE).exists():
        return False
    if not all((folder / n).is_file() for n in (FitSummary.FILE, "model.json", "model.npz")):
        return False
    try:
        FitSummary.read(folder / FitSummary.FILE)
    except WifiSlamError:
        return False
    return True


def _one_line(text) -> str:
    return " ".join(str(text).split()) or "(no message)"


def _reason(exc: BaseException) -> str:
    """The one-line reason of a floor's failure, as the command line would print it."""
    if isinstance(exc, WifiSlamError):
        return _one_line(exc)
    if isinstance(exc, OSError):
        reason = exc.strerror or str(exc)
        return _one_line(f"{reason}: {exc.filename}" if exc.filename is not None else reason)
    return _one_line(f"internal error ({type(exc).__name__}): {exc}")


def fit_floor(spec: FloorSpec, out_root: str) -> FloorResult:
    """The task of one floor: ``wifislam fit`` of its row into ``out_root/<name>/`` (replacing
    the run there), with ``report.html``. Never raises: a failure is returned as a ``failed``
    :class:`FloorResult` and its reason written to ``<name>/error.txt``."""
    from threadpoolctl import threadpool_limits

    from .. import _jax  # noqa: F401  (float64 and one XLA thread, before any JAX array)
    from .fit_one import fit_run

    start = time.perf_counter()
    out = Path(out_root) / spec.name
    options = dataclasses.replace(spec.options, out=str(out), force=True, resume=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with threadpool_limits(1):
                _, summary = fit_run(options, report=True)
        except Exception as exc:  # reported, and the other floors go on
            reason = _reason(exc)
            detail = "" if isinstance(exc, (WifiSlamError, OSError)) else \
                "\n" + "".join(traceback.format_exception(exc))
            with contextlib.suppress(OSError):
                write_text(out / ERROR_FILE, f"{reason}\n{detail}")
            return FloorResult(spec.name, "failed", wall_time_s=time.perf_counter() - start,
                               error=reason, warnings=_warning_lines(caught))
    (out / ERROR_FILE).unlink(missing_ok=True)
    return FloorResult.from_summary(spec.name, "done", summary,
                                    wall_time_s=time.perf_counter() - start,
                                    warnings=_warning_lines(caught))


def _warning_lines(caught) -> tuple:
    """The first line of each user-facing warning (not Runtime/Deprecation/Future), once each."""
    lines = []
    for w in caught:
        if issubclass(w.category, UserWarning):
            text = str(w.message).strip().splitlines()
            if text and text[0] not in lines:
                lines.append(text[0])
    return tuple(lines)


# ----------------------------------------------------------------------------- many floors
def default_workers(n_tasks: int | None = None) -> int:
    """The CPU count (the ones this process may use), capped at :data:`MAX_DEFAULT_WORKERS` and
    at ``n_tasks``."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cpus = os.cpu_count() or 1
    n = min(cpus, MAX_DEFAULT_WORKERS)
    return max(1, min(n, n_tasks) if n_tasks else n)


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None) -> Iterator:
    """A ``dask.distributed.Client``: of the scheduler at ``scheduler``, else of an in-process
    ``LocalCluster`` of ``workers`` single-threaded worker processes (closed afterwards)."""
    import logging

    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as exc:
            raise WifiSlamError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc)})") \
                from None
        with client:
            yield client
        return
    with LocalCluster(n_workers=workers or default_workers(), threads_per_worker=1,
                      processes=True, dashboard_address=None, silence_logs=logging.ERROR) \
            as cluster, Client(cluster) as client:
        yield client


def check_out(out) -> Path:
    """``out`` as a Path, after checking it can be the output folder (new, or a folder)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WifiSlamError(f"--out {out}: exists and is not a folder")
    return out


def fit_many(floors: Sequence[FloorSpec], out, *, client=None, workers: int | None = None,
             scheduler: str | None = None, force: bool = False,
             on_result: Callable[[int, int, FloorResult], None] | None = None) -> list[FloorResult]:
    """Fit every floor into ``out/<name>/`` and write the summary; returns a result per floor,
    in the order of ``floors``.

    Floors whose folder holds a complete run (:func:`run_complete`) are ``skipped`` unless
    ``force``. The others run as Dask tasks on ``client`` (or on a client of
    :func:`open_client`\\ ``(workers, scheduler)``, opened only when there is something to fit).
    ``on_result(k, n, result)`` is called as each floor finishes (k = 1..n, skipped ones
    first). On Ctrl-C the floors not yet finished are cancelled and written as ``not run``.
    """
    from .records import FitSummary

    out = check_out(out)
    root = str(out.resolve())
    results: dict[str, FloorResult] = {}
    count = 0

    def finished(result: FloorResult) -> None:
        nonlocal count
        count += 1
        results[result.name] = result
        if on_result is not None:
            on_result(count, len(floors), result)

    pending = []
    for spec in floors:
        folder = out / spec.name
        if not force and run_complete(folder):
            finished(FloorResult.from_summary(spec.name, "skipped",
                                              FitSummary.read(folder / FitSummary.FILE)))
        else:
            pending.append(spec)
    with contextlib.ExitStack() as stack:
        if pending and client is None:  # a scheduler that cannot be reached: nothing written
            n = min(workers, len(pending)) if workers else default_workers(len(pending))
            client = stack.enter_context(open_client(n, scheduler))
        try:
            if pending:
                _run_tasks(client, pending, root, finished)
        finally:  # also after Ctrl-C: the floors finished so far are in the summary
            stopped = "the run stopped before it finished"
            ordered = [results.get(s.name) or FloorResult(s.name, "not run", error=stopped)
                       for s in floors]
            write_summary(out, ordered)
    return ordered


def _run_tasks(client, pending: Sequence[FloorSpec], root: str, finished) -> None:
    """Submit one :func:`fit_floor` task per floor (in manifest order) and report each result
    as it arrives; a task lost with its worker is a failed floor."""
    from distributed import as_completed

    tag = uuid.uuid4().hex[:8]
    futures = {}
    for k, spec in enumerate(pending):
        fut = client.submit(fit_floor, spec, root, key=f"wifislam-fit-{spec.name}-{tag}",
                            priority=len(pending) - k, retries=0)
        futures[fut] = spec
    try:
        for fut in as_completed(futures):
            spec = futures[fut]
            try:
                result = fut.result()
            except Exception as exc:  # the worker died (killed, out of memory) or was lost
                result = FloorResult(spec.name, "failed",
                                     error=f"its task failed ({_reason(exc)})")
            finished(result)
    except BaseException:
        client.cancel(list(futures))
        raise


# ----------------------------------------------------------------------------- the summary
#: (column, header in summary.md / index.html) of the summary table
SUMMARY_COLUMNS = (("name", "floor"), ("status", "status"), ("scans", "scans"), ("aps", "APs"),
                   ("walks", "walks"), ("iterations", "iterations"),
                   ("fit_time_s", "fit s"), ("wall_time_s", "wall s"),
                   ("objective", "objective"), ("map_ate_m", "map ATE m"),
                   ("map_ate_metric_m", "map ATE m (metric)"), ("error", "error"))


def _cell(value, column: str) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if column == "objective":
            return f"{value:.6g}"
        return f"{value:.2f}" if column.endswith("_m") else f"{value:.1f}"
    return str(value)


def _counts(results: Sequence[FloorResult]) -> str:
    by = {}
    for r in results:
        by[r.status] = by.get(r.status, 0) + 1
    return ", ".join(f"{n} {s}" for s, n in by.items())


#: the characters that Markdown (CommonMark and GitHub's tables) gives a meaning: code, emphasis,
#: strike-through, links and images, table cells, the escape itself
_MD_SPECIAL = re.compile(r"([\\`*_\[\]|~!#])")


def _md(text: str) -> str:
    """``text`` (from file names or data) as literal text in a Markdown table cell: on one line,
    HTML-escaped (``<``, ``>``, ``&``: no raw HTML) and every Markdown metacharacter
    backslash-escaped (no links, images, code, emphasis or extra cells)."""
    return _MD_SPECIAL.sub(r"\\\1", html.escape(_one_line(text) if text else "", quote=False))


def write_summary(out, results: Sequence[FloorResult]) -> list[Path]:
    """``summary.csv``, ``summary.md`` and ``index.html`` of ``out`` (atomically), one row per
    floor; in the Markdown and the HTML, every text from names or data is escaped. Returns their
    paths."""
    out = Path(out)
    cols = [c for c, _ in SUMMARY_COLUMNS]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for r in results:
        writer.writerow([_cell(getattr(r, c), c) for c in cols])
    paths = [write_text(out / "summary.csv", buf.getvalue())]

    lines = [f"# wifislam fit-many: {len(results)} floors ({_counts(results)})", "",
             "| " + " | ".join(h for _, h in SUMMARY_COLUMNS) + " |",
             "|" + "---|" * len(SUMMARY_COLUMNS)]
    for r in results:
        lines.append("| " + " | ".join(_md(_cell(getattr(r, c), c)) for c in cols) + " |")
    lines += ["", "map ATE: RMSE of the training map after similarity alignment (latent "
              "coordinates; metric: in the kernel's metric), where the data have ground truth."]
    paths.append(write_text(out / "summary.md", "\n".join(lines) + "\n"))
    paths.append(write_text(out / "index.html", _index_html(out, results)))
    return paths


def _index_html(out: Path, results: Sequence[FloorResult]) -> str:
    """One page for all floors: the summary table, each floor linked to its own report and
    shown by its trajectory figure (relative links: the page stays valid if ``out`` moves)."""
    from urllib.parse import quote

    from .report.html import _CSS, _e, _table

    rows = []
    for r in results:
        folder = out / r.name
        name = _e(r.name)
        if (folder / "report.html").is_file():
            name = f'<a href="{quote(r.name)}/report.html">{name}</a>'
        thumb = ""
        if (folder / "trajectory.png").is_file():
            src = f"{quote(r.name)}/trajectory.png"
            thumb = (f'<a href="{src}"><img src="{src}" alt="trajectory of {_e(r.name)}" '
                     'width="220" loading="lazy"></a>')
        cells = [name, thumb] + [_e(_cell(getattr(r, c), c)) for c, _ in SUMMARY_COLUMNS[1:]]
        if r.error:  # a long reason in full in error.txt (linked), its start in the table
            short = r.error if len(r.error) <= 120 else r.error[:117].rstrip() + "..."
            cells[-1] = _e(short)
            if (folder / ERROR_FILE).is_file():
                cells[-1] = f'<a href="{quote(r.name)}/{ERROR_FILE}">{cells[-1]}</a>'
        rows.append(cells)
    headers = ["floor", "map"] + [h for _, h in SUMMARY_COLUMNS[1:]]
    title = f"wifislam fit-many \u2014 {len(results)} floors"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{_e(title)}</title><style>{_CSS}</style></head><body><main>"
            f"<header><h1>{_e(title)}</h1><p class=\"summary\">{_e(_counts(results))}; each "
            "floor's name links to its own report. Map ATE: RMSE of the training map after "
            "similarity alignment (latent coordinates; metric: the kernel's metric), where the "
            "data have ground truth.</p></header>"
            f"{_table(headers, rows)}</main></body></html>\n")
