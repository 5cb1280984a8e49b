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

design = es.Design(
    reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)),
    gains=es.ExplicitGains([[1, 1], [1, 1]]),  # K^i_j = 1 (Sec. 5)
    uncertainty=es.Case1(),  # Delta b(q, t) = Delta(t), a 2-vector
    mes=es.DiscreteMESGen(alpha=[0.01, 0.01], kappa=[0.01, 0.01], omega=[9.9, 9.8], t_f=4.0),  # Table 3
    cost=es.QuadraticCost(weights=(0.325, 0.325)),  # Table 3: Q1 = Q2 = 0.325
)
