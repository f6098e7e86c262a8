"""The package's layers depend in one direction only:

    base (errors, io, paths, defaults, _jax) -> data -> walks -> models -> evaluation -> workflow -> cli

A module may import from its own layer and the layers to its left, never to its right; imports
inside functions count too (a lazy import is still a dependency). This test reads every module's
source (nothing is imported) and fails on any import that points up.
"""

from __future__ import annotations

import ast
from pathlib import Path

import wifislam

PACKAGE = Path(wifislam.__file__).parent
#: layer order; the top-level modules not named here are the base layer
LAYERS = ["base", "data", "walks", "models", "evaluation", "workflow", "cli"]


def _layer(module: str) -> str:
    """The layer of ``wifislam.x.y`` (or of ``wifislam`` itself)."""
    parts = module.split(".")
    if len(parts) == 1:
        return "package"
    top = parts[1]
    if top in ("data", "walks", "models", "evaluation", "workflow"):
        return top
    if top in ("cli", "__main__"):
        return "cli"
    return "base"


def _imports(path: Path, module: str, names: bool = False):
    """(line, imported module) of every import statement in the file, resolved to absolute;
    ``names``: ``from a import b`` also yields ``a.b`` (b may be a module)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if node.module is None:  # from . import x: each name may be a module
                for alias in node.names:
                    yield node.lineno, f"{target}.{alias.name}"
            else:
                yield node.lineno, target
                if names:
                    for alias in node.names:
                        yield node.lineno, f"{target}.{alias.name}"


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        yield path, ".".join(parts)


def test_no_import_points_up():
    bad = []
    for path, module in _modules():
        here = _layer(module)
        if here == "package":  # wifislam/__init__.py re-exports from every layer, lazily
            continue
        for line, target in _imports(path, module):
            if not (target == "wifislam" or target.startswith("wifislam.")):
                continue
            there = _layer(target)
            if there == "package":
                bad.append(f"{path.relative_to(PACKAGE)}:{line} imports the top-level package")
            elif LAYERS.index(there) > LAYERS.index(here):
                bad.append(f"{path.relative_to(PACKAGE)}:{line} ({here}) imports {target} ({there})")
    assert not bad, "imports that point up a layer:\n" + "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The check itself can fail: a models module importing the workflow is caught."""
    fake = tmp_path / "wifislam" / "models" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("def f():\n    from ..workflow import scoring\n")
    found = [t for _, t in _imports(fake, "wifislam.models.x")]
    assert found == ["wifislam.workflow"]
    assert LAYERS.index(_layer(found[0])) > LAYERS.index(_layer("wifislam.models.x"))


def test_walks_need_no_jax():
    """The walks layer is numpy and scipy: no module of it imports JAX, optax or the models."""
    bad = []
    for path, module in _modules():
        if _layer(module) != "walks":
            continue
        for line, target in _imports(path, module):
            if target.split(".")[0] in ("jax", "optax") or target == "wifislam._jax":
                bad.append(f"{path.relative_to(PACKAGE)}:{line} imports {target}")
    assert not bad, "the walks layer imports JAX:\n" + "\n".join(bad)


#: the estimators, their test-time inference and the solvers of the models layer:
#: :mod:`wifislam.models.gp` (the GP mathematics and the objective's terms) sits below them and
#: imports none of them, directly or through another module
ESTIMATORS = ["dglvm", "bgplvm", "map_gplvm", "isomap", "graphslam", "fingerprinting", "base", "fit",
              "inference"]


def _model_imports(path: Path, module: str, known) -> list[tuple[int, str]]:
    """(line, module) of every ``wifislam.models`` module that a module imports, ``from a
    import b`` resolved to ``a.b`` where that is a module of ``known``."""
    out = []
    for line, target in _imports(path, module, names=True):
        while target and target not in known and "." in target:
            target = target.rsplit(".", 1)[0]
        if target in known and target.startswith("wifislam.models.") and target != module:
            out.append((line, target))
    return out


def _estimator_imports(paths: dict, roots) -> list[str]:
    """The estimator or solver modules (:data:`ESTIMATORS`) that the modules ``roots`` import,
    directly or through other modules of ``paths`` (module -> file): one chain each."""
    bad, seen = [], {}
    stack = [(m, f"{m}") for m in roots]
    while stack:
        module, chain = stack.pop()
        for line, target in _model_imports(paths[module], module, paths):
            if target.split(".")[2] in ESTIMATORS:
                bad.append(f"{chain}:{line} imports {target}")
            elif target not in seen and not target.startswith("wifislam.models.gp"):
                seen[target] = True
                stack.append((target, f"{chain}:{line} -> {target}"))
    return sorted(set(bad))


def test_gp_below_estimators():
    """No module of ``wifislam.models.gp`` imports an estimator or a solver, directly or through
    another models module, lazily neither."""
    paths = {module: path for path, module in _modules()}
    gp = [m for m in paths if m == "wifislam.models.gp" or m.startswith("wifislam.models.gp.")]
    bad = _estimator_imports(paths, gp)
    assert not bad, "the GP layer imports an estimator or solver:\n" + "\n".join(bad)


def test_the_checker_sees_gp_importing_an_estimator(tmp_path):
    """The check itself can fail: a gp module importing the DGLVM, a solver (lazily), or a
    helper that imports an estimator is caught; the GP layer's own imports are not."""
    root = tmp_path / "wifislam" / "models"
    (root / "gp").mkdir(parents=True)
    files = {"wifislam.models.gp.x": ("gp/x.py", "from .. import dglvm, helper\n"
                                       "from . import y\n"
                                       "def f():\n    from ..fit.lbfgs import minimize\n"),
             "wifislam.models.gp.y": ("gp/y.py", "from ..constants import LOG2PI\n"),
             "wifislam.models.helper": ("helper.py", "from .base import LatentModel\n"),
             "wifislam.models.constants": ("constants.py", ""),
             "wifislam.models.dglvm": ("dglvm.py", ""), "wifislam.models.base": ("base.py", ""),
             "wifislam.models.fit.lbfgs": ("fit/lbfgs.py", "")}
    paths = {}
    for module, (rel, text) in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        paths[module] = path
    found = _estimator_imports(paths, ["wifislam.models.gp.x", "wifislam.models.gp.y"])
    assert found == ["wifislam.models.gp.x:1 -> wifislam.models.helper:1 imports wifislam.models.base",
                     "wifislam.models.gp.x:1 imports wifislam.models.dglvm",
                     "wifislam.models.gp.x:4 imports wifislam.models.fit.lbfgs"]
