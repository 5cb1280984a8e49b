"""The certainty-equivalence law (not the paper's): ``u_r = -A^-1 (D^ L + w ||L||^2)`` (issue 12, Sec. 5).

Checked against an independent NumPy model of the two-link arm of Sec. 5 (H, C, G written out here from
Table 1's numbers, P solved by SciPy, the plant's q'' used for dV/dt by the chain rule), so neither the
library's Lie derivatives nor eq. general are trusted.
"""

import dataclasses
import time

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

import esiac_sym as es
from esiac_sym.errors import DesignError
from esiac_sym.verify.closed_loop import build_closed_loop
from esiac_sym.verify.simulate import Simulator

CE = "certainty_equivalence"
TRUE = np.array([-1.0, -3.0])  # Sec. 5.2: Delta = diag(-1, -3)


# -- an independent model of the arm (Sec. 5, eq. robot_g with the paper's gravity), gains K = 1 -------------
def _hcg(p, x):
    q1, q2, d1, d2 = x
    c2 = np.cos(q2)
    H11 = p.m1 * p.lc1 ** 2 + p.I1 + p.m2 * (p.l1 ** 2 + p.lc2 ** 2 + 2 * p.l1 * p.lc2 * c2) + p.I2
    H12 = p.m2 * p.l1 * p.lc2 * c2 + p.m2 * p.lc2 ** 2 + p.I2
    H22 = p.m2 * p.lc2 ** 2 + p.I2
    H = np.array([[H11, H12], [H12, H22]])
    hh = p.m2 * p.l1 * p.lc2 * np.sin(q2)
    C = np.array([[-hh * d2, -hh * (d1 + d2)], [hh * d1, 0.0]])
    G = np.array([p.m1 * p.lc1 * p.g * np.cos(q1) + p.m2 * p.g * (p.l2 * np.cos(q1 + q2) + p.l1 * np.cos(q1)),
                  p.m2 * p.lc2 * p.g * np.cos(q1 + q2)])
    return H, C, G


AT = np.kron(np.eye(2), np.array([[0.0, 1.0], [-1.0, -1.0]]))  # z_i'' = -z_i - z_i' (K = 1)
BT = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
P = solve_continuous_lyapunov(AT.T, -np.eye(4))  # At' P + P At = -I


def _z(x, yd):  # yd = [yd1, yd1', yd1'', yd2, yd2', yd2'']
    return np.array([x[0] - yd[0], x[2] - yd[1], x[1] - yd[3], x[3] - yd[4]])


def _u_hand(p, x, yd, dh):
    """u = H (v_s - rho) + C q' + G with rho = D^ G + w |G|^2, w = Bt' P z (u = A^-1 (v_s - b - rho), A = H^-1)."""
    H, C, G = _hcg(p, x)
    z = _z(x, yd)
    vs = np.array([yd[2] - z[0] - z[1], yd[5] - z[2] - z[3]])
    w = BT.T @ P @ z
    rho = np.diag(dh) @ G + w * (G @ G)
    return H @ (vs - rho) + C @ x[2:] + G


def _vdot_chain(p, x, yd, u, delta):
    """dV/dt = 2 z' P z' from the plant q'' = H^-1 (u - C q' - G) + Delta G (eq. robot_case2)."""
    H, C, G = _hcg(p, x)
    ddq = np.linalg.solve(H, u - C @ x[2:] - G) + np.diag(delta) @ G
    z = _z(x, yd)
    zdot = np.array([x[2] - yd[1], ddq[0] - yd[2], x[3] - yd[4], ddq[1] - yd[5]])
    return 2 * z @ P @ zdot


def _random(rng, lo, up):
    x = rng.uniform(lo, up)
    yd = np.concatenate([[rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-5, 5)] for _ in range(2)])
    return x, yd


@pytest.fixture(scope="module")
def model(example_files):
    return es.load_model_file(example_files["state_dependent"])


@pytest.fixture(scope="module")
def ce(model):
    unc = dataclasses.replace(model.design.uncertainty, law=CE)
    return es.design(model.system, dataclasses.replace(model.design, uncertainty=unc))


@pytest.fixture(scope="module")
def arm_params():
    return es.library.two_link_manipulator().params


@pytest.fixture(scope="module")
def domain(ce):
    return tuple(np.array(b, float) for b in ce.system.domain)


# -- the law ----------------------------------------------------------------------------------------------
def test_u_matches_the_hand_written_formula(ce, arm_params, domain):
    rng = np.random.default_rng(1)
    c = ce.controller
    np.testing.assert_allclose(np.array(ce.certificate.P), P, rtol=1e-12, atol=1e-12)
    worst = 0.0
    for _ in range(300):
        x, yd = _random(rng, *domain)
        dh = rng.uniform(-5, 5, 2)
        u = np.array(c.controller(x, yd, dh)).ravel()
        ref = _u_hand(arm_params, x, yd, dh)
        worst = max(worst, float(np.max(np.abs(u - ref)) / max(1.0, np.max(np.abs(ref)))))
        # u_r alone: -H (D^ G + w |G|^2)
        H, _, G = _hcg(arm_params, x)
        w = BT.T @ P @ _z(x, yd)
        ur = np.array(c.robust(x, yd, dh)).ravel()
        np.testing.assert_allclose(ur, -H @ (np.diag(dh) @ G + w * (G @ G)), rtol=1e-10, atol=1e-10)
    assert worst < 1e-10


def test_u_depends_on_each_entry_of_delta_hat(ce, designs, domain):
    """Two estimates of equal Frobenius norm: different u under certainty equivalence, equal u under eq. case2."""
    rng = np.random.default_rng(2)
    paper = designs["state_dependent"].controller
    d1, d2 = TRUE, TRUE[::-1]
    assert np.linalg.norm(d1) == pytest.approx(np.linalg.norm(d2))
    ce_diff, paper_diff = 0.0, 0.0
    for _ in range(50):
        x, yd = _random(rng, *domain)
        ce_diff = max(ce_diff, float(np.max(np.abs(np.array(ce.controller.controller(x, yd, d1))
                                                   - np.array(ce.controller.controller(x, yd, d2))))))
        paper_diff = max(paper_diff, float(np.max(np.abs(np.array(paper.controller(x, yd, d1))
                                                         - np.array(paper.controller(x, yd, d2))))))
    assert paper_diff < 1e-9  # the paper's law sees ||Delta_hat||_F only (issue 12)
    assert ce_diff > 1.0  # N m: the certainty-equivalence term D^ G differs by (d1 - d2) G


# -- the ISS bound ----------------------------------------------------------------------------------------
def test_vdot_is_below_the_iss_bound_at_random_states(ce, arm_params, domain):
    rng = np.random.default_rng(3)
    c = ce.controller
    N = 1000
    X, YD = zip(*(_random(rng, *domain) for _ in range(N)))
    X, YD = np.array(X).T, np.array(YD).T
    DH, DT = rng.uniform(-5, 5, (2, N)), rng.uniform(-5, 5, (2, N))
    # true Delta b = Delta G
    DB = np.array([np.diag(DT[:, j]) @ _hcg(arm_params, X[:, j])[2] for j in range(N)]).T
    vdot = np.array(c.vdot.map(N)(X, YD, DH, DB)).ravel()
    bound = np.array(c.iss_bound.map(N)(X, YD, DH, DT)).ravel()
    for j in range(N):
        x, yd, dh, dt = X[:, j], YD[:, j], DH[:, j], DT[:, j]
        z = _z(x, yd)
        _, _, G = _hcg(arm_params, x)
        w = BT.T @ P @ z
        e = dt - dh
        hand_vdot = -z @ z + 2 * w @ (e * G) - 2 * (w @ w) * (G @ G)
        hand_bound = -z @ z + 0.5 * e @ e
        chain = _vdot_chain(arm_params, x, yd, _u_hand(arm_params, x, yd, dh), dt)
        scale = 1.0 + abs(hand_vdot) + z @ z + e @ e
        assert abs(vdot[j] - hand_vdot) <= 1e-9 * scale  # eq. general with this u_r
        assert abs(chain - hand_vdot) <= 1e-8 * scale  # the plant itself (chain rule)
        assert abs(bound[j] - hand_bound) <= 1e-12 * scale
        assert vdot[j] <= bound[j] + 1e-10 * scale
    assert np.min(bound - vdot) >= -1e-9


def test_the_iss_bound_is_reached_in_the_worst_case(ce, arm_params):
    """e = diag(e1, 0), G2 = 0 (q1 + q2 = pi/2), w along e L with |w| |G| = |e| / 2: dV/dt = the bound."""
    c = ce.controller
    x = np.array([0.3, np.pi / 2 - 0.3, 0.7, -0.4])
    _, _, G = _hcg(arm_params, x)
    assert abs(G[1]) < 1e-12 * abs(G[0])
    for e1 in (0.8, -2.0):
        e = np.array([e1, 0.0])
        dh = TRUE - e
        w = np.sign(e1 * G[0]) * abs(e1) / (2 * np.linalg.norm(G)) * np.array([1.0, 0.0])
        z = np.linalg.solve(P, BT @ w)  # Bt' P z = Bt' Bt w = w
        assert np.allclose(BT.T @ P @ z, w, atol=1e-14)
        yd = np.array([x[0] - z[0], x[2] - z[1], 0.2, x[1] - z[2], x[3] - z[3], -0.1])
        db = TRUE * G
        vdot = float(c.vdot(x, yd, dh, db))
        bound = float(c.iss_bound(x, yd, dh, TRUE))
        assert bound == pytest.approx(-z @ z + 0.5 * e1 ** 2, rel=1e-12)
        assert abs(bound - vdot) < 1e-6 * max(1.0, abs(bound))
        # a state off the worst case stays strictly below
        w2 = 1.5 * w
        z2 = np.linalg.solve(P, BT @ w2)
        yd2 = np.array([x[0] - z2[0], x[2] - z2[1], 0.2, x[1] - z2[2], x[3] - z2[3], -0.1])
        assert float(c.iss_bound(x, yd2, dh, TRUE)) - float(c.vdot(x, yd2, dh, db)) > 1e-3


# -- the closed loop ----------------------------------------------------------------------------------------
def _cycles(result, scenario, dh, n=3):
    sim = Simulator(result, scenario)
    Js, walls = [], []
    for k in range(n):
        t0 = time.perf_counter()
        Js.append(sim.cycle(k, np.asarray(dh, float))[1])
        walls.append(time.perf_counter() - t0)
    return sim, Js, walls


def test_closed_loop_cost_vanishes_at_the_true_delta(ce, designs, model, capsys):
    sc = model.design.scenarios[0]
    assert sc.name == "paper" and sc.x0 == "reference"
    sim, Js, walls = _cycles(ce, sc, TRUE)
    assert sim.info.method == "cvodes" and not sim.cl.exact_sign  # smooth: chosen automatically
    assert max(Js) < 1e-6
    psim, pJs, pwalls = _cycles(designs["state_dependent"], sc, TRUE)
    assert psim.cl.exact_sign and psim.info.method == "implicit_sign"  # the paper's law, unchanged
    # under the paper's law the loop slides from z(0) = 0 at the true Delta (Filippov J = 0) and just as well at
    # the swapped estimate of the same norm: J cannot tell them apart, certainty equivalence can (below)
    assert max(abs(v) for v in pJs) < 1e-8 * 0.011
    assert abs(psim.cycle(0, np.array((-3.0, -1.0)))[1]) < 1e-8 * 0.011
    # J tells the entries apart: each one moved alone, and the swapped estimate of the same norm, cost more
    for dh in ((-0.7, -3.0), (-1.0, -2.7), (-3.0, -1.0)):
        assert sim.cycle(0, np.array(dh))[1] > 1e3 * max(max(Js), 1e-12)
    with capsys.disabled():
        print(f"\n[certainty equivalence] J at the true Delta {Js[0]:.3g} (paper's law {pJs[0]:.3g}); one cycle "
              f"{1e3 * np.median(walls):.2f} ms by {sim.info.method} (paper's law {1e3 * np.median(pwalls):.1f} ms by "
              f"{psim.info.method})")


def test_iss_certificate_along_a_trajectory(ce, model):
    """As verify/run.py does: margin = bound - dV/dt >= 0 at the samples of a cycle with a wrong estimate."""
    sc = model.design.scenarios[1]  # at rest: z(0) != 0
    sim = Simulator(ce, sc)
    cl = build_closed_loop(ce, sc)
    for dh in ((0.0, 0.0), (2.0, -5.0)):
        X = sim.cycle(0, np.array(dh))[0]
        S = X.shape[1]
        out = cl.probe.map(S)(X[:4], sim.tau[None, :], np.tile(np.array(dh)[:, None], (1, S)), np.zeros((1, S)))
        vdot, chain, bound = (np.array(out[i]).ravel() for i in (4, 5, 6))
        assert np.max(np.abs(vdot - chain)) <= 1e-7 * max(1.0, np.max(np.abs(vdot)))
        assert np.min(bound - vdot) >= -1e-9
        assert np.max(bound - vdot) > 0


# -- labels, Case 2, switching --------------------------------------------------------------------------------
def test_labels_and_records(ce, designs):
    c = ce.controller
    label = "certainty equivalence (not the paper's law)"
    assert label in c.equation and label in c.bound_text
    d = c.to_dict()
    assert d["law"] == CE and label in d["law_text"] and d["switching"] is None
    assert c.law == CE and c.switches is False
    p = designs["state_dependent"].controller
    assert p.law == "paper" and p.switches is True and "law" not in p.to_dict()
    assert p.equation == "Sec. 3, eq. case2"
    tv = designs["time_varying"].controller  # Case 1: no switching term, as before
    assert tv.switches is False and "law" not in tv.to_dict()


def test_case2_inherits_the_law(ce, model, domain):
    L = model.design.uncertainty.L
    spec = es.Case2(L=L, structure="diagonal", law=CE)
    res = es.design(model.system, dataclasses.replace(model.design, uncertainty=spec))
    c = res.controller
    assert c.case == "case2" and c.law == CE and not c.switches and "Sec. 4 Case 2" in c.equation
    rng = np.random.default_rng(5)
    for _ in range(20):
        x, yd = _random(rng, *domain)
        dh = rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(np.array(c.controller(x, yd, dh)), np.array(ce.controller.controller(x, yd, dh)),
                                   rtol=1e-13, atol=1e-12)


def test_boundary_layer_is_accepted_and_unused(ce, model, domain):
    unc = dataclasses.replace(model.design.uncertainty, law=CE)
    res = es.design(model.system, dataclasses.replace(model.design, uncertainty=unc,
                                                      switching=es.BoundaryLayer(1e-3)))
    c = res.controller
    assert not c.switches and c.to_dict()["switching"] is None and "kappa" not in c.bound_text
    rng = np.random.default_rng(6)
    for _ in range(20):
        x, yd = _random(rng, *domain)
        dh = rng.uniform(-5, 5, 2)
        dt = rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(np.array(c.controller(x, yd, dh)), np.array(ce.controller.controller(x, yd, dh)),
                                   rtol=1e-13, atol=1e-12)
        assert float(c.iss_bound(x, yd, dh, dt)) == pytest.approx(float(ce.controller.iss_bound(x, yd, dh, dt)))


# -- bad input ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("law", ["foo", "", None, 1, "Paper"])
def test_unknown_law_is_refused(model, law):
    L = model.design.uncertainty.L
    with pytest.raises(DesignError, match="law must be one of 'paper', 'certainty_equivalence'"):
        es.StateDependent(L=L, law=law)
    with pytest.raises(DesignError, match="case2 law"):
        es.Case2(L=L, law=law)


@pytest.mark.parametrize("shape", [(1, 2), (3, 1), (2, 2)])
def test_certainty_equivalence_needs_an_m_by_1_L(model, shape):
    x = model.system.x
    L = {(1, 2): model.design.uncertainty.L.T, (3, 1): ca.vertcat(model.design.uncertainty.L, x[0]),
         (2, 2): ca.diag(model.design.uncertainty.L)}[shape]
    bad = dataclasses.replace(model.design, uncertainty=es.StateDependent(L=L, law=CE))
    with pytest.raises(DesignError, match=rf"L must be m x 1 = 2 x 1 .* got {shape[0]} x {shape[1]}"):
        es.design(model.system, bad)
    # the paper's law takes any shape (only ||L||_F enters it), as before
    ok = dataclasses.replace(model.design, uncertainty=es.StateDependent(L=L))
    assert es.design(model.system, ok).controller.law == "paper"
