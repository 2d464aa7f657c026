"""constraints.txt against pyproject.toml: the lock CI installs is one the declared ranges allow.

A lock that drifted from the ranges would make CI test versions a wheel install can never
get (or the reverse); a dev tool left unpinned would make a check's verdict depend on the
day it was installed.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
from packaging.version import Version

ROOT = Path(__file__).resolve().parents[1]
DECIDING_TOOLS = {"ruff", "mypy", "pytest", "pytest-xdist", "hypothesis"}


def _lock() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    for raw in (ROOT / "constraints.txt").read_text().splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        assert sep, f"constraints.txt: {line!r} is not an exact pin"
        pins[canonicalize_name(name)] = Version(version)
    return pins


def _declared() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    reqs = [Requirement(r) for r in project["dependencies"]]
    for extra in project["optional-dependencies"].values():
        reqs += [Requirement(r) for r in extra]
    return reqs


def test_every_declared_dependency_is_locked_within_its_range() -> None:
    pins = _lock()
    checked = 0
    for req in _declared():
        if req.marker is not None and not req.marker.evaluate():
            continue
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} is declared but not in constraints.txt"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"constraints.txt pins {req.name}=={pins[name]}, outside {req.specifier}")
        checked += 1
    assert checked >= 20


def test_the_tools_that_decide_pass_or_fail_are_pinned_exactly() -> None:
    dev = {canonicalize_name(r.name): r for r in _declared()
           if canonicalize_name(r.name) in DECIDING_TOOLS}
    assert set(dev) == DECIDING_TOOLS
    for name, req in dev.items():
        (spec,) = req.specifier
        assert spec.operator == "==", f"{name} must be pinned exactly, not {req.specifier}"


def test_the_lock_holds_no_package_twice_and_not_hgcli() -> None:
    names = [canonicalize_name(line.partition("==")[0])
             for line in (ROOT / "constraints.txt").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert len(names) == len(set(names))
    assert "hgcli" not in names
