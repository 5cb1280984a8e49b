"""The library models: the planar n-link arm against the paper's two-link arm and physics."""

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es


def test_two_links_equal_the_textbook_arm():
    p = es.library.TABLE_1
    arm = es.library.planar_manipulator(2, masses=[p.m1, p.m2], lengths=[p.l1, p.l2], com=[p.lc1, p.lc2],
                                        inertias=[p.I1, p.I2], g=p.g)
    ref = es.library.two_link_manipulator(gravity="spong")
    rng = np.random.default_rng(0)
    F1 = ca.Function("F1", [arm.system.x], [arm.H, arm.C, arm.G, arm.system.f])
    F2 = ca.Function("F2", [ref.system.x], [ref.H, ref.C, ref.G, ref.system.f])
    for _ in range(50):
        v = rng.uniform(-3, 3, 4)
        for a, b in zip(F1(v), F2(v)):
            np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("n", [1, 3, 5])
def test_christoffel_skew_symmetry(n):
    """H' - 2 C is skew-symmetric (the passivity property of Christoffel-symbol C matrices)."""
    arm = es.library.planar_manipulator(n, masses=np.linspace(1, 2, n), lengths=np.linspace(0.5, 1, n))
    x = arm.system.x
    q, dq = x[:n], x[n:]
    Hdot = ca.jtimes(arm.H, q, dq)
    skew = ca.Function("S", [x], [Hdot - 2 * arm.C])
    rng = np.random.default_rng(n)
    for _ in range(20):
        v = rng.uniform(-2, 2, 2 * n)
        S = np.array(skew(v))
        np.testing.assert_allclose(S, -S.T, atol=1e-10)
    lin = es.linearize(arm.system)
    assert lin.relative_degree == (2,) * n


@pytest.mark.parametrize("n", [2, 4])
def test_coriolis_vector_identity(n):
    """f uses C q' = H' q' - d(q' H q')/dq / 2: it must equal the Christoffel matrix C times q'."""
    arm = es.library.planar_manipulator(n)
    x = arm.system.x
    q, dq = x[:n], x[n:]
    F = ca.Function("F", [x], [arm.system.f[n:], -ca.solve(arm.H, ca.mtimes(arm.C, dq) + arm.G)])
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b = F(rng.uniform(-2, 2, 2 * n))
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_newton_euler_equals_lagrange(n):
    """The O(n) recursive Newton-Euler inverse dynamics equals H w + C q' + G from the Lagrangian."""
    arm = es.library.planar_manipulator(n, masses=np.linspace(1, 3, n), lengths=np.linspace(0.4, 1.2, n),
                                        com=np.linspace(0.1, 0.5, n), inertias=np.linspace(0.05, 0.2, n))
    x = arm.system.x
    w = ca.SX.sym("w", n)
    F = ca.Function("F", [x, w], [arm.system.form.inverse_dynamics(w),
                                  ca.mtimes(arm.H, w) + ca.mtimes(arm.C, x[n:]) + arm.G])
    rng = np.random.default_rng(2)
    for _ in range(30):
        a, b = F(rng.uniform(-3, 3, 2 * n), rng.standard_normal(n))
        np.testing.assert_allclose(np.array(a), np.array(b), rtol=1e-11, atol=1e-10)
