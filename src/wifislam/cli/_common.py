"""What the subcommands share: argument types, loading the input, progress bars, warnings,
the run folder a command reads."""

from __future__ import annotations

import contextlib
import sys
import textwrap
import warnings
from pathlib import Path

from ..workflow import settings
from ..workflow.fit_one import join, load_inputs, take_split  # noqa: F401  (shared by the commands)

def fmt(text: str) -> str:
    return textwrap.dedent(text).strip("\n")


def int_at_least(lo: int):
    """An argparse type: a whole number >= lo (:func:`wifislam.workflow.settings.int_at_least`)."""
    return settings.argparse_type(settings.int_at_least(lo))


positive_int = int_at_least(1)
nonneg_int = int_at_least(0)


def float_above(lo: float, inclusive: bool):
    """An argparse type: a finite float > lo (>= lo when ``inclusive``;
    :func:`wifislam.workflow.settings.float_above`)."""
    return settings.argparse_type(settings.float_above(lo, inclusive))


positive_float = float_above(0.0, inclusive=False)
nonneg_float = float_above(0.0, inclusive=True)


class Progress:
    """tqdm progress bar on a terminal, silent otherwise.

    Called as ``callback(iteration, objective)`` after each optimiser iteration. Iterations are
    counted here (a two-stage fit restarts its own count at each stage).
    """

    def __init__(self, total: int, enabled: bool, desc: str, label: str = "ELBO", start: int = 0):
        self.bar = None
        self.count = int(start)
        self.label = label
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total or None, desc=desc, unit="it", leave=True, file=sys.stderr,
                            initial=self.count)

    def __call__(self, iteration: int, objective: float):
        self.count += 1
        if self.bar is not None:
            self.bar.n = min(self.count, self.bar.total) if self.bar.total else self.count
            self.bar.set_postfix_str(f"{self.label} {objective:.4g}", refresh=False)
            self.bar.refresh()

    def note(self, text: str) -> None:
        """A line on stderr that does not break the bar (above it, on a terminal)."""
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)
        else:
            print(text, file=sys.stderr, flush=True)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class WarningsToStderr:
    """Context manager: hold back the warnings raised inside (a progress bar may be drawing),
    then show them through the command's warning printer (:func:`print_warnings_as_lines`)."""

    def __enter__(self):
        self._cm = warnings.catch_warnings(record=True)  # keeps the command's filters
        self.caught = self._cm.__enter__()
        return self

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)
        for w in self.caught:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        return False


def print_warnings_as_lines():
    """Show every warning of a command as one ``warning: ...`` line on stderr (no library path,
    no source line, each text once). Call inside ``warnings.catch_warnings()``."""
    seen = set()

    def show(message, category, filename, lineno, file=None, line=None):
        text = str(message).strip()
        text = text.splitlines()[0] if text else ""
        if text and text not in seen:
            seen.add(text)
            print(f"warning: {text}", file=sys.stderr)

    warnings.showwarning = show
    warnings.simplefilter("always")
    for category in (RuntimeWarning, DeprecationWarning, FutureWarning):
        warnings.filterwarnings("ignore", category=category)


def say(args, msg: str):
    if not getattr(args, "quiet", False):
        print(msg)


def jax_ready():
    """Set up JAX (its compilation cache) just before the first model is made or loaded, so
    that bad input is reported before the ~2 s of importing JAX."""
    from .._jax import enable_compilation_cache

    enable_compilation_cache()


def load_run(run_dir):
    """The model of a run folder, after finishing any commit a killed command left there."""
    from ..workflow.run_folder import recover

    recover(run_dir)
    jax_ready()
    from ..models.persistence import load_model

    return load_model(run_dir)


@contextlib.contextmanager
def writing_into_run(run_dir, *paths):
    """Around a command's writes of ``paths``: refuses first to replace a file of the user's in
    the run folder ``run_dir``, then records the new entries in the run's manifest (paths
    outside the run folder are the user's choice and are left alone)."""
    from ..workflow.run_folder import check_may_write, record_written

    run_dir = Path(run_dir)
    inside = [Path(p) for p in paths if Path(p).parent.resolve() == run_dir.resolve()]
    check_may_write(run_dir, *(p.name for p in inside))
    yield
    record_written(run_dir, [p for p in inside if p.exists()])


class Terminated(KeyboardInterrupt):
    """SIGTERM (or SIGHUP) arrived: what ``timeout``, Slurm, Kubernetes and systemd send. Handled
    as Ctrl-C is (a fit saves its checkpoint), with exit status 143 (128 + 15)."""

    exit_status = 143


def sigterm_as_interrupt():
    """In the ``with`` block, SIGTERM and SIGHUP raise :class:`Terminated` (main thread only)."""
    import signal

    from ..workflow.signals import STOP_SIGNALS, handled_signals

    def raise_terminated(num, frame):
        raise Terminated(signal.Signals(num).name)

    return handled_signals(raise_terminated, [s for s in STOP_SIGNALS if s != signal.SIGINT])


def eval_input(args):
    """The trace ``localize``/``evaluate`` work on, loaded before the model (bad input first)."""
    split = split_of(args)
    traces, label = load_inputs([args.path])
    return join(take_split(traces, split), label)


def split_of(args) -> str:
    """--split, or by default the held-out 'test' part of the file the run was fitted on and
    every scan of any other file."""
    if args.split:
        return args.split
    from ..workflow.outputs import default_split

    split = default_split(args.run, args.path)
    if split == "test" and not getattr(args, "quiet", False):
        print(f"note: {args.path} is the run's training file: using its 'test' split "
              "(--split all for every scan)", file=sys.stderr)
    return split


def safe_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "-" for c in name)


def describe_settings(model) -> str:
    """A short list of the settings that matter most, e.g. "q=2, motion prior 1, 400 iterations"."""
    p = model.settings_json()
    bits = [f"q={p['latent_dim']}"] if "latent_dim" in p else []
    if p.get("diversity"):
        bits.append(f"diversity {p['diversity']:g}")
    if "dynamics" in p and not p.get("odometry"):
        bits.append("dynamics prior" if p["dynamics"] else "no dynamics prior")
    if p.get("motion_prior"):
        bits.append(f"motion prior {p['motion_prior']:g}")
    if p.get("odometry"):
        bits.append("PDR odometry (a map in metres)")
    if "max_iter" in p:
        bits.append(f"{p['max_iter']} iterations")
    return ", ".join(bits)
