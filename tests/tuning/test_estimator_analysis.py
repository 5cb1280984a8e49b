"""The estimator analysis and tuning stage (issue 12): derivatives, identifiability, prediction, tuning.

Independent references: central differences of the cycle cost against CasADi's
sensitivities; the structure of eq. case2 (u sees ||Delta_hat|| only, so the
direction tangent to the circle through Delta is not identifiable) against the
input sensitivity Gram matrix; the averaged map's halving iteration against the
simulated learning run.
"""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest

import esiac_sym as es
from esiac_sym.tuning import CycleCost, analyse_estimator
from esiac_sym.tuning.identifiability import flat_at_delta
from esiac_sym.verify.simulate import simulate

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def examples():
    out = {}
    for key, f in (("tv", "manipulator_time_varying.py"), ("sd", "manipulator_state_dependent.py")):
        mf = es.load_model_file(os.path.join(ROOT, "examples", f))
        out[key] = (es.design(mf.system, mf.design), mf.design.scenarios)
    return out


def _central(J, d, h):
    n = d.size
    E = np.eye(n) * h
    g = np.array([(J(d + E[i]) - J(d - E[i])) / (2 * h) for i in range(n)])
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            H[i, j] = (J(d + E[i] + E[j]) - J(d + E[i] - E[j]) - J(d - E[i] + E[j]) + J(d - E[i] - E[j])) / (4 * h * h)
    return g, H


def test_ad_gradient_and_hessian_against_central_differences_case1(examples):
    res, scen = examples["tv"]
    cost = CycleCost(res, scen[0])
    assert cost.smooth
    d = np.array([0.3, 0.5])
    der = cost.derivatives(d, k=3)
    f = cost._ad_function()
    # the scenario's fixed-step RK4 is a smooth map of delta_hat: its central differences are round-off clean
    g, H = _central(lambda x: cost.J(x, 3), d, 1e-3)
    assert np.allclose(der.g, g, rtol=1e-6, atol=0)
    assert np.allclose(der.H, H, rtol=1e-6, atol=1e-9)
    # and the scenario's own integrator (RK4 at 0.01 s) gives the same J to its accuracy
    assert abs(der.J - float(f(d, 3 * cost.t_f)[0])) <= 1e-6 * der.J


def test_ad_against_central_differences_on_a_nonquadratic_smooth_law(examples):
    res, scen = examples["sd"]
    bl = next(s for s in scen if s.name == "boundary_layer")
    design = es.design(res.system, dataclasses.replace(res.spec, scenarios=(), **bl.variant))
    cost = CycleCost(design, bl)
    assert cost.smooth
    d = np.array([-0.5, -1.0])
    der = cost.derivatives(d)
    f = cost._ad_function()
    h = 1e-3
    g = np.array([(float(f(d + h * e, 0.0)[0]) - float(f(d - h * e, 0.0)[0])) / (2 * h) for e in np.eye(2)])
    # the Hessian by central differences of the AD gradient (adaptive CVODES: J itself is smooth only to its rtol)
    H = np.column_stack([(cost.value_and_gradient(d + h * e)[1] - cost.value_and_gradient(d - h * e)[1]) / (2 * h)
                         for e in np.eye(2)])
    assert np.allclose(der.g, g, rtol=1e-5)
    # the stiff |G|^2 loop: the differenced AD gradient itself is asymmetric by 3e-5 relative (CVODES steps)
    assert np.allclose(der.H, 0.5 * (H + H.T), rtol=1e-4, atol=1e-4 * np.max(np.abs(H)))


def test_state_dependent_eq_case2_direction_not_identifiable_and_minimum_not_at_delta(examples):
    res, scen = examples["sd"]
    an = analyse_estimator(res, scen[0])
    p = an.first
    assert np.allclose(p.delta, (-1.0, -3.0))
    assert len(p.unidentifiable) == 1
    tangent = np.array([3.0, -1.0]) / np.sqrt(10.0)  # perpendicular to Delta = (-1, -3)
    assert abs(abs(np.dot(p.unidentifiable[0], tangent)) - 1) < 1e-6
    assert not an.identifiable
    # the Filippov solution (set-valued integrator) slides from z(0) = 0 at the true Delta: J = 0 there and on a
    # whole region around it (the "~0 over the region ||Delta_hat|| >= 1"), so no strict minimum at Delta
    assert an.J0 == pytest.approx(0.011, rel=0.01)
    assert abs(p.derivatives.J) <= 1e-8 * an.J0 and abs(p.J_min) <= 1e-8 * an.J0
    assert flat_at_delta(an, p) and p.minimum_at_delta is False and p.distance > 0.05 * np.sqrt(10.0)
    assert any("not identifiable" in f for f in an.findings)
    assert any("J is flat at the true Delta" in f and "cost assumption" in f for f in an.findings)
    assert p.derivatives.method.startswith("central differences")


def test_certainty_equivalence_makes_delta_identifiable_with_its_minimum_at_delta(examples):
    res, scen = examples["sd"]
    unc = dataclasses.replace(res.spec.uncertainty, law="certainty_equivalence")
    sc = dataclasses.replace(scen[0], variant={"uncertainty": unc})
    design = es.design(res.system, dataclasses.replace(res.spec, scenarios=(), uncertainty=unc))
    an = analyse_estimator(design, sc)
    assert an.identifiable and an.smooth
    assert an.first.minimum_at_delta
    assert np.all(np.array(an.first.eigenvalues) > 0)


@pytest.mark.slow
def test_averaged_map_predicts_the_paper_time_varying_halving(examples):
    res, scen = examples["tv"]
    sc = dataclasses.replace(scen[0], iterations=260, sil=False)
    an = analyse_estimator(res, sc, minimize=False)
    sim = simulate(res, sc, progress=False)
    from esiac_sym.tuning.landscape import cycle_mean_delta

    true = np.array([cycle_mean_delta(sim.closed_loop, sim.tau, k) for k in range(sim.iterations)])
    err = np.linalg.norm(sim.delta_hat - true, axis=1)
    below = np.flatnonzero(err <= err[0] / 2)
    assert below.size, "the simulated error never halves"
    assert an.predicted_halving is not None
    assert abs(an.predicted_halving - below[0]) <= 0.3 * below[0]


@pytest.mark.slow
def test_averaged_map_and_simulation_agree_the_paper_state_dependent_estimate_does_not_halve(examples):
    """Table 2 under eq. case2: the map predicts no halving (parameter 1 climbs, J flat along the tangent)."""
    res, scen = examples["sd"]
    rep_sc = dataclasses.replace(scen[0], sil=False)
    an = analyse_estimator(res, rep_sc, minimize=False)
    assert an.predicted_halving is None
    assert an.averaged.climbs == (0,)
    sim = simulate(res, rep_sc, progress=False)
    err = np.linalg.norm(sim.delta_hat - np.array([-1.0, -3.0]), axis=1)
    assert np.min(err) > err[0] / 2


def test_spec_search_keeps_the_best_measured_and_its_own_prediction(monkeypatch):
    """The last tuning stage: seeded perturbations of the filtered ES's own numbers, kept only when the closed
    loop measures them better, with the averaged prediction of the spec kept (not of the one it replaced)."""
    from esiac_sym.tuning import tune

    start = es.FilteredMES(a=[0.1, 0.1], gamma=[2.0, 2.0], omega=[9.9, 9.7], t_f=4.0, h=0.5, l=0.25)
    target = np.array([0.05, 0.3])  # the "closed loop" of this test: error = distance of a from target

    def fake_check(design, scenario, spec, N, J_star, J0, level):
        e = float(np.linalg.norm(np.log(np.asarray(spec.a)) - np.log(target)))
        return e < 0.05, np.full(2 * N, e), np.full(2 * N, 1.0)

    monkeypatch.setattr(tune, "_check", fake_check)
    m0, e0, J = fake_check(None, None, start, 5, 0.0, 1.0, 0.1)

    def score(met, err):
        return (not met, float(np.max(err[5:])))

    tried = []
    found = tune._spec_search(None, None, (m0, e0, J, start, "old"), 5, 0.0, 1.0, 0.1, 60,
                              np.random.default_rng(13), score, tried, lambda s: ("env of", s.a))
    assert found is not None and len(tried) <= 60
    met, err, _, spec, env = found
    assert err[0] < e0[0] and env == ("env of", spec.a)  # better, and its own prediction
    assert 0.1 <= spec.h <= 1.9 and spec.l in (1.0, 0.5, 0.25, 0.1) and tuple(spec.omega) == (9.9, 9.7)
    again = tune._spec_search(None, None, (m0, e0, J, start, "old"), 5, 0.0, 1.0, 0.1, 60,
                              np.random.default_rng(13), score, [], lambda s: ("env of", s.a))
    assert again[3] == spec  # seeded: the same search every time
