"""The library's seams (issue 18): modules talk through names their owners declare, functions stay short.

Both rules are read off the source with :mod:`ast`, so a new module or helper is covered the day it
is written:

* no module imports a private name (``_x``) of another module, nor reaches one as an attribute of an
  imported module (``mod._x``); a private *module* (``pkg._helpers``) is package-private and may be
  imported by the modules of its own package (``irl_lab._validation`` and ``irl_lab._cvx`` by the
  library, for example), and by nobody else;
* no function is longer than 100 lines of code (its docstring not counted).

The first rule covers the helpers the tests share (``tests/grading/_support.py``, the conftests,
``tests/strategies.py``: every module under ``tests/`` that is not a ``test_*`` file nor a
submission) as well: they talk to the package through its public names, as a notebook would. The
``test_*`` files themselves may unit-test private helpers.
"""
from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "irl_lab"
TESTS = PACKAGE.parent / "tests"
MAX_FUNCTION_LINES = 100


def _parsed(paths):
    for path in paths:
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        is_pkg = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_pkg else parts)
        package = name if is_pkg else name.rpartition(".")[0]
        yield path, name, package, ast.parse(path.read_text(), filename=str(path))


def _modules():
    return _parsed(sorted(PACKAGE.rglob("*.py")))


def _test_helpers():
    """The modules the tests share: everything under tests/ but test_* files and submissions."""
    return _parsed(sorted(p for p in TESTS.rglob("*.py")
                          if not p.name.startswith("test_") and "submissions" not in p.relative_to(TESTS).parts))


def _private(part: str) -> bool:
    return part.startswith("_") and not (part.startswith("__") and part.endswith("__"))


def _resolve(package: str, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = package.split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_module(dotted: str) -> bool:
    rel = Path(*dotted.split(".")[1:]) if "." in dotted else Path()
    base = PACKAGE / rel
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def _violation(importer: str, package: str, target: str) -> str | None:
    """Why ``importer`` (a module of ``package``) may not use ``target`` (dotted), or None.

    A private module ``owner._m`` may be used from ``owner`` and its subpackages; a private
    name ``module._x`` only from ``module`` itself.
    """
    parts = target.split(".")
    for i, part in enumerate(parts):
        if not _private(part):
            continue
        here, owner = ".".join(parts[: i + 1]), ".".join(parts[:i])
        if importer == here or importer.startswith(here + "."):
            continue  # inside the private thing itself
        if _is_module(here):
            if package == owner or package.startswith(owner + "."):
                continue
            return f"{target}: the module {here} is private to {owner}"
        if importer != owner:
            return f"{target}: the name {part} is private to {owner}"
    return None


def test_no_private_name_is_imported_across_modules():
    found = _private_uses(_modules())
    assert not found, f"{len(found)} private names used across modules:\n" + "\n".join(found)


def test_the_tests_shared_helpers_use_only_public_names():
    helpers = list(_test_helpers())
    assert {"tests.grading._support", "tests.grading._exercises", "tests.strategies"} <= {h[1] for h in helpers}
    found = _private_uses(helpers)
    assert not found, f"{len(found)} private names used by the tests' helpers:\n" + "\n".join(found)


def _private_uses(modules) -> list:
    found = []
    for path, name, package, tree in modules:
        imported_modules = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = _resolve(package, node)
                if not base.startswith("irl_lab"):
                    continue
                why = _violation(name, package, base)
                if why:
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {why}")
                    continue
                for alias in node.names:
                    if alias.name == "*":
                        continue
                    # A private *module* of this package (from . import _cvx) is allowed; a private
                    # name of a module (from .demos import _helper) is not.
                    why = _violation(name, package, f"{base}.{alias.name}")
                    if why:
                        found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {why}")
                    elif not _private(alias.name):
                        imported_modules[alias.asname or alias.name] = f"{base}.{alias.name}"
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.startswith("irl_lab"):
                        why = _violation(name, package, alias.name)
                        if why:
                            found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {why}")
                        if alias.asname:
                            imported_modules[alias.asname] = alias.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr) and isinstance(node.value, ast.Name)
                    and node.value.id in imported_modules):
                why = _violation(name, package, f"{imported_modules[node.value.id]}.{node.attr}")
                if why:
                    found.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {why} (attribute)")
    return found


def test_the_private_import_rule_catches_what_it_should():
    """The rule itself, on made-up names: own privates and package-private modules pass, the rest fail."""
    assert _violation("irl_lab.maxent", "irl_lab", "irl_lab._validation.check_rng") is None
    assert _violation("irl_lab.worlds.grid", "irl_lab.worlds", "irl_lab._validation.check_int") is None
    assert _violation("irl_lab.maxent", "irl_lab", "irl_lab.planning._lu_of") is not None
    assert _violation("irl_lab.max_margin_planning", "irl_lab", "irl_lab._cutting_plane.mmp_cutting_plane") is None
    assert _violation("irl_lab.grading.edition", "irl_lab.grading", "irl_lab.demos._parse") is not None
    assert _violation("irl_lab.grading.runner", "irl_lab.grading", "irl_lab._validation._helper") is not None
    assert _violation("irl_lab._validation", "irl_lab", "irl_lab._validation._helper") is None


def _code_lines(fn: ast.FunctionDef) -> int:
    body = fn.body
    doc = 0
    if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
            and isinstance(body[0].value.value, str):
        doc = body[0].end_lineno - body[0].lineno + 1
    return fn.end_lineno - fn.lineno + 1 - doc


def test_no_function_is_longer_than_100_lines():
    long = []
    for path, _, _, tree in _modules():
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = _code_lines(node)
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{path.relative_to(PACKAGE.parent)}:{node.lineno}: {node.name} has {n} lines")
    assert not long, "\n".join(long)
