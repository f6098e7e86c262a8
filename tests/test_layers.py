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


#: the estimators and solvers of the models layer: :mod:`wifislam.models.gp` (the GP
#: mathematics and the objective's terms) sits below them and imports none of them
ESTIMATORS = ["dglvm", "map_gplvm", "isomap", "graphslam", "fingerprinting", "base", "fit"]


def _estimator_imports(path: Path, module: str) -> list[str]:
    """The estimator or solver modules (:data:`ESTIMATORS`) that a module imports."""
    out = []
    for line, target in _imports(path, module, names=True):
        parts = target.split(".")
        if parts[:2] == ["wifislam", "models"] and len(parts) > 2 and parts[2] in ESTIMATORS:
            found = f"{path.name}:{line} imports wifislam.models.{parts[2]}"
            out += [] if found in out else [found]
    return out


def test_gp_below_estimators():
    """No module of ``wifislam.models.gp`` imports an estimator or a solver (lazily neither)."""
    bad = []
    for path, module in _modules():
        if module == "wifislam.models.gp" or module.startswith("wifislam.models.gp."):
            bad += _estimator_imports(path, module)
    assert not bad, "the GP layer imports an estimator or solver:\n" + "\n".join(bad)


def test_the_checker_sees_gp_importing_an_estimator(tmp_path):
    """The check itself can fail: gp modules importing the DGLVM and the solvers are caught."""
    fake = tmp_path / "wifislam" / "models" / "gp" / "x.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("from .. import dglvm\nfrom ..fit.lbfgs import minimize\n"
                    "from . import bound\nfrom ..odometry import rotate\n"
                    "def f():\n    from ...models.fit import svi\n")
    found = _estimator_imports(fake, "wifislam.models.gp.x")
    assert [f.split(" imports ")[1] for f in found] == [
        "wifislam.models.dglvm", "wifislam.models.fit", "wifislam.models.fit"]
