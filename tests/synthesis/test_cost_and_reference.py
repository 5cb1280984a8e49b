"""The cost of eq. cost and the reference derivatives, against hand formulas."""

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es


def test_manipulator_cost_integrand_by_hand(designs):
    res = designs["time_varying"]
    v = np.array([0.2, -0.1, 0.3, 0.4])
    yd = np.array(res.reference.generator(1.5)).ravel()
    e = np.array([v[0] - yd[0], v[1] - yd[3]])
    de = np.array([v[2] - yd[1], v[3] - yd[4]])
    assert float(res.cost_integrand(v, yd)) == pytest.approx(0.325 * e @ e + 0.325 * de @ de, rel=1e-14)


def test_sigmoid_reference_derivatives(designs):
    gen = designs["state_dependent"].reference.generator
    for t in (0.0, 0.7, 3.9):
        s = 1 / (1 + np.exp(-t))
        hand = [s, s * (1 - s), s * (1 - s) * (1 - 2 * s)]
        np.testing.assert_allclose(np.array(gen(t)).ravel(), hand + hand, rtol=1e-13)


def test_reference_validation():
    t = ca.SX.sym("t")
    s = ca.SX.sym("s")
    with pytest.raises(es.DesignError, match=r"yd must be m x 1 = 2 x 1"):
        es.build_reference(es.Reference.symbolic(t, ca.vertcat(t, t, t)), (2, 2), ("a", "b"))
    with pytest.raises(es.DesignError, match=r"yd uses symbol\(s\) s other than t"):
        es.build_reference(es.Reference.symbolic(t, ca.vertcat(t, s)), (2, 2), ("a", "b"))
    r = es.build_reference(es.Reference.runtime(), (2, 1), ("a", "b"))
    assert r.layout == ("a", "a'", "a''", "b", "b'") and r.size == 5


def test_cost_must_be_positive_definite():
    with pytest.raises(es.DesignError, match=r"not positive at z"):
        es.build_cost(es.QuadraticCost(weights=(1.0, 1.0)), (3,), 4.0)
    with pytest.raises(es.DesignError, match=r"F\(0\) = 1"):
        es.build_cost(es.CustomCost(lambda z: 1 + ca.sumsqr(z)), (2,), 4.0)
    c = es.build_cost(es.CustomCost(lambda z: ca.sumsqr(z) + z[0] ** 4), (2,), 4.0)
    assert float(c.F([1.0, 2.0])) == pytest.approx(6.0)
    with pytest.raises(es.DesignError, match="non-negative"):
        es.build_cost(es.QuadraticCost(weights=(1.0, -1.0)), (2,), 4.0)


def test_symbolic_reference_from_a_function_of_t():
    """``Reference.symbolic(lambda t: ...)`` is ``Reference.symbolic(t, yd(t))`` with a symbol of its own."""
    ref = es.Reference.symbolic(lambda t: [0.3 * t / (1 + t), 0.5])
    t = ca.SX.sym("t")
    explicit = es.Reference.symbolic(t, ca.vertcat(0.3 * t / (1 + t), 0.5))
    for tv in (0.0, 0.7, 3.0):
        a = ca.Function("a", [ref.t], [ref.yd])(tv)
        b = ca.Function("b", [explicit.t], [explicit.yd])(tv)
        assert float(ca.norm_inf(a - b)) == 0.0
    with pytest.raises(es.DesignError, match=r"reference: yd\(t\) raised ZeroDivisionError"):
        es.Reference.symbolic(lambda t: 1 / 0)
