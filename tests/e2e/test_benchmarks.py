"""The benchmark suite's own references are right (no timings here: those live in benchmarks/).

``benchmarks/law.py`` is the independent NumPy baseline and the exact
solution that BENCHMARKS.md compares everything with; the C harness must call
what it claims to. Checked against the design's CasADi functions, the
simulator's closed loop and scipy at tight tolerances.
"""

from __future__ import annotations

import importlib
import os
import shutil
import sys

import numpy as np
import pytest

import esiac_sym as es

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
if ROOT not in sys.path:  # benchmarks/ is not installed: `python -m benchmarks` runs from the repository root
    sys.path.insert(0, ROOT)
from benchmarks import charness, law  # noqa: E402


def _design(name):
    mf = es.load_model_file(os.path.join(ROOT, "examples", name + ".py"))
    return es.design(mf.system, mf.design)


@pytest.fixture(scope="module")
def tv():
    return _design("manipulator_time_varying")


def test_numpy_law_is_the_design(tv):
    rng = np.random.default_rng(1)
    for _ in range(200):
        x, yd, dh = rng.uniform(-3, 3, 4), rng.uniform(-2, 2, 6), rng.uniform(-2, 2, 2)
        want = np.array(tv.controller.controller(x, yd, dh)).ravel()
        assert np.allclose(law.controller(x, yd, dh), want, rtol=1e-12, atol=1e-10)
        k, J, s = float(rng.integers(0, 1000)), rng.uniform(0, 2), rng.uniform(-1, 1, 2)
        nxt, d = law.mes_step(k, J, s)
        assert np.allclose(nxt, np.array(tv.mes.step(k, J, s)[0]).ravel(), rtol=1e-12, atol=1e-12)
    X, YD, DH = rng.uniform(-3, 3, (4, 50)), rng.uniform(-2, 2, (6, 50)), rng.uniform(-2, 2, (2, 50))
    assert np.allclose(law.controller_batch(X, YD, DH), np.array(tv.controller.controller.map(50)(X, YD, DH)),
                       rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize("name", ["manipulator_time_varying", "manipulator_state_dependent"])
def test_numpy_closed_loop_is_the_simulators(name):
    res = _design(name)
    sim = importlib.import_module("esiac_sym.verify.simulate")
    cl = sim.build_closed_loop(res, res.spec.scenarios[0])
    rng = np.random.default_rng(2)
    for _ in range(50):
        x, dh, tau, k = rng.uniform(-2, 2, 4), rng.uniform(-2, 2, 2), rng.uniform(0, 4), int(rng.integers(0, 100))
        want = np.array(cl.rhs(x, tau, dh, k * law.T_F)).ravel()
        f = law.closed_loop_rhs(dh, k * law.T_F) if name.endswith("varying") else law.sd_closed_loop_rhs(dh)
        assert np.allclose(f(tau, np.r_[x, 0.0])[:4], want, rtol=1e-9, atol=1e-9)


def test_exact_cost_against_scipy():
    """The matrix-exponential J of a cycle against a tight Radau integration of the nonlinear NumPy loop."""
    from scipy.integrate import solve_ivp

    ex = law.ExactCase1(a=(1.2, 0.8), b=(0.2, 0.1))
    dh, k = np.array([0.3, -0.1]), 7
    x0 = np.array([0.6, 0.45, 0.2, 0.3])  # off the reference: z0 != 0
    z0 = np.array([x0[0] - 0.5, x0[2] - 0.25, x0[1] - 0.5, x0[3] - 0.25])
    s = solve_ivp(law.closed_loop_rhs(dh, k * law.T_F, a=(1.2, 0.8), b=(0.2, 0.1)), (0, law.T_F), np.r_[x0, 0.0],
                  method="DOP853", rtol=1e-12, atol=1e-13)
    assert s.status == 0
    assert abs(ex.cost(k, dh, z0) - s.y[4, -1]) <= 1e-9 * s.y[4, -1]


@pytest.mark.skipif(not shutil.which("gcc"), reason="no C compiler")
def test_harness_calls_what_it_times(tmp_path):
    hand = os.path.join(ROOT, "benchmarks", "hand_case1.c")
    proto = "void hand_controller(const double*, const double*, const double*, double*);\n"
    variants = [charness.copy_variant("controller", 12),
                charness.Variant("hand", "controller", 12, 2, "hand_controller(in, in + 4, in + 10, out);", proto)]
    pts = np.random.default_rng(3).uniform(-1, 1, (16, 12))
    times, outs = charness.run_harness(str(tmp_path), variants, {"controller": pts}, [hand], [], "gcc", ["-O2"],
                                       16, 100, 2)
    assert set(times) == {"loop", "hand"} and all(len(v) == 2 for v in times.values())
    want = np.array([law.controller(p[:4], p[4:10], p[10:]) for p in pts])
    assert np.allclose(outs["hand"], want, rtol=1e-12, atol=1e-10)
    assert np.array_equal(outs["loop"][:, 0], pts[:, 0])
