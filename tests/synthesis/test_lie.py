"""Lie derivatives against hand derivations, and every failure mode of the assumptions."""

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from systems import EXPECTED_RD, HAND, random_points


def _manipulator_hand(arm, v):
    """A = H^-1 and b = -H^-1 (C dq + G), evaluated numerically from H, C, G."""
    x = arm.system.x
    H = np.array(ca.Function("H", [x], [arm.H])(v))
    C = np.array(ca.Function("C", [x], [arm.C])(v))
    G = np.array(ca.Function("G", [x], [arm.G])(v)).ravel()
    Hinv = np.linalg.inv(H)
    return Hinv, -Hinv @ (C @ v[2:4] + G)


def test_manipulator_relative_degree_and_coordinates(arm):
    lin = es.linearize(arm.system)
    assert lin.relative_degree == (2, 2)
    assert lin.internal_dynamics_dim == 0
    for v in random_points(arm.system, 50, seed=3):
        xi = np.array(lin.xi(v)).ravel()
        np.testing.assert_allclose(xi, [v[0], v[2], v[1], v[3]], rtol=0, atol=1e-14)


def test_manipulator_decoupling_is_inverse_inertia(arm):
    lin = es.linearize(arm.system)
    for v in random_points(arm.system, 200, seed=1):
        A_hand, b_hand = _manipulator_hand(arm, v)
        np.testing.assert_allclose(np.array(lin.A(v)), A_hand, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(np.array(lin.b(v)).ravel(), b_hand, rtol=1e-11, atol=1e-12)


def test_manipulator_paper_vs_spong_gravity_differ():
    paper = es.library.two_link_manipulator(gravity="paper")
    spong = es.library.two_link_manipulator(gravity="spong")
    v = np.array([0.3, -0.2, 0.0, 0.0])
    Gp = float(ca.Function("G", [paper.system.x], [paper.G[0]])(v))
    Gs = float(ca.Function("G", [spong.system.x], [spong.G[0]])(v))
    p = es.library.TABLE_1
    # G1 differs by m2 g (l2 - lc2) cos(q1 + q2)
    assert Gp - Gs == pytest.approx(p.m2 * p.g * (p.l2 - p.lc2) * np.cos(0.1), rel=1e-12)


@pytest.mark.parametrize("key", sorted(HAND))
def test_hand_derived_systems(key):
    system, A, b, xi = HAND[key]()
    lin = es.linearize(system)
    assert lin.relative_degree == EXPECTED_RD[key]
    assert lin.A.size_out(0) == (system.m, system.p)
    for v in random_points(system, 100, seed=7):
        np.testing.assert_allclose(np.array(lin.A(v)), A(v), rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(np.array(lin.b(v)).ravel(), b(v), rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(np.array(lin.xi(v)).ravel(), xi(v), rtol=1e-12, atol=1e-13)


def test_relative_degree_vanishing_at_domain_centre():
    x = ca.SX.sym("x", 1)
    s = es.System(name="bilinear", x=x, f=ca.SX(0), g=x[0], h=x[0], output_names=["y"], domain=([-1], [1]))
    with pytest.raises(es.LinearizationError, match=r"output y: relative degree not well defined.*x=\[0\]"):
        es.linearize(s)
    # away from zero it is well defined
    s2 = es.System(name="bilinear", x=x, f=ca.SX(0), g=x[0], h=x[0], domain=([0.5], [1]))
    assert es.linearize(s2).relative_degree == (1,)


def test_relative_degree_vanishing_off_the_samples_found_by_local_search():
    x = ca.SX.sym("x", 2)
    root = 0.31415926
    s = es.System(name="offgrid", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(x[0] - root, 1 + x[1] ** 2),
                  h=x[0], domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"output y1: relative degree not well defined.*x=\[0\.3141"):
        es.linearize(s)


def test_decoupling_singular_everywhere():
    x = ca.SX.sym("x", 2)
    g = ca.vertcat(ca.horzcat(1, 1), ca.horzcat(2, 2))
    s = es.System(name="sing", x=x, f=ca.SX.zeros(2, 1), g=g, h=x, domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"decoupling matrix A has rank < m = 2.*rows of outputs y1, y2 dependent.*worst condition number"):
        es.linearize(s)


def test_decoupling_singular_at_one_point():
    """A = [[1, x1], [x1, 1]] is singular at x1 = +-1 only; the rows never vanish."""
    x = ca.SX.sym("x", 2)
    g = ca.vertcat(ca.horzcat(1, x[0]), ca.horzcat(x[0], 1))
    s = es.System(name="sing1", x=x, f=ca.SX.zeros(2, 1), g=g, h=x, domain=([-0.7, -1], [1.3, 1]))
    with pytest.raises(es.LinearizationError, match=r"rank < m = 2.*at x=\[1(\.0+)?, "):
        es.linearize(s)
    ok = es.System(name="sing1", x=x, f=ca.SX.zeros(2, 1), g=g, h=x, domain=([-0.7, -1], [0.7, 1]))
    lin = es.linearize(ok)
    # worst condition number of [[1, a], [a, 1]] is (1 + a) / (1 - a) at |a| = 0.7
    assert lin.checks.worst_condition == pytest.approx(1.7 / 0.3, rel=1e-6)


def test_internal_dynamics_refused_then_reported():
    x = ca.SX.sym("x", 2)
    s = es.System(name="zd", x=x, f=ca.vertcat(0, -x[1] + x[0]), g=ca.vertcat(1, 0), h=x[0],
                  domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"\(y1: 1\) sums to 1 < n = 2: internal dynamics of dimension 1"):
        es.linearize(s)
    lin = es.linearize(s, allow_internal_dynamics=True)
    assert lin.relative_degree == (1,)
    assert lin.internal_dynamics_dim == 1


def test_output_not_reached_by_input():
    x = ca.SX.sym("x", 2)
    s = es.System(name="unreach", x=x, f=ca.vertcat(-x[0], x[0]), g=ca.vertcat(0, 1), h=x[0],
                  domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"output y1: no relative degree"):
        es.linearize(s)


def test_numerically_zero_but_not_structurally():
    """sin^2 + cos^2 - 1 multiplies u: the relative degree must skip it."""
    x = ca.SX.sym("x", 2)
    zero = ca.sin(x[0] * x[1]) ** 2 + ca.cos(x[0] * x[1]) ** 2 - 1
    s = es.System(name="hidden", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(zero, 1), h=x[0],
                  domain=([-1, -1], [1, 1]))
    assert es.linearize(s).relative_degree == (2,)


def test_samples_are_deterministic_and_cover_corners():
    X1 = es.sample_domain([-1, -2], [1, 2])
    X2 = es.sample_domain([-1, -2], [1, 2])
    np.testing.assert_array_equal(X1, X2)
    for corner in ([-1, -2], [-1, 2], [1, -2], [1, 2], [0, 0]):
        assert np.any(np.all(np.isclose(X1.T, corner), axis=1))


def _generic_copy(system):
    """The same system without its mechanical form."""
    return es.System(name=system.name, x=system.x, f=system.f, g=system.g, h=system.h, domain=system.domain)


@pytest.mark.parametrize("n_links", [2, 3])
def test_mechanical_form_matches_the_generic_derivation(n_links):
    arm = es.library.planar_manipulator(n_links, masses=np.linspace(1, 2, n_links))
    mech, gen = arm.system, _generic_copy(arm.system)
    spec = es.Design(uncertainty=es.Case3(Q=mech.x[:n_links], C1=0.5), mes=None)
    rm, rg = es.design(mech, spec), es.design(gen, spec)
    assert rm.linearization.mechanical is not None and rg.linearization.mechanical is None
    rng = np.random.default_rng(0)
    for _ in range(50):
        v = random_points(mech, 1, seed=int(rng.integers(1 << 30)))[0]
        yd = rng.standard_normal(rm.reference.size)
        dh = rng.standard_normal(rm.controller.n_params)
        np.testing.assert_allclose(np.array(rm.linearization.A(v)), np.array(rg.linearization.A(v)), rtol=1e-10,
                                   atol=1e-12)
        np.testing.assert_allclose(np.array(rm.linearization.b(v)), np.array(rg.linearization.b(v)), rtol=1e-9,
                                   atol=1e-10)
        np.testing.assert_allclose(np.array(rm.controller.controller(v, yd, dh)),
                                   np.array(rg.controller.controller(v, yd, dh)), rtol=1e-9, atol=1e-9)
    # the law never inverts M: the generic derivation divides (inverting H), the mechanical one does not
    divisions = [sum(1 for k in range(F.n_instructions()) if F.instruction_id(k) == ca.OP_DIV)
                 for F in (rm.controller.controller, rg.controller.controller)]
    assert divisions[0] == 0 < divisions[1]
    assert rm.controller.controller.n_instructions() < rg.controller.controller.n_instructions()


def test_mechanical_form_singular_M_and_mismatch():
    x = ca.SX.sym("x", 2)
    M = ca.SX(1) * x[0]  # vanishes at x1 = 0
    s = es.System.mechanical(name="mm", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=M, fM=ca.SX(0),
                             h=x[0], domain=([0.5, -1], [1, 1]))
    assert es.linearize(s).relative_degree == (2,)
    s = es.System.mechanical(name="mm", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=M + 0.0, fM=ca.SX(0),
                             h=x[0], domain=([-1, -1], [1, 1]))
    with pytest.raises(es.LinearizationError, match=r"matrix M of the mechanical form (has rank|is not finite)"):
        es.linearize(s)
    form = es.MechanicalForm(f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=ca.SX(2), fM=ca.SX(0))
    with pytest.raises(es.ModelError, match=r"form does not match f and g"):
        es.System(name="mm", x=x, f=ca.vertcat(x[1], 0), g=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]),
                  form=form)


def test_mechanical_form_reports_the_conditioning_of_A_itself():
    arm = es.library.two_link_manipulator()
    gen = _generic_copy(arm.system)
    lm, lg = es.linearize(arm.system), es.linearize(gen)
    assert lm.checks.worst_condition == pytest.approx(lg.checks.worst_condition, rel=1e-9)
    assert lm.checks.min_sigma == pytest.approx(lg.checks.min_sigma, rel=1e-9)
