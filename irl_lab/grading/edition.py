"""The allowlisted ``irl_lab`` that the sandbox imports while one function is graded.

The sandbox never holds the answer. For each graded function the grader
writes an *edition* of ``irl_lab``: a package with the same module names that
contains only the definitions the exercise allows, and whatever those need.
It is generated from the library's own source and the exercise registry each
time the grader runs, so it cannot drift from either:

1. The *roots* are the ``MDP`` and ``Trajectories`` classes (the inputs are
   built from them), the exercise's ``context`` (what its notebook uses
   outside the graded functions) and the function's ``allow`` list.
2. Each root's *closure* is computed on the source: every top-level
   definition its code refers to, across modules, following ``from .x import
   y`` and ``module.attr``.
3. The *forbidden* set is derived, deny by default (:func:`derived_forbidden`):
   the reference of every graded function of the exercise and everything its
   closure reaches, except the closures of the wire classes and of what the
   exercise lists as ``shared``. A context root that reaches it is left out;
   an ``allow`` root is a registry error raised at build time, naming the
   helper, which reference reaches it, and the path. ``Class.method`` entries
   of ``forbidden`` drop that method and refuse any included code that
   mentions its name.
4. The graded functions the function ``uses`` (upstream of it) are stubs in
   the package: the grader computes their references in its own process
   (:mod:`irl_lab.grading.sandbox.upstream`), so no sandbox holds the code of
   any graded function.
5. The edition's modules hold the included definitions verbatim, in source
   order, with their external imports; a module-level ``__getattr__`` says
   what is missing and why. ``irl_lab.grading`` is a stub whose ``check()``
   does nothing.

Editions are kept per library version (a ``.version`` file); on first use a
grader drops those of versions no running grader holds (:func:`prune_editions`,
``python -m irl_lab.grading clean``).

Module names are derived from the package on disk, never listed here.
"""
from __future__ import annotations

import ast
import hashlib
import json
import os
import py_compile
import shutil
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Optional, Sequence

__all__ = ["Edition", "EditionError", "SourceGraph", "edition_for", "build_edition", "source_graph",
           "derived_forbidden", "prune_editions", "editions_dir"]

PACKAGE = "irl_lab"
#: Subpackages never copied into an edition (the grader itself).
_EXCLUDED = ("grading",)


class EditionError(ValueError):
    """The registry asks for something the edition cannot contain."""


# ---------------------------------------------------------------------------
# The library's source as a graph of top-level definitions
# ---------------------------------------------------------------------------
@dataclass
class _Module:
    name: str            # "irl_lab.occupancy"
    rel: str             # "occupancy.py" or "worlds/__init__.py"
    source: str
    tree: ast.Module
    is_package: bool
    future_annotations: bool
    defs: dict = field(default_factory=dict)       # name -> ast node (FunctionDef, ClassDef, Assign)
    order: list = field(default_factory=list)      # top-level statements in order
    bindings: dict = field(default_factory=dict)   # local name -> ("module", mod) | ("name", mod, name)
    init_stmts: list = field(default_factory=list)  # other top-level code, kept whenever the module is


def _assigned_names(node: ast.stmt) -> list:
    if isinstance(node, ast.Assign):
        targets = node.targets
    elif isinstance(node, ast.AnnAssign):
        targets = [node.target]
    else:
        return []
    out = []
    for t in targets:
        for n in ast.walk(t):
            if isinstance(n, ast.Name):
                out.append(n.id)
    return out


def _library_sources(package_dir: Path) -> list:
    """``[(module name, relative path, source, is a package)]`` of the package, ``grading`` excluded."""
    package_dir = Path(package_dir)
    out = []
    for path in sorted(package_dir.rglob("*.py")):
        rel = path.relative_to(package_dir)
        if rel.parts[0] in _EXCLUDED or "__pycache__" in rel.parts:
            continue
        parts = list(rel.with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        out.append((".".join([PACKAGE] + parts), rel.as_posix(), path.read_text(encoding="utf-8"), is_pkg))
    return out


def _digest(sources) -> str:
    return hashlib.sha256(b"".join(rel.encode() + b"\0" + src.encode() for _, rel, src, _ in sources)).hexdigest()[:16]


class SourceGraph:
    """Every module of the package (``grading`` excluded), parsed once."""

    def __init__(self, package_dir: Path):
        self.package_dir = Path(package_dir)
        self.modules: dict = {}
        sources = _library_sources(self.package_dir)
        for name, rel, src, is_pkg in sources:
            self.modules[name] = self._parse(name, rel, src, is_pkg)
        self.digest = _digest(sources)

    # -- parsing -------------------------------------------------------------
    def _absolute(self, mod: _Module, level: int, module: Optional[str]) -> str:
        base = mod.name.split(".")
        if not mod.is_package:
            base = base[:-1]
        if level > 1:
            base = base[: len(base) - (level - 1)]
        return ".".join(base + ([module] if module else []))

    def _parse(self, name: str, rel: str, src: str, is_pkg: bool) -> _Module:
        tree = ast.parse(src)
        future = any(isinstance(s, ast.ImportFrom) and s.module == "__future__"
                     and any(a.name == "annotations" for a in s.names) for s in tree.body)
        m = _Module(name, rel, src, tree, is_pkg, future)
        for i, stmt in enumerate(tree.body):
            m.order.append(stmt)
            if i == 0 and isinstance(stmt, ast.Expr) and isinstance(getattr(stmt, "value", None), ast.Constant):
                continue  # docstring
            if isinstance(stmt, ast.ImportFrom) and (stmt.level or (stmt.module or "").split(".")[0] == PACKAGE):
                base = self._absolute(m, stmt.level, stmt.module) if stmt.level else stmt.module
                for a in stmt.names:
                    local = a.asname or a.name
                    # A submodule or a name: decided once every module is known (see _binding).
                    m.bindings[local] = ("from", base, a.name)
            elif isinstance(stmt, ast.Import) and any(a.name.split(".")[0] == PACKAGE for a in stmt.names):
                raise EditionError(f"{name}: use relative imports inside {PACKAGE} ({ast.unparse(stmt)})")
            elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
                continue  # external: always kept
            elif isinstance(stmt, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                m.defs[stmt.name] = stmt
            elif isinstance(stmt, (ast.Assign, ast.AnnAssign)) and _assigned_names(stmt):
                names = _assigned_names(stmt)
                if names == ["__all__"]:
                    continue
                for n in names:
                    m.defs[n] = stmt
            else:
                m.init_stmts.append(stmt)
        return m

    def _binding(self, mod: _Module, local: str):
        b = mod.bindings.get(local)
        if b is None:
            return None
        _, base, attr = b
        sub = f"{base}.{attr}"
        if sub in self.modules:
            return ("module", sub)
        return ("name", base, attr)

    # -- resolution ------------------------------------------------------------
    def resolve(self, module: str, name: str, _seen=None) -> Optional[tuple]:
        """The definition ``name`` of ``module`` refers to: ("def", mod, name) or ("module", mod)."""
        _seen = _seen or set()
        if (module, name) in _seen:
            return None
        _seen.add((module, name))
        mod = self.modules.get(module)
        if mod is None:
            return None
        if name in mod.defs:
            return ("def", module, name)
        b = self._binding(mod, name)
        if b is None:
            sub = f"{module}.{name}"
            return ("module", sub) if sub in self.modules else None
        if b[0] == "module":
            return b
        return self.resolve(b[1], b[2], _seen)

    def lookup(self, entry: str) -> tuple:
        """A registry entry as a definition key.

        ``entry`` is a public name (``"occupancy_measure"``, ``"worlds"``), a dotted
        path (``"irl_lab.planning.PolicyEvaluator"``, ``"worlds.gridworld"``), a
        method (``"PolicyEvaluator.state_occupancy"``), or a private name found in
        exactly one module (``"_plan_augmented"``). Module paths that no longer
        exist (a renamed module) fall back to that unique-name search.
        Returns ("def", mod, name), ("module", mod) or ("method", mod, cls, meth).
        """
        parts = entry.split(".")
        if parts[0] == PACKAGE:
            parts = parts[1:]
        # Longest module prefix that exists.
        for i in range(len(parts), -1, -1):
            modname = ".".join([PACKAGE] + parts[:i])
            if modname in self.modules:
                rest = parts[i:]
                break
        else:  # pragma: no cover - the package itself always exists
            rest = parts
            modname = PACKAGE
        if not rest:
            return ("module", modname)
        key = self.resolve(modname, rest[0])
        if key is not None and len(rest) == 1:
            return key
        if key is not None and key[0] == "module" and len(rest) >= 2:
            return self.lookup(".".join([key[1]] + rest[1:]))
        if key is not None and key[0] == "def" and len(rest) == 2:
            node = self.modules[key[1]].defs[key[2]]
            if isinstance(node, ast.ClassDef) and any(getattr(b, "name", None) == rest[1] for b in node.body):
                return ("method", key[1], key[2], rest[1])
        # Unique-name fallback (a renamed module, or a private helper named bare).
        head, tail = rest[0], rest[1:]
        hits = [m for m, mod in self.modules.items() if head in mod.defs]
        if len(hits) == 1:
            return self.lookup(".".join([hits[0]] + [head] + tail))
        raise EditionError(f"cannot find {entry!r} in {PACKAGE}"
                           + (f" (defined in several modules: {', '.join(hits)})" if hits else ""))

    # -- dependencies --------------------------------------------------------------
    def _references(self, mod: _Module, node: ast.AST, dropped_methods: Iterable[str] = ()) -> tuple:
        """(dependency keys, attribute names) of ``node`` in ``mod``."""
        dropped = set(dropped_methods)
        keys, attrs = set(), set()

        def skip_annotations(n):
            if not mod.future_annotations:
                return
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n.returns = None
                for a in n.args.args + n.args.kwonlyargs + n.args.posonlyargs + [n.args.vararg, n.args.kwarg]:
                    if a is not None:
                        a.annotation = None

        def walk(n):
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.name in dropped:
                return
            if isinstance(n, ast.AnnAssign) and mod.future_annotations:
                for x in (n.target, n.value):
                    if x is not None:
                        walk(x)
                return
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and mod.future_annotations:
                items = (n.decorator_list + n.body + n.args.defaults
                         + [d for d in n.args.kw_defaults if d is not None])
                for x in items:
                    walk(x)
                return
            if isinstance(n, ast.Attribute):
                attrs.add(n.attr)
                chain, x = [n.attr], n.value
                while isinstance(x, ast.Attribute):
                    chain.append(x.attr)
                    attrs.add(x.attr)
                    x = x.value
                if isinstance(x, ast.Name):
                    key = self.resolve(mod.name, x.id)
                    if key is not None and key[0] == "module":
                        # module.attr[.attr...]: the definition it names, or the module itself.
                        cur = key
                        for a in reversed(chain):
                            if cur[0] != "module":
                                break
                            nxt = self.resolve(cur[1], a)
                            if nxt is None:
                                break
                            cur = nxt
                        keys.add(cur)
                        return
                    if key is not None:
                        keys.add(key)
                walk(x)
                return
            if isinstance(n, ast.Name):
                key = self.resolve(mod.name, n.id)
                if key is not None:
                    keys.add(key)
                return
            for c in ast.iter_child_nodes(n):
                walk(c)

        skip_annotations  # annotations are strings under `from __future__ import annotations`
        walk(node)
        return keys, attrs

    def _deps(self, key: tuple) -> tuple:
        """(dependency keys, attribute names) of one key, memoised."""
        memo = self.__dict__.setdefault("_deps_memo", {})
        if key in memo:
            return memo[key]
        if key[0] == "module":
            mod = self.modules[key[1]]
            nxt = {("def", mod.name, n) for n in mod.defs}
            if mod.is_package:
                for local in mod.bindings:
                    b = self._binding(mod, local)
                    b = self.resolve(b[1], b[2]) if b is not None and b[0] == "name" else b
                    if b is not None:
                        nxt.add(b)
            out = (nxt, set())
        else:
            mod = self.modules[key[1]]
            deps, attrs = self._references(mod, mod.defs[key[2]])
            for stmt in mod.init_stmts:
                d2, a2 = self._references(mod, stmt)
                deps |= d2
                attrs |= a2
            out = (deps, attrs)
        memo[key] = out
        return out

    def closure(self, roots: Sequence[tuple], forbidden: Sequence[tuple]) -> tuple:
        """(included definition keys, included modules, attribute names used) reached from ``roots``.

        Raises :class:`EditionError` naming the path if a forbidden key is reached.
        """
        forb_defs = {k for k in forbidden if k[0] in ("def", "module")}
        methods = {}
        for k in forbidden:
            if k[0] == "method":
                methods.setdefault((k[1], k[2]), set()).add(k[3])
        included, modules, attrs = set(), set(), set()
        parent: dict = {r: None for r in roots}
        todo = list(roots)
        while todo:
            key = todo.pop()
            if key in forb_defs:
                path, k = [], key
                while k is not None:
                    path.append(_show(k))
                    k = parent.get(k)
                err = EditionError(" <- ".join(path))
                err.key = key
                raise err
            if key[0] == "module":
                if key[1] in modules:
                    continue
                modules.add(key[1])
            elif key in included:
                continue
            else:
                included.add(key)
            deps, used = self._deps(key)
            if key[0] == "def" and (key[1], key[2]) in methods:
                mod = self.modules[key[1]]
                deps, used = self._references(mod, mod.defs[key[2]], methods[(key[1], key[2])])
            attrs |= used
            for k in deps:
                if k not in parent:
                    parent[k] = key
                    todo.append(k)
        for (m, cls), names in methods.items():
            for meth in names & attrs:
                raise EditionError(f"included code mentions .{meth}, which is forbidden here "
                                   f"({m}.{cls}.{meth})")
        return included, modules, attrs


def _show(key: tuple) -> str:
    if key[0] == "module":
        return key[1]
    if key[0] == "method":
        return f"{key[1]}.{key[2]}.{key[3]}"
    return f"{key[1]}.{key[2]}"


_GRAPH: dict = {}
_GRAPH_LOCK = threading.Lock()


def source_graph(package_dir: Optional[Path] = None) -> SourceGraph:
    """The parsed library (cached per directory and content)."""
    if package_dir is None:
        import irl_lab

        package_dir = Path(irl_lab.__file__).resolve().parent
    package_dir = Path(package_dir)
    with _GRAPH_LOCK:
        g = _GRAPH.get(package_dir)
        if g is None:
            g = _GRAPH[package_dir] = SourceGraph(package_dir)
        return g


# ---------------------------------------------------------------------------
# Writing an edition
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Edition:
    """An edition on disk: ``path`` holds the ``irl_lab`` package."""

    path: str
    label: str
    included: tuple      # "irl_lab.occupancy.occupancy_measure", ... (sorted)
    public: tuple        # names exported by the edition's irl_lab
    dropped: tuple       # context roots left out because they reach a forbidden definition
    classes: tuple       # wire classes present: "MDP", "Trajectories", "Demonstration"
    #: Upstream graded functions present as stubs: the grader computes them (see the harness).
    upstream: tuple = ()
    #: The forbidden definitions, each with why: (("irl_lab.planning.PolicyEvaluator",
    #: "reached by irl_lab.occupancy.occupancy_measure"), ...).
    forbidden: tuple = ()

    def has(self, dotted: str) -> bool:
        return dotted in self.included


_STUB_GRADING = '''"""irl_lab.grading inside the sandbox: check() does nothing while grading."""


class CheckReport:
    def __init__(self, name):
        self.name, self.passed, self.total, self.skipped = name, 0, 0, True
        self.lines = [f"check({name}) is skipped while grading"]

    def __bool__(self):
        return False

    def __str__(self):
        return "\\n".join(self.lines)


def check(function, fn=None, *, quiet=False):
    name = function if isinstance(function, str) else getattr(function, "__name__", "")
    return CheckReport(name)


class keep_going:
    """Swallows nothing while grading: the grader reports failed cells itself."""

    def __init__(self, file=None):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
'''

_UPSTREAM_HOOK = '''

def _upstream_call(name, args, kwargs):
    # Replaced by the grading harness before any student code runs: it sends the arguments
    # to the grader, which computes irl_lab's function in its own process and replies.
    raise RuntimeError(f"irl_lab.{name} is computed by the grader, and only while a graded function runs")
'''

_UPSTREAM_STUB = '''

def {name}(*args, **kwargs):
    """irl_lab.{name}, computed by the grader (its code is not in this sandbox): arguments and
    results cross as data, and only while {label} runs on one of its cases."""
    return _upstream_call("{name}", args, kwargs)
'''

_GETATTR = '''

def __getattr__(name):
    raise AttributeError(
        f"{{__name__}}.{{name}} is not available while {label} is graded: the grader's irl_lab "
        f"holds only what this exercise allows ({allowed})")
'''


def _lines(mod: _Module, node: ast.stmt) -> str:
    """The source lines of a top-level statement (which starts at column 0)."""
    lines = mod.__dict__.get("_lines")
    if lines is None:
        lines = mod.__dict__["_lines"] = mod.source.split("\n")
    return "\n".join(lines[node.lineno - 1:node.end_lineno])


def _segment(mod: _Module, node: ast.stmt, drop_methods: Iterable[str] = ()) -> str:
    lines = mod.source.split("\n")
    start = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
    text_lines = lines[start - 1:node.end_lineno]
    drop = set(drop_methods)
    if drop and isinstance(node, ast.ClassDef):
        cut = []
        for b in node.body:
            if isinstance(b, (ast.FunctionDef, ast.AsyncFunctionDef)) and b.name in drop:
                s = min([b.lineno] + [d.lineno for d in b.decorator_list])
                cut.append((s - start, b.end_lineno - start + 1))
        for a, z in sorted(cut, reverse=True):
            del text_lines[a:z]
        text_lines.append("    pass")
    return "\n".join(text_lines)


def _write_module(graph: SourceGraph, mod: _Module, included: set, modules: set, methods: dict,
                  label: str, allowed: str, upstream: Sequence[str] = ()) -> str:
    out = []
    body = mod.tree.body
    if body and isinstance(body[0], ast.Expr) and isinstance(getattr(body[0], "value", None), ast.Constant):
        out.append(_lines(mod, body[0]))
    exported = []
    emitted = set()
    for stmt in body:
        if isinstance(stmt, ast.ImportFrom) and stmt.module == "__future__":
            out.append(ast.unparse(stmt))
        elif isinstance(stmt, ast.ImportFrom) and stmt.level:
            keep = []
            for a in stmt.names:
                local = a.asname or a.name
                b = graph._binding(mod, local)
                if b is None:
                    continue
                target = b if b[0] == "module" else graph.resolve(b[1], b[2])
                ok = (target is not None and ((target[0] == "module" and target[1] in modules)
                                              or (target[0] == "def" and target in included)))
                if ok:
                    keep.append(a)
                    if not local.startswith("_"):
                        exported.append(local)
            if keep:
                out.append(ast.unparse(ast.ImportFrom(module=stmt.module, names=keep, level=stmt.level)))
        elif isinstance(stmt, (ast.Import, ast.ImportFrom)):
            out.append(_lines(mod, stmt))
        elif stmt in mod.init_stmts:
            if stmt is not body[0]:
                out.append(_lines(mod, stmt))
        else:
            names = [n for n, node in mod.defs.items() if node is stmt]
            if not names or id(stmt) in emitted:
                continue
            if any(("def", mod.name, n) in included for n in names):
                emitted.add(id(stmt))
                cls = names[0]
                out.append(_segment(mod, stmt, methods.get((mod.name, cls), ())))
                exported += [n for n in names if not n.startswith("_")]
    if upstream:
        out.append(_UPSTREAM_HOOK.strip("\n"))
        for name in upstream:
            out.append(_UPSTREAM_STUB.format(name=name, label=label).strip("\n"))
        exported += list(upstream)
    if mod.is_package:
        out.append(f"__all__ = {sorted(set(exported))!r}")
    out.append(_GETATTR.format(label=label, allowed=allowed.replace("{", "(").replace("}", ")")
                               .replace('"', "'") or "numpy, scipy, cvxpy"))
    return "\n\n".join(out) + "\n"


def _optional_keys(g: SourceGraph, optional: Sequence[str], forb: list) -> tuple:
    """The definitions of ``optional`` roots that stay clear of ``forb``, and what was dropped."""
    keys: list = []
    dropped: list = []
    for r in optional:
        try:
            k = g.lookup(r)
        except EditionError:
            dropped.append(r)
            continue
        if k[0] == "module":
            # A module root: each of its names that stays clear (a package keeps what it can).
            mod = g.modules[k[1]]
            names = list(mod.defs) + (list(mod.bindings) if mod.is_package else [])
            subkeys = [g.resolve(mod.name, n) for n in names if not n.startswith("_")]
            subkeys = [s for s in subkeys if s is not None and s[0] == "def"]
            clean = []
            for s in subkeys:
                try:
                    g.closure([s], forb)
                    clean.append(s)
                except EditionError:
                    pass
            if len(clean) < len(subkeys):
                dropped.append(f"part of {r}")
            keys += clean
            continue
        try:
            g.closure([k], forb)
            keys.append(k)
        except EditionError:
            dropped.append(r)
    return keys, dropped


def _write_edition(g: SourceGraph, base: Path, dest: Path, modules, included, methods, label: str,
                   allowed: str, upstream: tuple) -> None:
    """Write the edition's package into a temporary directory of ``base``, then rename it to ``dest``."""
    tmp = Path(tempfile.mkdtemp(prefix=".build-", dir=base))
    try:
        (tmp / _VERSION_FILE).write_text(library_version(g) + "\n", encoding="utf-8")
        pkg = tmp / PACKAGE
        for name in sorted(modules):
            mod = g.modules[name]
            target = pkg / mod.rel
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(_write_module(g, mod, included, modules, methods, label, allowed,
                                            upstream if name == PACKAGE else ()), encoding="utf-8")
        (pkg / "grading").mkdir(exist_ok=True)
        (pkg / "grading" / "__init__.py").write_text(_STUB_GRADING, encoding="utf-8")
        from .sandbox.grader import imported_modules

        names: set = set()
        for p in sorted(pkg.rglob("*.py")):
            names |= imported_modules(p.read_text(encoding="utf-8"))
            py_compile.compile(str(p), doraise=True,
                               invalidation_mode=py_compile.PycInvalidationMode.UNCHECKED_HASH)
        (tmp / IMPORTS_FILE).write_text(json.dumps(sorted(names)), encoding="utf-8")
        for p in [tmp] + sorted(tmp.rglob("*")):
            os.chmod(p, 0o755 if p.is_dir() else 0o644)
        try:
            os.rename(tmp, dest)
        except OSError:  # built concurrently by another thread: theirs is identical
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def build_edition(roots: Sequence[str], forbidden: Sequence[str] = (), *, optional: Sequence[str] = (),
                  label: str = "this function", allowed: str = "", directory: Optional[Path] = None,
                  graph: Optional[SourceGraph] = None, upstream: Sequence[str] = (),
                  reasons: Optional[dict] = None) -> Edition:
    """Write an edition holding ``roots`` (required) and each of ``optional`` that stays clear of
    ``forbidden``; raise :class:`EditionError` if a required root reaches a forbidden definition.

    ``upstream`` names become stubs in the package (the grader computes them, see
    :mod:`irl_lab.grading.sandbox.child`); ``reasons`` (dotted name -> why) is kept
    in :attr:`Edition.forbidden` for ``python -m irl_lab.grading list``.
    """
    g = graph or source_graph()
    forb = [g.lookup(f) for f in forbidden]
    for name in upstream:
        t = g.resolve(PACKAGE, name)
        if not name.isidentifier() or name.startswith("_") or (t is not None and t[0] == "module"):
            raise EditionError(f"{label}: upstream {name!r} is not a public function name of {PACKAGE}")
    methods: dict = {}
    for k in forb:
        if k[0] == "method":
            methods.setdefault((k[1], k[2]), set()).add(k[3])
    keys, dropped = [], []
    for r in roots:
        k = g.lookup(r)
        try:
            g.closure([k], forb)
        except EditionError as exc:
            hit = getattr(exc, "key", None)
            helper = _show(hit) if hit is not None else ""
            why = (reasons or {}).get(helper, "")
            raise EditionError(f"{label}: {r} cannot be in the edition, it reaches {helper or 'a forbidden definition'}"
                               + (f" ({why})" if why else "") + f": {exc}"
                               + ("; list it in the exercise's `shared` if the sandbox may hold it"
                                  if why and "reference of" not in why else "")) from None
        keys.append(k)
    more, dropped_optional = _optional_keys(g, optional, forb)
    keys += more
    dropped += dropped_optional
    included, modules, _ = g.closure(keys, forb)
    # A module is written if it holds an included definition, or is a package on the way to one.
    mods = {k[1] for k in included} | {k[1] for k in keys if k[0] == "module"}
    for m in list(mods):
        parts = m.split(".")
        for i in range(1, len(parts)):
            mods.add(".".join(parts[:i]))
    mods.add(PACKAGE)
    # Whole-module roots count as included modules; others only through their definitions.
    modules = mods
    upstream = tuple(dict.fromkeys(upstream))
    tag = hashlib.sha256(repr((g.digest, _BUILDER, sorted(included), sorted(modules), sorted(methods.items()), label,
                               allowed, upstream)).encode()).hexdigest()[:16]
    base = Path(directory) if directory is not None else _editions_dir()
    dest = base / f"{label}-{tag}"
    public = []
    top = g.modules[PACKAGE]
    for local in top.bindings:
        b = g._binding(top, local)
        t = b if b is not None and b[0] == "module" else (g.resolve(b[1], b[2]) if b else None)
        if t is not None and ((t[0] == "def" and t in included) or (t[0] == "module" and t[1] in modules)):
            public.append(local)
    public = [p for p in public if p not in upstream] + list(upstream)
    classes = tuple(c for c in ("MDP", "Trajectories", "Demonstration") if c in public)
    shown = tuple(sorted((reasons or {}).items())) or tuple((_show(k), "forbidden by the registry") for k in forb)
    ed = Edition(str(dest), label, tuple(sorted(f"{k[1]}.{k[2]}" for k in included)), tuple(sorted(public)),
                 tuple(dropped), classes, upstream, shown)
    if dest.exists():
        return ed
    _write_edition(g, base, dest, modules, included, methods, label, allowed, upstream)
    return ed


_DIR: list = []
_DIR_LOCK = threading.Lock()
#: In each edition: the library version (source digest and builder) it was built from.
_VERSION_FILE = ".version"
#: Beside the package: every module the edition's sources import (JSON list), written with it,
#: so that a cold start reads what the zygote must preload instead of parsing the edition.
IMPORTS_FILE = ".imports.json"
#: Shared-locked by every process using editions of one version (never readable by a sandbox user).
_LOCK_PREFIX = ".lock-"
_HELD: dict = {}  # (directory, version) -> the open lock file, held for the process's lifetime


def library_version(g: SourceGraph) -> str:
    return f"{g.digest}-{_BUILDER}"


_VERSION: list = []


def _current_version() -> str:
    """:func:`library_version` of the installed library, from its sources' digest alone (no
    parsing: a cold start whose editions are all kept never builds the source graph)."""
    with _GRAPH_LOCK:
        if not _VERSION:
            import irl_lab

            _VERSION.append(f"{_digest(_library_sources(Path(irl_lab.__file__).resolve().parent))}-{_BUILDER}")
        return _VERSION[0]


def _hold_version(base: Path, version: str) -> None:
    """Say (a shared flock for this process's lifetime) that editions of ``version`` are in use."""
    import fcntl

    key = (str(base), version)
    if key in _HELD:
        return
    fd = os.open(base / f"{_LOCK_PREFIX}{version}", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    fcntl.flock(fd, fcntl.LOCK_SH)
    _HELD[key] = fd


def prune_editions(base: Path, keep: Sequence[str] = (), *, legacy: bool = False) -> tuple:
    """Remove the editions in ``base`` of every library version but ``keep`` that no process uses.

    A version is in use while some process holds its lock file (:func:`_hold_version`); the whole
    pass runs under ``base/.prune`` (an exclusive flock), so two graders never prune at once.
    Editions without a version file (built before versions were recorded) go only with
    ``legacy`` (``python -m irl_lab.grading clean``): their users cannot be told apart.
    Returns (removed paths, bytes freed, versions kept because in use).
    """
    import fcntl

    base = Path(base)
    removed, freed, busy = [], 0, set()
    guard = os.open(base / ".prune", os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(guard, fcntl.LOCK_EX)
        by_version: dict = {}
        for entry in sorted(base.iterdir()):
            if entry.name.startswith("."):
                continue
            try:
                version = (entry / _VERSION_FILE).read_text(encoding="utf-8").strip()
            except OSError:
                version = ""
            if version in keep or (not version and not legacy) or entry.is_symlink() or not entry.is_dir():
                continue
            by_version.setdefault(version, []).append(entry)
        for version, entries in sorted(by_version.items()):
            lock = base / f"{_LOCK_PREFIX}{version}" if version else None
            fd = None
            if lock is not None and lock.exists():
                fd = os.open(lock, os.O_RDWR | os.O_NOFOLLOW | os.O_CLOEXEC)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    os.close(fd)
                    busy.add(version)
                    continue
            try:
                for entry in entries:
                    freed += sum(f.stat().st_size for f in entry.rglob("*") if f.is_file() and not f.is_symlink())
                    shutil.rmtree(entry, ignore_errors=True)
                    removed.append(str(entry))
                if lock is not None and lock.exists():
                    lock.unlink()
            finally:
                if fd is not None:
                    os.close(fd)
        for index in sorted(base.glob(".index-*.json")):  # descriptions of editions gone
            if _read_index(index) is None:
                try:
                    index.unlink()
                except OSError:
                    pass
    finally:
        os.close(guard)
    return removed, freed, sorted(busy)


def editions_dir() -> Path:
    """Where this process's editions are kept (see :func:`_editions_dir`)."""
    return _editions_dir()


def _editions_dir() -> Path:
    """Where editions are kept: a directory only the grader's uid can use (refused if it is
    anything else). A sandbox reaches its own edition through a descriptor the grader's side
    opens for it, never by path, so no sandbox can read another's (issue 20). Editions are
    named by a digest of the library's source, the builder and the registry entry, so a kept
    one is reused only while it is exactly what would be built."""
    import stat

    with _DIR_LOCK:
        if _DIR:
            return _DIR[0]
        if os.geteuid() == 0 and os.access("/run", os.W_OK):
            d = Path("/run") / "irl_lab_editions_sealed"
        else:
            d = Path(tempfile.gettempdir()) / f"irl_lab_editions_sealed_{os.geteuid()}"
        try:
            d.mkdir(mode=0o700)
        except FileExistsError:
            pass
        st = os.lstat(d)
        if not stat.S_ISDIR(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o077:
            raise RuntimeError(f"{d} exists but is not a directory that only uid {os.geteuid()} can use")
        # On first use: say which version this process uses, then drop the unused others'.
        version = _current_version()
        _hold_version(d, version)
        prune_editions(d, keep=(version,))
        _DIR.append(d)
        return d


_BUILDER = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:16]
_CACHE: dict = {}
_CACHE_LOCK = threading.Lock()

#: Always in an edition: the inputs of every graded call are built from them.
BASE_ROOTS = ("MDP", "Trajectories")


def derived_forbidden(ex, gf, graph: Optional[SourceGraph] = None) -> dict:
    """What must not be in ``gf``'s edition, and why: ``{"irl_lab.planning.PolicyEvaluator":
    "reached by irl_lab.occupancy.occupancy_measure", ...}``.

    Deny by default: the reference of every graded function of ``ex`` and every library
    definition it reaches (its call closure on the source), except what may be shared: the
    closure of the wire classes (:data:`BASE_ROOTS`) and of the entries the exercise lists in
    ``Exercise.shared`` and ``GradedFunction.shared``. A shared entry that reaches a graded
    function's reference is a build error. ``gf.forbidden`` adds names (whole algorithms such
    as ``dagger``, or ``Class.method`` entries) on top.
    """
    g = graph or source_graph()
    refs: dict = {}
    for f in ex.functions:
        refs.setdefault(g.lookup(f.reference_name), f)
    explicit = [g.lookup(x) for x in gf.forbidden]
    cut = list(refs) + [k for k in explicit if k[0] == "method"]
    exempt: set = set()
    for r in BASE_ROOTS + tuple(ex.shared) + tuple(gf.shared):
        try:
            inc, _, _ = g.closure([g.lookup(r)], cut)
        except EditionError as exc:
            raise EditionError(f"{ex.name}: {gf.name}: the shared {r} reaches a graded function's reference "
                               f"({exc}); a reference is never shared") from None
        exempt |= inc
    why: dict = {}
    for k, f in refs.items():
        why.setdefault(_show(k), {}).setdefault("the reference of", []).append(f.name)
    for k in refs:
        inc, _, _ = g.closure([k], [])
        for d in sorted(inc - exempt - set(refs)):
            why.setdefault(_show(d), {}).setdefault("reached by", []).append(_show(k))
    for k in explicit:
        why.setdefault(_show(k), {}).setdefault("listed in", []).append(f"{gf.name}'s forbidden")
    return {name: "; ".join(f"{how} {', '.join(who)}" for how, who in parts.items())
            for name, parts in sorted(why.items())}


def edition_for(ex, gf, *, graph: Optional[SourceGraph] = None, directory: Optional[Path] = None) -> Edition:
    """The edition for graded function ``gf`` of exercise ``ex`` (built once per process).

    Its forbidden set is :func:`derived_forbidden`; the graded functions ``gf`` uses are stubs
    that the grader answers (their reference code is never in a sandbox). ``graph`` and
    ``directory`` build from another copy of the library (not cached).
    """
    key = (ex.name, gf.name)
    index = None
    if graph is None and directory is None:
        with _CACHE_LOCK:
            ed = _CACHE.get(key)
        if ed is not None and Path(ed.path).exists():
            return ed
        index = _editions_dir() / f".index-{_index_key(ex, gf)}.json"
        ed = _read_index(index)
        if ed is not None:
            with _CACHE_LOCK:
                _CACHE[key] = ed
            return ed
    reasons = derived_forbidden(ex, gf, graph)
    roots = tuple(dict.fromkeys(BASE_ROOTS + tuple(gf.allow)))
    ed = build_edition(roots, tuple(reasons), optional=tuple(ex.context), label=gf.name,
                       allowed=gf.allowed or "numpy, scipy, cvxpy", graph=graph, directory=directory,
                       upstream=tuple(gf.uses), reasons=reasons)
    if index is not None:
        _write_index(index, ed)
        with _CACHE_LOCK:
            _CACHE[key] = ed
    return ed


def _index_key(ex, gf) -> str:
    """Everything an edition is derived from (see :func:`derived_forbidden` and the call of
    :func:`build_edition` above): the library's sources and this builder (the version), and
    the registry's entries that enter it. Equal keys give the same edition."""
    inputs = (_current_version(), BASE_ROOTS, ex.name, tuple(f.reference_name for f in ex.functions),
              tuple(ex.shared), tuple(ex.context), gf.name, tuple(gf.forbidden), tuple(gf.shared),
              tuple(gf.allow), gf.allowed, tuple(gf.uses))
    return hashlib.sha256(repr(inputs).encode()).hexdigest()[:24]


def _read_index(index: Path) -> Optional[Edition]:
    """The kept edition ``index`` describes, if the file and the edition are there (else None)."""
    import json

    try:
        data = json.loads(index.read_text(encoding="utf-8"))
        ed = Edition(str(data["path"]), str(data["label"]), tuple(data["included"]), tuple(data["public"]),
                     tuple(data["dropped"]), tuple(data["classes"]), tuple(data["upstream"]),
                     tuple(tuple(x) for x in data["forbidden"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if Path(ed.path).parent != index.parent or not (Path(ed.path) / PACKAGE / "__init__.py").is_file():
        return None
    return ed


def _write_index(index: Path, ed: Edition) -> None:
    """Keep ``ed``'s description beside it (the directory is the grader's alone), atomically."""
    import dataclasses
    import json

    tmp = index.with_name(f".tmp-{os.getpid()}-{threading.get_ident()}-{index.name}")
    try:
        tmp.write_text(json.dumps(dataclasses.asdict(ed)), encoding="utf-8")
        os.replace(tmp, index)
    except OSError:  # pragma: no cover - a full disk: built again next time
        try:
            tmp.unlink()
        except OSError:
            pass


_DEFAULT: list = []


def default_edition() -> Edition:
    """The edition of a bare :class:`~irl_lab.grading.sandbox.Session`: the classes
    the wire format builds (MDP, Trajectories, Demonstration) and nothing else."""
    with _CACHE_LOCK:
        if _DEFAULT and Path(_DEFAULT[0].path).exists():
            return _DEFAULT[0]
    ed = build_edition(BASE_ROOTS + ("Demonstration",), label="sandbox", allowed="the MDP classes only")
    with _CACHE_LOCK:
        _DEFAULT[:] = [ed]
    return ed
