"""Every registered exercise: each wrong submission gets the partial score and the reasons intended,
every graded function has one, and the hidden cases stay secret (the tables are in _exercises.py;
what is particular to one judge is in test_exercises_NN.py)."""
from __future__ import annotations

import pytest

from irl_lab.grading import checks as C

from ._exercises import WRONG, assert_graded_as, assert_hidden_cases_are_secret, grade_wrong

EXERCISES = sorted(C.exercises())
SUBMISSIONS = [(ex, name) for ex in sorted(WRONG) for name in sorted(WRONG[ex])]


@pytest.fixture(scope="module")
def graded():
    """exercise -> {submission: result}, each exercise's wrong submissions graded in one batch, once."""
    done: dict = {}

    def results(exercise: str) -> dict:
        if exercise not in done:
            done[exercise] = grade_wrong(exercise, WRONG[exercise])
        return done[exercise]

    return results


def test_every_exercise_has_wrong_submissions():
    assert sorted(WRONG) == EXERCISES


@pytest.mark.parametrize("exercise, name", SUBMISSIONS, ids=[n for _, n in SUBMISSIONS])
def test_wrong_submission(graded, exercise, name):
    assert_graded_as(graded(exercise)[name], C.exercise(exercise), WRONG[exercise][name])


@pytest.mark.parametrize("exercise", EXERCISES)
def test_every_graded_function_has_a_wrong_submission(exercise):
    hit = {key.split(":")[0] for spec in WRONG.get(exercise, {}).values() for key in spec}
    assert hit == {f.name for f in C.exercise(exercise).functions}


@pytest.mark.parametrize("exercise", EXERCISES)
def test_hidden_cases_are_secret_and_not_the_visible_ones(exercise):
    assert_hidden_cases_are_secret(C.exercise(exercise))
