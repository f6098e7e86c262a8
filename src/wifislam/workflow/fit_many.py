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
``failed`` row in the summary; the other floors go on. A finished floor also gets
``OUT/<name>/fit-many.json`` (:data:`SETTINGS_FILE`): the settings its row asked for (method,
preset, every model option, the input paths) and a digest of the ``fit.json`` they made. A rerun
skips a floor only when it is done with the settings its row asks for now; a floor that failed,
was never fitted, or is done with other settings (or by another fit than fit-many's) is fitted
again, replacing its run (:func:`floors_to_fit` says why; ``force=True`` refits all).
:func:`write_summary` writes ``OUT/summary.csv``, ``OUT/summary.md`` and ``OUT/index.html`` (one
page linking each floor's report, with its trajectory figure as a thumbnail); text from file
names or data is escaped in both.

:func:`fit_many` runs the tasks on a Dask client: an in-process ``LocalCluster`` of ``workers``
single-threaded worker processes by default, or the scheduler at ``scheduler`` (whose workers
must have wifislam installed and see the same files, by the same absolute paths). The
LocalCluster listens on 127.0.0.1 only, speaks TLS with credentials made for it alone (mutual
TLS: a client without them cannot connect, so other local users cannot run code on its
workers) and serves no HTTP (no dashboard, no routes; the HTTP servers Dask starts are closed).
A ``scheduler`` address is checked (:func:`check_scheduler_address`) and probed before Dask
connects, so that an endpoint that is not a Dask scheduler is a clear error; ``security``
(:func:`scheduler_security`) gives its TLS credentials. Each task sets up JAX itself (float64,
one XLA thread unless ``XLA_FLAGS`` says otherwise) and runs with BLAS limited to one thread
(and :func:`wifislam._parts.in_parts` in one), so W workers use W cores.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import hashlib
import html
import io
import ipaddress
import json
import os
import re
import socket
import ssl
import struct
import time
import traceback
import uuid
import warnings
from pathlib import Path
from typing import Callable, Iterator, Sequence

from ..errors import DataFormatError, WifiSlamError
from ..io import write_text
from .fit_one import FitOptions
from .settings import FIT_SETTINGS, manifest_parsers

__all__ = ["ManifestError", "FloorSpec", "FloorResult", "SETTING_COLUMNS", "read_manifest",
           "fit_floor", "fit_many", "check_out", "run_complete", "settings_changes",
           "floors_to_fit", "open_client", "check_scheduler_address", "scheduler_security",
           "default_workers", "write_summary", "ERROR_FILE", "SETTINGS_FILE", "SUMMARY_FILES"]

#: a failed floor's reason, in its sub-folder
ERROR_FILE = "error.txt"
#: a finished floor's record of the settings it was fitted with, in its sub-folder
SETTINGS_FILE = "fit-many.json"
#: seconds to wait for a ``--scheduler`` to answer (the probe, then Dask's own connect)
CONNECT_TIMEOUT_S = 20.0
#: what :func:`write_summary` writes into the output folder (no floor may have these names)
SUMMARY_FILES = ("summary.csv", "summary.md", "index.html")
#: the most workers the default (the CPU count) gives
MAX_DEFAULT_WORKERS = 16

_SAFE_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9._-]{0,99}$")


#: names a floor cannot have: the files written beside the floors' folders
_RESERVED = frozenset(SUMMARY_FILES)


class ManifestError(DataFormatError):
    """A manifest cannot be used: unknown column, missing or duplicate name, bad value."""


# ----------------------------------------------------------------------------- the manifest
def _setting_columns() -> dict:
    """Column -> parser of each setting, named as :class:`FitOptions` fields (the columns a
    manifest takes: :func:`.settings.manifest_parsers`). A parser returns the option's value or
    raises ValueError; a path (``anchors``) is resolved later, against the manifest's folder."""
    return manifest_parsers()


#: the columns that name a file (read from the manifest's folder when relative)
_PATH_COLUMNS = ("anchors",)


#: the :class:`FitOptions` fields that say where and how a run is written, not what is fitted
#: (a task sets them; a rerun refits rather than resumes, so checkpoints are not a setting)
_RUN_CONTROL = tuple(s.name for s in FIT_SETTINGS if not s.manifest)
#: the optional columns of a manifest: the options of ``wifislam fit`` but the run control
SETTING_COLUMNS = tuple(s.name for s in FIT_SETTINGS if s.manifest)
#: the model setting each column sets (``inducing`` -> ``num_inducing``), to check that it
#: applies to the row's method
_MODEL_SETTING = {s.name: s.model_key for s in FIT_SETTINGS if s.model_key is not None}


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
    except FileNotFoundError:  # worded as every other command's missing input
        raise WifiSlamError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise WifiSlamError(f"{path}: a folder, not a manifest (a CSV with one row per floor: "
                            "name,paths[,method,...])") from None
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
    #: a map in metres of several walks: the walks joined into one map, how many it placed by
    #: the radio model alone and how many the fit could not place
    #: (:mod:`wifislam.evaluation.diagnosis`); None otherwise
    walks_joined: int | None = None
    walks_placed_alone: int | None = None
    walks_not_placed: int | None = None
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
                   walks_joined=summary.walks_joined,
                   walks_placed_alone=(len(summary.walks_placed_alone)
                                       if isinstance(summary.walks_placed_alone, list) else None),
                   walks_not_placed=(len(summary.walks_not_placed)
                                     if isinstance(summary.walks_not_placed, list) else None),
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


def _requested_settings(options: FitOptions) -> dict:
    """What a floor's row asks for, as recorded in :data:`SETTINGS_FILE`: every
    :class:`FitOptions` field but the run control (:data:`_RUN_CONTROL`), paths as a list."""
    record = dataclasses.asdict(options)
    for key in _RUN_CONTROL:
        record.pop(key, None)
    record["paths"] = list(record["paths"])
    return record


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write_settings(folder: Path, options: FitOptions) -> None:
    """Record, beside the run just written, the settings that made it and its fit.json's digest
    (a later fit that replaces the run makes the record stale: see :func:`settings_changes`)."""
    from .records import FitSummary

    record = {"settings": _requested_settings(options),
              "fit_json_sha256": _digest(folder / FitSummary.FILE)}
    write_text(folder / SETTINGS_FILE, json.dumps(record, indent=1, sort_keys=True) + "\n")


def _shown(value) -> str:
    return "default" if value is None else str(value)


def settings_changes(folder, spec: FloorSpec) -> str | None:
    """For a complete run in ``folder`` (:func:`run_complete`): None when fit-many fitted it with
    exactly the settings ``spec`` asks for (method, preset, every model option, the input paths
    and anchors file), else why not, one line: ``its settings changed (max_iter 20 -> 21, seed
    0 -> 1)``, ``it has no record ...`` (fit-many did not fit it), ``its run was replaced ...``
    (another fit replaced it since). An option the record lacks counts as its default; one that
    ``fit`` no longer has is ignored. The input files' contents are not compared: ``force``
    refits after editing one."""
    from .records import FitSummary

    folder = Path(folder)
    try:
        record = json.loads((folder / SETTINGS_FILE).read_text(encoding="utf-8"))
        recorded, digest = record["settings"], record["fit_json_sha256"]
        if not isinstance(recorded, dict):
            raise TypeError
    except FileNotFoundError:
        return f"it has no record of the settings it was fitted with ({SETTINGS_FILE})"
    except (OSError, ValueError, KeyError, TypeError):
        return f"its record of the settings it was fitted with ({SETTINGS_FILE}) is unreadable"
    try:
        if _digest(folder / FitSummary.FILE) != digest:
            return (f"its run was replaced by another fit since fit-many fitted it "
                    f"({SETTINGS_FILE} is of another fit.json)")
    except OSError:
        return "its fit.json cannot be read"
    wanted = _requested_settings(spec.options)
    defaults = _requested_settings(FitOptions())
    changes = []
    for key, new in wanted.items():
        # an option added to fit since the record was written: as if it had its default then
        old = recorded.get(key, defaults[key])
        if old == new:
            continue
        if key == "paths":
            changes.append(f"paths {';'.join(map(str, old or []))} -> {';'.join(new or [])}")
        else:
            changes.append(f"{key} {_shown(old)} -> {_shown(new)}")
    return f"its settings changed ({', '.join(changes)})" if changes else None


def floors_to_fit(floors: Sequence[FloorSpec], out, force: bool = False) -> dict[str, str]:
    """The floors of ``floors`` a run into ``out`` fits, in order: name -> why.

    A floor is left out (skipped) only when ``out/<name>`` holds a complete run
    (:func:`run_complete`) fitted with the settings its row asks for (:func:`settings_changes`
    is None). The reason is ``""`` for a floor with no complete run (new, failed, interrupted),
    ``"--force"`` with ``force``, else what differs from the complete run there (which the new
    fit replaces, as ``wifislam fit --force`` would)."""
    out = Path(out)
    todo = {}
    for spec in floors:
        folder = out / spec.name
        if force:
            todo[spec.name] = "--force"
        elif not run_complete(folder):
            todo[spec.name] = ""
        else:
            changes = settings_changes(folder, spec)
            if changes is not None:
                todo[spec.name] = changes
    return todo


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
    the run there), with ``report.html`` and the record of its settings (:data:`SETTINGS_FILE`).
    Never raises: a failure is returned as a ``failed`` :class:`FloorResult` and its reason
    written to ``<name>/error.txt``."""
    from threadpoolctl import threadpool_limits

    from .. import _jax  # noqa: F401  (float64 and one XLA thread, before any JAX array)
    from .._parts import one_thread
    from .fit_one import fit_run

    start = time.perf_counter()
    out = Path(out_root) / spec.name
    options = dataclasses.replace(spec.options, out=str(out), force=True, resume=False)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with threadpool_limits(1), one_thread():
                _, summary = fit_run(options, report=True)
            _write_settings(out, spec.options)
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


_HOST_NAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
                        r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*\.?$")
_PORT = re.compile(r"^[0-9]{1,5}$")
_ADDRESS_FORM = "expected tcp://host:port or tls://host:port (IPv6 in brackets: tcp://[::1]:8786)"
#: the largest greeting (the length of a Dask scheduler's first message) the probe accepts
_MAX_GREETING = 1 << 20


def check_scheduler_address(address: str) -> str:
    """``address`` as a Dask scheduler address ``tcp://host:port`` or ``tls://host:port``
    (``host:port`` alone is tcp://); raises :class:`WifiSlamError` naming ``--scheduler`` for
    any other form: another protocol, no port, a port outside 1..65535, a host that is not a
    host name or IP address, an IPv6 address without its brackets, anything after the port."""
    def bad(why: str) -> WifiSlamError:
        return WifiSlamError(f"--scheduler {address}: {why}; {_ADDRESS_FORM}")

    scheme, sep, rest = address.strip().partition("://")
    if not sep:
        scheme, rest = "tcp", address.strip()
    scheme = scheme.lower()
    if scheme not in ("tcp", "tls"):
        raise bad(f"the protocol must be tcp:// or tls://, not {scheme}://")
    if rest.startswith("["):
        close = rest.find("]")
        if close < 0:
            raise bad("no closing bracket ']' after the IPv6 address")
        host, after = rest[1:close], rest[close + 1:]
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            raise bad(f"{host!r} is not an IPv6 address") from None
        if not after.startswith(":"):
            raise bad("no :port after the host" if not after else f"{after!r} after the host")
        shown, port = f"[{host}]", after[1:]
    else:
        if rest.count(":") > 1:
            raise bad("an IPv6 address goes in brackets")
        host, colon, port = rest.partition(":")
        if not colon:
            raise bad("no :port after the host")
        if not _HOST_NAME.match(host):
            raise bad(f"{host!r} is not a host name or IP address")
        shown = host
    if not _PORT.match(port) or not 1 <= int(port) <= 65535:
        raise bad(f"the port must be a number from 1 to 65535, got {port!r}")
    return f"{scheme}://{shown}:{int(port)}"


def scheduler_security(address: str, ca_file=None, cert=None, key=None):
    """The ``distributed.security.Security`` of a ``tls://`` ``--scheduler`` from the files of
    ``--tls-ca-file`` (the certificate authority that signed the cluster's certificates),
    ``--tls-cert`` and ``--tls-key`` (this client's certificate and key, PEM; the key may be in
    the certificate's file); None when none is given (Dask's own configuration then applies).
    Raises :class:`WifiSlamError` for a file that is missing, a key without a certificate, or
    TLS files with a tcp:// address."""
    given = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
    if not any(given.values()):
        return None
    if key and not cert:
        raise WifiSlamError("--tls-key needs --tls-cert (the certificate of that key)")
    for flag, path in given.items():
        if path and not Path(path).is_file():
            raise WifiSlamError(f"{flag} {path}: no such file")
    if not check_scheduler_address(address).startswith("tls://"):
        raise WifiSlamError(f"--tls-ca-file, --tls-cert and --tls-key are for a tls:// "
                            f"--scheduler address, not {address}")
    from distributed.security import Security

    return Security(tls_ca_file=ca_file and str(ca_file), tls_client_cert=cert and str(cert),
                    tls_client_key=key and str(key), require_encryption=True)


class _NotDask(Exception):
    """The endpoint answered, but not as a Dask scheduler does."""


def _read_exactly(sock, n: int) -> bytes:
    data = bytearray()
    while len(data) < n:
        chunk = sock.recv(n - len(data))
        if not chunk:
            raise _NotDask(f"it closed the connection after {len(data)} bytes" if data else
                           "it closed the connection without a word")
        data += chunk
    return bytes(data)


def _probe_scheduler(address: str, security, timeout: float) -> None:
    """Check that a Dask scheduler answers at ``address`` (checked), before Dask's client
    connects: a Dask server sends its handshake first, a length-prefixed message of a few
    hundred bytes. Raises :class:`WifiSlamError` naming ``--scheduler`` when nothing listens,
    nothing answers within ``timeout`` seconds, TLS fails, or what answers is not Dask (whose
    client would read its first bytes as a message length, and try to allocate that much)."""
    scheme, rest = address.split("://", 1)
    host, port = rest.rsplit(":", 1)
    host = host.strip("[]")
    context = None

    def error(why: str) -> WifiSlamError:
        return WifiSlamError(f"--scheduler {address}: {why}")

    if scheme == "tls":
        from distributed.security import Security

        try:
            context = (security or Security()).get_connection_args("client").get("ssl_context")
        except (OSError, ValueError, ssl.SSLError) as exc:
            raise error(f"cannot load the TLS files ({_one_line(exc)})") from None
        if context is None:
            raise error("a tls:// scheduler needs TLS credentials: --tls-ca-file, --tls-cert "
                        "and --tls-key (or Dask's distributed.comm.tls configuration)")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout) as raw:
            with (context.wrap_socket(raw, server_hostname=host) if context else raw) as sock:
                (size,) = struct.unpack("Q", _read_exactly(sock, 8))
                if not 16 <= size <= _MAX_GREETING:
                    raise _NotDask(f"its first bytes are not a Dask message (a length of {size})")
                body = _read_exactly(sock, size)
                (frames,) = struct.unpack_from("Q", body)
                if not 1 <= frames <= 64 or 8 * (frames + 1) > size:
                    raise _NotDask("its first message is not a Dask one")
    except _NotDask as exc:
        raise error(f"not a Dask scheduler: {exc}") from None
    except (socket.timeout, TimeoutError):
        raise error(f"no answer within {timeout:g} s; is it a Dask scheduler?") from None
    except ssl.SSLError as exc:
        raise error(f"TLS failed ({exc.reason or _one_line(exc)}); check --tls-ca-file, "
                    "--tls-cert and --tls-key") from None
    except OSError as exc:
        raise error(f"cannot connect ({_one_line(exc.strerror or exc)})") from None


@contextlib.contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, security=None,
                timeout: float = CONNECT_TIMEOUT_S) -> Iterator:
    """A ``dask.distributed.Client``: of the scheduler at ``scheduler`` (checked by
    :func:`check_scheduler_address` and probed, within ``timeout`` seconds, with the TLS
    credentials ``security`` of :func:`scheduler_security`), else of an in-process
    ``LocalCluster`` of ``workers`` single-threaded worker processes (:func:`_local_cluster`:
    TLS, no HTTP; closed afterwards). An unusable scheduler raises :class:`WifiSlamError`."""
    from distributed import Client

    if scheduler:
        address = check_scheduler_address(scheduler)
        _probe_scheduler(address, security, timeout)
        try:
            client = Client(address, security=security, timeout=f"{timeout}s")
        except OSError as exc:
            raise WifiSlamError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc)})") \
                from None
        with client:
            yield client
        return
    with _local_cluster(workers or default_workers()) as cluster, Client(cluster) as client:
        _close_http_servers(cluster, client)
        yield client


@contextlib.contextmanager
def _local_cluster(workers: int) -> Iterator:
    """A LocalCluster of ``workers`` single-threaded processes that only this process can use:
    on 127.0.0.1, mutual TLS with credentials made for it (``Security.temporary()``, in memory
    only: a client without them cannot connect), no dashboard and no HTTP routes."""
    import logging

    import dask
    from distributed import LocalCluster
    from distributed.security import Security

    # Dask starts an HTTP server on the scheduler and on each worker whatever the arguments;
    # without routes it serves nothing, and _close_http_servers closes it
    no_http = {"distributed.scheduler.http.routes": [], "distributed.worker.http.routes": []}
    with dask.config.set(no_http):  # the nannies keep this config for the workers they start
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               host="127.0.0.1", security=Security.temporary(),
                               dashboard_address=None, worker_dashboard_address=None,
                               scheduler_kwargs={"dashboard": False,
                                                 "dashboard_address": "127.0.0.1:0"},
                               silence_logs=logging.ERROR)
    with cluster:
        yield cluster


def _stop_http(server) -> None:
    """Close the HTTP server of a Dask scheduler or worker (on its event loop)."""
    http = getattr(server, "http_server", None)
    if http is not None:
        http.stop()
    getattr(server, "services", {}).pop("dashboard", None)


async def _stop_http_async(server) -> None:
    _stop_http(server)


def _close_http_servers(cluster, client) -> None:
    """Close the (route-less) HTTP servers of the LocalCluster's scheduler and workers."""
    cluster.sync(_stop_http_async, cluster.scheduler)
    client.run(_stop_worker_http)


def _stop_worker_http(dask_worker) -> None:
    _stop_http(dask_worker)


def check_out(out) -> Path:
    """``out`` as a Path, after checking it can be the output folder (new, or a folder)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise WifiSlamError(f"--out {out}: exists and is not a folder")
    return out


def fit_many(floors: Sequence[FloorSpec], out, *, client=None, workers: int | None = None,
             scheduler: str | None = None, security=None, force: bool = False,
             on_result: Callable[[int, int, FloorResult], None] | None = None) -> list[FloorResult]:
    """Fit every floor into ``out/<name>/`` and write the summary; returns a result per floor,
    in the order of ``floors``.

    Floors whose folder holds a complete run fitted with the settings their row asks for are
    ``skipped``, unless ``force`` (:func:`floors_to_fit`). The others run as Dask tasks on
    ``client`` (or on a client of :func:`open_client`\\ ``(workers, scheduler, security)``,
    opened only when there is something to fit), each replacing the run in its folder.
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

    todo = floors_to_fit(floors, out, force)
    pending = []
    for spec in floors:
        if spec.name in todo:
            pending.append(spec)
        else:
            finished(FloorResult.from_summary(spec.name, "skipped",
                                              FitSummary.read(out / spec.name / FitSummary.FILE)))
    with contextlib.ExitStack() as stack:
        if pending and client is None:  # a scheduler that cannot be reached: nothing written
            n = min(workers, len(pending)) if workers else default_workers(len(pending))
            client = stack.enter_context(open_client(n, scheduler, security))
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
                   ("walks", "walks"), ("walks_joined", "joined"),
                   ("walks_placed_alone", "placed alone"), ("walks_not_placed", "not placed"), ("iterations", "iterations"),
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
    """One page for all floors: a card per floor (its trajectory figure, large enough to read,
    linked to the floor's own report, with the floor's name and key number under it), then the
    summary table. The key number is the map's ATE: after the best rigid transform for a map in
    metres (and with no alignment when anchors placed it), else after a similarity; a failed
    floor shows its reason. Relative links: the page stays valid if ``out`` moves."""
    from urllib.parse import quote

    from .records import FitSummary
    from .report.html import _CSS, _e, _table

    def key_number(r: FloorResult) -> str:
        if r.status == "failed":
            return "failed" + (f": {r.error}" if r.error else "")
        try:
            summary = FitSummary.read(out / r.name / FitSummary.FILE)
        except WifiSlamError:
            summary = None
        rmse = (lambda b: b.get("rmse") if isinstance(b, dict) else None)
        if summary is not None and summary.latent_units == "m" and rmse(summary.ate_rigid_m):
            text = f"map ATE {rmse(summary.ate_rigid_m):.2f} m (rigid, metres)"
            if rmse(summary.ate_absolute_m) is not None:
                text += f", {rmse(summary.ate_absolute_m):.2f} m as anchored"
            return text
        if r.map_ate_m is not None:
            text = f"map ATE {r.map_ate_m:.2f} m (similarity)"
            if r.map_ate_metric_m is not None:
                text += f", {r.map_ate_metric_m:.2f} m in the kernel metric"
            return text
        return r.status + (", no ground truth to score the map" if r.status != "not run" else "")

    cards, rows = [], []
    for r in results:
        folder = out / r.name
        href = f"{quote(r.name)}/report.html" if (folder / "report.html").is_file() else None
        name = f'<a href="{href}">{_e(r.name)}</a>' if href else _e(r.name)
        img = ""
        if (folder / "trajectory.png").is_file():
            src = f"{quote(r.name)}/trajectory.png"
            img = (f'<img src="{src}" alt="map of {_e(r.name)}" loading="lazy">')
            img = f'<a href="{href or src}">{img}</a>'
        facts = ", ".join(x for x in (
            f"{r.scans} scans" if r.scans is not None else "",
            f"{r.walks} walks" if isinstance(r.walks, int) and r.walks > 1 else "",
            f"{r.iterations} iterations" if r.iterations is not None else "") if x)
        key = key_number(r)
        if len(key) > 160:
            key = key[:157].rstrip() + "..."
        cards.append(f'<figure class="floor">{img}<figcaption><b>{name}</b>'
                     f'<span class="key">{_e(key)}</span>'
                     + (f'<span class="n">{_e(facts)}</span>' if facts else "")
                     + "</figcaption></figure>")
        cells = [name] + [_e(_cell(getattr(r, c), c)) for c, _ in SUMMARY_COLUMNS[1:]]
        if r.error:  # a long reason in full in error.txt (linked), its start in the table
            short = r.error if len(r.error) <= 120 else r.error[:117].rstrip() + "..."
            cells[-1] = _e(short)
            if (folder / ERROR_FILE).is_file():
                cells[-1] = f'<a href="{quote(r.name)}/{ERROR_FILE}">{cells[-1]}</a>'
        rows.append(cells)
    headers = ["floor"] + [h for _, h in SUMMARY_COLUMNS[1:]]
    title = f"wifislam fit-many \u2014 {len(results)} floors"
    css = _CSS + (
        ".floors{display:grid;grid-template-columns:repeat(auto-fill,minmax(480px,1fr));"
        "gap:16px;margin:16px 0 24px}"
        "figure.floor img{width:100%;height:auto}"
        "figure.floor figcaption{text-align:left;font-size:.95em}"
        "figure.floor figcaption span{display:block}"
        ".key{font-size:1.05em;font-variant-numeric:tabular-nums}")
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{_e(title)}</title><style>{css}</style></head><body><main>"
            f"<header><h1>{_e(title)}</h1><p class=\"summary\">{_e(_counts(results))}. Each "
            "floor's map links to its own report; under it, the map's ATE (RMSE of the training "
            "map against the ground truth, where the data have it): after the best rigid "
            "transform for a map in metres (phone walks with their inertial streams), after a "
            "similarity for a map in latent coordinates. The table's map ATE is after a "
            "similarity for every floor (metric: in the kernel's metric).</p></header>"
            f'<div class="floors">{"".join(cards)}</div>'
            f"<h2>Summary</h2>{_table(headers, rows)}</main></body></html>\n")
