"""Trigonometric simplification before code generation (esiac_sym.codegen.trig).

The simplified graph is compared with the unsimplified one at 1000 random
points (``|a - b| <= 1e-12 max(1, |b|)``, the generated code's contract), and
with independent closed forms; where nothing is rewritten the result must be
bit for bit the original.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.codegen.trig import simplify_trig, trig_angles, trig_calls

N = 1000


def _eval(f: ca.Function, args):
    out = f.map(N)(*args)
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.array(o) for o in out]


def _points(f: ca.Function, rng, scale=np.pi):
    return [rng.uniform(-scale, scale, (f.numel_in(i), N)) for i in range(f.n_in())]


def _close(f, g, rng, scale=np.pi):
    args = _points(f, rng, scale)
    worst = 0.0
    for a, b in zip(_eval(g, args), _eval(f, args)):
        assert np.all(np.isfinite(b))
        worst = max(worst, float((np.abs(a - b) / np.maximum(1.0, np.abs(b))).max()))
    assert worst <= 1e-12, worst
    return worst


def _identical(f, g, rng):
    args = _points(f, rng)
    return all(np.array_equal(a, b) for a, b in zip(_eval(g, args), _eval(f, args)))


def test_angle_sums_share_the_single_angles():
    q = ca.SX.sym("q", 3)
    exprs = ca.vertcat(ca.cos(q[0] + q[1]), ca.sin(q[0] + q[1]), ca.cos(q[0] + q[1] + q[2]),
                       ca.sin(q[1] - q[2]), ca.cos(-q[0] - q[2]), ca.cos(q[1]) * q[0])
    f = ca.Function("f", [q], [exprs])
    g = simplify_trig(f)
    assert trig_angles(f) == 5 and trig_angles(g) == 3  # q0, q1, q2 only
    _close(f, g, np.random.default_rng(0))
    # against the closed forms, not only against CasADi
    v = np.random.default_rng(1).uniform(-3, 3, (3, N))
    got = np.array(g.map(N)(v))
    want = np.vstack([np.cos(v[0] + v[1]), np.sin(v[0] + v[1]), np.cos(v.sum(0)), np.sin(v[1] - v[2]),
                      np.cos(v[0] + v[2]), np.cos(v[1]) * v[0]])
    assert np.abs(got - want).max() <= 1e-14


def test_large_angles_stay_within_contract():
    """|q| up to 1e3: each angle's own rounding dominates, the rewrite adds only a few ulp."""
    q = ca.SX.sym("q", 4)
    f = ca.Function("f", [q], [ca.vertcat(ca.cos(q[0] + q[1] + q[2] + q[3]), ca.sin(q[0] + q[1]), ca.sin(q[2]),
                                          ca.cos(q[3]), ca.cos(q[0] + q[1] + q[2]) * ca.sin(q[1]))])
    g = simplify_trig(f)
    assert trig_angles(g) < trig_angles(f)
    _close(f, g, np.random.default_rng(2), scale=1e3)


def test_no_gain_no_rewrite_and_bit_exact():
    """One lone angle sum would cost two sincos for one cos: left alone, and the graph evaluates bit for bit."""
    q = ca.SX.sym("q", 2)
    f = ca.Function("f", [q], [ca.vertcat(ca.cos(q[0] + q[1]) * q[0], ca.exp(q[1]) + ca.exp(q[1]))])
    g = simplify_trig(f)
    assert trig_angles(g) == trig_angles(f) == 1
    assert _identical(f, g, np.random.default_rng(3))


@pytest.mark.parametrize("expr", [
    lambda q: ca.sin(2 * q[0] + q[1]) + ca.cos(q[0]) + ca.sin(q[1]),      # non-unit coefficient
    lambda q: ca.sin(q[0] * q[1]) + ca.cos(q[0]) + ca.sin(q[1]),          # not linear
    lambda q: ca.cos(q[0] + q[1] + 0.5) + ca.cos(q[0]) + ca.sin(q[1]),    # constant offset
    lambda q: ca.cos(q[0] + q[0]) + ca.cos(q[0]),                         # one entry twice: 2 q0
])
def test_other_arguments_untouched(expr):
    q = ca.SX.sym("q", 2)
    f = ca.Function("f", [q], [expr(q)])
    g = simplify_trig(f)
    assert trig_angles(g) == trig_angles(f)
    assert _identical(f, g, np.random.default_rng(4))


def test_two_link_controller():
    """The Case 1 law of the paper's arm: cos q2, sin q2, cos q1, cos(q1 + q2) become two sincos angles."""
    arm = es.library.two_link_manipulator(name="arm_trig")
    res = es.design(arm.system, es.Design(uncertainty=es.Case1(), gains=es.ExplicitGains([[1, 1], [1, 1]])))
    f = res.controller.controller
    g = simplify_trig(f)
    assert trig_angles(g) == 2 < trig_angles(f)
    assert trig_calls(g) <= 4 < trig_calls(f)
    lo, hi = (np.asarray(b) for b in arm.system.domain)
    rng = np.random.default_rng(5)
    x = lo[:, None] + (hi - lo)[:, None] * rng.random((4, N))
    args = [x, rng.uniform(-5, 5, (6, N)), rng.uniform(-5, 5, (2, N))]
    a, b = _eval(g, args)[0], _eval(f, args)[0]
    err = np.abs(a - b) / np.maximum(1.0, np.abs(b))
    assert err.max() <= 1e-12
    assert err.max() > 0  # the rewrite did change the arithmetic: this test compares two different graphs


@pytest.mark.parametrize("n", [3, 5])
def test_planar_arm_dynamics(n):
    """The n-link arm's f and g: every cos/sin of a link's absolute angle from the joints' sincos."""
    arm = es.library.planar_manipulator(n)
    s = arm.system
    H, C, G = arm.H, arm.C, arm.G
    f = ca.Function("dyn", [s.x], [ca.vec(H), ca.mtimes(C, s.x[n:]) + G])
    g = simplify_trig(f)
    assert trig_angles(g) <= n
    _close(f, g, np.random.default_rng(6 + n))


def test_names_and_sparsity_kept():
    x, y = ca.SX.sym("x", 2), ca.SX.sym("y")
    f = ca.Function("fn", [x, y], [ca.cos(x[0] + x[1]) * y + ca.cos(x[0]) * ca.sin(x[1]), y], ["x", "y"], ["a", "b"])
    g = simplify_trig(f)
    assert g.name() == "fn" and g.name_in() == ["x", "y"] and g.name_out() == ["a", "b"]
    assert [g.sparsity_out(i) == f.sparsity_out(i) for i in range(2)] == [True, True]
