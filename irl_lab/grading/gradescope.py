"""Gradescope autograder: the zip, its ``setup.sh`` and ``run_autograder``.

Layout inside the container (Gradescope's specification,
https://gradescope-autograders.readthedocs.io/en/latest/specs/)::

    /autograder/source/       the unpacked zip: irl_lab/, requirements.txt,
                              autograder.json, grading_secret (root-only)
    /autograder/submission/   the student's files
    /autograder/results/results.json   written by run_autograder, never by the sandbox

``run_autograder`` honours ``IRL_LAB_AUTOGRADER_ROOT`` (default ``/autograder``)
and ``IRL_LAB_PYTHON`` (default ``$ROOT/venv/bin/python``), so tests can run
it against a simulated layout in a temporary directory. The secret that seeds
the hidden cases travels in the zip, readable only by root; the sandbox runs
as another user and never sees it.
"""
from __future__ import annotations

import io
import json
import secrets as _secrets
import stat
import zipfile
from pathlib import Path
from typing import Optional

from . import checks as C

__all__ = ["build_autograder", "run_autograder", "pick_notebook", "candidate_notebooks", "grade_submission",
           "SETUP_SH", "RUN_AUTOGRADER"]

_PACKAGE = Path(__file__).resolve().parents[1]  # .../irl_lab
_REPO = _PACKAGE.parent
# What the grader needs at run time (pins taken from environment.txt).
_RUNTIME = ("numpy", "scipy", "cvxpy", "clarabel", "osqp", "highspy", "matplotlib", "nbformat", "jupytext", "psutil",
            "pyseccomp")

SETUP_SH = """#!/usr/bin/env bash
# Gradescope runs this once, as root, while it builds the autograder image: on its
# Ubuntu 20.04, 22.04 or 24.04 base. Python 3.11 comes from, in this order:
#   1. a python3.11 already installed (with venv and ensurepip);
#   2. apt, where python3.11 is a package (Ubuntu 22.04);
#   3. uv from PyPI (pinned) installing a pinned CPython 3.11 (Ubuntu 20.04 and 24.04).
# The runtime is installed with every transitive version pinned by the course's lock.
# IRL_LAB_AUTOGRADER_ROOT moves /autograder (the tests run this in a simulated layout).
set -euxo pipefail
ROOT="${IRL_LAB_AUTOGRADER_ROOT:-/autograder}"
UV_VERSION=@UV_VERSION@
PYTHON_VERSION=@PYTHON_VERSION@
cd "$ROOT/source"
export DEBIAN_FRONTEND=noninteractive
have_python311() { command -v python3.11 >/dev/null 2>&1 && python3.11 -c "import ensurepip, venv" >/dev/null 2>&1; }
if have_python311; then
  echo "setup.sh: using the installed $(command -v python3.11)"
  python3.11 -m venv "$ROOT/venv"
else
  apt-get update
  if apt-cache show python3.11 python3.11-venv >/dev/null 2>&1; then
    echo "setup.sh: python3.11 from apt"
    apt-get install -y --no-install-recommends python3.11 python3.11-venv
    python3.11 -m venv "$ROOT/venv"
  else
    echo "setup.sh: no python3.11 package here; CPython $PYTHON_VERSION through uv $UV_VERSION"
    apt-get install -y --no-install-recommends python3 python3-venv ca-certificates
    python3 -m venv "$ROOT/uv-tool"
    "$ROOT/uv-tool/bin/pip" install --no-cache-dir "uv==$UV_VERSION"
    export UV_PYTHON_INSTALL_DIR="$ROOT/python"
    "$ROOT/uv-tool/bin/uv" python install "$PYTHON_VERSION"
    "$ROOT/uv-tool/bin/uv" venv --seed --python "$PYTHON_VERSION" "$ROOT/venv"
  fi
fi
"$ROOT/venv/bin/python" -m pip install --no-cache-dir --upgrade pip
"$ROOT/venv/bin/python" -m pip install --no-cache-dir -r requirements.txt -c constraints.txt
# One unprivileged user per sandbox slot (the grader also creates them on demand).
for name in irl_lab_student irl_lab_student1; do
  id -u "$name" >/dev/null 2>&1 || useradd --system --no-create-home --home-dir /nonexistent \\
      --shell /usr/sbin/nologin --user-group "$name"
done
# libseccomp (Debian/Ubuntu: libseccomp2, in every base image) lets the sandbox refuse socket().
# Installed only where missing; after an installed python3.11, apt's lists may never have been
# fetched, so a miss updates them first.
if ! compgen -G "/usr/lib/*/libseccomp.so.2*" >/dev/null && ! compgen -G "/lib/*/libseccomp.so.2*" >/dev/null; then
  apt-get install -y --no-install-recommends libseccomp2 \\
    || { apt-get update && apt-get install -y --no-install-recommends libseccomp2; } || true
fi
# The sandbox user reads the interpreter, never the source (it imports an edition of irl_lab
# the grader writes for each graded function) nor the secret.
chmod -R a+rX "$ROOT/venv"
if [ -d "$ROOT/python" ]; then chmod -R a+rX "$ROOT/python"; fi
chmod 700 "$ROOT/source"
chmod 600 "$ROOT/source/grading_secret"
"""

RUN_AUTOGRADER = """#!/usr/bin/env bash
# Gradescope runs this for every submission, as root. It always leaves a valid
# results.json, even if the grader itself fails.
set -u
ROOT="${IRL_LAB_AUTOGRADER_ROOT:-/autograder}"
PY="${IRL_LAB_PYTHON:-$ROOT/venv/bin/python}"
mkdir -p "$ROOT/results"
rm -f "$ROOT/results/results.json"
chmod 600 "$ROOT/source/grading_secret"
cd "$ROOT"
PYTHONPATH="$ROOT/source" "$PY" -m irl_lab.grading run-autograder --root "$ROOT"
if [ ! -s "$ROOT/results/results.json" ]; then
  cat > "$ROOT/results/results.json" <<'JSON'
{"score": 0.0, "output": "The autograder itself failed; this is not a verdict on your submission. Your instructor can see the log.", "tests": []}
JSON
fi
exit 0
"""


#: The CPython that setup.sh installs through uv where apt has no python3.11.
PYTHON_VERSION = "3.11.18"


def _pins() -> dict:
    env = _REPO / "environment.txt"
    pins = {}
    if env.exists():
        for line in env.read_text().splitlines():
            line = line.strip()
            if "==" in line and not line.startswith("#"):
                pins[line.split("==")[0].strip().lower()] = line
    return pins


def _requirements() -> str:
    pins = _pins()
    return "".join(pins.get(p, p) + "\n" for p in _RUNTIME)


def _constraints() -> bytes:
    """environment.lock: every transitive pin, so Gradescope resolves what CI and students do."""
    return (_REPO / "environment.lock").read_bytes()


def setup_sh() -> str:
    uv = _pins().get("uv", "uv==").split("==")[1]
    if not uv:
        raise ValueError("environment.txt must pin uv (setup.sh installs it where apt has no python3.11)")
    return SETUP_SH.replace("@UV_VERSION@", uv).replace("@PYTHON_VERSION@", PYTHON_VERSION)


def _entry(name: str, mode: int) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.external_attr = (stat.S_IFREG | mode) << 16
    info.compress_type = zipfile.ZIP_DEFLATED
    return info


def build_autograder(exercise: str, out: Path, *, secret: Optional[str] = None,
                     config: Optional[Path] = None) -> str:
    """Write the Gradescope zip for ``exercise`` to ``out``; return where its secret came from.

    The secret is ``secret``, else ``$IRL_LAB_GRADING_SECRET``, else a fresh
    random one that exists only inside the zip. Only the library travels (no
    solution, no tests); the sandbox reads none of it (see :mod:`irl_lab.grading.edition`).
    Each check's Gradescope visibility comes from ``config`` (default
    ``exercises/course.toml``; see :mod:`irl_lab.grading.visibility`).
    """
    C.exercise(exercise)  # fail early on an unknown name
    import os

    from . import visibility
    shown = visibility.resolve(exercise, visibility.load(config))

    if secret:
        origin = "given"
    elif os.environ.get("IRL_LAB_GRADING_SECRET"):
        secret, origin = os.environ["IRL_LAB_GRADING_SECRET"], "$IRL_LAB_GRADING_SECRET"
    else:
        secret, origin = _secrets.token_hex(32), "freshly generated (stored only in the zip)"
    files = []
    for p in sorted(_PACKAGE.rglob("*")):
        rel = p.relative_to(_PACKAGE.parent)
        if p.is_file() and "__pycache__" not in rel.parts and p.suffix not in (".pyc", ".pyo"):
            files.append((rel.as_posix(), p.read_bytes(), 0o644))
    files += [
        ("setup.sh", setup_sh().encode(), 0o755),
        ("run_autograder", RUN_AUTOGRADER.encode(), 0o755),
        ("requirements.txt", _requirements().encode(), 0o644),
        ("constraints.txt", _constraints(), 0o644),
        ("autograder.json", (json.dumps({"exercise": exercise, "visibility": shown}, sort_keys=True,
                                        ensure_ascii=False) + "\n").encode(), 0o644),
        ("grading_secret", (secret + "\n").encode(), 0o600),
    ]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data, mode in sorted(files):
            z.writestr(_entry(name, mode), data)
    Path(out).write_bytes(buf.getvalue())
    return origin


#: At most this many notebooks of one submission are graded (the best counts).
MAX_NOTEBOOKS = 5


def candidate_notebooks(submission: Path, exercise: str) -> list:
    """The notebooks of ``submission`` that may be ``exercise``'s: those whose file name names it,
    else every one (checkpoints excluded), sorted by name."""
    nbs = [p for p in sorted(Path(submission).rglob("*.ipynb")) if ".ipynb_checkpoints" not in p.parts]
    named = [p for p in nbs if exercise in p.name]
    return named or nbs


def pick_notebook(submission: Path, exercise: str) -> tuple:
    """(the first candidate notebook or None, a note for the student or None); see :func:`run_autograder`
    for the rule when there are several (each is graded and the best counts)."""
    nbs = candidate_notebooks(submission, exercise)
    if not nbs:
        return None, "no .ipynb notebook found in your submission"
    if len(nbs) == 1:
        return nbs[0], None
    return nbs[0], f"your submission has {len(nbs)} notebooks that may be {exercise}"


def grade_submission(submission: Path, exercise: str, secret: bytes, *, limits=None, jobs: int = 2):
    """Grade a Gradescope submission folder: every candidate notebook (up to :data:`MAX_NOTEBOOKS`),
    the best-scoring counting (:func:`irl_lab.grading.gradebook.best_of`, the local rule); its
    notes name the one that counted and the others."""
    from .gradebook import best_of
    from .runner import failed_result, grade_paths
    from .sandbox import Limits

    nbs = candidate_notebooks(submission, exercise)
    if not nbs:
        return failed_result("", C.exercise(exercise), "no .ipynb notebook found in your submission")
    rels = [p.relative_to(submission).as_posix() for p in nbs]
    graded = grade_paths(nbs[:MAX_NOTEBOOKS], exercise=exercise, secret=secret, names=rels[:MAX_NOTEBOOKS],
                         jobs=jobs, limits=limits or Limits(), students=["submission"] * len(nbs[:MAX_NOTEBOOKS]))
    res = best_of(graded)
    if len(nbs) > 1:
        others = [f"{r.submission} ({r.score:g} / {r.max_score:g})" for r in graded if r is not res]
        others += [f"{n} (not graded: only the first {MAX_NOTEBOOKS} are)" for n in rels[MAX_NOTEBOOKS:]]
        res.notes.insert(0, f"your submission has {len(nbs)} notebooks of {exercise}; each was graded and the best "
                            f"counts: {res.submission} ({res.score:g} / {res.max_score:g}); not counted: "
                            + ", ".join(others))
    return res


def run_autograder(root: Path, weak_isolation: Optional[bool] = None) -> int:
    """Grade ``root/submission`` into ``root/results/results.json`` (called by ``run_autograder``).

    Where Landlock is unavailable, grading is refused (a failed result that says why) unless
    ``weak_isolation`` is true, or is None and ``autograder.json`` sets ``"weak_isolation": true``."""
    from .host import bound_memory, write_atomic
    from .sandbox.isolation import isolation_refusal
    from .reports import dumps, format_table, results_json
    from .runner import failed_result
    from .sandbox import Limits

    bound_memory()

    root = Path(root)
    source = root / "source"
    config = json.loads((source / "autograder.json").read_text(encoding="utf-8"))
    exercise = config["exercise"]
    secret = (source / "grading_secret").read_bytes().strip()
    results = root / "results"
    results.mkdir(parents=True, exist_ok=True)
    weak = bool(config.get("weak_isolation", False)) if weak_isolation is None else bool(weak_isolation)
    refusal = isolation_refusal(weak)
    if refusal:
        res = failed_result("", C.exercise(exercise), refusal)
    else:
        res = grade_submission(root / "submission", exercise, secret, limits=Limits(weak_isolation=weak))
    from . import visibility

    obj = visibility.apply(results_json(res), config.get("visibility", {}))
    write_atomic(results / "results.json", dumps(obj))
    try:
        print(format_table(res))  # Gradescope keeps stdout for the instructor
    except BrokenPipeError:  # pragma: no cover - results.json is written already
        pass
    return 0
