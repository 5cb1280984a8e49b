"""Shared fixtures: the example model files and small hand-derivable systems."""

import os
import sys

import pytest

import esiac_sym as es

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# the shared helpers (systems, cdriver, lastbit, perturbed_cli) beside this file, for the tests in the stage folders
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
EXAMPLES = {
    "state_dependent": os.path.join(ROOT, "examples", "manipulator_state_dependent.py"),
    "time_varying": os.path.join(ROOT, "examples", "manipulator_time_varying.py"),
}


@pytest.fixture(scope="session")
def example_files():
    return dict(EXAMPLES)


@pytest.fixture(scope="session")
def designs():
    """Both manipulator examples, designed once per session."""
    out = {}
    for key, path in EXAMPLES.items():
        mf = es.load_model_file(path)
        out[key] = es.design(mf.system, mf.design)
    return out


@pytest.fixture(scope="session")
def arm():
    return es.library.two_link_manipulator()
