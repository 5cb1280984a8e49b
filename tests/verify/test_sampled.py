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
