"""Physical parameters declared uncertain (es.Parameters, es.library.Payload) and their certainty-equivalence law
(es.PhysicalParameters), issue 28.

Checked against what does not share the code path: Pinocchio's inverse dynamics of a URDF to which the payload is
added as a link (the parametric model goes through the payload's spatial inertia added in the tool's recursive
Newton-Euler), a hand derivation for a cart whose mass is the parameter, the law's exact cancellation (J = 0 at the
true mass from the reference), and the ISS bound at every sample of a run.
"""

import dataclasses
import os
import xml.etree.ElementTree as ET

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.errors import DesignError, ModelError
from esiac_sym.model.parameters import system_at
from esiac_sym.verify.simulate import Simulator
from esiac_sym.verify.verification import verify_scenarios
from systems import payload_arm

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PANDA = os.path.join(ROOT, "examples", "urdf", "panda.urdf")
TWO_LINK = os.path.join(ROOT, "examples", "urdf", "two_link_arm.urdf")


def _cart(prior=([0.0], [2.0]), **kw):
    x, m = ca.SX.sym("x", 2), ca.SX.sym("m")
    return es.System.mechanical(name="cart", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), M=1 + m,
                                fM=-0.5 * x[1] - 9.81 * 0.1 * m, h=x[0], domain=([-1, -1], [1, 1]),
                                parameters=es.Parameters(m, prior=prior, units=["kg"], **kw))


def test_a_cart_with_its_mass_as_parameter_by_hand():
    """(1 + m) x'' = u - 0.5 x' - 0.981 m: the System is the model at m = nominal, the regressor w + 0.981."""
    s = _cart(nominal=[0.5])
    par = s.parameters
    xv, uv = np.array([0.2, 0.3]), 0.7
    f = ca.Function("f", [s.x], [s.f, s.g])
    fv, gv = (np.array(v).ravel() for v in f(xv))
    assert np.allclose(fv + gv * uv, [0.3, (uv - 0.15 - 0.4905) / 1.5], rtol=1e-15, atol=1e-15)
    w = ca.SX.sym("w")
    Y = ca.Function("Y", [s.x, w], [par.regressor(w)])
    assert abs(float(Y(xv, 0.4)) - (0.4 + 0.981)) < 1e-15
    fp, gp = par.plant([2.0])
    fg = ca.Function("p", [s.x], [fp, gp])
    fv, gv = (np.array(v).ravel() for v in fg(xv))
    assert np.allclose(fv + gv * uv, [0.3, (uv - 0.15 - 1.962) / 3.0], rtol=1e-15, atol=1e-15)
    assert s.to_dict()["parameters"]["prior"] == [[0.0], [2.0]]


@pytest.mark.parametrize("bad, match", [
    (dict(prior=([1.0], [0.0])), r"prior of m is \[1.0, 0.0\]: it must be finite with lower <= upper"),
    (dict(prior=([0.0, 1.0], [1.0, 2.0])), r"prior must have 1 lower and 1 upper bounds"),
    (dict(prior=([0.0], [float("inf")])), r"must be finite"),
    (dict(prior=([0.0], [1.0]), nominal=[float("nan")]), r"nominal must be 1 finite numbers"),
])
def test_a_bad_prior_is_a_one_line_error(bad, match):
    with pytest.raises(ModelError, match=match) as err:
        _cart(**bad)
    assert "\n" not in str(err.value)


def test_parameters_must_enter_affinely_and_only_the_dynamics():
    x, m = ca.SX.sym("x", 2), ca.SX.sym("m")
    kw = dict(name="cart", x=x, f0=ca.vertcat(x[1], 0), gB=ca.vertcat(0, 1), h=x[0], domain=([-1, -1], [1, 1]))
    par = es.Parameters(m, prior=([0.0], [2.0]))
    with pytest.raises(ModelError, match=r"M is not affine in the parameters \(m\)"):
        es.System.mechanical(M=1 + m * m, fM=-x[1], parameters=par, **kw)
    with pytest.raises(ModelError, match=r"h uses the uncertain parameters"):
        es.System.mechanical(**{**kw, "h": x[0] * m}, M=1 + m, fM=-x[1], parameters=par)
    other = ca.SX.sym("k")
    with pytest.raises(ModelError, match=r"fM uses symbol\(s\) k that are neither the state nor the declared"):
        es.System.mechanical(M=1 + m, fM=-other * x[1], parameters=par, **kw)


def _with_payload_link(tmp_path, urdf, payload):
    tree = ET.parse(urdf)
    payload.add_to_urdf(tree.getroot(), os.path.basename(urdf))
    path = tmp_path / "with_payload.urdf"
    tree.write(path)
    return str(path)


def test_the_panda_payload_model_is_pinocchios_urdf_with_the_payload_link(tmp_path):
    pin = pytest.importorskip("pinocchio")
    P = es.library.Payload("panda_link8", mass=(0.0, 5.0), offset=(0.0, 0.02, 0.1))
    s = es.library.from_urdf(PANDA, tip="panda_hand", payload=P)
    par = s.parameters
    assert par.names == ("payload_mass",) and par.prior == ((0.0,), (5.0,)) and par.nominal == (0.0,)
    w = ca.SX.sym("w", 7)
    at = {m: ca.Function("t", [s.x, w], [par.apply(w, [m])]) for m in (0.0, 2.0)}
    Y = ca.Function("Y", [s.x, w], [par.regressor(w)])
    path = _with_payload_link(tmp_path, PANDA, P.with_mass(2.0))
    model = pin.buildModelFromUrdf(path)
    data = model.createData()
    model.gravity.linear = np.array([0.0, 0.0, -9.81])
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(100):
        q, dq, a = rng.uniform(-1.5, 1.5, 7), rng.uniform(-2, 2, 7), rng.uniform(-3, 3, 7)
        qq, vv, aa = np.zeros(model.nq), np.zeros(model.nv), np.zeros(model.nv)
        qq[:7], vv[:7], aa[:7] = q, dq, a
        want = pin.rnea(model, data, qq, vv, aa)[:7]
        got = np.array(at[2.0](np.r_[q, dq], a)).ravel()
        worst = max(worst, np.max(np.abs(got - want)) / np.max(np.abs(want)))
        # affine: ID(2) = ID(0) + 2 Y
        lin = np.array(at[0.0](np.r_[q, dq], a)).ravel() + 2.0 * np.array(Y(np.r_[q, dq], a)).ravel()
        assert np.max(np.abs(lin - got)) <= 1e-12 * np.max(np.abs(got))
    assert worst < 1e-12, worst
    # the design model is the robot without the payload
    bare = es.library.from_urdf(PANDA, tip="panda_hand")
    fb = ca.Function("f", [bare.x], [bare.f, bare.g])
    fs = ca.Function("f", [s.x], [s.f, s.g])
    xv = rng.uniform(-1, 1, 14)
    for a, b in zip(fb(xv), fs(xv)):
        assert np.allclose(np.array(a), np.array(b), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("payload, match", [
    (lambda: es.library.Payload("no_such_link", mass=(0.0, 1.0)), r"payload link 'no_such_link' is not a link of"),
])
def test_a_payload_on_an_unknown_link_names_the_file(payload, match):
    with pytest.raises(ModelError, match=match) as err:
        es.library.from_urdf(TWO_LINK, gravity=(0, -9.8, 0), payload=payload())
    assert "two_link_arm.urdf" in str(err.value)


@pytest.mark.parametrize("kw, match", [
    (dict(mass=-1.0), r"mass -1.0 kg must be finite, >= 0"),
    (dict(mass=(3.0, 1.0)), r"mass range \(3.0, 1.0\) kg has lower > upper"),
    (dict(mass=1.0, offset=(0, 0)), r"offset must be 3 finite numbers"),
    (dict(mass=1.0, nominal=0.5), r"nominal is the design model's mass within a mass range"),
])
def test_a_bad_payload_is_a_one_line_error(kw, match):
    with pytest.raises(ModelError, match=match):
        es.library.Payload("link2", **kw)


@pytest.fixture(scope="module")
def arm():
    """The URDF two-link arm with a payload of 0-3 kg at the second link's tip, certainty equivalence in torque form."""
    return payload_arm(es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=4.0, l=0.5, normalized=0.01))


def test_the_law_cancels_the_whole_payload_at_the_true_mass(arm):
    """J = 0 from the reference at m^ = m (inertia, Coriolis and gravity of the payload all cancelled); not at
    another estimate; the estimate starts at the nominal mass inside the prior box."""
    assert arm.controller.case == "parameters" and not arm.controller.switches
    assert arm.mes.initial_delta_hat == (0.0,) and arm.mes.bounds == ((0.0,), (3.0,))
    sim = Simulator(arm, arm.spec.scenarios[0])
    _, J_true, _ = sim.cycle(0, np.array([1.5]))
    _, J_off, _ = sim.cycle(0, np.array([1.0]))
    assert J_true < 1e-8 * J_off and J_off > 1e-3  # rounding of the RK4 run: 2e-10 relative


def test_the_torque_is_the_inverse_dynamics_at_the_estimate(arm):
    """u(x, yd, m^) = ID(q, q', v_s; m^) with v_s = yd'' - K z (y = q, Abar = I, c = 0), by the regressor."""
    s = arm.system
    rng = np.random.default_rng(1)
    xv, ydv = rng.uniform(-1, 1, 4), rng.uniform(-1, 1, 6)
    z = np.array(arm.controller.error(xv, ydv)).ravel()
    K = np.array(arm.gains.K)
    vs = np.array([ydv[2] - K[0] @ z[0:2], ydv[5] - K[1] @ z[2:4]])
    w = ca.SX.sym("w", 2)
    m = ca.SX.sym("m")
    ID = ca.Function("ID", [s.x, w, m], [s.parameters.apply(w, m)])
    for mh in (0.0, 0.7, 2.9):
        u = np.array(arm.controller.controller(xv, ydv, [mh])).ravel()
        assert np.allclose(u, np.array(ID(xv, vs, mh)).ravel(), rtol=1e-12, atol=1e-12)


def test_the_iss_bound_holds_along_a_run_and_the_model_is_the_whole_uncertainty(arm):
    sc = dataclasses.replace(arm.spec.scenarios[0], iterations=2)
    m = verify_scenarios(arm, scenarios=[sc], probes=False).scenarios[0].metrics
    assert m.iss_worst_margin >= -1e-9
    assert m.vdot_consistency < 1e-9  # eq. general with the true plant's Delta b is the chain rule
    assert m.unmodelled_fraction is None or m.unmodelled_fraction < 1e-9


def test_a_plant_carrying_another_payload_is_the_model_at_that_mass(arm):
    twin = system_at(arm.system, [2.0], name="twin")
    sc = dataclasses.replace(arm.spec.scenarios[0], delta=[2.0], plant=twin, iterations=1)
    m = verify_scenarios(arm, scenarios=[sc], probes=False).scenarios[0].metrics
    assert m.unmodelled_fraction < 1e-8 and m.iss_worst_margin >= -1e-9
    ref = dataclasses.replace(arm.spec.scenarios[0], delta=[2.0], iterations=1)
    J_twin = Simulator(arm, sc).run(1, False).J
    J_ref = Simulator(arm, ref).run(1, False).J
    np.testing.assert_allclose(J_twin, J_ref, rtol=1e-9)


def test_add_delta_with_physical_parameters_is_refused(arm):
    twin = system_at(arm.system, [2.0], name="twin")
    sc = dataclasses.replace(arm.spec.scenarios[0], delta=[2.0], plant=twin, add_delta=True, iterations=1)
    with pytest.raises(DesignError, match=r"^scenario m: add_delta: with PhysicalParameters there is no modelled "
                                          r"Delta b to add on top of the plant"):
        Simulator(arm, sc)


def test_physical_parameters_needs_declared_parameters(designs):
    res = designs["time_varying"]
    with pytest.raises(DesignError, match=r"PhysicalParameters: the model declares no uncertain parameters"):
        es.design(res.system, dataclasses.replace(res.spec, uncertainty=es.PhysicalParameters(), mes=None,
                                                   scenarios=()))


def _centres(mes, c, K=40):
    s, d, out = np.array(mes.initial_state), np.array(mes.initial_delta_hat), []
    for k in range(K):
        s_next, d_next = mes.step(k, c * (d[0] - 1.0) ** 2, s)
        s, d = np.array(s_next).ravel(), np.array(d_next).ravel()
        out.append(s[0])
    return np.array(out)


def test_the_normalized_step_does_not_depend_on_the_scale_of_j():
    """Polyak's step J_f g / |g|^2 on J = c (d - 1)^2: the same centres for c = 0.1 and c = 10 (eps -> 0), where the
    gradient step with the same gamma moves 100 times faster for the larger c. (Near the minimum the gradient
    estimate is mostly dither noise: with eps -> 0 the centre comes within 0.03 of it, then leaves; eps bounds the
    step, at the price of this invariance.)"""
    kw = dict(a=[0.05], omega=[9.9], t_f=4.0, l=0.5)
    norm = es.build_mes(es.FilteredMES(gamma=[1.0], normalized=1e-12, **kw), 1)
    lo, hi = _centres(norm, 0.1), _centres(norm, 10.0)
    np.testing.assert_allclose(lo, hi, rtol=0, atol=1e-8)
    assert np.min(np.abs(lo - 1.0)) < 0.03
    plain = es.build_mes(es.FilteredMES(gamma=[0.05], **kw), 1)
    a, b = _centres(plain, 0.1), _centres(plain, 10.0)
    assert np.max(np.abs(a - b)) > 0.1  # the gradient step's iterates depend on the scale of J
