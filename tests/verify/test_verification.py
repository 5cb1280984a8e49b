"""Verification along the trajectories, the report and software in the loop."""

import json
import os
import re
import shutil

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.verify.scenario import Claim, CostBelow, EstimateError, InitialCost, IntegratorSpec, Scenario
from esiac_sym.report.tables import summary_table
from esiac_sym.workflow.stages import verify_design
from esiac_sym.verify.verification import compute_metrics, identifiability, verify_scenario
from esiac_sym.verify.simulate import simulate

FAST = IntegratorSpec(method="rk4", step=0.01, jit=False)  # no compile time in the tests
HAS_CC = any(shutil.which(c) for c in ("gcc", "cc", "clang"))


def _tv(**kw):
    base = dict(delta=lambda t: ca.vertcat(1 - 0.14 * ca.sin(0.01 * t), 1 - 0.12 * ca.cos(0.01 * t)),
                iterations=4, integrator=FAST)
    base.update(kw)
    return Scenario(**base)


def test_iss_certificate_holds_and_dvdt_matches_the_chain_rule(designs):
    res = designs["time_varying"]
    rep = verify_scenario(res, _tv(name="ok"), probes=False)
    m = rep.metrics
    assert rep.passed and rep.criteria[0].passed
    assert m.iss_margin.shape == (4, 401) and np.min(m.iss_margin) > 0
    assert m.vdot_consistency < 1e-10  # eq. general vs dV/dx xdot + dV/dtau through the plant
    # Case 1: dV/dt = -|z|^2 - 2|w|^2 + 2 w'(Delta - delta_hat), the bound -|z|^2 + |e|^2/2; margin = |w - e/2|^2 * 2
    sim = rep.simulation
    z = np.array(res.controller.error.map(401)(sim.X[2], res.reference.generator.map(401)(sim.tau[None, :])))
    P, Bt = res.certificate.P, res.certificate.Bt
    w = Bt.T @ P @ z
    e = m.delta_true_samples[2] - sim.delta_hat[2][:, None]
    assert np.allclose(m.iss_margin[2], 2 * np.sum((w - e / 2) ** 2, axis=0), rtol=1e-9, atol=1e-12)


def test_iss_check_fails_when_the_true_uncertainty_is_not_the_declared_one(designs):
    """delta (used for e_Delta) says 0, the plant has Delta b = (1, 0.88): the proof's bound must be violated."""
    res = designs["time_varying"]
    sc = Scenario("lie", delta=(0.0, 0.0), delta_b=lambda x, t: ca.vertcat(1.0, 0.88), iterations=2, integrator=FAST)
    rep = verify_scenario(res, sc, probes=False)
    assert rep.criteria[0].name.startswith("ISS") and rep.criteria[0].passed is False
    assert not rep.passed and rep.metrics.iss_worst_margin < -1e-3
    assert rep.metrics.vdot_consistency < 1e-10  # the plant itself is consistent with eq. general


def test_metrics_by_hand(designs):
    res = designs["time_varying"]
    sim = simulate(res, _tv(name="m", iterations=2), progress=False)
    m = compute_metrics(res, sim)
    X = sim.X[1]
    qd = 1 / (1 + np.exp(-sim.tau))
    e = np.vstack([X[0] - qd, X[1] - qd])
    assert np.isclose(m.max_output_error[1], np.max(np.abs(e)), rtol=0, atol=1e-15)
    assert np.isclose(m.J_sampled[1], m.J[1], rtol=1e-4)  # trapezoid on 401 samples vs the quadrature state
    dtrue = np.array([[1 - 0.14 * np.sin(0.01 * (4 + t)), 1 - 0.12 * np.cos(0.01 * (4 + t))] for t in sim.tau])
    mean = np.trapezoid(dtrue, sim.tau, axis=0) / 4.0
    assert np.allclose(m.delta_true[1], mean, atol=1e-12)
    assert np.isclose(m.estimate_error[1], np.linalg.norm(sim.delta_hat[1] - mean), atol=1e-12)
    assert m.w_switch_rate.shape == (2,) and m.u_max[1] > 0


def test_identifiability_of_the_two_laws(designs):
    ok, diff = identifiability(designs["state_dependent"])
    assert ok and diff < 1e-9  # eq. case2 sees ||Delta^||_F only
    ok, diff = identifiability(designs["time_varying"])
    assert not ok and diff > 1e-3  # eq. case1 uses delta_hat itself


def test_criteria_and_claims(designs):
    res = designs["time_varying"]
    sc = _tv(name="c", iterations=3, criteria=[CostBelow(1e-6)],
             claims=[Claim("J starts around 7", InitialCost(7.0), source="Sec. 5.4"),
                     Claim("J below 1 within 20", CostBelow(1.0, within=20)),
                     Claim("estimates converge", EstimateError(0.27, window=2))])
    rep = verify_scenario(res, sc, probes=False)
    assert isinstance(rep.criteria[0], type(rep.criteria[1])) and rep.criteria[0].name.startswith("ISS")
    assert rep.criteria[1].passed is False and not rep.passed  # J is far above 1e-6
    got = {c.text: r.passed for c, r in rep.claims}
    assert got == {"J starts around 7": False, "J below 1 within 20": True, "estimates converge": False}


def test_faulted_scenario_fails_the_verification(designs, tmp_path):
    res = designs["time_varying"]
    bad = Scenario("div", delta=(1.0, 1.0), iterations=2, integrator=FAST,
                   delta_f=lambda x, t: ca.vertcat(0, 0, 40 * x[2], 40 * x[3]))
    vr = verify_design(res, scenarios=[bad], write=False, probes=False)
    assert not vr.passed and vr.scenarios[0].simulation.fault.kind == "divergence"
    table = summary_table(vr)
    assert "FAIL" in table and "fault" in table


def test_verify_design_needs_scenarios(designs):
    res = designs["time_varying"]
    with pytest.raises(es.DesignError, match="declares no scenarios"):
        verify_design(res, scenarios=[], write=False)
    with pytest.raises(es.DesignError, match="scenario names must be unique"):
        verify_design(res, scenarios=[_tv(name="a"), _tv(name="a")], write=False)


@pytest.mark.slow
def test_report_files_are_complete_and_deterministic(designs, tmp_path):
    res = designs["time_varying"]
    claims = [Claim("J starts at an initial value around 7", InitialCost(7.0), source="Sec. 5.4")]
    scen = [_tv(name="paper", kind="faithful", claims=claims), _tv(name="at_rest", kind="sensitivity", x0=(0, 0, 0, 0), claims=claims)]
    outs = []
    for i in range(2):
        vr = verify_design(res, scenarios=scen, out_dir=str(tmp_path / f"r{i}"), iterations=3)
        outs.append(vr.out_dir)
    files = sorted(os.listdir(outs[0]))
    for name in ("report.md", "report.json", "timing.json", "paper_tracking.png", "paper_cost.png",
                 "paper_estimates.png", "paper_iss.png", "at_rest_cost.png"):
        assert name in files
    for name in ("report.md", "report.json"):
        with open(os.path.join(outs[0], name), "rb") as a, open(os.path.join(outs[1], name), "rb") as b:
            assert a.read() == b.read(), f"{name} differs between two runs"
    rec = json.load(open(os.path.join(outs[0], "report.json")))
    s0 = rec["scenarios"][0]
    assert s0["x0"] == [0.5, 0.5, 0.25, 0.25] and s0["integrator"]["options"]["step_size"] == 0.01
    assert len(s0["per_iteration"]["J"]) == 3 and s0["scenario"]["time"] == "global"
    assert rec["design"]["mes"]["omega"] == [9.9, 9.8] and "timing" not in json.dumps(s0)
    md = open(os.path.join(outs[0], "report.md")).read()
    assert "## Paper claims vs. measured" in md and "at_rest (sensitivity)" in md
    assert re.search(r"\| J starts at an initial value around 7 \| Sec\. 5\.4 \| paper \| J_0 = 0\.66\d* \|", md)
    assert "depends on x0" in md


@pytest.mark.slow
@pytest.mark.skipif(not HAS_CC, reason="no C compiler")
def test_sil_compiled_loop_matches_and_a_tampered_controller_is_caught(designs, tmp_path):
    from esiac_sym.codegen import generate as codegen
    from esiac_sym.artifacts import write_folder
    from esiac_sym.verify.targets.sil import run_sil

    res = designs["time_varying"]
    sc = _tv(name="sil", iterations=3)
    sym = simulate(res, sc, progress=False)
    good = run_sil(res, sc, sym, sil=True)
    assert good.passed and good.iterations == 3 and good.max_deviation <= 1e-12
    assert good.max_deviation_from_run < 1e-10  # same RK4 steps as the run (0.01 s, aligned with the samples)
    # the generated controller with one gain constant changed: the compiled loop must deviate
    files = codegen.generate(res)
    src = files[f"{res.name}.c"]
    start = src.index(f"/* {res.name}_controller:")
    lit = re.compile(r"(a\d+=)(\d\.\d+e[-+]\d\d);").search(src, start)  # first constant of the controller
    assert lit is not None
    tampered = f"{float(lit.group(2)) * 1.001:.16e}"
    files[f"{res.name}.c"] = src[:lit.start(2)] + tampered + src[lit.end(2):]
    folder = write_folder(str(tmp_path / res.name), files)
    bad = run_sil(res, sc, sym, sil=folder)
    assert not bad.passed and bad.max_state_deviation > 1e-6


def _pendulum(**mes):
    x = ca.SX.sym("x", 2)
    system = es.System(name="pend", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]))
    t = ca.SX.sym("t")
    spec = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]),
                     mes=es.DiscreteMESGen(omega=[9.9], t_f=4.0, **mes))
    return es.design(system, spec)


def test_default_criteria_fail_when_learning_makes_tracking_worse():
    sc = Scenario("plain", delta=[0.0], x0=(0.3, 0.0), iterations=12, integrator=FAST)
    assert sc.kind == "nominal" and sc.sil is None
    assert [type(c).__name__ for c in sc.criteria] == ["ISSMargin", "CostDecrease"]
    assert sc.criteria[1].factor == 1 and sc.criteria[1].window == 10
    # the truth is 0 = the initial estimate: a large dither can only add cost (J_0 is the best there is)
    worse = verify_scenario(_pendulum(alpha=[0.8], kappa=[0.05]), sc, probes=False)
    J = worse.metrics.J
    assert np.mean(J[-10:]) > J[0]  # independent of the criterion: what it must catch
    crit = {c.name: c for c in worse.criteria}
    assert crit["learning did not make J worse"].passed is False and not worse.passed
    assert worse.metrics.cost_change_percent() == pytest.approx(100 * (np.mean(J[-10:]) - J[0]) / J[0])
    # a tuning that learns passes the same default criteria, and the change is negative
    sc2 = Scenario("plain", delta=[2.0], x0="reference", iterations=12, integrator=FAST)
    good = verify_scenario(_pendulum(alpha=[0.05], kappa=[0.05]), sc2, probes=False)
    assert good.passed and good.metrics.cost_change_percent() < 0
    e = good.metrics.estimate_error
    assert good.metrics.estimate_error_change_percent() == pytest.approx(100 * (e[-1] - e[0]) / e[0])
    # declared criteria replace the default (the ISS margin is always checked)
    only = Scenario("c", delta=[0.0], criteria=[CostBelow(10.0)])
    assert [type(c).__name__ for c in only.criteria] == ["ISSMargin", "CostBelow"]


@pytest.mark.parametrize("bad", [1, "yes"])
def test_scenario_sil_must_be_a_bool(bad):
    with pytest.raises(es.DesignError, match="sil must be True, False or None"):
        Scenario("s", delta=[0.0], sil=bad)


@pytest.mark.slow
@pytest.mark.skipif(not HAS_CC, reason="software in the loop needs a C compiler")
def test_sil_runs_for_the_first_scenario_by_default_and_where_asked():
    res = _pendulum(alpha=[0.05], kappa=[0.05])
    mk = lambda name, **kw: Scenario(name, delta=[2.0], iterations=2, integrator=FAST, **kw)  # noqa: E731
    vr = verify_design(res, scenarios=[mk("a"), mk("b"), mk("c", sil=True), mk("d", kind="sensitivity", sil=True)],
                       sil="auto", write=False, probes=False)
    ran = {r.name: r.sil is not None for r in vr.scenarios}
    assert ran == {"a": True, "b": False, "c": True, "d": True}
    assert all(r.sil.passed for r in vr.scenarios if r.sil is not None)
    off = verify_design(res, scenarios=[mk("a", sil=False), mk("b")], sil="auto", write=False, probes=False)
    assert [r.sil for r in off.scenarios] == [None, None]
    none = verify_design(res, scenarios=[mk("a", sil=True)], sil=None, write=False, probes=False)
    assert none.scenarios[0].sil is None  # --no-sil wins


def test_samples_beyond_the_input_limits_are_counted():
    x = ca.SX.sym("x", 2)
    t = ca.SX.sym("t")
    spec = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]), uncertainty=None,
                     mes=None)
    kw = dict(name="lim", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
              domain=([-1.5, -5], [1.5, 5]))
    sc = Scenario("s", x0=(0.5, 0.0), iterations=1, integrator=FAST)
    from esiac_sym.report.tables import limit_exceedance as _limit_exceedance

    free = verify_scenario(es.design(es.System(**kw), spec), sc, probes=False)
    assert _limit_exceedance(free) is None
    u = free.metrics.u[0, 0]
    lo, up = -2.0, 3.0
    limited = verify_scenario(es.design(es.System(**kw, input_limits=([lo], [up])), spec), sc, probes=False)
    expected = np.mean((u < lo) | (u > up))
    (row,) = _limit_exceedance(limited)
    assert 0 < expected < 1 and row[3] == pytest.approx(expected)
    np.testing.assert_array_equal(limited.metrics.u, free.metrics.u)  # the limits do not saturate the law


def test_a_loop_that_does_not_learn_is_not_worse():
    """No estimator: J_k equals J_0 up to round-off, and the default criterion holds (it has a 1e-9 slack)."""
    x = ca.SX.sym("x", 2)
    t = ca.SX.sym("t")
    spec = es.Design(reference=es.Reference.symbolic(t, ca.sin(t)), gains=es.PoleGains([[-2, -2]]), uncertainty=None,
                     mes=None)
    res = es.design(es.System(name="nom", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1),
                              h=x[0], domain=([-1.5, -5], [1.5, 5])), spec)
    rep = verify_scenario(res, Scenario("s", x0=(0.4, 0.0), iterations=12, integrator=FAST), probes=False)
    J = rep.metrics.J
    assert np.allclose(J, J[0], rtol=1e-12) and rep.passed
    assert abs(rep.metrics.cost_change_percent()) < 1e-8 and rep.metrics.estimate_error_change_percent() is None
    # without the slack, a J that is 1e-15 relative above J_0 would fail
    from esiac_sym.verify.scenario import CostDecrease

    m = rep.metrics
    bumped = type(m)(**{**m.__dict__, "J": np.r_[J[:1], J[1:] * (1 + 1e-15)]})
    assert CostDecrease(window=10).evaluate(bumped).passed
    assert not CostDecrease(window=10, rtol=0).evaluate(bumped).passed


@pytest.mark.parametrize("kw", [{"factor": 0}, {"window": 0}, {"window": 1.5}, {"rtol": -1}])
def test_cost_decrease_options_are_checked(kw):
    from esiac_sym.verify.scenario import CostDecrease

    with pytest.raises(es.DesignError, match="CostDecrease"):
        CostDecrease(**kw)
