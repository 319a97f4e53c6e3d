"""Editions derived, deny by default (issue 20 item 3), pruned (issue 18 item 5), listed.

The forbidden set of an edition is the call closure of every graded function's reference of
the exercise, minus what the exercise lists as shared; nobody has to remember a new helper.
"""
from __future__ import annotations

import dataclasses
import fcntl
import os
import shutil

import pytest

from irl_lab.grading import edition as E
from irl_lab.grading import exercises as X
from irl_lab.grading.__main__ import main
from irl_lab.grading.edition import EditionError, SourceGraph, build_edition, derived_forbidden, edition_for

LIBRARY = E.source_graph().package_dir
EX2 = X.exercise("02_policy_value")

#: The private helpers the exercise modules used to list by hand (issue 20).
HAND_LISTED = {
    ("07_after_max_margin", "soft_value_iteration"): ("irl_lab.maxent._soft_backup", "irl_lab.maxent._newton",
                                                      "irl_lab.maxent._dual_parts"),
    ("07_after_max_margin", "maxent_gradient"): ("irl_lab.maxent._dual_parts",),
    ("06_maximum_margin_planning", "loss_augmented_policy"): ("irl_lab.max_margin_planning._plan_augmented",),
    ("06_maximum_margin_planning", "mmp_subgradient"): ("irl_lab.max_margin_planning._subgradient_from",
                                                        "irl_lab.max_margin_planning._objective_from",
                                                        "irl_lab.max_margin_planning._mmp_subgradient"),
    ("03_max_margin_objective", "max_margin_step"): ("irl_lab.max_margin._max_margin_qp",
                                                     "irl_lab.max_margin._polish_mixture"),
    ("05_max_margin_irl", "mix_policies"): ("irl_lab.max_margin._polish_mixture",),
    ("01_imitation_learning", "value_gap"): ("irl_lab.metrics._start_value",),
}


@pytest.fixture()
def scratch_library(tmp_path):
    """A copy of the library whose occupancy_measure calls a new helper, and a public root calling it too."""
    lib = tmp_path / "irl_lab"
    shutil.copytree(LIBRARY, lib, ignore=shutil.ignore_patterns("__pycache__", "grading"))
    occ = lib / "occupancy.py"
    src = occ.read_text()
    old = "    return eta * (1 - mdp.gamma) if normalize else eta\n"
    assert src.count(old) == 1
    src = src.replace(old, "    eta = _new_flow_helper(eta)\n" + old)
    src += ("\n\ndef _new_flow_helper(eta):\n    return eta + 0.0\n\n\n"
            "def flow_report(mdp, policy):\n    return _new_flow_helper(mdp.initial)\n")
    occ.write_text(src)
    return SourceGraph(lib)


def test_a_new_helper_a_reference_calls_is_absent_without_anyone_listing_it(scratch_library, tmp_path):
    g = scratch_library
    # What the hand-kept list did: forbid the reference and let everything else in.
    old_style = build_edition(("MDP", "Trajectories", "irl_lab.occupancy.flow_report"),
                              ("irl_lab.occupancy.occupancy_measure",), label="old", graph=g, directory=tmp_path)
    assert old_style.has("irl_lab.occupancy._new_flow_helper")
    for gf in EX2.functions:
        why = derived_forbidden(EX2, gf, g)
        assert why["irl_lab.occupancy._new_flow_helper"].startswith("reached by irl_lab.occupancy.occupancy_measure")
        ed = edition_for(EX2, gf, graph=g, directory=tmp_path)
        assert not ed.has("irl_lab.occupancy._new_flow_helper") and not ed.has("irl_lab.occupancy.flow_report")
        assert not any("_new_flow_helper" in p.read_text() for p in (tmp_path / os.path.basename(ed.path)).rglob("*.py"))
        assert dict(ed.forbidden)["irl_lab.occupancy._new_flow_helper"].startswith("reached by")
    # An allowed root that shares the helper is a build error naming it ...
    occ = EX2.function("occupancy_measure")
    leaky = dataclasses.replace(occ, allow=occ.allow + ("irl_lab.occupancy.flow_report",))
    ex = dataclasses.replace(EX2, functions=tuple(leaky if f is occ else f for f in EX2.functions))
    with pytest.raises(EditionError, match=r"flow_report cannot be in the edition, it reaches "
                                           r"irl_lab\.occupancy\._new_flow_helper \(reached by irl_lab\.occupancy"
                                           r"\.occupancy_measure[^)]*\).*list it in the exercise's `shared`"):
        edition_for(ex, leaky, graph=g, directory=tmp_path)
    # ... unless the exercise lists it as shared; a shared name that reaches a reference never builds.
    shared = dataclasses.replace(leaky, shared=("irl_lab.occupancy.flow_report",))
    ex = dataclasses.replace(EX2, functions=tuple(shared if f is occ else f for f in EX2.functions))
    ed = edition_for(ex, shared, graph=g, directory=tmp_path)
    assert ed.has("irl_lab.occupancy._new_flow_helper") and not ed.has("irl_lab.occupancy.occupancy_measure")
    bad = dataclasses.replace(occ, shared=("feature_expectations",))
    ex = dataclasses.replace(EX2, functions=tuple(bad if f is occ else f for f in EX2.functions))
    with pytest.raises(EditionError, match="a reference is never shared"):
        edition_for(ex, bad, graph=g, directory=tmp_path)


def test_the_hand_listed_private_helpers_are_derived_and_no_exercise_lists_one():
    for ex in X.exercises().values():
        for gf in ex.functions:
            assert not any(name.rsplit(".", 1)[-1].startswith("_") for name in gf.forbidden), (gf.name, gf.forbidden)
            ed = edition_for(ex, gf)
            for name in HAND_LISTED.get((ex.name, gf.name), ()):
                assert not ed.has(name), (gf.name, name)
    why = derived_forbidden(X.exercise("07_after_max_margin"), X.exercise("07_after_max_margin").function(
        "soft_value_iteration"))
    assert why["irl_lab.maxent._newton"] == "reached by irl_lab.maxent.soft_value_iteration, irl_lab.maxent.maxent_gradient"
    ex1 = X.exercise("01_imitation_learning")
    assert derived_forbidden(ex1, ex1.function("value_gap"))["irl_lab.metrics._start_value"] == \
        "reached by irl_lab.metrics.value_gap"
    # Deny by default is stricter than the list was: optimal_policy evaluates a policy on a one-action
    # MDP (value_gap's answer), so no edition of exercise 1 holds it any more.
    for gf in ex1.functions:
        assert "optimal_policy" not in edition_for(ex1, gf).public


def test_list_shows_each_editions_derived_forbidden_set_and_why(capsys):
    assert main(["list", "--editions"]) == 0
    out = capsys.readouterr().out
    assert "irl_lab.metrics._start_value: reached by irl_lab.metrics.value_gap" in out
    assert "irl_lab.occupancy.occupancy_measure: the reference of occupancy_measure" in out
    assert "upstream stubs (computed by the grader): occupancy_measure" in out
    assert "shared: state_values" in out


def _fake_edition(base, name, version):
    d = base / name
    (d / "irl_lab").mkdir(parents=True)
    (d / "irl_lab" / "__init__.py").write_text("x = 1\n")
    if version is not None:
        (d / E._VERSION_FILE).write_text(version + "\n")
    return d


def test_editions_of_unused_library_versions_are_pruned_under_a_lock(tmp_path, monkeypatch, capsys):
    old = _fake_edition(tmp_path, "f-old", "v-old")
    busy = _fake_edition(tmp_path, "f-busy", "v-busy")
    mine = _fake_edition(tmp_path, "f-mine", "v-mine")
    legacy = _fake_edition(tmp_path, "f-legacy", None)
    # Another grader uses v-busy: it holds the version's lock shared.
    fd = os.open(tmp_path / f"{E._LOCK_PREFIX}v-busy", os.O_RDWR | os.O_CREAT, 0o600)
    fcntl.flock(fd, fcntl.LOCK_SH)
    try:
        removed, freed, in_use = E.prune_editions(tmp_path, keep=("v-mine",))
        assert removed == [str(old)] and freed > 0 and in_use == ["v-busy"]
        assert busy.exists() and mine.exists() and legacy.exists() and not old.exists()
        # `clean` keeps only this library's version, takes the legacy editions (no version file)
        # too, and never one in use.
        monkeypatch.setattr(E, "_DIR", [tmp_path])
        assert main(["clean"]) == 0
        out = capsys.readouterr().out
        assert "removed 2 editions" in out and "kept 1 library versions in use" in out
        assert not legacy.exists() and not mine.exists() and busy.exists()
    finally:
        os.close(fd)
    assert E.prune_editions(tmp_path)[0] == [str(busy)]
    assert not (tmp_path / f"{E._LOCK_PREFIX}v-busy").exists()


def test_a_real_edition_records_its_library_version(tmp_path):
    ed = build_edition(("MDP",), label="v", directory=tmp_path)
    assert (tmp_path / os.path.basename(ed.path) / E._VERSION_FILE).read_text().strip() == E.library_version(E.source_graph())


def test_exercise_modules_use_the_frameworks_public_names_and_share_only_through_common():
    import ast
    from pathlib import Path

    from irl_lab.grading import framework

    for name in ("visible_rng", "case_label", "enough_cases", "answer_scale", "case_seed", "public_name"):
        assert name in framework.__all__ and callable(getattr(framework, name))
    folder = Path(X.__file__).parent
    siblings = {p.stem for p in folder.glob("*.py")} - {"__init__", "_common"}
    for path in sorted(folder.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                names = [a.name for a in node.names]
                assert not [n for n in names if n.startswith("_")], (path.name, node.module, names)
                if path.stem != "__init__":
                    assert node.module not in siblings, (path.name, "imports its sibling", node.module)
