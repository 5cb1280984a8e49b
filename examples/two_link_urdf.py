"""Sec. 5.3-5.4 of the paper on the two-link arm read from a URDF, verified against MuJoCo and a heavier arm.

Model: examples/urdf/two_link_arm.urdf by es.library.from_urdf (H, C, G of its rigid bodies, equal to
es.library.two_link_manipulator(gravity="spong") to rounding), gravity 9.8 m/s^2 along -y.
Design: as examples/manipulator_time_varying.py (Case 1, eq. case1; the discrete MES eq. esa_gen with Table 3;
cost eq. cost with Q1 = Q2 = 0.325; gains K = 1; q_d(t) = 1 / (1 + exp(-t))), against the eq. time-varying
uncertainty Delta_1(t) = 1 - 0.14 sin(0.01 t), Delta_2(t) = 1 - 0.12 cos(0.01 t).
Scenarios: `mujoco`, the same robot simulated by MuJoCo from the same URDF (RK4 at the sampled run's step, the
compiled runtime computing the torques), compared per iteration with the CasADi sampled run; `mismatch`, the
true plant a URDF whose second link weighs 6 kg instead of 5.
"""

import casadi as ca

import esiac_sym as es

system = es.library.from_urdf("urdf/two_link_arm.urdf", gravity=(0, -9.8, 0), name="two_link_urdf")

t = ca.SX.sym("t")
q_d = 1 / (1 + ca.exp(-t))  # Sec. 5: q_id(t) = 1 / (1 + exp(-t)), i = 1, 2


def delta_t(t):
    """Eq. time-varying, in global time k t_f + tau."""
    return ca.vertcat(1 - 0.14 * ca.sin(0.01 * t), 1 - 0.12 * ca.cos(0.01 * t))


CRITERIA = [es.ISSMargin(), es.CostBounded(1.5), es.CostDecrease(1.0, window=10)]
RK4 = es.IntegratorSpec(method="rk4", step=0.01)  # Case 1 is smooth and not stiff (as manipulator_time_varying.py)
SCENARIOS = [
    es.Scenario("mujoco", kind="nominal", delta=delta_t, x0="reference", iterations=20, criteria=CRITERIA,
                integrator=RK4, plant=es.MuJoCoPlant("urdf/two_link_arm.urdf"), add_delta=True,
                description="The paper's set-up (Table 3, eq. time-varying, x0 on the reference) with MuJoCo as the "
                            "plant: the robot loaded from the design's URDF, stepped by its RK4 at the sampled run's "
                            "step, the compiled runtime computing the torques every T_s and learning from the J it "
                            "accumulates; the uncertainty enters as the generalized force M(q) Delta(t) with "
                            "MuJoCo's mass matrix. Compared per iteration with the CasADi sampled run."),
    es.Scenario("mismatch", kind="sensitivity", delta=delta_t, x0="reference", iterations=20, criteria=CRITERIA,
                integrator=RK4,
                plant=es.library.from_urdf("urdf/two_link_arm_m2_6kg.urdf", gravity=(0, -9.8, 0),
                                           name="two_link_m2_6kg"), add_delta=True,
                description="Model mismatch: the controller designed on two_link_arm.urdf runs an arm whose second "
                            "link weighs 6 kg instead of 5 (examples/urdf/two_link_arm_m2_6kg.urdf), and Delta(t) on top "
                            "of it (add_delta=True), matched through the heavier arm's own decoupling matrix."),
]

design = es.Design(
    reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)),
    gains=es.ExplicitGains([[1, 1], [1, 1]]),  # K^i_j = 1 (Sec. 5)
    uncertainty=es.Case1(),  # Delta b(q, t) = Delta(t), a 2-vector
    mes=es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0),  # Table 3
    cost=es.QuadraticCost(weights=(0.325, 0.325)),  # Table 3: Q1 = Q2 = 0.325
    scenarios=SCENARIOS,
)
