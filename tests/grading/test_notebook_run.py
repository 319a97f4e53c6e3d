"""A student's *Run All*: every student notebook runs to its end, stubs and all, and every
check() prints its feedback; keep_going() reports a crashing example and never hides one
from the grader."""
from __future__ import annotations

import io
import os

import nbformat
import pytest
from nbclient import NotebookClient

from irl_lab.grading import checks as C
from irl_lab.grading import keep_going
from irl_lab.grading import sandbox as sb

from ._support import EXERCISES


def _outputs(cell) -> str:
    text = []
    for o in cell.get("outputs", []):
        if o.get("output_type") == "stream":
            text.append(o["text"])
        elif o.get("output_type") == "error":
            text.append(f"{o['ename']}: {o['evalue']}")
    return "".join(text)


@pytest.mark.parametrize("name", sorted(C.exercises()))
def test_run_all_on_the_student_notebook_reaches_every_check(name):
    nb = nbformat.read(EXERCISES / f"{name}.ipynb", as_version=4)
    # No allow_errors: one uncaught exception (an example that crashes) fails the run.
    NotebookClient(nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(EXERCISES)}}).execute()
    text = "\n".join(_outputs(c) for c in nb.cells if c.cell_type == "code")
    for gf in C.exercise(name).functions:
        assert f"{gf.name}: 0/" in text, f"no check() feedback for {gf.name} in {name}"
        assert "not implemented yet (it raises NotImplementedError)" in text
    assert "⚠ not implemented yet" in text, "the example calls report the stub"


def test_keep_going_reports_and_goes_on_but_not_for_interrupts_or_in_the_sandbox(monkeypatch):
    out = io.StringIO()
    with keep_going(file=out):
        raise NotImplementedError
    assert "not implemented yet" in out.getvalue()
    out = io.StringIO()
    with keep_going(file=out):
        {}["missing"]
    assert "KeyError" in out.getvalue() and "Traceback" in out.getvalue() and "goes on" in out.getvalue()
    with pytest.raises(KeyboardInterrupt):
        with keep_going(file=io.StringIO()):
            raise KeyboardInterrupt
    monkeypatch.setenv(sb.SANDBOX_ENV_FLAG, "1")
    with pytest.raises(ValueError):  # in grading the cell fails, and the grader's note says so
        with keep_going(file=io.StringIO()):
            raise ValueError("boom")
    assert os.environ[sb.SANDBOX_ENV_FLAG] == "1"
