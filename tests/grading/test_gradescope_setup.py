"""setup.sh on Gradescope's three Ubuntu bases, run in a simulated layout with stub system
commands; and the instructor's per-check visibility setting."""
from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import zipfile
from pathlib import Path

import pytest

from irl_lab.grading import checks as C
from irl_lab.grading import visibility
from irl_lab.grading.gradescope import PYTHON_VERSION, build_autograder, run_autograder

from ._support import EXERCISE, REPO, SOLUTION, WorldReadableDir, notebook_from

# One stub for every system command setup.sh may call. It logs its name and arguments, and
# acts just enough for the script to go on: `-m venv DIR` and `uv venv DIR` make a DIR/bin
# of stubs, `pip install uv==...` puts a uv stub beside pip, `apt-get install ... python3.11`
# puts a python3.11 stub on PATH, `apt-cache show` answers as the simulated Ubuntu would.
STUB = r"""#!/bin/bash
me=$(basename "$0")
echo "$me $*" >> "$STUB_LOG"
case "$me" in
  python*)
    if [ "${1:-}" = "-m" ] && [ "${2:-}" = "venv" ]; then
      mkdir -p "$3/bin"; for t in python pip; do cp "$0" "$3/bin/$t"; done
    fi
    if [ "${1:-}" = "-c" ]; then exit "${STUB_PY311_WORKS:-0}"; fi ;;
  pip)
    if [ "${1:-}" = "install" ] && [[ "$*" == *"uv=="* ]]; then cp "$0" "$(dirname "$0")/uv"; fi ;;
  uv)
    if [ "${1:-}" = "venv" ]; then
      dir="${@: -1}"; mkdir -p "$dir/bin"; for t in python pip; do cp "$0" "$dir/bin/$t"; done
    fi ;;
  apt-cache) exit "${STUB_APT_HAS_PY311:-100}" ;;
  apt-get)
    if [ "${1:-}" = "install" ] && [[ " $* " == *" python3.11 "* ]]; then cp "$0" "$STUB_BIN/python3.11"; fi ;;
  id) exit 1 ;;
esac
exit 0
"""
STUBBED = ("apt-get", "apt-cache", "useradd", "id", "python3")
REAL = ("bash", "chmod", "mkdir", "cp", "basename", "dirname", "cat", "rm", "env")


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    out = tmp_path_factory.mktemp("zip") / "autograder.zip"
    build_autograder(EXERCISE, out, secret="setup-test")
    return out


def _layout(package: Path, root: Path) -> Path:
    src = root / "source"
    with zipfile.ZipFile(package) as z:
        for info in z.infolist():
            dest = src / info.filename
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(z.read(info))
            dest.chmod(stat.S_IMODE(info.external_attr >> 16))
    return src / "setup.sh"


def _run_setup(package: Path, root: Path, *, python311: str, apt_has_python311: bool) -> list:
    """Run setup.sh with only stubs and a few real tools on PATH; return the logged calls."""
    bin_ = root / "bin"
    bin_.mkdir()
    stub = bin_ / "_stub"
    stub.write_text(STUB)
    stub.chmod(0o755)
    for name in STUBBED + (("python3.11",) if python311 != "absent" else ()):
        shutil.copy(stub, bin_ / name)
    for name in REAL:
        os.symlink(shutil.which(name), bin_ / name)
    setup = _layout(package, root)
    log = root / "calls.log"
    env = {"PATH": str(bin_), "IRL_LAB_AUTOGRADER_ROOT": str(root), "STUB_LOG": str(log), "STUB_BIN": str(bin_),
           "STUB_PY311_WORKS": "0" if python311 == "works" else "1",
           "STUB_APT_HAS_PY311": "0" if apt_has_python311 else "100"}
    proc = subprocess.run([str(bin_ / "bash"), str(setup)], env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert stat.S_IMODE((root / "source" / "grading_secret").stat().st_mode) == 0o600
    calls = log.read_text().splitlines()
    # Every branch ends the same way: the runtime pinned by the lock, in ROOT/venv, and the users.
    assert f"python -m pip install --no-cache-dir -r requirements.txt -c constraints.txt" in calls
    assert (root / "venv" / "bin" / "python").exists()
    assert sum(c.startswith("useradd ") for c in calls) == 2
    return calls


def test_setup_uses_an_installed_python311_without_apt(package):
    with WorldReadableDir() as root:
        calls = _run_setup(package, root, python311="works", apt_has_python311=False)
    # apt at most for a missing libseccomp (the sandbox's system-call filter), never for a Python
    assert not any(c.startswith(("apt-cache", "uv ")) for c in calls)
    assert all(c.endswith("libseccomp2") or c == "apt-get update" for c in calls if c.startswith("apt-get"))
    assert not any("python3" in c for c in calls if c.startswith("apt-get"))
    assert f"python3.11 -m venv {root}/venv" in calls


def test_setup_on_ubuntu_22_04_takes_python311_from_apt(package):
    with WorldReadableDir() as root:
        calls = _run_setup(package, root, python311="absent", apt_has_python311=True)
    assert "apt-get update" in calls and "apt-cache show python3.11 python3.11-venv" in calls
    assert "apt-get install -y --no-install-recommends python3.11 python3.11-venv" in calls
    assert f"python3.11 -m venv {root}/venv" in calls and not any(c.startswith("uv ") for c in calls)


@pytest.mark.parametrize("python311", ["absent", "broken"])  # 20.04 and 24.04: no package, or no venv module
def test_setup_without_a_python311_package_installs_a_pinned_python_through_uv(package, python311):
    with WorldReadableDir() as root:
        calls = _run_setup(package, root, python311=python311, apt_has_python311=False)
    uv = [ln.split("==")[1] for ln in (REPO / "environment.txt").read_text().splitlines() if ln.startswith("uv==")][0]
    assert not any("python3.11 python3.11-venv" in c and c.startswith("apt-get install") for c in calls)
    assert f"python3 -m venv {root}/uv-tool" in calls
    assert f"pip install --no-cache-dir uv=={uv}" in calls
    assert f"uv python install {PYTHON_VERSION}" in calls
    assert f"uv venv --seed --python {PYTHON_VERSION} {root}/venv" in calls


def test_the_pinned_python_is_a_3_11():
    assert PYTHON_VERSION.startswith("3.11.") and all(p.isdigit() for p in PYTHON_VERSION.split("."))


# ------------------------------------------------------------------ visibility
def test_visibility_defaults_to_after_the_due_date_and_the_most_specific_key_wins():
    ex = C.exercise(EXERCISE)
    occ = ex.function("occupancy_measure")
    names = [f"{f.name}: {c.title}" for f in ex.functions for c in f.checks]
    assert set(visibility.resolve(EXERCISE, {})) == set(names)
    assert set(visibility.resolve(EXERCISE, {}).values()) == {"after_due_date"}
    table = {"default": "hidden", EXERCISE: "after_published", f"{EXERCISE}.occupancy_measure": "visible",
             f"{EXERCISE}.occupancy_measure: {occ.checks[-1].title}": "hidden"}
    got = visibility.resolve(EXERCISE, table)
    assert [got[f"occupancy_measure: {c.title}"] for c in occ.checks] == ["visible"] * (len(occ.checks) - 1) + ["hidden"]
    assert got[f"policy_value: {ex.function('policy_value').checks[0].title}"] == "after_published"
    assert set(visibility.resolve("04_svm_analogy", table).values()) == {"hidden"}


@pytest.mark.parametrize("table, phrase", [
    ({"default": "soon"}, "use one of"),
    ({"02_policy_valu": "visible"}, "names no exercise"),
    ({"02_policy_value.occupancy_measure: nope": "visible"}, "names no exercise"),
])
def test_a_bad_visibility_setting_is_refused_by_name(table, phrase):
    with pytest.raises(ValueError, match=phrase):
        visibility.resolve(EXERCISE, table)


def test_the_committed_setting_is_valid_and_the_documented_default():
    table = visibility.load()
    assert table.get("default") == "after_due_date"
    for name in C.exercises():
        visibility.resolve(name, table)


def test_a_zip_built_with_a_setting_applies_it_in_results(tmp_path):
    cfg = tmp_path / "g.toml"
    cfg.write_text(f'[visibility]\ndefault = "visible"\n"{EXERCISE}.policy_value" = "hidden"\n')
    zp = tmp_path / "a.zip"
    build_autograder(EXERCISE, zp, secret="vis-test", config=cfg)
    with WorldReadableDir() as root:
        _layout(zp, root)
        (root / "submission").mkdir()
        notebook_from(SOLUTION, root / "submission" / "mine.ipynb")
        assert run_autograder(root) == 0
        obj = json.loads((root / "results" / "results.json").read_text())
    vis = {t["name"].split(":")[0]: t["visibility"] for t in obj["tests"]}
    assert vis["policy_value"] == "hidden" and vis["occupancy_measure"] == "visible"
    assert "later, as your instructor set" in obj["output"]
    with pytest.raises(ValueError, match="no such file"):
        build_autograder(EXERCISE, zp, config=tmp_path / "missing.toml")
