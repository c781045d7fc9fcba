"""The floors of lightloop, held by a test over the import graph (docs/architecture.md).

Every ``import`` and ``from ... import`` in the package's own modules (at module level or
inside a function: a lazy import is still a dependency) is read with :mod:`ast`, resolved
to the top-level package it names, and checked against :data:`ALLOWED`. A module that
looks another of ours up by a string (``importlib.import_module("...controller...")``)
hides a dependency from this test and from every static tool, so that is refused too.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: package -> the packages of ours it may import ("" is the root package: ``__version__``)
ALLOWED: dict[str, set[str]] = {
    "bundle": set(),
    "climate": {"bundle"},
    "controller": {"bundle"},
    "sensor_models": {"bundle"},
    "pictures": {"bundle"},
    "scenario": {"bundle", "climate", "controller", "sensor_models"},
    "farm": {"", "bundle", "climate"},
    "addon": {"", "bundle", "climate", "controller", "sensor_models", "scenario", "farm", "pictures"},
    "demo": {"", "bundle", "climate", "controller", "sensor_models", "scenario", "farm", "pictures",
             "bench"},
    "serve": {"", "bundle", "controller", "sensor_models", "scenario"},
    "bench": {"", "bundle", "controller", "serve"},
}
#: the only packages that may import bpy
BPY_PACKAGES = {"addon", "farm"}
OURS = set(ALLOWED) | {""}
#: the root ``__init__.py`` is the Blender extension's entry point: it registers the add-on
ALLOWED["__init__"] = {"addon"}


def package_modules(root: Path = ROOT):
    """``(package, path)`` for every module of ours (not tests, benchmarks, the venv)."""
    for pkg in ALLOWED:
        for p in sorted((root / pkg).rglob("*.py")):
            yield pkg, p
    yield "", root / "cli.py"
    yield "__init__", root / "__init__.py"


def imports_of(path: Path, root: Path = ROOT) -> list[tuple[str, int]]:
    """``(target, line)`` for each import in ``path``: a top-level package of ours (``""``
    for the root package), ``"bpy"``, or ``"importlib:<text>"`` for a string lookup of ours."""
    rel = path.relative_to(root)
    here = list(rel.parts[:-1])  # the package the module lives in, from the root
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - (node.level - 1)] if node.level > 1 else here
                if node.level - 1 > len(here):
                    raise AssertionError(f"{rel}:{node.lineno}: relative import above the package")
                parts = base + (node.module.split(".") if node.module else [])
                if not parts and node.module is None:  # "from .. import x": x may be a package
                    parts = [a.name for a in node.names][:1] if all(
                        a.name in OURS for a in node.names) else []
                out.append((parts[0] if parts else "", node.lineno))
            elif node.module and node.module.split(".")[0] == "bpy":
                out.append(("bpy", node.lineno))
            elif node.module and node.module.split(".")[0] == "lightloop":
                sub = node.module.split(".")[1:2]
                out.append((sub[0] if sub else "", node.lineno))
        elif isinstance(node, ast.Import):
            for a in node.names:
                top = a.name.split(".")[0]
                if top == "bpy":
                    out.append(("bpy", node.lineno))
                elif top == "lightloop":
                    sub = a.name.split(".")[1:2]
                    out.append((sub[0] if sub else "", node.lineno))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) \
                == "import_module" and node.args:
            text = ast.unparse(node.args[0])
            if "PKG" in text or "lightloop" in text or any(
                    f".{p}" in text or f"{p}." in text for p in OURS if p):
                out.append((f"importlib:{text}", node.lineno))
    return out


def violations(root: Path = ROOT) -> list[str]:
    bad = []
    for pkg, path in package_modules(root):
        allowed = ALLOWED.get(pkg, OURS - {"addon"}) | {pkg}  # the root cli.py: all but the add-on
        for target, line in imports_of(path, root):
            where = f"{path.relative_to(root)}:{line}"
            if target == "bpy":
                if pkg not in BPY_PACKAGES:
                    bad.append(f"{where}: imports bpy (only {sorted(BPY_PACKAGES)} may)")
            elif target.startswith("importlib:"):
                bad.append(f"{where}: looks up {target[10:]} by name; import it plainly")
            elif target in OURS and target not in allowed:
                bad.append(f"{where}: '{pkg or 'lightloop'}' imports '{target or 'lightloop'}' "
                           f"(allowed: {sorted(x or 'lightloop' for x in allowed - {pkg})})")
    return bad


def test_no_package_imports_one_above_it():
    assert violations() == []


@pytest.mark.parametrize("where, line, why", [
    ("bundle/format.py", "from ..controller import core", "'bundle' imports 'controller'"),
    ("climate/solar.py", "from ..farm import sun", "'climate' imports 'farm'"),
    ("controller/core.py", "from ..sensor_models import effects", "'controller' imports 'sensor_models'"),
    ("sensor_models/model.py", "    from ..controller.loop import run", "'sensor_models' imports 'controller'"),
    ("farm/plan.py", "import lightloop.controller.core", "'farm' imports 'controller'"),
    ("controller/loop.py", "import bpy", "imports bpy"),
    ("scenario/spec.py", "from ..demo import report", "'scenario' imports 'demo'"),
    ("demo/run.py", "m = importlib.import_module(f'{PKG}.controller.loop')", "by name"),
])
def test_the_layer_test_fails_on_a_forbidden_import(tmp_path, where, line, why):
    """A copy of the tree with one forbidden import added is caught, naming file and rule."""
    for pkg, path in package_modules():
        dst = tmp_path / path.relative_to(ROOT)
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_text(path.read_text(encoding="utf-8"), encoding="utf-8")
    assert violations(tmp_path) == []
    target = tmp_path / where
    text = target.read_text(encoding="utf-8")
    if line.startswith("    "):  # inside a function: a lazy import is a dependency too
        text += f"\n\ndef _added():\n{line}\n"
    else:
        text += f"\n{line}\n"
    target.write_text(text, encoding="utf-8")
    found = violations(tmp_path)
    assert len(found) == 1 and found[0].startswith(where) and why in found[0], found


def test_docs_architecture_table_is_the_allowed_imports():
    """docs/architecture.md's table of floors says what ALLOWED enforces, row for row."""
    import re

    rows = {}
    for line in (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8").splitlines():
        m = re.match(r"\|\s*[\w ]+\|\s*`(\w+)/`\s*\|([^|]*)\|", line)
        if m:
            names = set(re.findall(r"`(\w+)`", m.group(2)))
            rows[m.group(1)] = {"" if n == "lightloop" else n for n in names}
    packages = {p for p in ALLOWED if p != "__init__"}
    assert set(rows) == packages
    for pkg in packages:
        assert rows[pkg] == ALLOWED[pkg], pkg
