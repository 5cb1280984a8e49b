"""Sec. 5.1-5.2 of the paper: the two-link manipulator with a state-dependent uncertainty.

Plant: q'' = H^-1 tau - H^-1 (C q' + G) + Delta b(q), Delta b = diag(D1, D2) G(q)
(eq. robot_case2), true (D1, D2) = (-1, -3). Controller: eq. case2 of Sec. 3 with
L = G; MES: eq. esa with Table 2; cost eq. cost with Q1 = Q2 = 5; gains K = 1.
"""

import casadi as ca

import esiac_sym as es

arm = es.library.two_link_manipulator(name="manipulator_state_dependent")
system = arm.system

t = ca.SX.sym("t")
q_d = 1 / (1 + ca.exp(-t))  # Sec. 5: q_id(t) = 1 / (1 + exp(-t)), i = 1, 2

# Verification scenarios (esiac-design --verify). The true Delta = diag(-1, -3) (Sec. 5.2), Delta b = Delta G(q).
# The paper does not state x0: every cycle starts on the reference (z(0) = 0), so J measures only the uncertainty;
# "at_rest" shows the other common choice. Claims are Sec. 5.2's, checked literally; the neighbourhood of
# (-1, -3) is taken as 20 % of |Delta| = 3.16, i.e. 0.63.
CLAIMS = [
    es.Claim("J starts at an initial value around 6", es.InitialCost(6.0, rtol=0.25), source="Sec. 5.2, Fig. 2"),
    es.Claim("J decreases below 0.5 within 100 iterations", es.CostBelow(0.5, within=100), source="Sec. 5.2, Fig. 2"),
    es.Claim("the estimates converge to a neighbourhood of the true (-1, -3)", es.EstimateError(0.63, window=10),
             source="Sec. 5.2, Fig. 3"),
]
CRITERIA = [es.ISSMargin(), es.CostBounded(1.5), es.CostDecrease(1.0, window=10)]
SCENARIOS = [
    es.Scenario("paper", kind="faithful", delta=(-1.0, -3.0), x0="reference", iterations=100,
                criteria=CRITERIA, claims=CLAIMS,
                description="Table 2 and eq. robot_case2 as stated, the exact sign of eq. case2 (integrated as the "
                            "set-valued Sgn: the Filippov solution, no numerical chattering); x0 on the reference."),
    es.Scenario("at_rest", kind="sensitivity", delta=(-1.0, -3.0), x0=(0.0, 0.0, 0.0, 0.0), iterations=100,
                criteria=CRITERIA, claims=CLAIMS, sample_period=5e-5,
                description="As `paper` but every cycle starts at rest at q = 0 (the paper does not state x0). "
                            "The runtime runs sampled at 50 us here: from rest the tracking errors are large and "
                            "at the design's 100 us the sampled loop diverges in the first cycle."),
    es.Scenario("boundary_layer", kind="improvement", delta=(-1.0, -3.0), x0="reference", iterations=100,
                variant={"switching": es.BoundaryLayer(1e-3)}, criteria=CRITERIA,
                description="Not the paper's law: sign replaced by tanh(s / 1e-3) (smooth, so the adaptive BDF "
                            "integrates it; a sampled implementation does not chatter either); the ISS bound gains the "
                            "layer's term."),
    # Beyond the paper: `esiac-design examples/manipulator_state_dependent.py --tune-mes --tune-form filtered_es`
    # finds delta_hat not identifiable under eq. case2, switches to the certainty-equivalence law and proposes:
    es.Scenario("tuned_ce", kind="improvement", delta=(-1.0, -3.0), x0="reference", iterations=40,
                variant={"uncertainty": es.StateDependent(L=arm.G, structure="diagonal", law="certainty_equivalence"),
                         "mes": es.FilteredMES(a=[0.02071, 0.1423], gamma=[109.4, 921.3], omega=[9.9, 9.7], t_f=4.0,
                                               h=0.5, l=1.0)},
                criteria=[es.ISSMargin(), es.CostDecrease(2.0, window=10)],
                description="Not the paper's law: certainty equivalence, u_r = -A^-1 (Delta_hat G + w ||G||^2) "
                            "(ISS bound -|z|^2 + |e_Delta|^2 / 2), under which J depends on each entry of delta_hat, "
                            "with the filtered ES (Krstic and Wang 2000) --tune-mes proposes. It misses the tuner's "
                            "target (10 % of |Delta| = 0.316 from iteration 20): the cost's Hessian at Delta is "
                            "ill-conditioned (eigenvalues 0.021 and 0.00045: D2 acts through the small gravity torque "
                            "of link 2), and the gain the slow direction needs amplifies the washout's response to "
                            "the falling J."),
]

# Robustness (esiac-design examples/manipulator_state_dependent.py --campaign): eq. case2's controller and Table 2's
# MES on arms whose link masses and lengths are +-20 % off the design model (es.library.uniform_rod_arm: uniform
# rods, Table 1 at its defaults), with another true Delta (+-20 % around (-1, -3)) and x0 up to 0.05 off the
# reference. Each sample integrates the exact sign (0.25 s per sample), so CI runs 32; `--samples 2000 --dask
# SCHEDULER` runs a large one.
CAMPAIGNS = [
    es.Campaign(name="robustness", scenario="paper", samples=32, seed=2026, plant=es.library.uniform_rod_arm,
                vary={"plant.m1": es.Uniform(8.0, 12.0), "plant.m2": es.Uniform(4.0, 6.0),
                      "plant.l1": es.Uniform(0.8, 1.2), "plant.l2": es.Uniform(0.8, 1.2),
                      "delta": es.Uniform([-1.2, -3.6], [-0.8, -2.4]), "dx0": es.Uniform(-0.05, 0.05)},
                description="Link masses and lengths +-20 %, the true Delta +-20 %, x0 near the reference: the "
                            "paper's scenario and criteria on arms that are not the design model."),
]

design = es.Design(
    reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)),
    gains=es.ExplicitGains([[1, 1], [1, 1]]),  # K^i_j = 1 (Sec. 5)
    uncertainty=es.StateDependent(L=arm.G, structure="diagonal"),  # Delta = diag(D1, D2), L = G
    switching=es.Sign(),  # the paper's exact sign
    mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0),  # Table 2
    # the runtime's sample period: the robust term's gain (about |G|^2 = 2.2e4 1/s) makes the loop diverge when sampled
    # at 1 ms or 250 us (benchmarks section 9); at 100 us it tracks as the continuous loop does
    sample_period=1e-4,
    cost=es.QuadraticCost(weights=(5.0, 5.0)),  # Table 2: Q1 = Q2 = 5
    scenarios=SCENARIOS,
    campaigns=CAMPAIGNS,
)
