"""Learning a payload's mass on the Franka Panda (examples/urdf/panda.urdf), in MuJoCo at 1 kHz: beyond the paper.

Model: the Panda of examples/panda.py (es.library.from_urdf, fixed at panda_link0, gravity -z) carrying a box
fixed to its flange, panda_link8, its centre of mass 0.1 m along the flange axis, of unknown mass: the prior
range is 0 to 5 kg (the Panda's rated payload is 3 kg), the design model carries none (the nominal mass 0).
The mass is a physical parameter of the model (es.library.Payload -> es.Parameters): the rigid-body dynamics
are affine in it, with the exact regressor Y = d ID / d m.
Design (beyond the paper): es.PhysicalParameters, certainty equivalence in torque form, u = ID(q, q', a_s; m^)
(the inverse dynamics at the estimated mass: at m^ = m the whole payload, inertia, Coriolis and gravity terms,
is cancelled), with gains placing every joint's error poles at -8, -8 rad/s; the estimate m^ is learnt by a
filtered ES with a Newton step on the model's curvature of J (es.FilteredMES(curvature=...): the curvature, which
falls thirteenfold from 0.5 to 4.5 kg, read from a table at the estimate, so the rate per iteration is the same over
the whole prior) and a decaying dither (decay=...), one estimator for the whole prior range, started at the
prior's centre (2.5 kg) and kept in the prior's box.
Scenarios: three true masses across the prior, 0.5, 2 and 4 kg; each runs MuJoCo with the payload added to the
URDF and the compiled runtime computing the torques every 1 ms, beside the CasADi sampled run of the design
model carrying the same payload. The true plant is the only uncertainty (no modelled term added).
How the estimator's numbers were chosen: `esiac-design panda_payload.py --tune-mes` (es.tune_over_prior), over
five plants drawn from the prior (0.5, 1.5, 2.5, 3.5 and 4.5 kg, the midpoints of five equal strata of 0-5 kg),
each from three starts, judged by the worst of them (the estimate's centre within max(5 %, 0.05 kg) and J - J_* at
most (J_0 - J_*) / 10 from iteration 20 on, CasADi runs of the design model at each mass); the curvature table is
the one it measured on those plants; not at the scenarios' masses.
"""

import casadi as ca

import esiac_sym as es

FLANGE = dict(link="panda_link8", offset=(0.0, 0.0, 0.1))  # the box's centre of mass in the flange frame [m]
PRIOR = (0.0, 5.0)  # kg
system = es.library.from_urdf("urdf/panda.urdf", tip="panda_hand", payload=es.library.Payload(**FLANGE, mass=PRIOR),
                              name="panda_payload")

READY = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]  # the URDF's "ready" pose; each joint moves 0.2 rad
t = ca.SX.sym("t")
q_d = ca.vertcat(*[q0 + 0.2 / (1 + ca.exp(-t)) for q0 in READY])

RK4 = es.IntegratorSpec(method="rk4", step=0.01)
CRITERIA = [es.ISSMargin(), es.CostDecrease(10.0, window=10)]  # J at least 90 % below J_0 over the last 10


def _scenario(mass: float) -> es.Scenario:
    label = f"{mass:g}".replace(".", "_")
    return es.Scenario(
        f"mass_{label}kg", kind="improvement", delta=[mass], x0="reference", iterations=30, integrator=RK4,
        criteria=CRITERIA, plant=es.MuJoCoPlant("urdf/panda.urdf", payload=es.library.Payload(**FLANGE, mass=mass)),
        description=f"A {mass:g} kg box on the flange (prior 0-5 kg), in MuJoCo with the compiled runtime at 1 kHz, "
                    "beside the CasADi sampled run of the design model carrying it; the estimate starts at 2.5 kg. "
                    "Criterion: the mean J of the last 10 iterations at most J_0 / 10.")


SCENARIOS = [_scenario(m) for m in (0.5, 2.0, 4.0)]

design = es.Design(
    reference=es.Reference.symbolic(t, q_d),
    gains=es.PoleGains([[-8.0, -8.0]] * 7),
    uncertainty=es.PhysicalParameters(),
    # from --tune-mes, over the prior: gamma is the averaged contraction per iteration; the curvature d^2 J / d m^2
    # [1/kg^2] at 0.5, 1.5, 2.5, 3.5 and 4.5 kg
    mes=es.FilteredMES(a=[0.4], gamma=[0.3], omega=[9.9], t_f=4.0, h=0.5, l=0.5, delta0=[2.5], decay=0.9,
                       decay_floor=0.1,
                       curvature=([[0.5, 1.5, 2.5, 3.5, 4.5]], [[0.06401, 0.01796, 0.00924, 0.006235, 0.004756]])),
    cost=es.QuadraticCost(weights=[0.325] * 7),
    sample_period=1e-3,
    scenarios=SCENARIOS,
)
