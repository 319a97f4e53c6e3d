"""environment.lock is in step with environment.txt, and the venv is what the lock says.

environment.txt names the packages the course uses, each pinned; environment.lock
(``make lock``: ``uv pip compile --universal``) pins every transitive dependency
as well, and is what ``make venv`` and Gradescope's ``setup.sh`` install. These
checks run offline: they compare the two files, the lock's own "# via"
bookkeeping, and the installed distributions.
"""
from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

import pytest
from packaging.markers import Marker
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

REPO = Path(__file__).resolve().parents[1]
ENV, LOCK = REPO / "environment.txt", REPO / "environment.lock"
FIX = "run `make lock` (uv pip compile) and commit environment.lock"


def top_level() -> dict:
    """{canonical name: version} of environment.txt; every line must be an exact pin."""
    pins = {}
    for n, line in enumerate(ENV.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        req = Requirement(line)
        spec = list(req.specifier)
        assert len(spec) == 1 and spec[0].operator == "==", f"environment.txt line {n}: {line!r} is not pinned with =="
        pins[canonicalize_name(req.name)] = spec[0].version
    return pins


def lock_entries() -> dict:
    """{canonical name: [(version, marker or None, [via ...])]} of environment.lock."""
    entries: dict = {}
    current = None
    via_block = False
    for line in LOCK.read_text().splitlines():
        if not line.strip() or line.startswith("# "):
            continue
        if not line.startswith(" "):
            req = Requirement(line.strip())
            spec = list(req.specifier)
            assert len(spec) == 1 and spec[0].operator == "==", f"environment.lock: {line!r} is not an exact pin"
            current = (spec[0].version, str(req.marker) if req.marker else None, [])
            entries.setdefault(canonicalize_name(req.name), []).append(current)
            via_block = False
            continue
        text = line.strip().lstrip("#").strip()
        if text.startswith("via"):
            rest = text[3:].strip()
            via_block = not rest
            if rest:
                current[2].append(rest)
        elif via_block and text:
            current[2].append(text)
    return entries


def _origin(via: str) -> str:
    return "environment.txt" if via.startswith("-r") else canonicalize_name(re.split(r"[\s\[]", via)[0])


def test_every_top_level_pin_is_in_the_lock_at_the_same_version():
    pins, lock = top_level(), lock_entries()
    for name, version in pins.items():
        assert name in lock, f"{name} is in environment.txt but not in environment.lock: {FIX}"
        versions = {v for v, _, _ in lock[name]}
        assert versions == {version}, f"{name}: environment.txt pins {version}, the lock has {sorted(versions)}: {FIX}"
        assert any(_origin(v) == "environment.txt" for _, _, vias in lock[name] for v in vias), \
            f"the lock does not know {name} comes from environment.txt: {FIX}"


def test_every_locked_package_is_needed_by_environment_txt():
    """A package dropped from environment.txt leaves no orphan pins behind."""
    pins, lock = top_level(), lock_entries()
    for name, rows in lock.items():
        for _, _, vias in rows:
            assert vias, f"environment.lock: {name} says nothing about why it is there: {FIX}"
            for via in vias:
                origin = _origin(via)
                if origin == "environment.txt":
                    assert name in pins, f"the lock says {name} comes from environment.txt, which no longer has it: {FIX}"
                else:
                    assert origin in lock, f"the lock keeps {name} for {origin}, which it no longer pins: {FIX}"


def test_the_lock_is_one_universal_resolution_for_python_3_11():
    head = LOCK.read_text().splitlines()[:3]
    assert any("uv pip compile --universal --python-version 3.11 environment.txt -o environment.lock" in h
               for h in head), f"environment.lock was not produced by `make lock`: {FIX}"


def test_the_venv_has_the_locked_versions():
    """make venv installs the lock: every pin whose marker applies here is installed at that version."""
    wrong = []
    for name, rows in lock_entries().items():
        for version, marker, _ in rows:
            if marker and not Marker(marker).evaluate():
                continue
            try:
                have = metadata.version(name)
            except metadata.PackageNotFoundError:
                wrong.append(f"{name} missing (lock: {version})")
                continue
            if have != version:
                wrong.append(f"{name} {have} (lock: {version})")
    if wrong and not (REPO / ".venv" / ".irl-lab-installed").exists():
        pytest.skip("not running in the repository's venv")
    assert not wrong, "the venv differs from environment.lock (run `make venv`): " + ", ".join(wrong[:10])
