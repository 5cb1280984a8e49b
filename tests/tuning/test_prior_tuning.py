"""Estimators over a prior range (issue 28): the decaying dither, the regularized Newton ES, the estimate's centre,
the estimator's divergence named, and the filtered ES tuned over plants drawn from the prior.

Independent references: a NumPy transcription of the filtered ES recursion with the decaying dither, a quadratic
cost on which the literature's Riccati filter is driven to divergence and the regularized step is not, the
estimator's own state (the centre against the dither removed from its output), and re-simulation of the tuner's
proposal on the plants it reports.
"""

import dataclasses
import math

import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.errors import DesignError
from esiac_sym.synthesis.estimator.mes import estimate_centre, parametric_step
from esiac_sym.tuning.prior import prior_plants, tune_over_prior
from esiac_sym.verify.simulate import Simulator, simulate
from systems import payload_arm



def _filtered_numpy(Js, a, gamma, w, t_f, h, lp, d0, rho, f):
    """The filtered ES with the decaying dither, from its docstring's equations, in NumPy."""
    th, xi, jf, out = d0, 0.0, 0.0, []
    for k, J in enumerate(Js):
        jk = J if k == 0 else jf
        eta = J - jk
        jf = jk + h * eta
        c_k = f + (1 - f) * rho ** k
        xi = xi + lp * (eta * math.sin(w * t_f * k) / c_k - xi)
        th = th - gamma * xi
        c_next = f + (1 - f) * rho ** (k + 1)
        out.append((th, th + a * c_next * math.sin(w * t_f * (k + 1))))
    return out


def test_the_decaying_dither_is_the_recursion_and_a_constant_one_is_unchanged():
    spec = dict(a=[0.2], gamma=[0.7], omega=[9.9], t_f=4.0, h=0.5, l=0.5, delta0=[1.0])
    m = es.build_mes(es.FilteredMES(decay=0.8, decay_floor=0.2, **spec), 1)
    Js = [1.0, 0.7, 1.3, 0.4, 0.9, 0.2]
    ref = _filtered_numpy(Js, 0.2, 0.7, 9.9, 4.0, 0.5, 0.5, 1.0, 0.8, 0.2)
    st = m.initial_state
    for k, J in enumerate(Js):
        st, d = m.step(k, J, st)
        assert abs(float(st[0]) - ref[k][0]) < 1e-14 and abs(float(d) - ref[k][1]) < 1e-14
    # with a constant J nothing is learnt: D^ - th is the dither alone, a (f + (1 - f) rho^(k+1)) sin(theta (k+1))
    st = m.initial_state
    for k in range(60):
        st, d = m.step(k, 1.0, st)
        want = 0.2 * (0.2 + 0.8 * 0.8 ** (k + 1)) * math.sin(9.9 * 4.0 * (k + 1))
        assert abs(float(d) - float(st[0]) - want) < 1e-15
    # decay = 1 is the filtered ES of the literature, bit for bit
    m1, m0 = es.build_mes(es.FilteredMES(decay=1.0, **spec), 1), es.build_mes(es.FilteredMES(**spec), 1)
    s1, s0 = m1.initial_state, m0.initial_state
    for k, J in enumerate(Js):
        (s1, d1), (s0, d0) = m1.step(k, J, s1), m0.step(k, J, s0)
        assert float(d1) == float(d0)
    assert "decay" not in dict(m0.params) and dict(m.params)["decay"] == (0.8,)


@pytest.mark.parametrize("spec", [
    es.FilteredMES(a=[0.2, 0.1], gamma=[0.7, 0.3], omega=[9.9, 12.3], t_f=4.0, l=0.5, decay=0.9, normalized=0.01,
                   bounds=([-1, -1], [1, 1])),
    es.NewtonMES(a=[0.2, 0.1], gamma=0.5, omega=[9.9, 12.3], t_f=4.0, l=0.5, decay=0.9, regularization=0.1,
                 max_step=[0.05, 0.1]),
    es.FilteredMES(a=[0.2, 0.1], gamma=[70.0, 30.0], omega=[9.9, 12.3], t_f=4.0, l=0.5, decay=0.9,
                   max_step=[0.05, 0.1]),
    es.FilteredMES(a=[0.2, 0.1], gamma=[0.3, 0.2], omega=[9.9, 12.3], t_f=4.0, l=0.5, decay=0.9,
                   curvature=([[0.0, 1.0, 2.0], [-1.0, 1.0, 3.0]], [[0.5, 0.2, 0.1], [2.0, 1.0, 1.5]])),
])
def test_the_runtime_step_with_its_constants_as_input_is_the_same_step(spec):
    """The compiled runtime's step (constants read from p) computes what the design's step computes."""
    m = es.build_mes(spec, 2)
    ps = parametric_step(m)
    s1 = s2 = m.initial_state
    rng = np.random.default_rng(4)
    for k in range(8):
        J = float(rng.uniform(0.1, 2.0))
        s1, d1 = m.step(k, J, s1)
        s2, d2 = ps.function(k, J, s2, ps.values)
        np.testing.assert_allclose(np.array(d1), np.array(d2), rtol=1e-13, atol=1e-15)
        np.testing.assert_allclose(np.array(s1), np.array(s2), rtol=1e-13, atol=1e-15)
    if spec.max_step is not None:  # the trust box, shrinking with the dither: |th(k+1) - th(k)| <= max_step c_(k+1)
        st, steps = m.initial_state, []
        for k in range(12):
            nxt, _ = m.step(k, float(rng.uniform(0.1, 2.0)), st)
            c = 0.1 + 0.9 * 0.9 ** (k + 1)
            steps.append(np.abs(np.array(nxt).ravel()[:2] - np.array(st).ravel()[:2]) / (np.array(spec.max_step) * c))
            st = nxt
        assert np.max(steps) <= 1 + 1e-12 and np.max(steps) > 0.99  # reached: the box acts


def _run_quadratic(m, c, star, N):
    """``N`` cycles on ``J(d) = c |d - star|^2`` (the certainty-equivalence cost's shape): centres and steps."""
    st = m.initial_state
    d = np.asarray(m.initial_delta_hat, float)
    n = m.n_params
    centres = [np.asarray(st[:n], float)]
    for k in range(N):
        J = c * float(np.sum((d - star) ** 2))
        st, dn = m.step(k, J, st)
        st = np.array(st).ravel()
        d = np.array(dn).ravel()
        centres.append(st[:n])
    return np.array(centres)


def test_the_regularized_newton_step_does_not_diverge_where_the_riccati_filter_does():
    """The literature's Newton ES with its Riccati filter started at a wrong inverse Hessian blows up on a steep
    quadratic (the Hessian estimate is not yet positive); the regularized step in a trust box stays bounded,
    moves at most max_step per cycle and converges."""
    common = dict(a=[0.1], gamma=0.2, omega=[9.9], t_f=4.0, l=0.5, delta0=[0.0])
    star = np.array([1.0])
    with np.errstate(over="ignore", invalid="ignore"):
        riccati = _run_quadratic(es.build_mes(es.NewtonMES(r=0.5, Gamma0=[[50.0]], **common), 1), 40.0, star, 40)
    assert not np.all(np.isfinite(riccati)) or np.max(np.abs(riccati)) > 1e3
    # eps = 10 against the true Hessian 80: an eighth of it
    reg = es.build_mes(es.NewtonMES(regularization=10.0, max_step=[0.2], **common), 1)
    c = _run_quadratic(reg, 40.0, star, 60)
    assert np.all(np.isfinite(c)) and np.max(np.abs(np.diff(c[:, 0]))) <= 0.2 + 1e-12
    assert np.max(np.abs(c[40:, 0] - 1.0)) < 0.05


def test_the_centre_is_the_estimators_state_and_clipped_rows_are_unknown():
    m = es.build_mes(es.FilteredMES(a=[0.3], gamma=[5.0], omega=[9.9], t_f=4.0, decay=0.8, bounds=([-0.5], [0.5]),
                                    delta0=[0.2]), 1)
    st, D, S = m.initial_state, [m.initial_delta_hat], [m.initial_state]
    for k in range(10):
        st, d = m.step(k, 1.0 + (k % 3), st)
        D.append(np.array(d).ravel())
        S.append(np.array(st).ravel())
    c = estimate_centre(m, np.array(D))
    th, dh = np.array(S)[:, 0], np.array(D)[:, 0]
    clipped = (dh <= -0.5) | (dh >= 0.5)
    assert clipped.any() and (~clipped).sum() >= 3
    np.testing.assert_allclose(c[~clipped, 0], th[~clipped], atol=1e-14)
    assert np.all(np.isnan(c[clipped, 0]))
    assert estimate_centre(es.build_mes(es.DiscreteMESGen(alpha=[0.1], kappa=[0.1], omega=[9.9], t_f=4.0), 1),
                           np.zeros((3, 1))) is None


def test_plants_drawn_from_the_prior_are_stratified():
    p = prior_plants([0.0], [5.0], 5)
    np.testing.assert_allclose(p[:, 0], [0.5, 1.5, 2.5, 3.5, 4.5])
    q = prior_plants([0.0, -1.0], [1.0, 1.0], 4, seed=3)
    for i, (lo, hi) in enumerate(((0.0, 1.0), (-1.0, 1.0))):  # a Latin hypercube: one plant per stratum
        np.testing.assert_allclose(np.sort(q[:, i]), lo + (hi - lo) * (np.arange(4) + 0.5) / 4)
    with pytest.raises(DesignError, match="plants must be a positive int"):
        prior_plants([0.0], [1.0], 0)


@pytest.fixture(scope="module")
def arm():
    return payload_arm(es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=4.0, l=0.5, delta0=[1.5]), delta=2.7,
                       step=0.02)


def test_tuning_over_the_prior_reports_what_its_proposal_does_on_each_plant(arm):
    """The proposal is judged on plants drawn from the prior (not the scenario's 2.7 kg), stays in the prior's
    box, and what it reports per plant is what a re-simulation of the proposal measures."""
    pt = tune_over_prior(arm, arm.spec.scenarios[0], iterations=8, horizon=12, plants=3, runs=24, robust=())
    assert pt.feasible and pt.runs <= 24
    np.testing.assert_allclose([p[0] for p in pt.plants], [0.5, 1.5, 2.5])
    assert pt.spec.bounds == ((0.0,), (3.0,)) and tuple(pt.spec.delta0) == (1.5,) and pt.spec.decay < 1
    assert "over the prior" in pt.lines()[0] and pt.to_dict()["plants"] == [[0.5], [1.5], [2.5]]
    d = dataclasses.replace(arm.spec, scenarios=(), mes=pt.spec)
    tuned = es.design(arm.system, d, reuse=arm)
    compared = 0
    for theta, meas in zip(pt.plants, pt.measured):
        if not np.all(np.isfinite(meas)):
            continue  # a plant the search stopped before (worse than the best already)
        compared += 1
        sc = dataclasses.replace(arm.spec.scenarios[0], delta=list(theta), iterations=12)
        r = simulate(tuned, sc, progress=False)
        err = np.max(np.abs(r.mes_state[8:12, 0] - theta[0]))
        assert abs(err - meas[2]) <= 1e-9 * max(1.0, err)
    assert compared == 3
    with pytest.raises(DesignError, match="needs a design of es.PhysicalParameters"):
        nominal = es.design(arm.system, dataclasses.replace(arm.spec, uncertainty=es.Case1(), mes=None))
        tune_over_prior(nominal, arm.spec.scenarios[0])


def test_a_diverging_estimator_is_named_in_the_fault(arm):
    """A cycle that fails with an estimate 1e3 times its scale blames the estimator, not the loop or the cost."""
    sim = Simulator(arm, arm.spec.scenarios[0])
    hint = sim._estimator_diverged(3, np.array([1e7]), [np.array([1.5]), np.array([40.0]), np.array([9e4])])
    assert hint.startswith("the estimator diverged, not the loop: the MES filtered_es")
    assert "1e+07" in hint and "NewtonMES(regularization" in hint
    assert sim._estimator_diverged(3, np.array([3.0]), [np.array([1.5])]) == ""


def test_the_averaged_map_of_the_polyak_step_predicts_its_simulation():
    """The normalized (Polyak) step's own averaged map (not the gradient step's) against the estimator run on a
    quadratic cost: it halves the error within 3 iterations of when the run's centre does, and both are below
    10 % of the start by iteration 15 (the gradient step's map predicted 'never' for the Panda payload's)."""
    from esiac_sym.synthesis.estimator.averaging import _halving, averaged_map

    for c in (0.005, 0.01):
        m = es.build_mes(es.FilteredMES(a=[0.4], gamma=[0.5], omega=[9.9], t_f=4.0, h=0.5, l=0.5, delta0=[2.5],
                                        normalized=0.0007318, decay=0.85), 1)
        centre = np.abs(_run_quadratic(m, c, np.array([0.5]), 30)[:, 0] - 0.5)
        avg = averaged_map(m)
        pred = avg.predict(np.array([[2 * c]]), np.array([2.0]), 30)
        assert "Polyak" in avg.derivation and "nonlinear" in avg.derivation
        assert abs(_halving(pred) - _halving(centre)) <= 3
        assert pred[15] < 0.2 and centre[15] < 0.2


def test_the_newton_step_on_the_models_curvature_does_not_see_the_scale_of_the_cost():
    """With the table equal to the cost's curvature, the iterates on J and on 15 J are the same (the step divides
    the gradient estimate by the curvature), and the centre's error contracts at the rate gamma asks for; the
    averaged map predicts the run's halving within 3 iterations."""
    from esiac_sym.synthesis.estimator.averaging import _halving, averaged_map

    runs = []
    for c in (0.002, 0.03):
        m = es.build_mes(es.FilteredMES(a=[0.4], gamma=[0.3], omega=[9.9], t_f=4.0, l=0.5, delta0=[2.5], decay=0.9,
                                        curvature=([0.0, 5.0], [2 * c, 2 * c])), 1)
        runs.append(np.abs(_run_quadratic(m, c, np.array([0.5]), 30)[:, 0] - 0.5))
        pred = averaged_map(m).predict(np.array([[2 * c]]), np.array([2.0]), 30)
        assert abs(_halving(pred) - _halving(runs[-1])) <= 3
    np.testing.assert_allclose(runs[0], runs[1], rtol=1e-9, atol=1e-12)
    assert runs[0][0] == 2.0 and np.max(runs[0][15:]) < 0.05  # 2 kg of error to under 2.5 % of it by iteration 15
    # the table is interpolated at the centre: a table half the curvature doubles the first step
    m2 = es.build_mes(es.FilteredMES(a=[0.4], gamma=[0.3], omega=[9.9], t_f=4.0, l=0.5, delta0=[2.5], decay=0.9,
                                     curvature=([0.0, 5.0], [0.002, 0.002])), 1)
    half = np.abs(_run_quadratic(m2, 0.002, np.array([0.5]), 3)[:, 0] - 0.5)
    np.testing.assert_allclose(2.0 - half[2], 2 * (2.0 - runs[0][2]), rtol=1e-9)


@pytest.mark.parametrize("kw, match", [
    (dict(curvature=([0.0, 1.0], [0.1, 0.2]), normalized=0.01), "two steps: give one"),
    (dict(curvature=([1.0, 0.0], [0.1, 0.2])), "points must be finite and increasing"),
    (dict(curvature=([0.0, 1.0], [0.1, -0.2])), "values finite and positive"),
    (dict(curvature=([0.0, 1.0], [0.1])), "must both be 1 rows"),
    (dict(decay=1.5), "decay = 1.5"),
    (dict(max_step=[0.0]), "max_step_1 = 0 must be positive"),
])
def test_bad_estimator_options_are_one_line_errors(kw, match):
    with pytest.raises(DesignError, match=match):
        es.FilteredMES(a=[0.1], gamma=[0.3], omega=[9.9], t_f=4.0, **kw)


def test_the_tuners_mujoco_check_runs_the_proposal_on_every_plant_and_agrees_with_the_casadi_twin():
    """mujoco=True: the proposal in MuJoCo on each plant drawn from the prior (the scenario's MuJoCoPlant carrying
    that plant's payload); its centre errors are those of the CasADi runs of the design model at the same masses,
    a second engine, to the models' difference (MuJoCo keeps the URDF's joint damping)."""
    pytest.importorskip("mujoco")
    import os

    urdf = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "examples",
                        "urdf", "two_link_arm.urdf")
    res = payload_arm(es.FilteredMES(a=[0.05], gamma=[1.0], omega=[9.9], t_f=4.0, l=0.5, delta0=[1.5]), delta=2.7,
                      step=0.002)
    plant = es.MuJoCoPlant(urdf, payload=es.library.Payload("link2", mass=2.7, offset=(1.0, 0.0, 0.0)),
                           gravity=(0, -9.8, 0))
    sc = dataclasses.replace(res.spec.scenarios[0], plant=plant)
    pt = tune_over_prior(res, sc, iterations=4, horizon=6, plants=2, runs=8, robust=(), mujoco=True)
    assert len(pt.mujoco) == 2 and all(np.all(np.isfinite(m)) for m in pt.mujoco)
    for cas, mj in zip(pt.measured, pt.mujoco):
        if np.all(np.isfinite(cas)):
            assert abs(mj[2] - cas[2]) <= 0.003  # kg (measured: 3e-4 and 7e-5)
    assert any("in MuJoCo" in line for line in pt.lines()) and len(pt.to_dict()["mujoco"]) == 2


def test_the_tuned_scenarios_criteria_are_the_tolerance_the_tuner_judged_by(arm):
    """A light payload's tolerance is the floor (1 % of the 3 kg width = 0.03 kg), not 5 % of its mass; the
    criterion, on the dithered estimate, adds the dither's amplitude at iteration N."""
    pt = tune_over_prior(arm, arm.spec.scenarios[0], iterations=4, horizon=6, plants=2, runs=4, robust=())
    sp = pt.spec
    dither = sp.a[0] * (sp.decay_floor + (1 - sp.decay_floor) * sp.decay ** 4)
    est = [c for c in pt.criteria(0.2) if type(c).__name__ == "EstimateError"][0]
    assert abs(est.value - (0.03 + dither)) < 1e-12 and pt.floor_abs == pytest.approx(0.03)
    est = [c for c in pt.criteria(2.0) if type(c).__name__ == "EstimateError"][0]
    assert abs(est.value - (0.1 + dither)) < 1e-12
