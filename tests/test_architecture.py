"""The import rules of docs/architecture.md, checked on the source (AST), not by convention.

* ``heactv.system.engine`` imports nothing of the vehicle, the studies, the CLI or the FMU shims:
  it runs any FMI 2.0 system.
* ``heactv.system.vehicle`` imports the engine, ``heactv.fmus`` and ``heactv.components`` only.
* ``heactv.system.studies`` import the engine, the vehicle, ``heactv.components`` and
  ``heactv.fmus`` (never the CLI).
* ``heactv.components`` import no other heactv package (pure physics).
* No module imports another module's private name (``from m import _x``, ``m._x``), ours or a
  library's.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: source folder -> import name (pyproject.toml's package-dir)
PACKAGES = {"components": "heactv.components", "fmus": "heactv.fmus", "system": "heactv.system"}

#: names with a leading underscore that are public API (the standard library's)
PUBLIC_UNDERSCORE = {"os._exit", "sys._getframe"}

ALLOWED = {
    "heactv.system.engine": ("heactv.system.engine", "heactv.components.errors"),
    "heactv.system.vehicle": ("heactv.system.engine", "heactv.system.vehicle", "heactv.fmus", "heactv.components"),
    "heactv.system.studies": ("heactv.system.engine", "heactv.system.vehicle", "heactv.system.studies",
                              "heactv.fmus", "heactv.components"),
    "heactv.components": ("heactv.components",),
}


def _modules():
    for folder, pkg in PACKAGES.items():
        for path in sorted((ROOT / folder).rglob("*.py")):
            if "build" in path.relative_to(ROOT).parts[1:]:
                continue
            rel = path.relative_to(ROOT / folder).with_suffix("")
            parts = [p for p in rel.parts if p != "__init__"]
            yield path, ".".join([pkg, *parts]), path.name == "__init__.py"


def _imports(path: Path, module: str, is_package: bool):
    """``(line, imported module, names)`` of every import, relative ones resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name, [], {a.name: a.asname or a.name}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            yield node.lineno, target, [a.name for a in node.names], {a.name: a.asname or a.name for a in node.names}


def _layer(module: str) -> str | None:
    for layer in ALLOWED:
        if module == layer or module.startswith(layer + "."):
            return layer
    return None


MODULES = list(_modules())


def test_the_source_tree_is_found():
    names = {m for _, m, _ in MODULES}
    assert {"heactv.system.engine.master", "heactv.system.engine.run", "heactv.system.vehicle.scenario",
            "heactv.system.studies.bench", "heactv.components.estimator"} <= names


def _targets(target: str, names: list[str]) -> list[str]:
    """The modules an import names: ``from heactv.system.engine import fmu`` is
    ``heactv.system.engine.fmu``; ``from heactv.system.engine.fmu import Instance`` is
    ``heactv.system.engine.fmu``."""
    if not names:
        return [target]
    return [f"{target}.{n}" if _is_module(target, n) else target for n in names]


@pytest.mark.parametrize("path,module,is_package", MODULES, ids=[m for _, m, _ in MODULES])
def test_layers_import_only_what_they_may(path, module, is_package):
    layer = _layer(module)
    if layer is None:
        return
    bad = []
    for line, target, names, _ in _imports(path, module, is_package):
        for t in _targets(target, names):
            if t.startswith("heactv.") and not any(t == a or t.startswith(a + ".") for a in ALLOWED[layer]):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {module} imports {t}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("path,module,is_package", MODULES, ids=[m for _, m, _ in MODULES])
def test_no_private_name_crosses_a_module(path, module, is_package):
    bad = []
    tree = ast.parse(path.read_text(), str(path))
    aliases = {}
    for line, target, names, alias in _imports(path, module, is_package):
        if target == "__future__":
            continue
        for n in names:
            if n.startswith("_") and not n.startswith("__"):
                # a package's own private helper module is part of the package (components._params)
                same_package = target.rpartition(".")[0] == module.rpartition(".")[0] or target == module.rpartition(".")[0]
                if not (same_package and _is_module(target, n)):
                    bad.append(f"{path.relative_to(ROOT)}:{line}: imports private {n} from {target}")
        for n, local in alias.items():
            aliases[local] = f"{target}.{n}" if names else n
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and node.value.id in aliases and node.attr.startswith("_") and not node.attr.startswith("__") \
                and f"{aliases[node.value.id]}.{node.attr}" not in PUBLIC_UNDERSCORE:
            bad.append(f"{path.relative_to(ROOT)}:{node.lineno}: uses private {node.value.id}.{node.attr}")
    assert not bad, "\n".join(bad)


def _is_module(package: str, name: str) -> bool:
    """Whether ``package.name`` is a module of ours (``from . import _params``)."""
    for folder, pkg in PACKAGES.items():
        if package == pkg or package.startswith(pkg + "."):
            sub = package[len(pkg):].strip(".").split(".") if package != pkg else []
            base = ROOT / folder / Path(*sub) if sub else ROOT / folder
            return (base / f"{name}.py").is_file() or (base / name).is_dir()
    return False
