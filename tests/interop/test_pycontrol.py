"""``to_control``: the design as python-control objects, against independent references.

* the closed loop of ``to_control(.., "plant", scenario=)`` and ``"controller"``, simulated by
  python-control's ``input_output_response`` (SciPy), against our simulator's cycle (CasADi
  CVODES, tight tolerances) on scenarios of both examples;
* the discrete MES nlsys stepped on the J of a simulator run against that run's estimates, for
  every MES variant;
* the error dynamics against python-control's own ``place``/``lqr`` and the design's ``At``;
* the plant and controller of a hand-derived pendulum against the formulas, and the signal names;
* the errors, by type and message.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import control as ct
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.interop.pycontrol import WHICH, ErrorDynamics, control_initial_state, signal_names, to_control
from esiac_sym.verify.simulate import Simulator

#: The comparison integrators: CVODES for ours, SciPy for python-control, both far tighter than the 1e-6 asked.
TIGHT = es.IntegratorSpec(method="cvodes", rtol=1e-12, atol=1e-12, samples=101, max_num_steps=100000)
IVP = {"rtol": 1e-11, "atol": 1e-11}


def _variant(result, scenario):
    """The design a scenario runs (its variant, designed as verify does)."""
    if not scenario.variant:
        return result
    return es.design(result.system, dataclasses.replace(result.spec, scenarios=(), **scenario.variant), reuse=result)


def _scenario(result, name):
    return next(s for s in result.spec.scenarios if s.name == name)


def pendulum(names=True):
    """theta' = omega, omega' = -sin(theta) - 0.1 omega + 2 u, y = theta: r = 2, A = 2, b = -sin(theta) - 0.1 omega."""
    x = ca.SX.sym("x", 2)
    kw = dict(state_names=["theta", "omega"], input_names=["torque"], output_names=["theta"]) if names else {}
    return es.System(name="pendulum", x=x, f=ca.vertcat(x[1], -ca.sin(x[0]) - 0.1 * x[1]), g=ca.vertcat(0, 2.0),
                     h=x[0], domain=([-1.5, -3], [1.5, 3]), **kw)


T_SYM = ca.SX.sym("t")
PEND_SCENARIOS = (es.Scenario("load", delta=(0.3,), x0=(0.1, 0.0), iterations=20, integrator=es.IntegratorSpec(
    method="cvodes")), es.Scenario("drift", delta=lambda t: 0.3 + 0.01 * t, x0=(0.1, 0.0), iterations=5))


def pendulum_design(**kw):
    spec = dict(reference=es.Reference.symbolic(T_SYM, 0.5 * ca.sin(T_SYM)), scenarios=PEND_SCENARIOS)
    spec.update(kw)
    return es.design(pendulum(), es.Design(**spec))


@pytest.fixture(scope="module")
def pend():
    return pendulum_design()


@pytest.fixture(scope="module")
def cart():
    """A cart with default state and input names, an output named position and a run-time reference."""
    x = ca.SX.sym("x", 2)
    s = es.System(name="cart", x=x, f=ca.vertcat(x[1], -0.5 * x[1]), g=ca.vertcat(0, 1.0), h=x[0],
                  domain=([-2, -2], [2, 2]), output_names=["position"])
    return es.design(s, es.Design(reference=es.Reference.runtime(), uncertainty=None, mes=None))


# -- 1. the closed loop against the simulator -------------------------------------------------------------------

@pytest.mark.parametrize("example, name, k, method", [
    ("time_varying", "paper", 3, "DOP853"),          # Case 1, Delta(t) in global time: cycle 3 starts at t0 = 12
    ("time_varying", "at_rest", 0, "DOP853"),        # x0 = 0, off the reference
    ("state_dependent", "boundary_layer", 0, "LSODA"),  # eq. case2 with tanh(s / 1e-3): smooth, stiff
    ("state_dependent", "tuned_ce", 1, "LSODA"),     # certainty equivalence (variant: uncertainty, MES)
])
def test_interconnect_reproduces_the_simulator(designs, example, name, k, method):
    base = designs[example]
    scenario = _scenario(base, name)
    res = _variant(base, scenario)
    sim = Simulator(res, dataclasses.replace(scenario, integrator=TIGHT), jit=False)
    dh = np.array([0.6, 1.3]) if example == "time_varying" else np.array([-0.5, -2.0])
    X, _, _ = sim.cycle(k, dh)
    plant, ctrl = to_control(res, "plant", scenario=scenario), to_control(res, "controller")
    loop = ct.interconnect([plant, ctrl], inputs=["delta_hat1", "delta_hat2"], outputs=["q1", "q2", "tau1", "tau2"])
    x0 = control_initial_state(res, "plant", scenario)
    assert np.array_equal(x0, np.array(sim.cl.x0))
    U = np.tile(dh[:, None], (1, sim.tau.size))
    run = ct.input_output_response(loop, sim.tau, U=U, X0=x0, params={"t0": k * res.cost.t_f},
                                   solve_ivp_method=method, solve_ivp_kwargs=IVP)
    err = np.abs(run.states - X)
    assert err.max() <= 1e-6 * max(1.0, np.abs(X).max()), err.max()
    # the outputs: y = h(x) and u of the design's controller at the simulator's states
    gen = res.reference.generator
    u = np.column_stack([np.array(res.controller.controller(X[:, j], gen(tj), dh)).ravel()
                         for j, tj in enumerate(sim.tau)])
    assert np.abs(run.outputs[2:] - u).max() <= 1e-6 * max(1.0, np.abs(u).max())
    assert np.abs(run.outputs[:2] - run.states[:2]).max() == 0
    # the true plant matters: the nominal model is far off (and for global time, so is the wrong t0)
    nominal = ct.interconnect([to_control(res, "plant"), ctrl], inputs=["delta_hat1", "delta_hat2"], outputs=["q1"])
    off = ct.input_output_response(nominal, sim.tau, U=U, X0=x0, solve_ivp_method=method, solve_ivp_kwargs=IVP)
    assert np.abs(off.states - X).max() > 1e-4
    if k and callable(scenario.delta):  # Delta(t) in global time: t0 = k t_f matters
        late = ct.input_output_response(loop, sim.tau, U=U, X0=x0, solve_ivp_method=method, solve_ivp_kwargs=IVP)
        assert np.abs(late.states - X).max() > 1e-5


def test_variant_scenarios_need_the_variant_only_where_it_matters(designs):
    base = designs["state_dependent"]
    rng = np.random.default_rng(2)
    for name in ("boundary_layer", "tuned_ce"):  # switching; the law and the MES: the true plant is the same
        sc = _scenario(base, name)
        mine, theirs = to_control(base, "plant", scenario=sc), to_control(_variant(base, sc), "plant", scenario=sc)
        x, u = rng.uniform(-1, 1, 4), rng.uniform(-50, 50, 2)
        assert np.array_equal(mine.dynamics(0.5, x, u), theirs.dynamics(0.5, x, u))
        assert np.array_equal(control_initial_state(base, "plant", sc), control_initial_state(_variant(base, sc),
                                                                                              "plant", sc))
    assert to_control(base, "error", scenario="boundary_layer").K == base.gains.K
    with pytest.raises(es.DesignError, match="whose switching the controller depends on"):
        to_control(base, "controller", scenario="boundary_layer")
    with pytest.raises(es.DesignError, match=r"variant of the design \(mes, uncertainty\) whose mes the mes depends on"):
        to_control(base, "mes", scenario="tuned_ce")


def test_closed_loop_object_is_the_interconnect(designs):
    res = designs["time_varying"]
    scenario = _scenario(res, "paper")
    loop = to_control(res, "closed_loop", scenario="paper")
    assert loop.input_labels == ["delta_hat1", "delta_hat2"]
    assert loop.output_labels == ["q1", "q2", "tau1", "tau2"] and loop.state_labels == ["q1", "q2", "dq1", "dq2"]
    sim = Simulator(res, dataclasses.replace(scenario, integrator=TIGHT), jit=False)
    dh = np.array([1.0, 0.9])
    X, _, _ = sim.cycle(0, dh)
    run = ct.input_output_response(loop, sim.tau, U=np.tile(dh[:, None], (1, sim.tau.size)),
                                   X0=control_initial_state(res, "closed_loop", "paper"), solve_ivp_method="DOP853",
                                   solve_ivp_kwargs=IVP)
    assert np.abs(run.states - X).max() <= 1e-6


# -- 2. the MES against the simulator's run -------------------------------------------------------------------

def _mes_matches(res, sim):
    mes = to_control(res, "mes")
    assert mes.dt == res.cost.t_f and mes.input_labels == ["J"]
    N = sim.J.size
    run = ct.input_output_response(mes, np.arange(N) * res.cost.t_f, U=sim.J[None, :], X0=res.mes.initial_state,
                                   squeeze=False)
    assert run.outputs.shape == (res.mes.n_params, N)
    assert np.abs(run.outputs.T - sim.delta_hat).max() <= 1e-12
    assert run.states.shape == (len(res.mes.initial_state), N)  # the estimator's own state, nothing more
    assert np.abs(run.states.T - sim.mes_state[:N]).max() <= 1e-12
    # the iteration index enters the dither: one cycle late is another sequence
    late = ct.input_output_response(mes, (np.arange(N) + 1) * res.cost.t_f, U=sim.J[None, :],
                                    X0=control_initial_state(res, "mes"), squeeze=False)
    assert np.abs(late.outputs.T - sim.delta_hat).max() > 1e-6


@pytest.mark.parametrize("example, name", [("time_varying", "paper"), ("state_dependent", "boundary_layer"),
                                           ("time_varying", "tuned_filtered")])
def test_mes_reproduces_the_simulator_examples(designs, example, name):
    base = designs[example]
    scenario = _scenario(base, name)
    res = _variant(base, scenario)
    sim = Simulator(res, scenario, jit=False).run(20, progress=False)
    assert sim.fault is None and sim.J.size == 20
    _mes_matches(res, sim)


@pytest.mark.parametrize("mes", [
    es.DiscreteMESGen(alpha=[0.05], kappa=[0.05], omega=[3.0], t_f=4.0),
    es.DiscreteMES(a=[0.1], omega=[3.0], t_f=4.0, delta0=[0.05], bounds=([-0.1], [0.12])),  # the box reached
    es.FilteredMES(a=[0.1], gamma=[1.0], omega=[3.0], t_f=4.0, bounds=([-0.2], [0.2])),
    es.NewtonMES(a=[0.05], gamma=0.05, omega=[3.0], t_f=4.0, r=0.05, Gamma0=[[0.1]]),
    es.ContinuousMES(a=[0.1], omega=[3.0]),
    es.ContinuousMESGen(a=[0.1], k=[1.0], omega=[3.0]),
], ids=lambda m: type(m).__name__)
def test_mes_reproduces_the_simulator_every_variant(mes):
    res = pendulum_design(mes=mes)
    sim = Simulator(res, PEND_SCENARIOS[0], jit=False).run(20, progress=False)
    assert sim.fault is None
    _mes_matches(res, sim)


# -- 3. the error dynamics against python-control's design functions --------------------------------------------

def _blocks(ed):
    off = 0
    for r in ed.relative_degree:
        yield slice(off, off + r)
        off += r


@pytest.mark.parametrize("gains", [es.PoleGains([[-1, -2], [-3, -4]]), es.PoleGains([[-1 + 1j, -1 - 1j], [-3, -0.5]],
                                                                                    method="place")],
                         ids=["acker", "place"])
def test_place_reproduces_pole_gains(designs, gains):
    base = designs["time_varying"]
    res = es.design(base.system, dataclasses.replace(base.spec, gains=gains, scenarios=(), campaigns=()), reuse=base)
    ed = to_control(res, "error")
    assert isinstance(ed, ErrorDynamics)
    assert np.array_equal(ed.closed_loop.A, res.certificate.At) and np.array_equal(ed.closed_loop.B, res.certificate.Bt)
    assert np.array_equal(ct.feedback(ed.open_loop, ed.gains).A, res.certificate.At)
    for i, blk in enumerate(_blocks(ed)):
        poles = np.linalg.eigvals(res.certificate.At[blk, blk])
        K = ct.place(ed.open_loop.A[blk, blk], ed.open_loop.B[blk, i:i + 1], poles)
        assert np.allclose(K.ravel(), res.gains.K[i], rtol=1e-9, atol=1e-12), (K, res.gains.K[i])
        assert np.allclose(ed.gains.D[i, blk], res.gains.K[i], rtol=0, atol=0)
    expect = np.sort_complex(np.array([p for row in gains.poles for p in row], dtype=complex))
    assert np.allclose(np.sort_complex(ed.closed_loop.poles()), expect, atol=1e-9)


@pytest.mark.parametrize("gains", [es.LQRGains(Q=[[1, 2], [3, 4]], R=[0.5, 2.0]), None], ids=["weighted", "default"])
def test_lqr_reproduces_lqr_gains(designs, gains):
    base = designs["time_varying"]
    res = es.design(base.system, dataclasses.replace(base.spec, gains=gains, scenarios=(), campaigns=()), reuse=base)
    ed = to_control(res, "error")
    Q = np.diag([1.0, 2.0, 3.0, 4.0]) if gains is not None else np.eye(4)
    R = np.diag([0.5, 2.0]) if gains is not None else np.eye(2)
    K, _, _ = ct.lqr(ed.open_loop, Q, R)  # the stacked chains: decoupled, so one Riccati equation gives every block
    assert np.allclose(K, ed.gains.D, rtol=1e-10, atol=1e-11)
    assert np.array_equal(ed.closed_loop.A, res.certificate.At)
    assert ed.to_dict()["K"] == [list(k) for k in res.gains.K]
    with pytest.raises(dataclasses.FrozenInstanceError):
        ed.K = ()


# -- 4. the pendulum by hand, names ------------------------------------------------------------------------------

def test_pendulum_plant_and_controller_by_hand(pend):
    rng = np.random.default_rng(3)
    plant = to_control(pend, "plant")
    true = to_control(pend, "plant", scenario="load")
    drift = to_control(pend, "plant", scenario=PEND_SCENARIOS[1])
    ctrl = to_control(pend, "controller")
    K, P = np.array(pend.gains.K[0]), pend.certificate.P
    for _ in range(5):
        x, u, t, dh = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 1), rng.uniform(0, 4), rng.uniform(-1, 1, 1)
        xdot = np.array([x[1], -np.sin(x[0]) - 0.1 * x[1] + 2 * u[0]])
        assert np.allclose(plant.dynamics(t, x, u), xdot, rtol=1e-14, atol=1e-14)
        # Case 1: Delta f = g A^-1 Delta = [0, 2] (Delta / 2); "drift" sees t0 + t (time="global")
        assert np.allclose(true.dynamics(t, x, u), xdot + [0, 0.3], rtol=1e-14, atol=1e-14)
        assert np.allclose(drift.dynamics(t, x, u, params={"t0": 8.0}), xdot + [0, 0.3 + 0.01 * (8 + t)], atol=1e-14)
        assert np.array_equal(plant.output(t, x, u), x)  # y = theta, then omega
        # eq. norm + eq. case1: u = A^-1 (v_s - b - (w + delta_hat)), v_s = yd'' - K e, w = Bt' P z
        yd = 0.5 * np.array([np.sin(t), np.cos(t), -np.sin(t)])
        z = x - yd[:2]
        w = (P @ z)[1]
        u_hand = (yd[2] - K @ z - (-np.sin(x[0]) - 0.1 * x[1]) - (w + dh[0])) / 2
        assert np.allclose(ctrl.output(t, [], np.concatenate([x, dh])), [u_hand], rtol=1e-13, atol=1e-13)


def test_reference_as_input_equals_internal(pend):
    inside, fed = to_control(pend, "controller"), to_control(pend, "controller", reference="input")
    assert fed.input_labels == ["theta", "omega", "delta_hat1", "theta_d", "theta_d_1", "theta_d_2"]
    rng = np.random.default_rng(5)
    for t in rng.uniform(0, 4, 5):
        x, dh = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 1)
        yd = 0.5 * np.array([np.sin(t), np.cos(t), -np.sin(t)])  # by hand
        u = inside.output(t, [], np.concatenate([x, dh]))
        assert np.allclose(fed.output(t, [], np.concatenate([x, dh, yd])), u, rtol=1e-14, atol=1e-14)
        assert not np.allclose(fed.output(t, [], np.concatenate([x, dh, yd[[1, 0, 2]]])), u, rtol=1e-6, atol=0)
    # the closed loop wired by name: a ramp y_d = 0.1 + 0.05 t, which python-control's linear interpolation of U
    # reproduces exactly, fed as signals against evaluated inside
    ramp = pendulum_design(reference=es.Reference.symbolic(T_SYM, 0.1 + 0.05 * T_SYM))
    loop, fed = to_control(ramp, "closed_loop", "load"), to_control(ramp, "closed_loop", "load", reference="input")
    assert fed.input_labels == ["delta_hat1", "theta_d", "theta_d_1", "theta_d_2"]
    T = np.linspace(0, 4, 41)
    U = np.vstack([np.full(T.size, 0.2), 0.1 + 0.05 * T, np.full(T.size, 0.05), np.zeros(T.size)])
    x0 = [0.3, -0.2]
    a = ct.input_output_response(loop, T, U=U[:1], X0=x0, solve_ivp_method="DOP853", solve_ivp_kwargs=IVP)
    b = ct.input_output_response(fed, T, U=U, X0=x0, solve_ivp_method="DOP853", solve_ivp_kwargs=IVP)
    assert np.abs(a.states - b.states).max() <= 1e-9
    assert np.abs(a.outputs - b.outputs).max() <= 1e-8


@pytest.mark.parametrize("example", ["time_varying", "state_dependent"])
def test_example_signal_names(designs, example):
    res = designs[example]
    plant, ctrl, mes = (to_control(res, w) for w in ("plant", "controller", "mes"))
    assert plant.state_labels == ["q1", "q2", "dq1", "dq2"] and plant.input_labels == ["tau1", "tau2"]
    assert plant.output_labels == ["q1", "q2", "dq1", "dq2"]  # y = (q1, q2), then the states not outputs
    assert to_control(res, "plant", outputs="y").output_labels == ["q1", "q2"]
    assert ctrl.input_labels == ["q1", "q2", "dq1", "dq2", "delta_hat1", "delta_hat2"] and ctrl.nstates == 0
    assert ctrl.output_labels == ["tau1", "tau2"]
    assert to_control(res, "controller", reference="input").input_labels[6:] == [
        "q1_d", "q1_d_1", "q1_d_2", "q2_d", "q2_d_1", "q2_d_2"]
    assert mes.output_labels == ["delta_hat1", "delta_hat2"] and mes.input_labels == ["J"]
    assert mes.state_labels == (["delta_hat1", "delta_hat2"] if example == "time_varying" else ["x1", "x2"])
    ed = to_control(res, "error")
    assert ed.open_loop.state_labels == ["e_q1", "e_q1_1", "e_q2", "e_q2_1"]
    assert ed.open_loop.input_labels == ["v_q1", "v_q2"] and ed.closed_loop.input_labels == ["delta_q1", "delta_q2"]
    assert ed.gains.input_labels == ed.open_loop.output_labels and ed.gains.output_labels == ["v_q1", "v_q2"]


def test_own_models_through_every_which(pend, cart):
    got = {w: to_control(pend, w) for w in WHICH}
    assert got["plant"].output_labels == ["theta", "omega"] and got["plant"].input_labels == ["torque"]
    assert got["controller"].input_labels == ["theta", "omega", "delta_hat1"]
    assert got["closed_loop"].input_labels == ["delta_hat1"] and got["closed_loop"].output_labels == ["theta", "torque"]
    assert got["mes"].state_labels == ["delta_hat1"] and got["error"].closed_loop.state_labels == ["e_theta", "e_theta_1"]
    # the cart: default names x1, x2, u1, an output named position, a run-time reference, no uncertainty
    got = {w: to_control(cart, w) for w in WHICH if w != "mes"}
    assert got["plant"].state_labels == ["x1", "x2"] and got["plant"].output_labels == ["position", "x1", "x2"]
    assert got["controller"].input_labels == ["x1", "x2", "position_d", "position_d_1", "position_d_2"]
    assert got["controller"].output_labels == ["u1"]
    loop = got["closed_loop"]
    assert loop.input_labels == ["position_d", "position_d_1", "position_d_2"]
    assert loop.output_labels == ["position", "u1"]
    # tracking a constant reference from rest: the error decays as exp(At t) (here v = -K e exactly)
    T = np.linspace(0, 4, 41)
    run = ct.input_output_response(loop, T, U=np.vstack([np.ones(T.size), np.zeros((2, T.size))]), X0=[0, 0],
                                   solve_ivp_method="DOP853", solve_ivp_kwargs=IVP)
    ed = got["error"]
    lin = ct.initial_response(ed.closed_loop, T, X0=[-1.0, 0.0])
    assert np.abs(run.states[0] - 1 - lin.states[0]).max() <= 1e-8
    names = signal_names(cart)
    assert names.reference == ("position_d", "position_d_1", "position_d_2") and names.delta_hat == ()
    assert names.plant_outputs == ("position", "x1", "x2") and names.to_dict()["error"] == ["e_position", "e_position_1"]


def test_scenario_with_its_own_plant(pend):
    """Scenario(plant=System): that model's f, g and the matched uncertainty through its own A (here 2.5, not 2)."""
    x = ca.SX.sym("x", 2)
    other = es.System(name="heavier", x=x, f=ca.vertcat(x[1], -1.2 * ca.sin(x[0]) - 0.2 * x[1]), g=ca.vertcat(0, 2.5),
                      h=x[0], domain=([-1.5, -3], [1.5, 3]), state_names=["theta", "omega"], input_names=["torque"],
                      output_names=["theta"])
    sc = dataclasses.replace(PEND_SCENARIOS[0], name="mismatch", plant=other, integrator=TIGHT, add_delta=True)
    plant = to_control(pend, "plant", scenario=sc)
    xv, uv = np.array([0.3, -0.4]), np.array([0.7])
    hand = [xv[1], -1.2 * np.sin(xv[0]) - 0.2 * xv[1] + 2.5 * uv[0] + 0.3]  # g A^-1 Delta = [0, 2.5] 0.3 / 2.5
    assert np.allclose(plant.dynamics(0.0, xv, uv), hand, rtol=1e-14, atol=1e-14)
    sim = Simulator(pend, sc, jit=False)
    X, _, _ = sim.cycle(0, [0.2])
    run = ct.input_output_response(to_control(pend, "closed_loop", scenario=sc), sim.tau, U=np.full((1, sim.tau.size),
                                   0.2), X0=control_initial_state(pend, "plant", sc), solve_ivp_method="DOP853",
                                   solve_ivp_kwargs=IVP)
    assert np.abs(run.states - X).max() <= 1e-6
    wrong = dataclasses.replace(sc, plant=pendulum(names=False))
    with pytest.raises(es.DesignError, match="plant pendulum has state names x1, x2 but the design model pendulum has "
                                             "theta, omega"):
        to_control(pend, "plant", scenario=wrong)


def test_initial_states(designs, pend):
    res = designs["time_varying"]
    for sc in res.spec.scenarios[:2]:
        cl = Simulator(res, dataclasses.replace(sc, integrator=TIGHT), jit=False).cl
        assert np.array_equal(control_initial_state(res, "plant", sc), np.array(cl.x0))
    assert np.array_equal(control_initial_state(pend, "plant", "load"), [0.1, 0.0])
    sd = designs["state_dependent"]
    assert np.array_equal(control_initial_state(sd, "mes"), sd.mes.initial_state)


# -- 5. errors ---------------------------------------------------------------------------------------------------

def test_errors(designs, pend, cart):
    res = designs["state_dependent"]
    with pytest.raises(es.DesignError, match=r"which must be one of 'plant', 'controller', 'closed_loop', 'mes', "
                                             r"'error', got 'ctrl'") as info:
        to_control(res, "ctrl")
    assert isinstance(info.value, ValueError)
    with pytest.raises(TypeError, match="needs an esiac_sym DesignResult"):
        to_control(res.spec, "plant")
    with pytest.raises(TypeError, match="unexpected keyword"):
        to_control(res, "plant", solver="rk4")
    with pytest.raises(TypeError, match="reference= applies to which='controller' and 'closed_loop' only, not 'mes'"):
        to_control(res, "mes", reference="input")
    with pytest.raises(TypeError, match="outputs= applies to which='plant' only"):
        to_control(res, "closed_loop", outputs="y")
    with pytest.raises(es.DesignError, match="reference must be 'internal'.*or 'input'.*got 'table'"):
        to_control(res, "controller", reference="table")
    with pytest.raises(es.DesignError, match="outputs must be 'y\\+x'"):
        to_control(res, "plant", outputs="x")
    with pytest.raises(es.DesignError, match="scenario 'nope' is not a scenario of the design.*paper, at_rest"):
        to_control(res, "plant", scenario="nope")
    with pytest.raises(es.DesignError, match="scenario boundary_layer runs a variant of the design \\(switching\\) whose "
                                             "switching the closed_loop depends on: pass the variant's design"):
        to_control(res, "closed_loop", scenario="boundary_layer")
    with pytest.raises(es.DesignError, match="scenario must be an es.Scenario"):
        to_control(res, "plant", scenario=3)
    with pytest.raises(es.DesignError, match="scenario bare: delta \\(the true parameters, 2 entries"):
        to_control(res, "plant", scenario=es.Scenario("bare"))
    with pytest.raises(es.DesignError, match="scenario short: delta must have 2 entries, got 3"):
        to_control(res, "plant", scenario=es.Scenario("short", delta=(1.0, 2.0, 3.0)))
    with pytest.raises(es.DesignError, match=r"scenario odd: delta_b\(x, t\) uses w, but may depend on"):
        to_control(pend, "plant", scenario=es.Scenario("odd", delta=(0.1,), delta_b=lambda x, t: ca.SX.sym("w")))
    with pytest.raises(es.DesignError, match="the design has no MES estimator"):
        to_control(cart, "mes")
    with pytest.raises(es.DesignError, match="reference='internal' needs Reference.symbolic.*position_d, position_d_1"):
        to_control(cart, "controller", reference="internal")
    with pytest.raises(es.DesignError, match="the plant's initial state is a scenario's x0"):
        control_initial_state(pend, "plant")
    with pytest.raises(es.DesignError, match="control_initial_state: which must be"):
        control_initial_state(pend, "error")


@pytest.mark.parametrize("kw, message", [
    (dict(input_names=["theta"]), "input name 'theta' is also a state name"),
    (dict(output_names=["omega"]), "output 'omega' is named like state 'omega' but h_1 = x_0 is not that state"),
    (dict(state_names=["th.eta", "omega"]), "state name 'th.eta' cannot name a python-control signal"),
    (dict(input_names=["-u"]), "input name '-u' cannot name a python-control signal"),
])
def test_names_python_control_cannot_use(kw, message):
    x = ca.SX.sym("x", 2)
    names = dict(state_names=["theta", "omega"], input_names=["torque"], output_names=["theta"])
    names.update(kw)
    s = es.System(name="p", x=x, f=ca.vertcat(x[1], -x[0]), g=ca.vertcat(0, 1.0), h=x[0], domain=([-1, -1], [1, 1]),
                  **names)
    res = es.design(s, es.Design(uncertainty=None, mes=None))
    with pytest.raises(es.ModelError, match=message):
        to_control(res, "closed_loop", reference="input")
    assert isinstance(to_control(res, "error"), ErrorDynamics)  # the error dynamics have names of their own
    if "output_names" in kw:
        assert to_control(res, "plant", outputs="y").output_labels == ["omega"]
