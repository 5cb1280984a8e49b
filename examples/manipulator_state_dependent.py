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

design = es.Design(
    reference=es.Reference.symbolic(t, ca.vertcat(q_d, q_d)),
    gains=es.ExplicitGains([[1, 1], [1, 1]]),  # K^i_j = 1 (Sec. 5)
    uncertainty=es.StateDependent(L=arm.G, structure="diagonal"),  # Delta = diag(D1, D2), L = G
    switching=es.Sign(),  # the paper's exact sign
    mes=es.DiscreteMES(a=[0.05, 0.04], omega=[7.4, 7.5], t_f=4.0),  # Table 2
    cost=es.QuadraticCost(weights=(5.0, 5.0)),  # Table 2: Q1 = Q2 = 5
)
