"""The pinned environment: ``constraints.txt`` pins every dependency, and the tests run in it.

The committed ``generated/`` and ``reports/`` and the tests' expectations were made with exactly the
releases ``constraints.txt`` names; the README's install command (and ``.ci/run``) installs them with
``-c constraints.txt``. These tests fail when the environment is not that one (a pin not installed),
when a dependency of the package or of an extra is not pinned (a new requirement added without
``bash .ci/update-pins``), or when a pin contradicts ``pyproject.toml``'s range, which stays a range
(``>=``) for users who install the package alone.
"""

from __future__ import annotations

import os
import re
from importlib import metadata

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CONSTRAINTS = os.path.join(ROOT, "constraints.txt")
EXTRAS = ("test", "campaign", "urdf", "mujoco")


def pins() -> dict:
    """``{canonical name: version}`` of ``constraints.txt``; every non-comment line must be ``name==version``."""
    out = {}
    with open(CONSTRAINTS, encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            m = re.fullmatch(r"([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;=]+)", line)
            assert m, f"constraints.txt:{n}: not an exact pin 'name==version': {line!r}"
            name = canonicalize_name(m.group(1))
            assert name not in out, f"constraints.txt:{n}: {m.group(1)} pinned twice"
            out[name] = m.group(2)
    return out


def _closure() -> dict:
    """Every distribution the package needs with all its extras: ``{canonical name: who requires it}``."""
    env = default_environment()
    seen: dict = {}
    todo = [(Requirement(r), "esiac_sym") for r in metadata.requires("esiac_sym") or ()
            if Requirement(r).marker is None or any(Requirement(r).marker.evaluate({**env, "extra": e}) for e in EXTRAS)]
    while todo:
        req, parent = todo.pop()
        name = canonicalize_name(req.name)
        if name in seen:
            continue
        seen[name] = parent
        try:
            dist = metadata.distribution(req.name)
        except metadata.PackageNotFoundError:
            continue  # reported by the test below
        for r in dist.requires or ():
            sub = Requirement(r)
            extras = [{**env, "extra": e} for e in (req.extras or {""})]
            if sub.marker is None or any(sub.marker.evaluate(e) for e in extras):
                todo.append((sub, name))
    return seen


def test_constraints_pin_exact_versions():
    p = pins()
    assert len(p) >= 20 and "casadi" in p and "numpy" in p


def test_the_pinned_releases_are_installed():
    """The suite runs in the pinned environment (else the committed outputs are not the reference)."""
    wrong = []
    for name, version in sorted(pins().items()):
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            wrong.append(f"{name}: not installed, constraints.txt pins {version}")
            continue
        if have != version:
            wrong.append(f"{name} {have} is installed, constraints.txt pins {version}")
    assert not wrong, ("not the pinned environment (install it with pip install -e '.[test]' -c constraints.txt):\n"
                       + "\n".join(wrong))


def test_every_dependency_of_the_package_and_its_extras_is_pinned():
    p = pins()
    need = _closure()
    missing = sorted(f"{n} (required by {who})" for n, who in need.items() if n not in p)
    assert not missing, "not pinned (run bash .ci/update-pins): " + ", ".join(missing)
    assert {"mujoco", "dask", "adam-robotics", "pin", "fmpy", "pytest"} <= set(need)  # the extras are in the closure


def test_the_package_asks_for_ranges_that_the_pins_satisfy():
    p = pins()
    reqs = [Requirement(r) for r in metadata.requires("esiac_sym") or ()]
    assert reqs
    for req in reqs:
        assert not any(s.operator in ("==", "===") for s in req.specifier), \
            f"pyproject.toml pins {req}: the package alone takes ranges; pins belong in constraints.txt"
        name = canonicalize_name(req.name)
        assert name in p, f"{req.name} is not pinned"
        assert req.specifier.contains(p[name], prereleases=True), f"the pin {req.name}=={p[name]} is outside {req}"


@pytest.mark.parametrize("name", ["run", "update-pins"])
def test_ci_scripts_install_from_the_pins(name):
    with open(os.path.join(ROOT, ".ci", name), encoding="utf-8") as fh:
        text = fh.read()
    assert "pip install -e '.[test]' -c constraints.txt" in text
