"""No solver banner on any call (issue 18, item 10).

HiGHS prints "Running HiGHS ... Copyright ..." from C++ when a process makes its first
``highspy.Highs`` object, which cvxpy does on every HiGHS solve; so the first call of a fresh
process is the one to check, in a subprocess, at the file-descriptor level.
"""
from __future__ import annotations

import subprocess
import sys

import numpy as np

import irl_lab
from irl_lab.worlds import abbeel_ng

_SCRIPT = """
import numpy as np, irl_lab
from irl_lab.worlds import abbeel_ng
w = abbeel_ng(size=8, macro=4, rng=np.random.default_rng(0))
pi = irl_lab.optimal_policy(w.mdp, theta=w.theta)
for formulation in ("payoff", "q"):
    irl_lab.lp_irl(w.mdp, pi, formulation=formulation)
"""


def test_lp_irl_prints_nothing_in_a_fresh_process():
    out = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == "", (out.stdout, out.stderr)


def test_lp_irl_prints_nothing_in_process(capfd):
    w = abbeel_ng(size=8, macro=4, rng=np.random.default_rng(1))
    pi = irl_lab.optimal_policy(w.mdp, theta=w.theta)
    capfd.readouterr()
    irl_lab.lp_irl(w.mdp, pi)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
