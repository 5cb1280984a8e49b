"""``Scenario(plant=System)``: a true plant that is not the design model (model mismatch).

Checked against what does not share the scenario's code path: a campaign sample with the same link
parameters (the campaign's fused RK4 cycle, built with the parameters as symbols), an RK4 written out here
with the true plant's own ``f``, ``g`` and the matched uncertainty ``[0; Delta(t)]`` derived by hand for the
manipulator (``g A^-1 Delta = [0; H^-1 H Delta]``), and the default run bit for bit when the plant is the
design model under another name.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.errors import DesignError
from esiac_sym.report.markdown import report_markdown
from esiac_sym.report.record import report_record
from esiac_sym.verify.campaigns.sample import CampaignRunner
from esiac_sym.verify.plants.mujoco import MuJoCoPlant
from esiac_sym.verify.plants.model_plant import plant_info, same_expressions, true_plant
from esiac_sym.verify.verification import check_scenarios, verify_scenarios
from esiac_sym.verify.targets.sampled import run_sampled
from esiac_sym.verify.simulate import Simulator

K = 3


@pytest.fixture(scope="module")
def tv(designs):
    res = designs["time_varying"]
    paper = next(s for s in res.spec.scenarios if s.name == "paper")
    return res, paper


def _heavier(name="heavier"):
    return es.library.uniform_rod_arm(m2=6.0, name=name)  # the design's paper gravity, link 2 of 6 kg


def test_a_plant_with_other_parameters_runs_as_the_campaign_sample_with_those_parameters(tv):
    res, paper = tv
    sc = dataclasses.replace(paper, plant=_heavier(), iterations=K)
    J = Simulator(res, sc).run(K, False).J
    camp = es.Campaign(name="heavier", scenario="paper", samples=1, plant=es.library.uniform_rod_arm,
                       vary={"plant.m2": es.Choice([6.0])})
    runner = CampaignRunner(dataclasses.replace(res, spec=dataclasses.replace(res.spec, scenarios=(
        dataclasses.replace(paper, iterations=K),))), camp)
    Jc = np.array(runner.run(0).record["J"])
    assert Jc.size == K
    np.testing.assert_allclose(J, Jc, rtol=1e-9, atol=0)
    J0 = Simulator(res, dataclasses.replace(paper, iterations=K)).run(K, False).J
    assert np.min(np.abs(J - J0) / J0) > 1e-2  # the heavier arm is another plant


def test_the_true_plant_is_integrated_with_its_own_matched_uncertainty(tv):
    """One cycle by RK4 written out here: xdot = f_p + g_p u + [0; Delta(t)] with the heavier arm's f_p, g_p."""
    res, paper = tv
    plant = _heavier()
    sc = dataclasses.replace(paper, plant=plant, iterations=1)
    sim = Simulator(res, sc)
    X, J, _ = sim.cycle(0, np.zeros(2))
    t = ca.SX.sym("t")
    yd = res.reference.generator(t)
    xs = plant.x
    dtrue = ca.vertcat(1 - 0.14 * ca.sin(0.01 * t), 1 - 0.12 * ca.cos(0.01 * t))  # eq. time-varying, k = 0
    ctrl = res.controller.controller(xs, yd, ca.DM.zeros(2))
    rhs = ca.Function("rhs", [xs, t], [ca.vertcat(plant.f + ca.mtimes(plant.g, ctrl) + ca.vertcat(0, 0, dtrue),
                                                  res.cost_integrand(xs, yd))])
    x, q, h = np.array(sim.cl.x0), 0.0, 0.01
    for i in range(400):
        ti = i * h
        k1 = np.array(rhs(x, ti)).ravel()
        k2 = np.array(rhs(x + h / 2 * k1[:4], ti + h / 2)).ravel()
        k3 = np.array(rhs(x + h / 2 * k2[:4], ti + h / 2)).ravel()
        k4 = np.array(rhs(x + h * k3[:4], ti + h)).ravel()
        step = h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x, q = x + step[:4], q + step[4]
    assert abs(J - q) <= 1e-10 * q
    assert np.max(np.abs(X[:, -1] - x)) < 1e-10


def test_a_plant_with_the_design_models_expressions_is_the_design_model(tv):
    res, paper = tv
    base = Simulator(res, dataclasses.replace(paper, iterations=K)).run(K, False)
    for plant in (res.system, es.library.two_link_manipulator(name="copy").system):
        sc = dataclasses.replace(paper, plant=plant, iterations=K)
        assert true_plant(res, sc) is None and same_expressions(plant, res.system)
        assert plant_info(res, sc).same_as_design
        run = Simulator(res, sc).run(K, False)
        assert np.array_equal(run.J, base.J) and np.array_equal(run.X, base.X)
    assert not same_expressions(_heavier(), res.system)


def _renamed(**names):
    return dataclasses.replace(es.library.two_link_manipulator().system, **names)


@pytest.mark.parametrize("plant, match", [
    (lambda: es.library.planar_manipulator(3).system, r"scenario paper: plant \w+ has 6 states but the design model "
                                                      r"manipulator_time_varying has 4"),
    (lambda: _renamed(state_names=("a", "b", "c", "d")), r"plant manipulator has state names a, b, c, d but the design "
                                                         r"model manipulator_time_varying has q1, q2, dq1, dq2"),
    (lambda: _renamed(input_names=("u1", "u2")), r"has input names u1, u2 but the design model"),
    (lambda: _renamed(output_names=("y1", "y2")), r"has output names y1, y2 but"),
])
def test_a_plant_that_does_not_fit_the_design_is_a_one_line_error(tv, plant, match):
    res, paper = tv
    sc = dataclasses.replace(paper, plant=plant())
    with pytest.raises(DesignError, match=match) as err:
        check_scenarios(res, [sc])
    assert "\n" not in str(err.value)


def test_a_plant_that_is_not_a_model_is_refused_where_it_is_given(tmp_path):
    with pytest.raises(DesignError, match=r"scenario s: plant must be None \(the design model\), an es.System or an "
                                          r"es.MuJoCoPlant, got int"):
        es.Scenario("s", plant=3)
    urdf = tmp_path / "arm.urdf"
    urdf.write_text("<robot name='r'/>")
    with pytest.raises(DesignError, match="a MuJoCo plant runs against the sampled run; sample_period cannot be "
                                          "False"):
        es.Scenario("s", plant=MuJoCoPlant(str(urdf)), sample_period=False)


def test_the_sampled_run_integrates_the_true_plant(tv):
    res, paper = tv
    sc = dataclasses.replace(paper, plant=_heavier(), iterations=2)
    cont = Simulator(res, sc).run(2, False)
    sm = run_sampled(res, sc, cont, iterations=2)
    base = dataclasses.replace(paper, iterations=2)
    sm0 = run_sampled(res, base, Simulator(res, base).run(2, False), iterations=2)
    assert np.max(np.abs(sm.J - cont.J) / cont.J) < 1e-2  # sampling: a few 1e-3 (as for the design model)
    assert np.min(np.abs(sm.J - sm0.J) / sm0.J) > 1e-2


def test_the_report_names_the_plant_only_when_the_scenario_has_one(tv):
    res, paper = tv
    assert "plant" not in paper.to_dict()
    sc = dataclasses.replace(paper, name="heavier_arm", plant=_heavier(), iterations=2)
    vr = verify_scenarios(res, scenarios=[dataclasses.replace(paper, iterations=2), sc], probes=False)
    rec = report_record(vr)
    first, second = rec["scenarios"]
    assert "plant" not in first and "plant" not in first["scenario"]
    assert second["scenario"]["plant"] == {"kind": "System", "name": "heavier", "n": 4, "p": 2, "m": 2}
    assert second["plant"]["kind"] == "system" and not second["plant"]["same_as_design"]
    assert second["plant"]["difference"] > 0.1
    md = report_markdown(vr)
    assert md.count("- plant: System heavier, not the design model (model mismatch)") == 1
