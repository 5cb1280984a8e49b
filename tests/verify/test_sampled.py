"""The sampled run (:mod:`esiac_sym.verify.targets.sampled`): the compiled runtime with a zero-order hold in closed loop.

Independent references: the continuous-time run of the same scenario (the sampled loop converges to it as
T_s -> 0, at first order: halving T_s about halves the difference in J), the design's CasADi functions on the
recorded states (the replay), and the limits' own definitions.
"""

from __future__ import annotations

import dataclasses
import shutil

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.errors import DesignError
from esiac_sym.verify.closed_loop import scenario_design
from esiac_sym.verify.targets.sampled import run_sampled
from esiac_sym.verify.simulate import Simulator

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None and shutil.which("cc") is None,
                                reason="no C compiler on PATH")


def _design(sample_period):
    x = ca.SX.sym("x", 2)
    system = es.System(name="smpend", x=x, f=ca.vertcat(x[1], -9.8 * ca.sin(x[0])), g=ca.vertcat(0, 1), h=x[0],
                       domain=([-1.5, -5], [1.5, 5]))
    t = ca.SX.sym("t")
    return es.design(system, es.Design(reference=es.Reference.symbolic(t, 0.5 * ca.sin(t)),
                                       gains=es.PoleGains([[-2, -3]]), uncertainty=es.Case1(),
                                       mes=es.DiscreteMESGen(alpha=[0.05], kappa=[0.5], omega=[9.9], t_f=2.0),
                                       cost=es.QuadraticCost(weights=(1.0, 1.0)), sample_period=sample_period))


SC = es.Scenario("s", delta=[0.4], x0=(0.3, 0.0), iterations=6)


def _runs(T_s, scenario=SC):
    res = _design(T_s)
    des = scenario_design(res, scenario)
    sim = Simulator(des, scenario).run(None, False)
    return sim, run_sampled(des, scenario, sim)


def test_sampled_converges_to_the_continuous_run():
    diffs = []
    for T_s in (0.04, 0.02, 0.01):
        sim, sm = _runs(T_s)
        assert sm.passed and sm.fault is None and sm.replay["passed"]
        assert sm.replay["max_u_deviation"] < 1e-12 and sm.replay["max_J_deviation"] < 1e-12
        assert sm.samples_per_cycle == round(2.0 / T_s) and sm.iterations == 6
        assert sm.status_counts == {"OK": 6 * (sm.samples_per_cycle - 1), "UPDATED": 6}
        diffs.append(sm.versus_continuous["J_relative_difference_max"])
    assert diffs[0] > diffs[1] > diffs[2] > 0
    assert 1.5 < diffs[0] / diffs[1] < 2.8 and 1.5 < diffs[1] / diffs[2] < 2.8  # first order in T_s (the hold)


def test_limits_act_and_are_reported():
    sc = dataclasses.replace(SC, saturation=([-4.0], [4.0]), rate_limit=[8.0])
    sim, sm = _runs(0.01, sc)
    assert sm.replay["passed"]
    assert sm.limits["saturation_fraction"][0] > 0 and sm.limits["rate_limit_fraction"][0] > 0
    _, free = _runs(0.01)
    assert free.limits["saturation_fraction"] == [0.0]
    assert sm.to_dict()["config"]["u_max"] == [4.0] and sm.to_dict()["config"]["du_max"] == [8.0]


def test_sampled_divergence_is_a_fault_with_the_reason(designs):
    """The paper's state-dependent law sampled at 1 ms diverges in its first cycle (a measured fact)."""
    res = designs["state_dependent"]
    sc = dataclasses.replace([s for s in res.spec.scenarios if s.name == "paper"][0], sample_period=1e-3)
    des = scenario_design(res, sc)
    sim = Simulator(des, sc).run(1, False)
    sm = run_sampled(des, sc, sim, iterations=1)
    assert not sm.passed and sm.iterations == 0
    assert "diverged" in sm.fault and "T_s rho = 22.2" in sm.fault


def test_scenario_sampling_options_are_checked():
    with pytest.raises(DesignError, match="sample_period must be a positive number"):
        es.Scenario("a", sample_period=0.0)
    with pytest.raises(DesignError, match="saturation needs u_min < u_max"):
        es.Scenario("a", saturation=([1.0], [0.0]))
    with pytest.raises(DesignError, match="rate_limit must be positive"):
        es.Scenario("a", rate_limit=[-1.0])
    res = _design(0.01)
    with pytest.raises(DesignError, match="does not divide the cycle time"):
        run_sampled(res, dataclasses.replace(SC, sample_period=0.03))
    with pytest.raises(DesignError, match="saturation has 2 entries, u has 1"):
        run_sampled(res, dataclasses.replace(SC, saturation=([-1.0, -1.0], [1.0, 1.0])))


def test_off_when_asked():
    from esiac_sym.verify.verification import verify_scenario, verify_scenarios

    res = _design(0.01)
    vr = verify_scenarios(res, sil=None, scenarios=[dataclasses.replace(SC, iterations=2)], probes=False)
    assert all(r.sampled is None for r in vr.scenarios)  # without the compiled C in the loop: none

    rep = verify_scenario(res, dataclasses.replace(SC, iterations=2, sample_period=False), sampled=True,
                          probes=False)
    assert rep.sampled is None
    rep = verify_scenario(res, dataclasses.replace(SC, iterations=2), sampled=True, probes=False)
    assert rep.sampled is not None and rep.sampled.passed
    assert np.array_equal(rep.sampled.J.shape, (2,))
    # the report's figure of it: the runtime's u over cycles 0 and 1, as held between samples
    from esiac_sym.report.figures import scenario_figures

    assert rep.sampled.last_cycle == 1 and rep.sampled.u_first.shape == (rep.sampled.samples_per_cycle, 1)
    assert f"{SC.name}_sampled.png" in [name for name, _ in scenario_figures(rep)]


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_a_computation_delay_feeds_the_plant_the_torque_of_delay_samples_before(delay):
    """Each recorded state follows from the one before by the plant's RK4 step with the torque the runtime computed
    ``delay`` samples earlier (the cycle's first torque before that), evaluated here by CasADi, not by the C loop."""
    from esiac_sym.verify.closed_loop import build_closed_loop
    from esiac_sym.verify.targets.sampled import _plant_step

    res = _design(0.01)
    sc = dataclasses.replace(SC, iterations=2)
    r = run_sampled(res, sc, keep_samples=True, delay=delay)
    cl = build_closed_loop(res, sc)
    F = _plant_step(cl, r.T_s, r.substeps)
    worst, moved = 0.0, 0.0
    for k in range(2):
        for j in range(r.samples_per_cycle - 1):
            ua = r.U[k][max(j - delay, 0)]
            nxt = np.array(F(r.X[k][j], ua, j * r.T_s, k * 2.0)).ravel()
            worst = max(worst, float(np.max(np.abs(nxt - r.X[k][j + 1]))))
            if delay:  # the undelayed torque would have moved the state elsewhere
                other = np.array(F(r.X[k][j], r.U[k][j], j * r.T_s, k * 2.0)).ravel()
                moved = max(moved, float(np.max(np.abs(other - r.X[k][j + 1]))))
    assert worst < 1e-12
    assert delay == 0 or moved > 1e-6
    with pytest.raises(DesignError, match="delay must be an int of 0 to 8 samples"):
        run_sampled(res, sc, delay=9)


@pytest.mark.slow
def test_the_largest_sample_period_of_the_state_dependent_example_is_the_one_measured_independently():
    """Issue 29 measured, with a harness of its own around the same runtime: the state-dependent example's sampled
    loop tracks (J within 10 % of the continuous-time J) up to T_s = 155 us, and with one sample of delay up to
    73-80 us (diverging at its own 100 us). The bisection finds the limit between its last pass and first failure."""
    import os

    from esiac_sym.verify.targets.sampled import max_sample_period

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    mf = es.load_model_file(os.path.join(root, "examples", "manipulator_state_dependent.py"))
    res = es.design(mf.system, mf.design)
    sim = es.simulate(res, mf.design.scenarios[0], iterations=1, progress=False)
    lim0 = max_sample_period(res, mf.design.scenarios[0], delay=0, continuous=sim)
    lim1 = max_sample_period(res, mf.design.scenarios[0], delay=1, continuous=sim)
    assert 150e-6 <= lim0.T_s_max < lim0.T_s_fail <= 1.011 * lim0.T_s_max and lim0.T_s_fail < 165e-6
    assert 72e-6 <= lim1.T_s_max < lim1.T_s_fail <= 1.011 * lim1.T_s_max and lim1.T_s_fail < 82e-6
    assert lim0.J_difference <= 0.1 and lim1.J_difference <= 0.1
    assert any(T == 1e-4 and not ok for T, ok, _ in lim1.checked)  # the design's own period fails with a delay
