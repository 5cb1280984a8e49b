"""Sec. 5.3-5.4 of the paper: the two-link manipulator with a time-varying uncertainty.

Plant: q'' = H^-1 tau - H^-1 (C q' + G) + Delta(t), with eq. time-varying
Delta_1(t) = 1 - 0.14 sin(0.01 t), Delta_2(t) = 1 - 0.12 cos(0.01 t).
Controller: Case 1, eq. case1; MES: the discrete eq. esa_gen with Table 3;
cost eq. cost with Q1 = Q2 = 0.325; gains K = 1.
"""

import casadi as ca

import esiac_sym as es

arm = es.library.two_link_manipulator(name="manipulator_time_varying")
system = arm.system

t = ca.SX.sym("t")
q_d = 1 / (1 + ca.exp(-t))  # Sec. 5: q_id(t) = 1 / (1 + exp(-t)), i = 1, 2

# Verification scenarios (esiac-design --verify). The true uncertainty is eq. time-varying in global time
# k t_f + tau. The paper does not state x0: every cycle starts on the reference (z(0) = 0), so J measures only
# the uncertainty; "at_rest" shows the other common choice. Claims are Sec. 5.4's, checked literally; the
# neighbourhood of "track Delta(t)" is taken as 20 % of |Delta(0)| = 1.33, i.e. 0.27.


def delta_family(t, a1=1.0, a2=1.0, b1=0.14, b2=0.12):
    """Eq. time-varying with its offsets and amplitudes as arguments (the defaults are the paper's)."""
    return ca.vertcat(a1 - b1 * ca.sin(0.01 * t), a2 - b2 * ca.cos(0.01 * t))


DELTA_T = delta_family  # Delta_1(t) = 1 - 0.14 sin(0.01 t), Delta_2(t) = 1 - 0.12 cos(0.01 t)
CLAIMS = [
    es.Claim("J starts at an initial value around 7", es.InitialCost(7.0, rtol=0.25), source="Sec. 5.4, Figs. 6-7"),
    es.Claim("J decreases below 1 within 20 iterations", es.CostBelow(1.0, within=20), source="Sec. 5.4, Fig. 7"),
    es.Claim("the estimates converge to a neighbourhood of the true Delta(t) within 100 iterations",
             es.EstimateError(0.27, window=10), source="Sec. 5.4, Fig. 8"),
]
CRITERIA = [es.ISSMargin(), es.CostBounded(1.5), es.CostDecrease(1.0, window=10)]
SCENARIOS = [
    es.Scenario("paper", kind="faithful", delta=DELTA_T, x0="reference", iterations=100,
                criteria=CRITERIA, claims=CLAIMS,
                # Case 1 loop is smooth and not stiff (closed-loop Jacobian spectral radius 1.2 1/s): fixed-step
                # RK4 at 0.01 s is accurate (step-halving probe in the report) and fast
                integrator=es.IntegratorSpec(method="rk4", step=0.01),
                description="Table 3 and eq. time-varying as stated; x0 on the reference (z(0) = 0)."),
    es.Scenario("at_rest", kind="sensitivity", delta=DELTA_T, x0=(0.0, 0.0, 0.0, 0.0), iterations=100,
                criteria=CRITERIA, claims=CLAIMS,
                description="As `paper` but every cycle starts at rest at q = 0 (the paper does not state x0)."),
    es.Scenario("cost_x10", kind="sensitivity", delta=DELTA_T, x0="reference", iterations=100,
                variant={"cost": es.QuadraticCost(weights=(3.25, 3.25))}, claims=CLAIMS,
                criteria=[es.ISSMargin(), es.CostDecrease(5.0, window=10)],
                integrator=es.IntegratorSpec(method="rk4", step=0.01),
                description="Hypothesis, not the paper's Table 3: Q1 = Q2 = 3.25 (ten times Table 3). With Table 3, "
                            "J_0 is about 0.66, ten times below the reported 'around 7'; this run tests whether the "
                            "reported curves correspond to a tenfold cost."),
    es.Scenario("saturated", kind="sensitivity", delta=DELTA_T, x0="reference", iterations=20,
                saturation=([-90.0, -90.0], [90.0, 90.0]), rate_limit=[2000.0, 2000.0],
                description="The runtime's limits exercised: in the sampled run the runtime saturates u at "
                            "+-90 N m (u_1 peaks near 112 N m in `paper`) and limits its rate to 2000 N m/s; the "
                            "continuous-time run (the same as `paper`'s first 20 iterations) has no limits, so the "
                            "sampled-versus-continuous difference is the limits' effect on J and the estimates."),
    # Beyond the paper: estimators tuned by `esiac-design examples/manipulator_time_varying.py --tune-mes
    # --tune-form FORM` (20 iterations; the numbers it prints, run as the paper's equations with them)
    es.Scenario("tuned_esa_gen", kind="improvement", delta=DELTA_T, x0="reference", iterations=40,
                variant={"mes": es.DiscreteMESGen(alpha=[0.01468, 0.009534], kappa=[0.1159, 0.0799], omega=[9.9, 9.7],
                                                  t_f=4.0)},
                criteria=[es.ISSMargin(), es.CostDecrease(10.0, window=10), es.EstimateError(0.333, window=20)],
                integrator=es.IntegratorSpec(method="rk4", step=0.01),
                description="Table 3's estimator (the discrete eq. esa_gen) with the numbers of --tune-mes "
                            "--tune-form esa_gen_discrete --tune-target 0.25: target from iteration 20 on "
                            "|delta_hat - Delta| <= 0.25 |Delta| = 0.333 and J_20 - J_* <= (J_0 - J_*) / 10."),
    es.Scenario("tuned_filtered", kind="improvement", delta=DELTA_T, x0="reference", iterations=40,
                variant={"mes": es.FilteredMES(a=[0.09986, 0.09546], gamma=[2.422, 4.17], omega=[9.9, 9.7],
                                               t_f=4.0, h=0.9062, l=0.5)},
                criteria=[es.ISSMargin(), es.CostDecrease(10.0, window=10), es.EstimateError(0.333, window=20)],
                integrator=es.IntegratorSpec(method="rk4", step=0.01),
                description="Not the paper's estimator: the filtered ES (washout and low-pass, Krstic and Wang 2000) "
                            "with the numbers of --tune-mes --tune-form filtered_es (target 10 % of |Delta| = 0.133 "
                            "from iteration 20, which it misses at 11 %: the dither it needs to measure the gradient "
                            "against the washout's response to the falling J is itself about 0.14). Criterion: J "
                            "falls tenfold and the error stays within 25 % of |Delta| (0.333)."),
]

# Robustness (esiac-design examples/manipulator_time_varying.py --campaign): the designed controller and Table 3's
# MES on arms whose link masses and lengths are +-20 % off the design model (es.library.uniform_rod_arm: uniform
# rods, Table 1 at its defaults), with another Delta(t) of the family of eq. time-varying (offsets +-20 %,
# amplitudes 0 to 0.3) and x0 up to 0.05 off the reference. 256 samples run in CI; `--samples 10000 --dask
# SCHEDULER` (or `--dask local:W`) runs a large one.
CAMPAIGNS = [
    es.Campaign(name="robustness", scenario="paper", samples=256, seed=2026, plant=es.library.uniform_rod_arm,
                delta=delta_family,
                vary={"plant.m1": es.Uniform(8.0, 12.0), "plant.m2": es.Uniform(4.0, 6.0),
                      "plant.l1": es.Uniform(0.8, 1.2), "plant.l2": es.Uniform(0.8, 1.2),
                      "delta.a1": es.Uniform(0.8, 1.2), "delta.a2": es.Uniform(0.8, 1.2),
                      "delta.b1": es.Uniform(0.0, 0.3), "delta.b2": es.Uniform(0.0, 0.3),
                      "dx0": es.Uniform(-0.05, 0.05)},
                description="Link masses and lengths +-20 %, Delta(t) of the family of eq. time-varying, x0 near "
                            "the reference: the paper's scenario and criteria on arms that are not the design model."),
]

design = es.Design(
    reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)),
    gains=es.ExplicitGains([[1, 1], [1, 1]]),  # K^i_j = 1 (Sec. 5)
    uncertainty=es.Case1(),  # Delta b(q, t) = Delta(t), a 2-vector
    mes=es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0),  # Table 3
    cost=es.QuadraticCost(weights=(0.325, 0.325)),  # Table 3: Q1 = Q2 = 0.325
    scenarios=SCENARIOS,
    campaigns=CAMPAIGNS,
)
