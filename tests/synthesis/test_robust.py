"""Each robust law reduces dV/dt as the theorems' proofs say.

dV/dt is computed independently of eq. general: from the plant itself,
z' = (d xi / dx)(f + g u + g A^+ Delta b) - d/dt yd, and V' = 2 z' P z'. It must
equal the controller's eq. general value and stay below the proof's bound.
"""

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from systems import mimo_mixed


def _parts(system):
    lin = es.linearize(system)
    gains = es.design_gains(lin.relative_degree, es.ExplicitGains([[1.0] * r for r in lin.relative_degree])
                            if system.m == 2 and lin.relative_degree == (2, 2) else None)
    cert = es.lyapunov_certificate(lin.relative_degree, gains)
    ref = es.build_reference(es.Reference.runtime(), lin.relative_degree, system.output_names)
    return lin, gains, cert, ref


@pytest.fixture(scope="module")
def arm_parts():
    arm = es.library.two_link_manipulator()
    return arm, _parts(arm.system)


@pytest.fixture(scope="module")
def mimo_parts():
    s = mimo_mixed()[0]
    return s, _parts(s)


def _yd_shift(yd, rd):
    out, off = [], 0
    for r in rd:
        out.extend(yd[off + 1: off + r + 1])
        off += r + 1
    return np.array(out)


def _plant_vdot(system, lin, cert, u, v, yd, delta_b):
    x = system.x
    fg = ca.Function("fg", [x], [system.f, system.g])
    Jxi = ca.Function("Jxi", [x], [ca.jacobian(lin.xi_expr, x)])
    f, g = (np.array(a) for a in fg(v))
    A = np.array(lin.A(v))
    xdot = f.ravel() + g @ u + g @ (np.linalg.pinv(A) @ delta_b)
    zdot = np.array(Jxi(v)) @ xdot - _yd_shift(yd, lin.relative_degree)
    z = np.array(lin.xi(v)).ravel() - np.concatenate(
        [yd[sum(r + 1 for r in lin.relative_degree[:i]):][:r] for i, r in enumerate(lin.relative_degree)])
    return 2 * z @ cert.P @ zdot, z


def _truth(kind, ctl, v, theta, eta, L_fn):
    D = np.array(ctl.delta_matrix(theta))
    if kind == "case1":
        return np.asarray(theta, float)
    if kind in ("state_dependent", "case2"):
        return D @ np.array(L_fn(v)).ravel()
    return D @ (np.array(L_fn(v)).ravel() + eta)


SWITCHING = [es.Sign(), es.BoundaryLayer(0.05, "tanh"), es.BoundaryLayer(0.2, "sat")]


def _specs(system, arm=None):
    x = system.x
    L = arm.G if arm is not None else ca.vertcat(1 + x[0] ** 2, ca.cos(x[1]))
    Q = ca.vertcat(ca.sin(x[0]), x[1] * x[2])
    return {
        "state_dependent": (es.StateDependent(L=L, structure="diagonal"), L),
        "case1": (es.Case1(), None),
        "case2": (es.Case2(L=L, structure="full"), L),
        "case3": (es.Case3(Q=Q, C1=0.7, structure="diagonal"), Q),
    }


@pytest.mark.parametrize("switching", SWITCHING, ids=["sign", "tanh", "sat"])
@pytest.mark.parametrize("kind", ["state_dependent", "case1", "case2", "case3"])
@pytest.mark.parametrize("which", ["manipulator", "mimo"])
def test_vdot_below_iss_bound(which, kind, switching, arm_parts, mimo_parts):
    if which == "manipulator":
        arm, (lin, gains, cert, ref) = arm_parts
        system = arm.system
    else:
        system, (lin, gains, cert, ref) = mimo_parts
        arm = None
    unc, L_expr = _specs(system, arm)[kind]
    ctl = es.build_controller(lin, gains, cert, ref, unc, switching)
    L_fn = ca.Function("L", [system.x], [L_expr]) if L_expr is not None else None
    rng = np.random.default_rng(42)
    lo, up = np.array(system.domain[0]), np.array(system.domain[1])
    worst_margin, n_tight = np.inf, 0
    for _ in range(300):
        v = lo + rng.random(lo.size) * (up - lo)
        yd = rng.standard_normal(ref.size)
        th_hat = 2 * rng.standard_normal(ctl.n_params)
        theta = th_hat + 0.5 * rng.standard_normal(ctl.n_params) if rng.random() < 0.5 \
            else 2 * rng.standard_normal(ctl.n_params)
        eta = rng.standard_normal(system.m)
        eta *= 0.7 * rng.random() / np.linalg.norm(eta)
        delta_b = _truth(kind, ctl, v, theta, eta, L_fn)
        u = np.array(ctl.controller(v, yd, th_hat)).ravel()
        vdot_plant, z = _plant_vdot(system, lin, cert, u, v, yd, delta_b)
        vdot_general = float(ctl.vdot(v, yd, th_hat, delta_b))
        assert vdot_plant == pytest.approx(vdot_general, rel=1e-7, abs=1e-7 * (1 + z @ z))
        bound = float(ctl.iss_bound(v, yd, th_hat, theta))
        margin = bound - vdot_plant
        assert margin >= -1e-8 * (1 + abs(bound)), (v, yd, th_hat, theta)
        worst_margin = min(worst_margin, margin)
        n_tight += margin < 0.1 * (1 + abs(bound))
    assert np.isfinite(worst_margin)


def test_nominal_alone_violates_the_bound(arm_parts):
    """The check above can fail: without u_r, Case 1's bound is broken when the estimate is exact."""
    arm, (lin, gains, cert, ref) = arm_parts
    ctl = es.build_controller(lin, gains, cert, ref, es.Case1())
    rng = np.random.default_rng(0)
    violated = 0
    lo, up = np.array(arm.system.domain[0]), np.array(arm.system.domain[1])
    for _ in range(50):
        v = lo + rng.random(4) * (up - lo)
        yd = rng.standard_normal(ref.size)
        theta = 3 * rng.standard_normal(2)
        u_n = np.array(ctl.nominal(v, yd)).ravel()
        vdot, _ = _plant_vdot(arm.system, lin, cert, u_n, v, yd, theta)
        violated += vdot > float(ctl.iss_bound(v, yd, theta, theta)) + 1e-9
    assert violated > 10


def test_sign_is_zero_on_the_reference(arm_parts):
    """On the reference (z = 0), sign(0) = 0: the Sec. 3 robust term vanishes, Case 3 keeps D^ Q only."""
    arm, (lin, gains, cert, ref) = arm_parts
    v = np.array([0.3, -0.4, 0.5, 0.1])
    xi = np.array(lin.xi(v)).ravel()
    yd = np.array([xi[0], xi[1], 0.7, xi[2], xi[3], -0.2])
    sd = es.build_controller(lin, gains, cert, ref, es.StateDependent(L=arm.G))
    np.testing.assert_allclose(np.array(sd.error(v, yd)).ravel(), 0, atol=1e-15)
    np.testing.assert_array_equal(np.array(sd.robust(v, yd, [1.0, -2.0])).ravel(), [0.0, 0.0])
    Q = ca.vertcat(1, arm.system.x[0])
    c3 = es.build_controller(lin, gains, cert, ref, es.Case3(Q=Q, C1=1.0))
    A = np.array(lin.A(v))
    expected = -np.linalg.solve(A, np.diag([1.0, -2.0]) @ np.array([1.0, 0.3]))
    np.testing.assert_allclose(np.array(c3.robust(v, yd, [1.0, -2.0])).ravel(), expected, rtol=1e-12)


def test_case1_law_by_hand(arm_parts):
    """u_r = -A^{-1} (Bt' P z + D^) with the manipulator's P."""
    arm, (lin, gains, cert, ref) = arm_parts
    ctl = es.build_controller(lin, gains, cert, ref, es.Case1())
    v = np.array([0.1, 0.2, -0.3, 0.4])
    yd = np.array([0.5, 0.25, 0.1, -0.5, 0.0, 0.3])
    z = np.array([v[0] - 0.5, v[2] - 0.25, v[1] + 0.5, v[3] - 0.0])
    w = np.array([0.5 * z[0] + 1.0 * z[1], 0.5 * z[2] + 1.0 * z[3]])  # rows of Bt' P for P block [[1.5, .5], [.5, 1]]
    A = np.array(lin.A(v))
    dh = np.array([0.7, -1.1])
    np.testing.assert_allclose(np.array(ctl.robust(v, yd, dh)).ravel(), -np.linalg.solve(A, w + dh), rtol=1e-12)
    vs = np.array([0.1 - z[1] - z[0], 0.3 - z[3] - z[2]])
    b = np.array(lin.b(v)).ravel()
    np.testing.assert_allclose(np.array(ctl.nominal(v, yd)).ravel(), np.linalg.solve(A, vs - b), rtol=1e-12)
    np.testing.assert_allclose(np.array(ctl.controller(v, yd, dh)).ravel(),
                               np.linalg.solve(A, vs - b) - np.linalg.solve(A, w + dh), rtol=1e-11)


def test_right_inverse_when_p_exceeds_m():
    from systems import wide

    s, A_fn, b_fn, _ = wide()
    res = es.design(s, es.Design(uncertainty=None, mes=None))
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = rng.uniform(-1, 1, 2)
        yd = rng.standard_normal(3)
        u = np.array(res.controller.controller(v, yd, [])).ravel()
        A = A_fn(v)
        z = np.array([v[0] - yd[0], v[1] - yd[1]])
        K = res.gains.K[0]
        vs = yd[2] - K[0] * z[0] - K[1] * z[1]
        np.testing.assert_allclose(u, np.linalg.pinv(A) @ (vs - b_fn(v)), rtol=1e-11, atol=1e-12)
    # a 1 x 3 matrix is not "nonsingular": the summary says what was checked
    summary = res.summary()
    assert "decoupling matrix A (1 x 3): full row rank 1 on X" in summary and "nonsingular on X" not in summary


def test_bad_uncertainty_specs(arm_parts):
    arm, (lin, gains, cert, ref) = arm_parts
    with pytest.raises(es.DesignError, match=r"Case 3 Q must be m x 1 = 2 x 1"):
        es.build_controller(lin, gains, cert, ref, es.Case3(Q=arm.G[0], C1=1.0))
    with pytest.raises(es.DesignError, match=r"C1 .* must be a positive number"):
        es.build_controller(lin, gains, cert, ref, es.Case3(Q=arm.G, C1=0.0))
    y = ca.SX.sym("y")
    with pytest.raises(es.DesignError, match=r"state_dependent L uses symbol\(s\) y"):
        es.build_controller(lin, gains, cert, ref, es.StateDependent(L=arm.G * y))
    with pytest.raises(es.DesignError, match=r"structure must be one of"):
        es.build_controller(lin, gains, cert, ref, es.StateDependent(L=arm.G, structure="banded"))
    with pytest.raises(es.DesignError, match=r"eps must be a positive number"):
        es.BoundaryLayer(0.0)
