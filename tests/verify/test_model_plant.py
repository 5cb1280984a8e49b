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
    sc = dataclasses.replace(paper, plant=_heavier(), iterations=K, add_delta=True)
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
    sc = dataclasses.replace(paper, plant=plant, iterations=1, add_delta=True)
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
        sc = dataclasses.replace(paper, plant=plant, iterations=K, add_delta=True)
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


# -- the true plant is the uncertainty: the ISS check sees the plant's Delta b (issue 28) ------------------------------
def _probe(sim, sim_run):
    """The closed loop's probe at every sample of ``sim_run`` (as compute_metrics evaluates it)."""
    cl = sim.cl
    N, n, S = sim_run.X.shape
    X = sim_run.X.transpose(1, 0, 2).reshape(n, N * S)
    out = cl.probe.map(N * S)(X, np.tile(sim_run.tau, N)[None, :],
                              np.repeat(sim_run.delta_hat, S, axis=0).T, np.repeat(np.arange(N) * cl.t_f, S)[None, :])
    return {nm: np.array(v) for nm, v in zip(cl.probe.name_out(), out)}, X


@pytest.mark.parametrize("add_delta", [False, True])
def test_delta_b_of_a_true_plant_is_its_difference_from_the_design_model(tv, add_delta):
    """By hand for the arm (y = q, r = 2): Delta b = q'' of the true plant minus q'' of the design model under the
    same u, and nothing else (the plant is the uncertainty), or with the scenario's modelled Delta(t) on top when
    ``add_delta``. Before, eq. general used the modelled Delta(t) alone and differed from the chain rule through the
    plant by 6.3 (relative) in the URDF example's mismatch scenario."""
    res, paper = tv
    plant = _heavier()
    sim = Simulator(res, dataclasses.replace(paper, plant=plant, iterations=2, add_delta=add_delta))
    run = sim.run(2, False)
    o, X = _probe(sim, run)
    sysm = res.system
    u_s = ca.SX.sym("u", 2)
    design_qdd = ca.Function("d", [sysm.x, u_s], [(sysm.f + ca.mtimes(sysm.g, u_s))[2:]])
    true_qdd = ca.Function("t", [plant.x, u_s], [(plant.f + ca.mtimes(plant.g, u_s))[2:]])
    tau = np.tile(run.tau, run.X.shape[0])
    t0 = np.repeat(np.arange(run.X.shape[0]) * sim.cl.t_f, run.X.shape[2])
    dtrue = np.array(sim.cl.delta_true.map(tau.size)(t0 + tau))
    want = np.array(true_qdd.map(X.shape[1])(X, o["u"])) - np.array(design_qdd.map(X.shape[1])(X, o["u"]))
    np.testing.assert_allclose(o["delta_b"], want + dtrue if add_delta else want, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(want)) > 0.1 and np.max(np.abs(dtrue)) > 0.8  # both parts are there to tell apart
    m = verify_scenarios(res, scenarios=[dataclasses.replace(paper, plant=plant, iterations=2, add_delta=add_delta)],
                         probes=False).scenarios[0].metrics
    assert m.vdot_consistency < 1e-9, m.vdot_consistency  # eq. general is the plant's dV/dt now
    assert m.unmodelled_fraction == 0.0  # Case 1 models any m-vector Delta b


def test_a_structure_that_does_not_model_the_plant_says_how_much_and_keeps_its_bound(designs):
    """The state-dependent example with a scalar structure (Delta b = D G(q), one parameter) against a heavier arm:
    the mass changes the inertia and Coriolis terms too, and a scalar D cannot match a Delta b that is not along
    G. The rest is measured, the bound with it holds at every sample (a theorem: the test checks its
    implementation), and without it the bound would fail. (The example's own diagonal structure with L = G models
    any Delta b where G has no zero entry.)"""
    base = designs["state_dependent"]
    spec = dataclasses.replace(base.spec, uncertainty=dataclasses.replace(base.spec.uncertainty, structure="scalar"),
                               mes=es.DiscreteMES(a=[0.1], omega=[7.4], t_f=base.spec.mes.t_f))
    res = es.design(base.system, spec)
    paper = dataclasses.replace(res.spec.scenarios[0], delta=(0.5,))
    sc = dataclasses.replace(paper, plant=_heavier(), iterations=1)
    sim = Simulator(res, sc)
    run = sim.run(1, False)
    o, X = _probe(sim, run)
    rest = o["unmodelled"].ravel()
    # by hand: the scalar least-squares fit D = L' db / |L|^2 and the rest db - D L, L = G(q) of the design
    L = np.array(ca.Function("L", [res.system.x], [res.spec.uncertainty.L]).map(X.shape[1])(X))
    db = o["delta_b"]
    D = np.sum(L * db, axis=0) / np.sum(L * L, axis=0)
    np.testing.assert_allclose(rest, np.linalg.norm(db - D * L, axis=0), rtol=1e-8, atol=1e-10)
    assert np.max(rest) / np.max(np.linalg.norm(db, axis=0)) > 0.01
    margin = o["bound"].ravel() - o["vdot"].ravel()
    assert np.min(margin / np.maximum(1.0, np.abs(o["vdot"].ravel()))) > -1e-9
    vr = verify_scenarios(res, scenarios=[sc], probes=False)
    m = vr.scenarios[0].metrics
    assert 0.01 < m.unmodelled_fraction <= 1.0
    assert m.vdot_consistency < 1e-6
    assert "The declared structure models all but" in report_markdown(vr)
    assert report_record(vr)["scenarios"][0]["iss"]["unmodelled_fraction"] == m.unmodelled_fraction


def test_add_delta_is_a_bool_and_reported_with_a_plant():
    with pytest.raises(DesignError, match=r"^scenario s: add_delta must be True or False, got 1$"):
        es.Scenario("s", delta=[1.0], plant=_heavier(), add_delta=1)
    assert es.Scenario("s", delta=[1.0], plant=_heavier()).to_dict()["add_delta"] is False
    assert "add_delta" not in es.Scenario("s", delta=[1.0]).to_dict()
