"""The settings of a fit, declared once: the command line, the manifests and the checks read them.

Each :class:`FitSetting` is one option of ``wifislam fit`` (a :class:`~.fit_one.FitOptions`
field): its flag, how its text is parsed (a ``wifislam fit`` argument, a ``fit-many`` manifest
cell), its help, and the model constructor setting it sets, if any (checked against the method
by :func:`wifislam.models.registry.accepts`). In the spirit of scikit-learn's
``_parameter_constraints``: the command's flags (:func:`add_fit_arguments`), the manifest's
columns (:func:`manifest_parsers`), the flags that must apply to the method
(:data:`MODEL_FLAGS`) and the constructor values (:func:`model_values`) come from
:data:`FIT_SETTINGS`, so that a new setting is one entry here.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Callable

from ..data.preprocess import PREPROCESSING_METHODS
from ..defaults import DEFAULT_MAX_ITER, DEFAULT_PRESET
from ..models.registry import METHODS, PRESETS

__all__ = ["FitSetting", "FIT_SETTINGS", "DEFAULT_METHOD", "MODEL_FLAGS", "LABEL_FREE_METHODS", "int_at_least",
           "float_above", "choice", "boolean", "argparse_type", "add_fit_arguments", "manifest_parsers",
           "model_values"]


# ----------------------------------------------------------------------------- parsers
def int_at_least(lo: int) -> Callable[[str], int]:
    """A parser of whole numbers >= ``lo``; ValueError naming the problem."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise ValueError(f"expected a whole number, got {text!r}") from None
        if v < lo:
            raise ValueError(f"must be at least {lo}, got {v}")
        return v
    parse.__name__ = f"int>={lo}"
    return parse


def float_above(lo: float, inclusive: bool) -> Callable[[str], float]:
    """A parser of finite numbers above ``lo`` (or at least, ``inclusive``); NaN is refused."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise ValueError(f"expected a number, got {text!r}") from None
        if not ((v >= lo if inclusive else v > lo) and v != float("inf")):  # NaN fails both
            raise ValueError(f"must be {'at least' if inclusive else 'more than'} {lo:g}, "
                             f"got {text}")
        return v
    parse.__name__ = f"float{'>=' if inclusive else '>'}{lo:g}"
    return parse


def choice(options) -> Callable[[str], str]:
    """A parser of one of ``options``."""
    options = tuple(options)

    def parse(text: str) -> str:
        if text not in options:
            raise ValueError(f"expected one of {', '.join(options)}, got {text!r}")
        return text
    parse.options = options
    return parse


_BOOL = {"": False, "0": False, "false": False, "no": False, "n": False,
         "1": True, "true": True, "yes": True, "y": True}


def boolean(text: str) -> bool:
    """true/false, 1/0, yes/no, y/n (an empty cell: false)."""
    try:
        return _BOOL[text.lower()]
    except KeyError:
        raise ValueError(f"expected true or false (or 1/0, yes/no), got {text!r}") from None


# ----------------------------------------------------------------------------- the table
@dataclasses.dataclass(frozen=True)
class FitSetting:
    """One option of ``wifislam fit``.

    name : the :class:`~.fit_one.FitOptions` field (and the ``argparse`` destination)
    flag : the command-line flag
    parse : text -> value (ValueError with the reason); None for a switch (``store_true``)
    help : the flag's help text
    model_key : the model constructor setting it sets (the flag must apply to the method), or
        None for an option of the run (the data, the output, the odometry's mode)
    model_value : the constructor value of the option's value (default: the value itself;
        ``--no-dynamics`` sets ``dynamics=False``); None = the preset's
    metavar, default, required : as ``argparse`` takes them
    manifest : whether a ``fit-many`` manifest may set it (not the run folder's controls)
    """

    name: str
    flag: str
    parse: Callable[[str], Any] | None
    help: str
    model_key: str | None = None
    model_value: Callable[[Any], Any] | None = None
    metavar: str | None = None
    default: Any = None
    required: bool = False
    manifest: bool = True

    @property
    def choices(self):
        return getattr(self.parse, "options", None)

    def value_for_model(self, value):
        """The constructor value of the option's ``value`` (None: the preset's)."""
        if value is None:
            return None
        return value if self.model_value is None else self.model_value(value)


#: ``wifislam fit --method``'s default
DEFAULT_METHOD = "dglvm"
#: the methods ``fit`` takes (the label-free ones)
LABEL_FREE_METHODS = tuple(m for m, info in METHODS.items() if info.label_free)

FIT_SETTINGS: tuple[FitSetting, ...] = (
    FitSetting("method", "--method", choice(LABEL_FREE_METHODS),
               f"model (default: {DEFAULT_METHOD})", default=DEFAULT_METHOD),
    FitSetting("preset", "--preset", choice(sorted(PRESETS)),
               "settings of the model: 'recommended' (default; bgplvm/dglvm: q=2 with the motion "
               "prior, the best maps measured) or 'paper' (the paper's: q=10, no motion prior; "
               "what 'reproduce' runs). Flags below override either", default=DEFAULT_PRESET),
    FitSetting("latent_dim", "--latent-dim", int_at_least(1),
               "latent dimensions (default: 2; 10 with --preset paper for bgplvm/dglvm)",
               model_key="latent_dim", metavar="Q"),
    FitSetting("inducing", "--inducing", int_at_least(1),
               "inducing points (bgplvm/dglvm; default 50, capped at the number of scans)",
               model_key="num_inducing", metavar="M"),
    FitSetting("diversity", "--diversity", float_above(0.0, True),
               "weight of the diversity prior (dglvm; default 0.01, the paper's)",
               model_key="diversity", metavar="LAMBDA"),
    FitSetting("no_dynamics", "--no-dynamics", None, "drop the dynamics prior over scan times",
               model_key="dynamics", model_value=lambda on: False if on else None),
    FitSetting("motion_prior", "--motion-prior", float_above(0.0, True),
               "bgplvm/dglvm: weight of the motion prior (few sharp turns, steady pace; not in the "
               "paper; default 1 with --preset recommended, 0 = off)",
               model_key="motion_prior", metavar="GAMMA"),
    FitSetting("init", "--init", choice(("pca", "isomap")),
               "initialisation of the latent points", model_key="init"),
    FitSetting("preprocessing", "--preprocessing", choice(PREPROCESSING_METHODS),
               "RSSI preprocessing (default uw-classic: absent = -92 dBm, (rssi+85)/15)",
               model_key="preprocessing"),
    FitSetting("seed", "--seed", int_at_least(-2**63), "random seed (default 0)",
               model_key="seed"),
    FitSetting("max_iter", "--max-iter", int_at_least(1),
               f"L-BFGS iterations in all (default {DEFAULT_MAX_ITER}, as 'reproduce')",
               model_key="max_iter", metavar="N"),
    FitSetting("time_budget", "--time-budget", float_above(0.0, False),
               "stop fitting after this long", model_key="time_budget", metavar="SECONDS"),
    FitSetting("solver", "--solver", choice(("auto", "lbfgs", "svi")),
               "bgplvm/dglvm: lbfgs (full batch), svi (stochastic variational, minibatches of "
               "walk stretches, memory independent of the number of scans; --max-iter counts "
               "epochs) or auto (default: svi from 2000 scans)", model_key="solver"),
    FitSetting("batch_size", "--batch-size", int_at_least(1),
               "scans per minibatch of --solver svi (default 512)", model_key="batch_size",
               metavar="B"),
    FitSetting("split", "--split", str,
               "fit this split of every file (an error where a file has none); default: a file's "
               "'train' split where its data set defines one (the UW paper file: lap 1), else "
               "every scan", metavar="NAME"),
    FitSetting("all_scans", "--all-scans", None, "fit every scan, ignoring a train split"),
    FitSetting("resume", "--resume", None,
               "continue an interrupted fit from DIR to --max-iter iterations in all (or "
               "its placement of phone walks, where it stopped there)",
               manifest=False),
    FitSetting("force", "--force", None,
               "replace the run already in DIR (its model, evaluation, maps, report; other files "
               "are kept)", manifest=False),
    FitSetting("out", "--out", str,
               "run folder to write (new or empty, unless --force or --resume)", metavar="DIR",
               required=True, manifest=False),
    FitSetting("odometry", "--odometry", choice(("auto", "pdr", "none")),
               "bgplvm/dglvm: fuse pedestrian dead reckoning (steps and headings from the phone's "
               "inertial streams) into a map in metres. auto (default): when every walk has "
               "inertial streams and the latent space is 2-D; pdr: always (an error if it "
               "cannot); none: WiFi only", default="auto"),
    FitSetting("anchors", "--anchors", str,
               "a few known positions (trace,time,x,y; metres in the building's frame) that put "
               "the odometry map (or graphslam's) in building coordinates", metavar="FILE.csv"),
    FitSetting("floor_plan", "--floor-plan", str,
               "the floor's plan (GeoJSON; ILC's geojson_map.json, with its floor_info.json "
               "beside it), for graphslam and the odometry model: the map is registered onto its "
               "walkable space and held to it, in the plan's frame", model_key="floor_plan",
               metavar="FILE"),
    FitSetting("checkpoint_every", "--checkpoint-every", float_above(0.0, True),
               "save the fit's state into DIR this often, so that --resume continues it after a "
               "kill (SIGKILL, the OOM killer); default 60, 0 = only when interrupted (Ctrl-C, "
               "SIGTERM)", metavar="SECONDS", default=60.0, manifest=False),
)

#: ``(flag, constructor setting)`` of every option that sets a model setting
MODEL_FLAGS = tuple((s.flag, s.model_key) for s in FIT_SETTINGS if s.model_key is not None)


# ----------------------------------------------------------------------------- readers
def argparse_type(parse):
    """``parse`` as an ``argparse`` type: its ValueError becomes the usage error's message."""
    def convert(text: str):
        try:
            return parse(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    convert.__name__ = getattr(parse, "__name__", "value")
    return convert


def add_fit_arguments(parser: argparse.ArgumentParser) -> None:
    """``wifislam fit``'s options (after its positional paths), in :data:`FIT_SETTINGS`' order."""
    for s in FIT_SETTINGS:
        kw: dict[str, Any] = {"help": s.help}
        if s.parse is None:
            kw["action"] = "store_true"
        elif s.choices is not None:
            kw["choices"] = list(s.choices)
        elif s.parse is not str:
            kw["type"] = argparse_type(s.parse)
        if s.parse is not None:
            if s.metavar:
                kw["metavar"] = s.metavar
            if s.default is not None:
                kw["default"] = s.default
        if s.required:
            kw["required"] = True
        parser.add_argument(s.flag, dest=s.name, **kw)


def manifest_parsers() -> dict[str, Callable[[str], Any]]:
    """Column -> parser of each setting a ``fit-many`` manifest may set (a switch parses as
    :func:`boolean`; a path is resolved later, against the manifest's folder)."""
    return {s.name: (boolean if s.parse is None else s.parse)
            for s in FIT_SETTINGS if s.manifest}


def model_values(opts) -> dict:
    """``{constructor setting: value}`` of the options ``opts`` (a
    :class:`~.fit_one.FitOptions` or the command's namespace), None where the preset's applies."""
    return {s.model_key: s.value_for_model(getattr(opts, s.name, None))
            for s in FIT_SETTINGS if s.model_key is not None}
