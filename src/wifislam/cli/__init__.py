"""The ``wifislam`` command line: a thin layer over the Python API.

Every subcommand exits 0 on success and 2 on bad usage or bad input, with a one-line reason on
stderr (add ``--debug`` for the traceback).


One module per group of subcommands (:mod:`.fit`, :mod:`.results`, :mod:`.data_commands`,
:mod:`.experiments`), each with a ``register(add)`` that adds its parsers; :mod:`._common` holds
what they share. Bad input raises :class:`~wifislam.errors.WifiSlamError`, which :func:`main`
turns into the one-line message."""

from __future__ import annotations

import argparse
import os
import re
import sys
import warnings

from .. import __version__
from ..errors import WifiSlamError
from . import data_commands, experiments, export, fit, fit_many, results
from ._common import fmt, jax_ready, print_warnings_as_lines, sigterm_as_interrupt

__all__ = ["main", "build_parser"]

def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="wifislam",
        description="Label-free WiFi-SLAM: recover the walk, a signal map per access point and a "
                    "localizer from unlabelled WiFi scans.",
        epilog=fmt("""
            typical session:
              wifislam data fetch uw-floor
              wifislam info ~/.cache/wifislam/uw-floor.txt
              wifislam fit ~/.cache/wifislam/uw-floor.txt --method dglvm --out run
              wifislam evaluate run ~/.cache/wifislam/uw-floor.txt
              wifislam report run

            run 'wifislam COMMAND --help' for the options and examples of each command."""),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"wifislam {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add(name, help_, func, examples):
        p = sub.add_parser(name, help=help_, description=help_, epilog=fmt(examples),
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        # SUPPRESS: without the flag here, 'wifislam --debug COMMAND' keeps the top-level value
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
        p.set_defaults(func=func)
        return p

    for module in (fit, fit_many, results, export, data_commands, experiments):
        module.register(add)
    return parser


_TMP_NAME = re.compile(r"(?P<dir>^|[\\/])\.(?P<name>[^\\/]+?)\.[A-Za-z0-9_]{6,}\.tmp$")


def _os_error_text(exc: OSError) -> str:
    """``reason: path`` of an OSError, naming the final file rather than a temporary one."""
    name = exc.filename
    if name is not None:
        name = _TMP_NAME.sub(lambda m: m.group("dir") + m.group("name"), str(name))
    reason = exc.strerror or str(exc)
    return f"{reason}: {name}" if name is not None else reason


def _one_line(text: str) -> str:
    return " ".join(str(text).split()) or "(no message)"


def main(argv=None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status.

    0 = success, 2 = bad usage or bad input (one line on stderr), 130 = interrupted (Ctrl-C),
    143 = terminated (SIGTERM, SIGHUP), 1 = an unexpected internal error (one line; ``--debug``
    re-raises every error with its traceback).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help/--version (0) or bad usage (2, argparse printed why)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    debug = getattr(args, "debug", False)
    name = args.command + (f" {args.data_command}" if getattr(args, "data_command", None) else "")
    try:
        with warnings.catch_warnings(), sigterm_as_interrupt():
            print_warnings_as_lines()
            if args.command == "reproduce":
                jax_ready()
            return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. 'wifislam info DIR | head': the reader left, stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except WifiSlamError as exc:
        if debug:
            raise
        print(f"wifislam {name}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # missing files, permissions, a full disk, a file where a folder goes
        if debug:
            raise
        print(f"wifislam {name}: error: {_one_line(_os_error_text(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP (Terminated)
        if debug:
            raise
        print(f"\nwifislam {name}: interrupted", file=sys.stderr)
        return getattr(exc, "exit_status", 130)
    except Exception as exc:  # a bug: still one line, the traceback with --debug
        if debug:
            raise
        print(f"wifislam {name}: internal error ({type(exc).__name__}): {_one_line(exc)}; "
              "rerun with --debug for the traceback", file=sys.stderr)
        return 1
