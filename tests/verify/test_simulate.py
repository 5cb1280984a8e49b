"""Closed-loop simulation against independent references.

* Case 1 (Sec. 4): the error dynamics are exactly linear, z' = (At - Bt Bt' P) z + Bt e_Delta, so z(t)
  and J = int z' W z follow from matrix exponentials (Van Loan for J), with At, Bt written by hand and
  P from scipy; the simulation integrates the nonlinear manipulator in x-coordinates.
* Sec. 3 with the exact sign: a hand-written numpy manipulator and controller integrated by
  scipy's Radau.
* The MES between cycles: eqs. esa and esa_gen stepped by hand from the simulated J.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

import esiac_sym as es
from esiac_sym.verify.scenario import IntegratorSpec, Scenario
from esiac_sym.verify.simulate import Simulator, build_closed_loop, simulate

T_F = 4.0
SIG = lambda t: 1.0 / (1.0 + np.exp(-t))  # noqa: E731 - q_id(t) of Sec. 5


def _qd(t):
    s = SIG(t)
    return s, s * (1 - s), s * (1 - s) * (1 - 2 * s)


def _hand_error_matrices():
    """At, Bt for K^i_j = 1 (eq. tildA, tildB), z = [e1, e1', e2, e2'], and P of eq. lyap by scipy."""
    blk = np.array([[0.0, 1.0], [-1.0, -1.0]])
    At = scipy.linalg.block_diag(blk, blk)
    Bt = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    P = scipy.linalg.solve_continuous_lyapunov(At.T, -np.eye(4))
    return At, Bt, P


def _z_of_x(X, tau):
    """z = [q1 - qd, dq1 - qd', q2 - qd, dq2 - qd'] at the samples (X: 4 x S)."""
    qd, dqd, _ = _qd(tau)
    return np.vstack([X[0] - qd, X[2] - dqd, X[1] - qd, X[3] - dqd])


def _case1_exact(z0, delta_hat, tau, W, delta_const=None, t0=None):
    """z(tau) and J over [0, tau[-1]] for Case 1 by matrix exponentials.

    Constant Delta: state [z; 1]. Eq. time-varying: state [z; 1; sin(0.01 t); cos(0.01 t)] from t0.
    """
    At, Bt, P = _hand_error_matrices()
    Acl = At - Bt @ Bt.T @ P
    if delta_const is not None:
        e = np.asarray(delta_const) - np.asarray(delta_hat)
        Abar = np.zeros((5, 5))
        Abar[:4, :4], Abar[:4, 4] = Acl, Bt @ e
        y0 = np.concatenate([z0, [1.0]])
    else:
        # e(t) = [1 - dh1 - 0.14 s, 1 - dh2 - 0.12 c], s' = 0.01 c, c' = -0.01 s
        Abar = np.zeros((7, 7))
        Abar[:4, :4] = Acl
        Abar[:4, 4] = Bt @ (1.0 - np.asarray(delta_hat))
        Abar[:4, 5] = Bt @ np.array([-0.14, 0.0])
        Abar[:4, 6] = Bt @ np.array([0.0, -0.12])
        Abar[5, 6], Abar[6, 5] = 0.01, -0.01
        y0 = np.concatenate([z0, [1.0, np.sin(0.01 * t0), np.cos(0.01 * t0)]])
    Z = np.array([(scipy.linalg.expm(Abar * t) @ y0)[:4] for t in tau]).T
    nb = Abar.shape[0]
    M = np.zeros((nb, nb))
    M[:4, :4] = W
    C = np.block([[-Abar.T, M], [np.zeros((nb, nb)), Abar]])
    E = scipy.linalg.expm(C * tau[-1])
    G = E[nb:, nb:].T @ E[:nb, nb:]
    return Z, float(y0 @ G @ y0)


X0 = (0.2, 0.9, -0.3, 0.4)  # off the reference, so z(0) != 0


def _z0():
    qd, dqd, _ = _qd(0.0)
    return np.array([X0[0] - qd, X0[2] - dqd, X0[1] - qd, X0[3] - dqd])


METHODS = [("rk4", 0.01, 1e-8), ("cvodes", None, 1e-6), ("rk45", None, 1e-6), ("rosenbrock", None, 1e-6)]


@pytest.mark.slow
@pytest.mark.parametrize("method,step,tol", METHODS)
def test_case1_cycle_matches_matrix_exponential(designs, method, step, tol):
    res = designs["time_varying"]
    sc = Scenario("exact", delta=(0.7, -0.4), x0=X0, iterations=1,
                  integrator=IntegratorSpec(method=method, step=step, jit=False))
    sim = Simulator(res, sc)
    dh = np.array([0.1, 0.2])
    X, J, _ = sim.cycle(0, dh)
    W = 0.325 * np.eye(4)  # Table 3: Q1 = Q2 = 0.325 on e and e'
    Z, J_exact = _case1_exact(_z0(), dh, sim.tau, W, delta_const=(0.7, -0.4))
    assert np.max(np.abs(_z_of_x(X, sim.tau) - Z)) < tol
    assert abs(J - J_exact) < tol * max(1.0, J_exact)


@pytest.mark.slow
@pytest.mark.parametrize("k", [0, 7])
def test_time_varying_delta_sees_global_time(designs, k):
    """Eq. time-varying in global time k t_f + tau, against the exact solution started at t0 = k t_f."""
    res = designs["time_varying"]
    delta = lambda t: ca.vertcat(1 - 0.14 * ca.sin(0.01 * t), 1 - 0.12 * ca.cos(0.01 * t))  # noqa: E731
    dh = np.array([0.3, -0.2])
    W = 0.325 * np.eye(4)
    out = {}
    for time_ in ("global", "cycle"):
        sc = Scenario("tv", delta=delta, x0=X0, time=time_, integrator=IntegratorSpec(method="rk4", step=0.01, jit=False))
        out[time_] = Simulator(res, sc).cycle(k, dh)
    tau = np.linspace(0, T_F, 401)
    Zg, Jg = _case1_exact(_z0(), dh, tau, W, t0=k * T_F)
    Zc, Jc = _case1_exact(_z0(), dh, tau, W, t0=0.0)
    assert np.max(np.abs(_z_of_x(out["global"][0], tau) - Zg)) < 1e-8
    assert abs(out["global"][1] - Jg) < 1e-8
    assert np.max(np.abs(_z_of_x(out["cycle"][0], tau) - Zc)) < 1e-8
    assert abs(out["cycle"][1] - Jc) < 1e-8
    if k:
        assert abs(Jg - Jc) > 1e-4  # the two conventions really differ at k = 7


# ----------------------------------------------------------------------------- Sec. 3, hand-written numpy
PAR = dict(I1=10 / 12, I2=5 / 12, m1=10.0, m2=5.0, l1=1.0, l2=1.0, lc1=0.5, lc2=0.5, g=9.8)  # Table 1


def _arm(x):
    p = PAR
    q1, q2, dq1, dq2 = x
    c2 = np.cos(q2)
    H11 = p["m1"] * p["lc1"] ** 2 + p["I1"] + p["m2"] * (p["l1"] ** 2 + p["lc2"] ** 2 + 2 * p["l1"] * p["lc2"] * c2) \
        + p["I2"]
    H12 = p["m2"] * p["l1"] * p["lc2"] * c2 + p["m2"] * p["lc2"] ** 2 + p["I2"]
    H22 = p["m2"] * p["lc2"] ** 2 + p["I2"]
    H = np.array([[H11, H12], [H12, H22]])
    h = p["m2"] * p["l1"] * p["lc2"] * np.sin(q2)
    C = np.array([[-h * dq2, -h * dq1 - h * dq2], [h * dq1, 0.0]])
    G = np.array([p["m1"] * p["lc1"] * p["g"] * np.cos(q1)
                  + p["m2"] * p["g"] * (p["l2"] * np.cos(q1 + q2) + p["l1"] * np.cos(q1)),
                  p["m2"] * p["lc2"] * p["g"] * np.cos(q1 + q2)])  # eq. robot_g as printed
    return H, C, G


def _hand_closed_loop(delta_hat, delta_true, P):
    """Eq. robot + eq. robot_case2, controller eqs. norm + case2 with L = G, cost Q1 = Q2 = 5."""

    def rhs(t, s):
        x = s[:4]
        H, C, G = _arm(x)
        dq = x[2:]
        qd, dqd, ddqd = _qd(t)
        e, de = x[:2] - qd, dq - dqd
        vs = ddqd - de - e  # K1 = K2 = 1
        z = np.array([e[0], de[0], e[1], de[1]])
        w = np.array([(P @ z)[1], (P @ z)[3]])  # Bt' P z
        nG = np.linalg.norm(G)
        tau_ = H @ vs + C @ dq + G - H @ (w * nG ** 2 + np.linalg.norm(delta_hat) * nG * np.sign(w))
        ddq = np.linalg.solve(H, tau_ - C @ dq - G) + np.asarray(delta_true) * G
        return np.concatenate([dq, ddq, [5.0 * (e @ e) + 5.0 * (de @ de)]])

    return rhs


@pytest.mark.slow
@pytest.mark.parametrize("delta_hat,horizon", [((0.0, 0.0), T_F), ((0.05, 0.04), 1.0)])
@pytest.mark.parametrize("method", ["auto", "rk4"])
def test_sign_loop_matches_scipy_radau(designs, delta_hat, horizon, method):
    res = designs["state_dependent"]
    sc = Scenario("radau", delta=(-1.0, -3.0), x0=(0.0, 0.0, 0.0, 0.0), iterations=1,
                  integrator=IntegratorSpec(method=method))
    sim = Simulator(res, sc)
    if method == "rk4":
        assert sim.info.step < 2.785 / 2.2e4  # the stiff |G|^2 loop, exact sign
    else:  # the exact sign of eq. case2: the set-valued implicit step, one macro-step per sample interval
        assert sim.info.method == "implicit_sign" and sim.info.step == pytest.approx(sim.tau[1] - sim.tau[0])
    X, J, _ = sim.cycle(0, delta_hat)
    _, _, P = _hand_error_matrices()
    n = int(round(horizon / (sim.tau[1] - sim.tau[0])))
    ref = scipy.integrate.solve_ivp(_hand_closed_loop(delta_hat, (-1.0, -3.0), P), (0.0, horizon), np.zeros(5),
                                    method="Radau", t_eval=sim.tau[:n + 1], rtol=1e-10, atol=1e-12)
    assert ref.success
    Zr = _z_of_x(ref.y[:4], ref.t)
    w = np.vstack([(P @ Zr)[1], (P @ Zr)[3]])
    if any(delta_hat):
        assert np.all(w[:, 1:] < 0)  # precondition: sign(w) constant, so Radau's solution is accurate
    assert np.max(np.abs(X[:, :n + 1] - ref.y[:4])) < 1e-6
    J_ref = ref.y[4, -1]
    J_sim = 5.0 * np.trapezoid(np.sum(_z_of_x(X[:, :n + 1], ref.t) ** 2, axis=0), ref.t) if horizon < T_F else J
    # the default step (half the RK4 stability limit) promises about 4e-6 relative on J (0.9 of it: 2e-4);
    # on the shorter horizon J_sim is a trapezoid over the samples
    assert abs(J_sim - J_ref) < (1e-5 if horizon == T_F else 1e-4) * J_ref


# ----------------------------------------------------------------------------- MES between cycles
def test_discrete_esa_gen_stepped_by_hand(designs):
    """Sec. 5.4: D(k+1) = D(k) + t_f (alpha sqrt(w) cos(w t_f k) - kappa sqrt(w) sin(w t_f k) J(k))."""
    res = designs["time_varying"]
    sc = Scenario("mes", delta=(1.0, 0.9), iterations=4, integrator=IntegratorSpec(method="rk4", step=0.01, jit=False))
    run = simulate(res, sc, progress=False)
    a = k_ = np.array([0.01, 0.01])
    w = np.array([9.9, 9.8])
    D = np.zeros(2)
    for k in range(4):
        assert np.allclose(run.delta_hat[k], D, rtol=0, atol=1e-14)
        D = D + T_F * (a * np.sqrt(w) * np.cos(w * T_F * k) - k_ * np.sqrt(w) * np.sin(w * T_F * k) * run.J[k])
    assert np.allclose(run.delta_hat_next, D, rtol=0, atol=1e-14)
    sim = Simulator(res, sc)
    assert abs(sim.cycle(2, run.delta_hat[2])[1] - run.J[2]) < 1e-12  # J(k) is the cycle run with delta_hat(k)


def test_discrete_esa_stepped_by_hand(designs):
    """Sec. 5.2 eq. esa: x(k+1) = x(k) + a t_f sin(w t_f k + pi/2) J, D(k+1) = x(k+1) + a sin(w t_f k - pi/2)."""
    res = designs["state_dependent"]
    run = simulate(res, Scenario("mes", delta=(-1.0, -3.0), iterations=3), progress=False)
    a, w = np.array([0.05, 0.04]), np.array([7.4, 7.5])
    x, D = np.zeros(2), np.zeros(2)
    for k in range(3):
        assert np.allclose(run.delta_hat[k], D, rtol=0, atol=1e-14)
        x = x + a * T_F * np.sin(w * T_F * k + np.pi / 2) * run.J[k]
        D = x + a * np.sin(w * T_F * k - np.pi / 2)
    assert np.allclose(run.mes_state[-1], x, atol=1e-14) and np.allclose(run.delta_hat_next, D, atol=1e-14)


def test_continuous_esa_gen_is_integrated_over_each_cycle(designs):
    """Eq. esa_gen read as sampled data: over a cycle, D' = a sqrt(w) cos(w t) - k sqrt(w) sin(w t) J(k) exactly."""
    res = designs["time_varying"]
    spec = dataclasses.replace(res.spec, mes=es.ContinuousMESGen(a=[0.02, 0.01], k=[0.03, 0.01], omega=[9.9, 9.8]),
                               scenarios=())
    rc = es.design(res.system, spec)
    run = simulate(rc, Scenario("c", delta=(1.0, 0.9), iterations=3,
                                integrator=IntegratorSpec(method="rk4", step=0.01, jit=False)), progress=False)
    a, kk, w = np.array([0.02, 0.01]), np.array([0.03, 0.01]), np.array([9.9, 9.8])
    D = np.zeros(2)
    for k in range(3):
        assert np.allclose(run.delta_hat[k], D, atol=1e-9)
        t0, t1 = k * T_F, (k + 1) * T_F
        D = D + a * np.sqrt(w) * (np.sin(w * t1) - np.sin(w * t0)) / w \
            + kk * np.sqrt(w) * (np.cos(w * t1) - np.cos(w * t0)) / w * run.J[k]
    assert np.allclose(run.delta_hat_next, D, atol=1e-9)


# ----------------------------------------------------------------------------- faults and hints
def test_cvodes_on_the_exact_sign_stalls_and_is_reported(designs):
    res = designs["state_dependent"]
    spec = dataclasses.replace(res.spec, mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0,
                                                            delta0=[-1.0, -3.0]), scenarios=())
    rs = es.design(res.system, spec)  # start at the true parameters: the loop slides at once
    run = simulate(rs, Scenario("stall", delta=(-1.0, -3.0), iterations=2, integrator=IntegratorSpec(method="cvodes")),
                   progress=False)
    assert run.fault is not None and run.fault.iteration == 0 and run.iterations == 0
    assert run.fault.kind == "integrator failure" and "TOO_MUCH_WORK" in run.fault.message
    assert run.fault.time is not None and run.fault.time < 0.5
    assert "rk4" in run.fault.hint and "BoundaryLayer" in run.fault.hint
    ok = simulate(rs, Scenario("fixed", delta=(-1.0, -3.0), iterations=1), progress=False)
    assert ok.fault is None and ok.integrator.method == "implicit_sign"
    assert abs(ok.J[0]) < 1e-8 * 0.011  # sliding from z(0) = 0 at the true parameters: the Filippov J is 0


def test_collocation_on_the_exact_sign_fails_with_a_hint(designs):
    res = designs["state_dependent"]
    spec = dataclasses.replace(res.spec, mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0,
                                                            delta0=[-1.0, -3.0]), scenarios=())
    rs = es.design(res.system, spec)
    run = simulate(rs, Scenario("coll", delta=(-1.0, -3.0), iterations=1,
                                integrator=IntegratorSpec(method="collocation", step=0.01)), progress=False)
    assert run.fault is not None and "rootfinder" in run.fault.message and "BoundaryLayer" in run.fault.hint


def test_divergence_ends_the_scenario(designs):
    res = designs["time_varying"]
    sc = Scenario("div", delta=(1.0, 1.0), iterations=3, delta_f=lambda x, t: ca.vertcat(0, 0, 40 * x[2], 40 * x[3]),
                  integrator=IntegratorSpec(method="rk4", step=0.01, jit=False))
    run = simulate(res, sc, progress=False)
    assert run.fault is not None and run.fault.kind == "divergence" and run.fault.iteration == 0
    assert 0.0 < run.fault.time < T_F and "diverges" in run.fault.hint


def test_initial_state_on_the_reference(designs):
    cl = build_closed_loop(designs["time_varying"], Scenario("r", delta=(0.0, 0.0)))
    qd, dqd, _ = _qd(0.0)
    assert np.allclose(cl.x0, [qd, qd, dqd, dqd], atol=1e-15) and cl.x0_source.startswith("reference")


def test_matched_injection_is_delta_b_in_the_accelerations(designs):
    """Delta f = g A^+ Delta b is exactly [0; Delta b] for the manipulator (g = [0; H^-1], A = H^-1)."""
    res = designs["state_dependent"]
    cl = build_closed_loop(res, Scenario("m", delta=(-1.0, -3.0)))
    x, u = np.array([0.3, -0.7, 1.1, -0.4]), np.array([2.0, -1.0])
    nominal = ca.Function("f", [res.system.x], [res.system.f + ca.mtimes(res.system.g, ca.DM(u))])
    df = np.array(cl.plant(x, u, 0.5, 0.0)).ravel() - np.array(nominal(x)).ravel()
    _, _, G = _arm(x)
    assert np.allclose(df, [0.0, 0.0, -1.0 * G[0], -3.0 * G[1]], rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    (dict(name="a b"), "scenario name"),
    (dict(name="s", iterations=0), "iterations must be a positive int"),
    (dict(name="s", time="local"), "time must be 'global'"),
    (dict(name="s", x0="zero"), "x0 must be 'reference' or a vector"),
    (dict(name="s", kind="tuned"), "kind must be one of"),
    (dict(name="s", delta=("a", 1)), "delta must be numbers"),
])
def test_scenario_errors(kwargs, match):
    with pytest.raises(es.DesignError, match=match):
        Scenario(**kwargs)


def test_scenario_errors_against_the_design(designs):
    res = designs["time_varying"]
    with pytest.raises(es.DesignError, match="x0 has 3 entries but the state has n = 4"):
        build_closed_loop(res, Scenario("s", delta=(1, 1), x0=(0, 0, 0)))
    with pytest.raises(es.DesignError, match=r"delta \(the true parameters, 2 entries"):
        build_closed_loop(res, Scenario("s"))
    with pytest.raises(es.DesignError, match="delta must have 2 entries"):
        build_closed_loop(res, Scenario("s", delta=(1, 1, 1)))
    with pytest.raises(TypeError):
        Scenario("s", delta=(1, 1), tolerance=1e-3)
    with pytest.raises(es.DesignError, match="integrator method must be one of"):
        IntegratorSpec(method="euler")
