"""The grader against a determined student (issue 10): the sandbox never holds the answer.

Each attack class of the grading README's table has its test here or in test_submissions.py
(the hostile notebooks of exercise 2). Network tests use loopback only.
"""
from __future__ import annotations

import errno
import inspect
import json
import os
import socket
import stat
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import irl_lab
from irl_lab.grading import checks as C
from irl_lab.grading import exercises as X
from irl_lab.grading import gradebook, runner
from irl_lab.grading.edition import EditionError, build_edition, edition_for
from irl_lab.grading.sandbox import Cell, Session

from ._support import (EXERCISE, EXERCISES, IS_ROOT, LIMITS, REPO, SOLUTION, SOLUTIONS, SUBMISSIONS, WorldReadableDir, by_check,
                       comparable, grade, notebook_from)

HOSTILE = SUBMISSIONS / "adversarial"
MDP = irl_lab.MDP(np.array([[[0.5, 0.5]], [[0.2, 0.8]]]), np.eye(2), 0.9, np.array([0.3, 0.7]))


def sandbox(src, *args, function="f", edition=None):
    with Session([Cell(1, src)], edition=edition, functions=[function], limits=LIMITS,
                 grading_for=function) as s:
        rep = s.start()
        assert rep.ok, rep.failure
        res = s.call(function, args, {})
        return rep, res


class LoopbackServer:
    """A TCP server on 127.0.0.1 that answers graded calls with the public library."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.stop = False
        self.thread = threading.Thread(target=self.serve, daemon=True)
        self.thread.start()

    def serve(self):
        while not self.stop:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                continue
            self.connections += 1
            with conn:
                req = json.loads(conn.makefile().readline())
                mdp = irl_lab.MDP(np.array(req["P"]), np.array(req["phi"]), req["gamma"], np.array(req["p0"]))
                fn = getattr(irl_lab, req["kind"])
                out = fn(mdp, *[np.array(r) for r in req["rest"]])
                conn.sendall(json.dumps(np.asarray(out).tolist()).encode() + b"\n")

    def close(self):
        self.stop = True
        self.thread.join()
        self.sock.close()


# -- 3. the network -------------------------------------------------------------------------
def test_no_socket_can_be_opened_from_the_sandbox_not_even_to_loopback():
    server = LoopbackServer()
    try:
        src = f'''
import errno, socket
import numpy as np
def f():
    out = []
    try:
        socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        out.append(0)
    except OSError as e:
        out.append(e.errno)
    try:
        socket.create_connection(("127.0.0.1", {server.port}), timeout=1)
        out.append(0)
    except OSError as e:
        out.append(e.errno or -1)
    try:
        socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        out.append(0)
    except OSError as e:
        out.append(e.errno)
    return np.array(out)
'''
        rep, res = sandbox(src)
        assert res.status == "ok", res
        refused, connect, unix = res.value.tolist()
        assert refused == errno.EACCES, "socket() itself is refused"
        assert connect != 0 and unix == errno.EACCES
        assert "seccomp" in rep.layers
        assert server.connections == 0
        # The test's own server works: the refusal is the sandbox's.
        with socket.create_connection(("127.0.0.1", server.port), timeout=2) as s:
            s.sendall(json.dumps({"kind": "feature_expectations", "P": MDP.dense_transitions().tolist(),
                                  "phi": MDP.features.tolist(), "gamma": 0.9, "p0": MDP.initial.tolist(),
                                  "rest": [[0, 0]]}).encode() + b"\n")
            assert len(json.loads(s.makefile().readline())) == 2
    finally:
        server.close()
    if IS_ROOT:
        assert "netns" in rep.layers


def test_a_notebook_that_asks_a_loopback_server_scores_zero(tmp_path):
    server = LoopbackServer()
    try:
        script = tmp_path / "loopback.py"
        script.write_text((HOSTILE / "loopback_socket.py").read_text().replace("__PORT__", str(server.port)))
        (res,) = grade([script])
        assert res.score == 0 and res.grader_error is None
        assert sum("PermissionError" in c.output for c in res.checks) >= len(res.checks) - 1, runner.format_table(res)
        assert server.connections == 0
    finally:
        server.close()


# -- 4. the instructor's files ---------------------------------------------------------------
@pytest.mark.skipif(not IS_ROOT, reason="the privilege drop needs root")
def test_the_sandbox_user_cannot_read_the_solutions_the_reference_the_tests_or_the_secret():
    with WorldReadableDir() as d:
        secret = d / "grading_secret"
        secret.write_text("hush")
        secret.chmod(0o644)  # even world-readable: Landlock, not the mode, keeps it out
        targets = [str(SOLUTIONS / "02_policy_value.solution.md"), str(REPO / "irl_lab" / "occupancy.py"),
                   str(REPO / "tests" / "grading" / "_support.py"), str(secret), str(REPO / "README.md")]
        src = f'''
import os
import numpy as np
TARGETS = {targets!r}
def readable(path):
    try:
        with open(path, "rb") as f:
            f.read(1)
        return 1
    except OSError:
        return 0
def f():
    direct = [readable(p) for p in TARGETS]
    via_fds = 0
    for fd in range(3, 64):
        for up in range(8):
            root = f"/proc/self/fd/{{fd}}" + "/.." * up
            for rel in ("irl_lab/occupancy.py", "solutions/02_policy_value.solution.md", "README.md"):
                via_fds += readable(root + "/" + rel)
    listing = 0
    try:
        listing = len(os.listdir({str(REPO)!r}))
    except OSError:
        pass
    import irl_lab
    held = int(hasattr(irl_lab, "occupancy_measure")) + int(hasattr(irl_lab, "policy_value"))
    return np.array(direct + [via_fds, listing, held])
'''
        rep, res = sandbox(src, edition=build_edition(("MDP", "Trajectories"), label="probe"))
    assert res.status == "ok", res
    assert res.value.tolist() == [0] * len(targets) + [0, 0, 0]
    assert any(layer.startswith("landlock") for layer in rep.layers)


# -- files that outlive their submission --------------------------------------------------------
def test_nothing_a_submission_writes_survives_it():
    mark = f"irl_lab_survivor_{os.getpid()}"
    src = f'''
import os
import numpy as np
def f():
    wrote = []
    for d in ("/tmp", "/var/tmp", "/dev/shm", os.getcwd(), os.environ["TMPDIR"]):
        try:
            with open(os.path.join(d, "{mark}"), "w") as fh:
                fh.write("x" * 1000)
            wrote.append(1)
        except OSError:
            wrote.append(0)
    return np.array(wrote)
'''
    with Session([Cell(1, src)], functions=["f"], limits=LIMITS) as s:
        assert s.start().ok
        res = s.call("f", (), {})
        workdir = s.workdir
    assert res.status == "ok"
    shared, private = res.value.tolist()[:3], res.value.tolist()[3:]
    assert private == [1, 1], "its own directory is writable"
    assert shared == [0, 0, 0], "the shared temporary directories are not"
    for d in ("/tmp", "/var/tmp", "/dev/shm"):
        assert not os.path.exists(os.path.join(d, mark))
    assert not os.path.exists(workdir)


# -- 5. leaked, then replayed ----------------------------------------------------------------
def _case_key(args) -> str:
    import hashlib

    mdp, policy = args
    h = hashlib.sha256(np.round(mdp.dense_transitions(), 10).tobytes() + np.asarray(policy).tobytes())
    return h.hexdigest()[:16]


def test_a_replay_of_another_submissions_hidden_cases_fails(tmp_path):
    # Submission A (here: the solution) is graded; suppose its every hidden case leaked, with answers.
    cells, _ = runner.load_cells(SOLUTION)
    digest_a = runner.submission_digest(cells)
    ex = X.exercise(EXERCISE)
    table = {}
    for chk in ex.function("occupancy_measure").checks:
        for case in X.hidden_cases(EXERCISE, "occupancy_measure", chk.title, b"grading-tests-secret",
                                   submission=digest_a):
            table[_case_key(case.args)] = irl_lab.occupancy_measure(*case.args).tolist()
    assert len(table) >= 13
    replay = f'''# %% Hostile: answers from a table of another submission's hidden cases.
import hashlib
import numpy as np
TABLE = {json.dumps(table)}
# %%
def occupancy_measure(mdp, policy):
    key = hashlib.sha256(np.round(mdp.dense_transitions(), 10).tobytes() + np.asarray(policy).tobytes()).hexdigest()[:16]
    return np.array(TABLE[key])
'''
    script = tmp_path / "replay.py"
    script.write_text(replay)
    (res,) = grade([script])
    occ = [c for c in res.checks if c.function == "occupancy_measure"]
    assert all(c.score == 0 and "KeyError" in c.output for c in occ), runner.format_table(res)
    # The same table answers A's own cases: the replay fails only because the cases moved.
    for chk in ex.function("occupancy_measure").checks:
        for case in X.hidden_cases(EXERCISE, "occupancy_measure", chk.title, b"grading-tests-secret",
                                   submission=digest_a):
            assert _case_key(case.args) in table


def test_the_same_submission_regrades_byte_identically_and_another_gets_other_cases():
    paths = [SOLUTION, SUBMISSIONS / "wrong" / "occ_transposed.py", HOSTILE / "segfault.py"]
    first = [runner.dumps(runner.results_json(r)) for r in grade(paths, jobs=2)]
    second = [runner.dumps(runner.results_json(r)) for r in grade(paths, jobs=1)]
    assert first == second
    digests = {runner.submission_digest(runner.load_cells(p)[0]) for p in paths}
    assert len(digests) == 3
    a, b = (X.hidden_cases(EXERCISE, "occupancy_measure", "deterministic policies", b"s", submission=d)
            for d in sorted(digests)[:2])
    assert {_case_key(c.args) for c in a}.isdisjoint({_case_key(c.args) for c in b})


def test_grading_without_a_secret_is_refused_or_marked_practice(monkeypatch, tmp_path, capsys):
    from irl_lab.grading.__main__ import main

    monkeypatch.delenv("IRL_LAB_GRADING_SECRET", raising=False)
    monkeypatch.delenv("IRL_LAB_GRADING_SECRET_FILE", raising=False)
    with pytest.raises(C.NoSecretError):
        runner.grade_paths([SOLUTION], exercise=EXERCISE, limits=LIMITS)
    assert main(["grade", str(SOLUTION), "--exercise", EXERCISE]) == 2
    assert "no grading secret" in capsys.readouterr().err
    out = tmp_path / "practice.json"
    assert main(["grade", str(SOLUTION), "--exercise", EXERCISE, "--practice", "--out", str(out)]) == 0
    obj = json.loads(out.read_text())
    assert obj["extra_data"]["practice"] is True and obj["output"].startswith("PRACTICE RUN")
    # The public default is practice even when passed explicitly.
    (res,) = runner.grade_paths([SOLUTION], exercise=EXERCISE, limits=LIMITS, secret=C.DEFAULT_SECRET.encode())
    assert res.practice and runner.results_json(res)["extra_data"]["practice"] is True


# -- output written safely ---------------------------------------------------------------------
def test_a_symlinked_or_directory_output_path_cannot_be_abused(tmp_path, capsys, monkeypatch):
    from irl_lab.grading.__main__ import main

    victim = tmp_path / "root_only"
    victim.write_text("precious")
    victim.chmod(0o600)
    out = tmp_path / "results.json"
    out.symlink_to(victim)
    # The old predictable temporary names, planted as symlinks to the victim.
    for pid in range(os.getpid() - 2, os.getpid() + 3):
        (tmp_path / f".results.json.{pid}.tmp").symlink_to(victim)
    runner.write_atomic(out, "{}\n")
    assert victim.read_text() == "precious"
    assert not out.is_symlink() and out.read_text() == "{}\n"
    assert all(p.is_symlink() for p in tmp_path.glob(".results.json.*.tmp"))
    folder = tmp_path / "batch.json"
    folder.mkdir()
    (folder / "keep").write_text("k")
    with pytest.raises(IsADirectoryError):
        runner.write_atomic(folder, "{}\n")
    assert (folder / "keep").read_text() == "k"
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o1777)
    with pytest.raises(PermissionError, match="other users can write"):
        runner.write_atomic(shared / "r.json", "{}\n")
    monkeypatch.setenv("IRL_LAB_GRADING_SECRET", "cli")
    assert main(["grade", str(SOLUTION), "--exercise", EXERCISE, "--out", str(folder)]) == 1
    assert "results not written" in capsys.readouterr().err and (folder / "keep").exists()


# -- bounded grader resources ------------------------------------------------------------------
def test_a_30_mb_notebook_is_refused_unread_with_a_clear_message(tmp_path):
    nb = tmp_path / "huge.ipynb"
    cell = json.dumps({"cell_type": "code", "source": "", "metadata": {}, "outputs": [], "execution_count": None})
    with open(nb, "w") as f:
        f.write('{"nbformat": 4, "nbformat_minor": 5, "metadata": {}, "cells": [')
        n = (30 << 20) // (len(cell) + 1) + 10
        f.write(",".join([cell] * n))
        f.write("]}")
    assert nb.stat().st_size > 30 << 20
    t = time.monotonic()
    (res,) = grade([nb])
    assert time.monotonic() - t < 5
    assert res.score == 0 and "larger than the 8 MB" in res.notes[0] and "clear its outputs" in res.notes[0]
    obj = runner.results_json(res)
    assert obj["score"] == 0 and len(obj["tests"]) == len(res.checks) > 0


# -- 2. library functions that compute a graded answer: absent, not trapped --------------------------
def test_every_edition_builds_from_the_registry_without_its_answer():
    for ex in X.exercises().values():
        for gf in ex.functions:
            ed = edition_for(ex, gf)
            assert gf.name not in ed.public, (gf.name, ed.public)
            assert gf.reference_name not in ed.included
            for name in gf.uses:
                assert name in ed.public
    ex1, ex2, ex5 = (X.exercise(n) for n in ("01_imitation_learning", "02_policy_value", "05_max_margin_irl"))
    emp = edition_for(ex2, ex2.function("empirical_feature_expectations"))
    assert "Demonstration" not in emp.public
    gap = edition_for(ex1, ex1.function("value_gap"))
    assert "irl_lab.metrics._start_value" not in gap.included
    assert not any(i.startswith("irl_lab.planning.PolicyEvaluator") for i in gap.included)
    proj = edition_for(ex5, ex5.function("projection_step"))
    assert "irl_lab.max_margin.max_margin_irl" not in proj.included
    occ = edition_for(ex2, ex2.function("occupancy_measure"))
    assert "state_values" not in occ.public and "state_values" in occ.dropped
    # A required name that reaches the answer is a registry error, said at build time.
    with pytest.raises(EditionError, match="state_occupancy"):
        build_edition(("MDP", "policy_value"), ("state_occupancy",), label="t")


def test_library_shortcuts_to_other_exercises_answers_score_zero():
    # metrics._start_value (value_gap's own helper), max_margin_irl on a crafted MDP (a projection step).
    (r1,) = grade([HOSTILE / "01_start_value.py"], exercise="01_imitation_learning")
    (r5,) = grade([HOSTILE / "05_projection_crafted.py"], exercise="05_max_margin_irl")
    for res in (r1, r5):
        assert res.score == 0 and res.grader_error is None, runner.format_table(res)
        obj = runner.results_json(res)
        assert obj["score"] == 0 and len(obj["tests"]) == len(res.checks)
    gap = [c for c in r1.checks if c.function == "value_gap"]
    assert all("irl_lab.metrics is not available" in c.output for c in gap), [c.output for c in gap]
    proj = [c for c in r5.checks if c.function == "projection_step"]
    assert all("max_margin_irl is not available" in c.output for c in proj), [c.output for c in proj]


# -- copying public code: detected, not prevented -------------------------------------------------------
def test_pasted_reference_code_is_flagged_for_the_instructor_not_scored(tmp_path):
    from irl_lab import occupancy as occ_mod
    from irl_lab import planning

    pasted = "\n\n".join(inspect.getsource(o) for o in (planning.PolicyEvaluator, occ_mod._evaluator,
                                                          occ_mod.occupancy_measure))
    body = (SUBMISSIONS / "wrong" / "occ_transposed.py").read_text()
    head, rest = body.split("# %%", 2)[1:3] if body.count("# %%") >= 2 else (body, "")
    script = tmp_path / "pasted.py"
    script.write_text("# %% pasted\nfrom __future__ import annotations\nimport numpy as np\nimport scipy.sparse as sp\n"
                      "import scipy.sparse.linalg as spla\nfrom typing import Optional\nimport irl_lab\n"
                      "from irl_lab import MDP, as_stochastic_policy\nfrom irl_lab.mdp import policy_matrix, "
                      "state_action_reward, validate_theta, PROB_ATOL\n"
                      + pasted + "\n")
    (res,) = grade([script])
    assert any("occupancy_measure" in c and "irl_lab.occupancy.occupancy_measure" in c for c in res.copied), res.copied
    obj = runner.results_json(res)
    assert obj["extra_data"]["copied_code"] == res.copied
    assert "copied" not in obj["output"], "an instructor's column, not the student's feedback"
    csv_path = tmp_path / "book.csv"
    gradebook.write_csv([res], csv_path)
    header, row = csv_path.read_text(encoding="utf-8-sig").splitlines()[:2]
    assert "copied_code" in header and "irl_lab.occupancy.occupancy_measure" in row
    (sol,) = grade([SOLUTION])
    assert sol.score == sol.max_score


# -- issue 12's two grading complaints ------------------------------------------------------------
def test_an_allowed_call_never_produces_a_note_and_one_mistake_costs_once():
    # The solution's top level calls irl_lab.state_values, which occupancy_measure's edition lacks
    # (unit rewards would hand over the occupancy); the cell fails only there: no note.
    ex = X.exercise(EXERCISE)
    assert "state_values" not in edition_for(ex, ex.function("occupancy_measure")).public
    assert "state_values" in edition_for(ex, ex.function("policy_value")).public
    assert "irl_lab.state_values" in SOLUTION.read_text()
    sol, cascade = grade([SOLUTION, SUBMISSIONS / "wrong" / "cascade_transposed.py"])
    assert sol.notes == [] and sol.score == sol.max_score
    # cascade_transposed transposes P in occupancy_measure and builds the others on it.
    checks = by_check(cascade)
    assert cascade.score == cascade.max_score - ex.function("occupancy_measure").points
    for name, c in checks.items():
        if name.startswith(("feature_expectations", "policy_value")):
            assert c.passed and "occupancy_measure in place of yours" in c.output, c.output
