"""The wrong submissions of every exercise, and the assertions test_exercises.py makes for each of
them over the registry: exactly the partial score and the reasons intended, hidden cases that stay
secret. The per-chapter files (test_exercises_NN.py) hold what is particular to one judge."""
from __future__ import annotations

import hashlib

import numpy as np

from irl_lab.grading import checks as C
from irl_lab.grading.sandbox import encode_value

from ._support import SECRET, SUBMISSIONS, by_check, grade

_SVM_BUT_MIRRORED = ("soft_svm: overlapping classes", "soft_svm: separable classes, small C", "soft_svm: edge cases")

#: exercise -> {submission under submissions/wrong/: {check ("function: title") or function: the phrase
#: its failure must contain}}; every other check of the exercise passes, and the score follows. A
#: phrase may be a tuple of alternatives, or None for a check the mistake may or may not show on.
WRONG = {
    "01_imitation_learning": {
        "01_bc_last_label": {"behavior_cloning: majority vote": "the last label wins",
                             "behavior_cloning: tied votes, demonstrations of different lengths": "the last label wins"},
        "01_bc_no_fallback": {"behavior_cloning: states no demonstration visits": "sums to 0, not 1 (a state no "
                                                                                  "demonstration visits"},
        "01_dagger_executed_actions": {"dagger_step": "labelled each visited state with the action that was executed"},
        "01_dagger_no_aggregation": {"dagger_step: aggregating with earlier rounds": "DAgger aggregates",
                                     "dagger_step: states never labelled": "DAgger aggregates"},
        "01_gap_wrong_sign": {"value_gap": "wrong sign"},
        "01_gap_transposed": {"value_gap": "transposed P"},
    },
    "02_policy_value": {
        "occ_undiscounted": {"occupancy_measure": "total mass 50"},
        "occ_normalised": {"occupancy_measure": "off by a factor (1−γ)"},
        "occ_start_state0": {"occupancy_measure": "starts every trajectory in state 0"},
        "occ_transposed": {"occupancy_measure": "transposed P"},
        "occ_no_policy": {"occupancy_measure": "did not multiply the state occupancy by the policy"},
        "occ_power_iteration": {"occupancy_measure: edge cases": "did you truncate the discounted sum"},
        "mu_tile": {"feature_expectations": "np.tile"},
        "emp_undiscounted": {"empirical_feature_expectations": "not discounted"},
        "emp_sum_not_mean": {"empirical_feature_expectations": "off by a factor m"},
        "emp_equal_length_only": {"empirical_feature_expectations: demonstrations of different lengths":
                                  "raised AttributeError: 'list' object has no attribute 'states'"},
        "value_wrong_sign": {"policy_value": "wrong sign"},
        "value_array": {"policy_value": "should be a single number, got an array of shape (1,)"},
        # One mistake costs once: downstream functions are graded with irl_lab's occupancy_measure.
        "cascade_transposed": {"occupancy_measure": "transposed P"},
        "bad_outputs": {"occupancy_measure": "is None (a missing `return`?)",
                        "feature_expectations": "not numbers",
                        "empirical_feature_expectations": "complex numbers",
                        "policy_value": "NaN"},
    },
    "03_max_margin_objective": {
        "03_mm_sign_flipped": {"max_margin_step: the expert against random policies": "wrong sign of the margin",
                               "max_margin_step: a single competing policy": "wrong sign of the margin"},
        "03_mm_last_policy_only": {"max_margin_step: the expert against random policies": "only the newest",
                                   "max_margin_step: the expert inside the hull": "only the newest"},
    },
    "04_svm_analogy": {
        "04_half_convention": {"soft_svm": "without the ½"},
        # Without slack the overlapping data sets are infeasible: the submission's own status check says so.
        "04_no_slack": {"soft_svm: overlapping classes": "ended with status",
                        "soft_svm: separable classes, small C": "no slack: that is the hard-margin SVM",
                        "soft_svm: edge cases": ("ended with status", "no slack"),
                        "soft_svm: mirrored data, the IRL analogy": "no slack: that is the hard-margin SVM"},
        # Without xi >= 0 the QP is unbounded.
        "04_no_xi_nonneg": {**{c: ("status unbounded", "wrong w", "ended with status") for c in _SVM_BUT_MIRRORED},
                            "soft_svm: mirrored data, the IRL analogy": None},
        # On mirrored data b = 0 is optimal, so only that check passes.
        "04_no_bias": {c: "no bias" for c in _SVM_BUT_MIRRORED},
    },
    "05_max_margin_irl": {
        "05_proj_no_clip": {"projection_step: clipping α to [0, 1]": "α was not clipped to [0, 1]",
                            "projection_step: edge cases": "α was not clipped to [0, 1]"},
        "05_proj_wrong_denominator": {
            "projection_step: steps of the projection method": "the denominator is the squared length of the step",
            "projection_step: clipping α to [0, 1]": "the denominator is the squared length of the step",
            "projection_step: edge cases": "contains nan"},
        "05_mix_no_sum_constraint": {"mix_policies": "not 1: the mixture's probabilities must add up to one"},
        "05_mix_closest_vertex": {"mix_policies": "you picked the single policy closest to μ_E",
                                  # right whenever the nearest point is a vertex, as it may be here
                                  "mix_policies: a single policy, repeated policies": None},
    },
    "06_maximum_margin_planning": {
        "06_hamming_inverted": {"hamming_loss": "inverted"},
        "06_lap_no_loss": {"loss_augmented_policy": "that is plain planning"},
        "06_lap_loss_subtracted": {"loss_augmented_policy": "you subtracted the loss"},
        "06_sub_wrong_sign": {"mmp_subgradient": "wrong sign of the data term"},
        "06_sub_no_regulariser": {"mmp_subgradient": "the regulariser is missing"},
        "06_sub_plain_planning": {"mmp_subgradient: one demonstration": "you planned for θ·φ(s) alone",
                                  "mmp_subgradient: several weighted demonstrations": "you planned for θ·φ(s) alone",
                                  "mmp_subgradient: edge cases": None},
    },
    "07_after_max_margin": {
        "07_svi_hard_max": {"soft_value_iteration": "hard max"},
        "07_svi_no_discount": {"soft_value_iteration": "missing discount"},
        # Right at tau = 1 (and wherever the temperature cannot matter), wrong elsewhere.
        "07_svi_wrong_temperature": {"soft_value_iteration: other temperatures": "wrong temperature",
                                     "soft_value_iteration: edge cases": "wrong temperature"},
        # A library shortcut that is not in the exercise's edition of irl_lab: the call fails there.
        "07_trap_finite_horizon": {"soft_value_iteration": "soft_value_iteration_finite is not available"},
        "07_grad_wrong_sign": {"maxent_gradient": "wrong sign"},
        "07_grad_greedy_policy": {"maxent_gradient": "greedy policy"},
        "07_round_wrong_direction": {"mwal_round": "wrong direction"},
        "07_round_no_mapping": {"mwal_round": "mapped into [0, 1]"},
    },
}


def grade_wrong(exercise: str, table: dict) -> dict:
    """Grade ``submissions/wrong/<name>.py`` for every name of ``table``: {name: result}."""
    names = sorted(table)
    results = grade([SUBMISSIONS / "wrong" / f"{n}.py" for n in names], exercise=exercise, names=names)
    return dict(zip(names, results))


def expected_failures(ex: C.Exercise, spec: dict) -> dict:
    """{check name: phrase} from a spec keyed by check name ("fn: title") or by function name."""
    out = {}
    for f in ex.functions:
        for c in f.checks:
            name = f"{f.name}: {c.title}"
            for key, phrase in spec.items():
                if key in (name, f.name):
                    out[name] = phrase
    unknown = [k for k in spec if k not in {f.name for f in ex.functions}
               and k not in {f"{f.name}: {c.title}" for f in ex.functions for c in f.checks}]
    assert not unknown, f"the spec names no check of {ex.name}: {unknown}"
    return out


def assert_graded_as(res, ex: C.Exercise, spec: dict) -> None:
    """Every check named by ``spec`` scores 0 with its phrase in the feedback; every other passes.

    A phrase may be a tuple of alternatives, or None for a check that the mistake may or may
    not show on (hidden cases vary per submission, and some mistakes are invisible on some).
    """
    failing = expected_failures(ex, spec)
    checks = by_check(res)
    assert set(checks) == {f"{f.name}: {c.title}" for f in ex.functions for c in f.checks}
    lost = 0.0
    for name, chk in checks.items():
        phrase = failing.get(name, "")
        if name in failing and phrase is None:
            lost += chk.points - chk.score
        elif name in failing:
            assert chk.score == 0, f"{name} should fail: {chk.output}"
            alternatives = phrase if isinstance(phrase, tuple) else (phrase,)
            assert any(a in chk.output for a in alternatives), f"{name}: {chk.output!r}"
            lost += chk.points
        else:
            assert chk.passed, f"{name} should pass: {chk.output}"
    assert res.score == ex.points - lost
    assert res.grader_error is None and res.incidents == 0


def fingerprint(case: C.Case) -> str:
    """A hash of everything a case sends to the sandbox."""
    tree, arrays = encode_value({"args": case.args, "kwargs": case.kwargs})
    h = hashlib.sha256(repr(tree).encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(k.encode() + str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


def assert_hidden_cases_are_secret(ex: C.Exercise) -> None:
    """Hidden cases are a function of the secret, differ between secrets and from the visible cases."""
    def prints(secret):
        return [fingerprint(case) for f in ex.functions for c in f.checks
                for case in C.hidden_cases(ex.name, f.name, c.title, secret, submission="a notebook")]

    a, b, other = prints(SECRET), prints(SECRET), prints(b"another secret")
    assert a == b
    assert not set(a) & set(other)
    visible = {fingerprint(case) for f in ex.functions for case in f.visible()}
    assert not set(a) & visible
    assert len(set(a)) == len(a), "two hidden cases are identical"
