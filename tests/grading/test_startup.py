"""How grading starts (issue 19 item 4): the zygote imports the heavy modules only when a
sandbox needs them, from an allowlist, and the command line starts it before irl_lab's imports."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from irl_lab import _early
from irl_lab.grading.sandbox import Cell, Session
from irl_lab.grading.sandbox import grader as G
from irl_lab.grading.sandbox.zygote import BASE, ON_DEMAND

from ._support import LIMITS


def test_modules_needed_reads_every_import_and_keeps_only_the_allowlist():
    src = '''
import numpy as np
import cvxpy as cp
from scipy import optimize, sparse
def f():
    import matplotlib.pyplot as plt
    from scipy.optimize._linprog import linprog
    import os, json, requests
'''
    got = G.modules_needed([src])
    assert got == ("scipy.optimize", "cvxpy", "matplotlib", "matplotlib.pyplot")  # ON_DEMAND's order
    assert set(got) <= set(ON_DEMAND)
    # A cell that does not parse counts for nothing (the sandbox reports it), the others still count.
    assert G.modules_needed(["def broken(:\n", "import scipy.stats"]) == ("scipy.stats",)
    assert G.modules_needed(["from scipy import *\nimport scipy.sparse"]) == ()  # BASE's, held already
    assert G.modules_needed([]) == ()


def test_modules_needed_reads_the_edition(tmp_path):
    pkg = tmp_path / "irl_lab"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from .a import g\n")
    (pkg / "a.py").write_text("import numpy as np\nimport scipy.sparse.linalg as spla\nfrom scipy.special import logsumexp\n")
    assert G.modules_needed((), str(tmp_path)) == ("scipy.sparse.linalg", "scipy.special")


def test_the_zygote_holds_what_the_notebook_imports_before_its_code_runs():
    # The first line runs before the notebook's own `import cvxpy`: the zygote imported it
    # before forking this sandbox because the notebook names it (anywhere, here in a function).
    src = '''
import sys
HELD = ["cvxpy" in sys.modules, "scipy.stats" in sys.modules]
def f():
    import cvxpy
    return np.array(HELD, dtype=float)
import numpy as np
'''
    with Session([Cell(1, src)], functions=["f"], limits=LIMITS, grading_for="f") as s:
        assert s.start().ok, s.output
        res = s.call("f", (), {})
    assert res.status == "ok", res
    assert res.value[0] == 1.0


def test_the_zygote_imports_only_allowlisted_modules_and_never_irl_lab():
    z = G.zygote()
    got = z.preload(["irl_lab", "irl_lab.planning", "this_module_does_not_exist", "os", "scipy.special"])
    assert set(got) <= {"scipy.special"}
    assert z.alive()  # irl_lab was refused, not imported (the zygote would have ended itself)
    with Session([Cell(1, "import sys\ndef f():\n    return float(any((m == 'irl_lab' or m.startswith('irl_lab.')) and "
                           "'/proc/self/fd/' not in str(getattr(sys.modules[m], '__file__', '') or '') "
                           "for m in list(sys.modules)))\n")],
                 functions=["f"], limits=LIMITS, grading_for="f") as s:
        assert s.start().ok
        res = s.call("f", (), {})
    assert res.status == "ok" and float(res.value) == 0.0  # only the edition's irl_lab in a sandbox
    assert "irl_lab" not in BASE + ON_DEMAND


@pytest.mark.parametrize("argv, expected", [
    (["python", "-m", "irl_lab.grading", "grade", "a.ipynb"], True),
    (["python", "-s", "-X", "importtime", "-m", "irl_lab.grading", "run-autograder"], True),
    (["python", "-m", "irl_lab.grading", "list"], False),
    (["python", "-m", "irl_lab.grading"], False),
    (["python", "-m", "pytest", "-m", "irl_lab.grading", "grade"], False),
    (["python", "script.py", "-m", "irl_lab.grading", "grade"], False),
    (["python", "-c", "pass", "-m", "irl_lab.grading", "grade"], False),
])
def test_grading_command_line(argv, expected):
    assert _early.grading_command_line(argv) is expected


def test_the_grader_adopts_the_zygote_started_early(monkeypatch):
    monkeypatch.setattr(sys, "orig_argv", [sys.executable, "-m", "irl_lab.grading", "grade", "x.ipynb"])
    assert _early.take_zygote() is None
    _early.start()
    assert len(_early._LAUNCHED) == 1
    proc = _early._LAUNCHED[0][0]
    z = G.Zygote()  # a second handle, beside the process-wide one
    try:
        assert z.proc is proc and z.alive() and not _early._LAUNCHED
        assert z.request({"op": "ping"}, timeout=60)
    finally:
        z.close()
    assert proc.poll() is not None  # closing reaps it


def test_the_command_line_starts_the_zygote_before_importing_the_library():
    # The hook is irl_lab's first statement: irl_lab._early (standard library only) is imported
    # before numpy; what it does there is test_the_grader_adopts_the_zygote_started_early's.
    env = {k: v for k, v in os.environ.items() if not k.startswith("IRL_LAB_GRADING_SECRET")}
    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "irl_lab.grading", "grade", "nothing.ipynb"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "secret" in p.stderr  # no secret: refused after the imports
    mods = [ln.rsplit("|", 1)[-1].strip() for ln in p.stderr.splitlines() if ln.startswith("import time:")]
    assert mods.index("irl_lab._early") < mods.index("numpy") < mods.index("irl_lab")


def test_kept_editions_are_found_without_parsing_the_library(tmp_path, monkeypatch):
    import dataclasses

    from irl_lab.grading import edition as E
    from irl_lab.grading import exercises as X

    monkeypatch.setattr(E, "_DIR", [tmp_path])
    monkeypatch.setattr(E, "_CACHE", {})
    ex = X.exercise("02_policy_value")
    gf = ex.function("feature_expectations")
    built = E.edition_for(ex, gf)  # built (parsing the library) and described in an index file
    assert E._current_version() == E.library_version(E.source_graph())
    assert len(list(tmp_path.glob(".index-*.json"))) == 1

    def no_parsing(*a, **k):
        raise AssertionError("the library was parsed")
    monkeypatch.setattr(E, "_CACHE", {})  # a fresh process: nothing in memory
    monkeypatch.setattr(E, "SourceGraph", no_parsing)
    monkeypatch.setattr(E, "_GRAPH", {})
    assert E.edition_for(ex, gf) == built
    # Another registry entry is another edition: built, not taken from the index.
    other = dataclasses.replace(gf, allow=tuple(gf.allow) + ("greedy_policy",))
    monkeypatch.setattr(E, "_CACHE", {})
    with pytest.raises(AssertionError, match="parsed"):
        E.edition_for(ex, other)
    # An index whose edition is gone is not trusted, and the pruning removes it.
    import shutil

    shutil.rmtree(built.path)
    monkeypatch.setattr(E, "_CACHE", {})
    with pytest.raises(AssertionError, match="parsed"):
        E.edition_for(ex, gf)
    E.prune_editions(tmp_path, keep=(E._current_version(),))
    assert not list(tmp_path.glob(".index-*.json"))


def test_a_cold_start_imports_no_scipy_module_the_graded_code_does_not_need():
    # scipy.optimize, .spatial, .ndimage and .special cost 0.05-0.09 s each on a cold start;
    # the library and the grader import them where they are used (issue 19 item 4).
    code = ("import sys, irl_lab, irl_lab.grading.runner, irl_lab.grading.exercises, irl_lab.grading.__main__\n"
            "print(' '.join(m for m in ('scipy.optimize', 'scipy.spatial', 'scipy.ndimage', 'scipy.special',"
            " 'scipy.stats', 'cvxpy', 'matplotlib') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == []


def test_an_edition_lists_its_imports_and_the_list_is_what_parsing_gives(tmp_path, monkeypatch):
    from pathlib import Path

    from irl_lab.grading import edition as E
    from irl_lab.grading import exercises as X

    monkeypatch.setattr(E, "_DIR", [tmp_path])
    monkeypatch.setattr(E, "_CACHE", {})
    monkeypatch.setattr(G, "_EDITION_IMPORTS", {})
    ex = X.exercise("07_after_max_margin")
    for gf in ex.functions:
        path = E.edition_for(ex, gf).path
        listed = G._edition_imports(path)
        parsed = set()
        for f in Path(path).rglob("*.py"):
            parsed |= G.imported_modules(f.read_text(encoding="utf-8"))
        assert listed == parsed and "numpy" in listed
        # Without the list (an edition from before it), the sources are parsed: the same answer.
        (Path(path) / E.IMPORTS_FILE).unlink()
        monkeypatch.setattr(G, "_EDITION_IMPORTS", {})
        assert G._edition_imports(path) == listed


def test_the_reference_tokens_warmed_in_the_background_are_the_ones_computed_in_place(monkeypatch):
    from irl_lab.grading import exercises as X
    from irl_lab.grading import similarity as S

    ex = X.exercise("02_policy_value")
    monkeypatch.setattr(S, "_REF_CACHE", {})
    S.warm_references(ex.functions).join(timeout=120)
    warmed = {gf.name: S.reference_tokens(gf) for gf in ex.functions}
    monkeypatch.setattr(S, "_REF_CACHE", {})
    fresh = {gf.name: S.reference_tokens(gf) for gf in ex.functions}
    assert warmed == fresh and all(len(v) >= 1 for v in fresh.values())
