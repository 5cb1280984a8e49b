"""A 7-joint industrial arm from its URDF: the Franka Emika Panda (examples/urdf/panda.urdf, Apache-2.0).

The model is the URDF's rigid bodies (es.library.from_urdf: H(q) by the recursive Newton-Euler algorithm
over adam-robotics' parse, the fingers locked at 0 and carried as payload), fixed at panda_link0, gravity
along -z, the URDF's joint limits as the domain and its effort limits as the actuator limits.
Design as in Sec. 5.3-5.4 of the paper: Case 1 (eq. case1) with an unknown constant Delta, one entry per joint
(an acceleration offset, rad/s^2), estimated by the discrete MES eq. esa_gen with Table 3's numbers extended to
7 parameters (es.design's default), LQR gains, the quadratic cost on the tracking error.
"""

import casadi as ca

import esiac_sym as es

system = es.library.from_urdf("urdf/panda.urdf", tip="panda_hand")

# Each joint moves 0.2 rad along the paper's sigmoid, from the URDF's "ready" pose (inside the limits).
READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
t = ca.SX.sym("t")
q_d = ca.vertcat(*[q0 + 0.2 / (1 + ca.exp(-t)) for q0 in READY])

DELTA = [0.3, -0.2, 0.25, -0.3, 0.2, -0.25, 0.3]  # rad/s^2, the scenarios' true Delta (not known to the design)
RK4 = es.IntegratorSpec(method="rk4", step=0.01)
SCENARIOS = [
    es.Scenario("table3", kind="nominal", delta=DELTA, x0="reference", iterations=20, integrator=RK4,
                criteria=[es.ISSMargin(), es.CostBounded(1.5)],
                description="Table 3's estimator (es.design's default for 7 parameters) as the paper tunes it: every "
                            "cycle starts on the reference. It barely learns in 20 iterations (the estimator analysis "
                            "predicts the error halves at iteration 221), so the criterion is that the certificate "
                            "holds and J stays within 1.5 J_0, not that it falls."),
    es.Scenario("mujoco", kind="nominal", delta=DELTA, x0="reference", iterations=10, integrator=RK4,
                criteria=[es.ISSMargin(), es.CostBounded(1.5)], plant=es.MuJoCoPlant("urdf/panda.urdf"),
                add_delta=True,
                description="As `table3` for 10 iterations, with MuJoCo as the plant: the Panda loaded from the same "
                            "URDF, its joint damping (0.003 N m s/rad per joint in the file, which the rigid-body "
                            "model leaves out) kept, so the comparison shows what the damping changes."),
    # Beyond the paper: the numbers of `esiac-design examples/panda.py --tune-mes --tune-target 0.25` (it reports that
    # the 25 % target is missed: the smallest input-sensitivity eigenvalue is 7e-6 of the largest)
    es.Scenario("tuned", kind="improvement", delta=DELTA, x0="reference", iterations=40, integrator=RK4,
                variant={"mes": es.DiscreteMESGen(
                    alpha=[0.001913, 0.001821, 0.00172, 0.001611, 0.001495, 0.001372, 0.001242],
                    kappa=[0.1333, 0.1224, 0.1136, 0.1065, 0.1006, 0.09583, 0.09187],
                    omega=[9.8998, 9.8664, 9.8331, 9.7998, 9.7664, 9.7331, 9.6998], t_f=4.0)},
                criteria=[es.ISSMargin(), es.CostDecrease(2.0, window=10)],
                description="The estimator of --tune-mes (not the paper's numbers): J must fall at least twofold "
                            "(mean of the last 10 iterations <= J_0 / 2)."),
]

design = es.Design(
    reference=es.Reference.symbolic(t, q_d),
    uncertainty=es.Case1(),
    cost=es.QuadraticCost(weights=[0.325] * 7),
    scenarios=SCENARIOS,
)
