"""NumPy implementations of the time-varying example, the independent baselines of sections 3, 4 and 6.

Written from the paper (Sec. 5, Table 1, Table 3, eqs. ``case1``, ``esa_gen``,
``cost``, ``time-varying``) for the design of
``examples/manipulator_time_varying.py``, not derived from esiac_sym's graphs:

* :func:`controller`: the Case 1 law in computed-torque form (as ``hand_case1.c``);
* :func:`mes_step`: the discrete eq. ``esa_gen``;
* :func:`closed_loop_rhs`: plant with the true ``Delta(t)`` (``q'' = H^-1 (u - C q' - G) + Delta(t)``),
  the controller and the cost integrand as one extra state, for ``scipy.integrate.solve_ivp``;
* :class:`ExactCase1`: under the Case 1 law the tracking error obeys the linear
  ``z' = (At - Bt Bt' P) z + Bt (Delta(t) - delta_hat)``; with ``Delta(t)``'s
  sine and cosine as two more states the cycle is a linear time-invariant
  system, and ``J = int z' Q z dt`` follows from one matrix exponential
  (Van Loan's block form) for all cycles. Exact to rounding: the accuracy reference.
"""

from __future__ import annotations

import math
from typing import Callable, Tuple

import numpy as np

__all__ = ["T_F", "Q_COST", "OMEGA", "ALPHA", "KAPPA", "delta_true", "reference", "controller", "controller_batch",
           "mes_step", "closed_loop_rhs", "ExactCase1", "learning_run",
           "sd_closed_loop_rhs", "sd_mes_step", "learning_run_with"]

T_F = 4.0
Q_COST = 0.325
OMEGA = np.array([9.9, 9.8])
ALPHA = np.array([0.01, 0.01])
KAPPA = np.array([0.01, 0.01])
_GAIN_A = T_F * ALPHA * np.sqrt(OMEGA)
_GAIN_K = T_F * KAPPA * np.sqrt(OMEGA)


def delta_true(t: float, a=(1.0, 1.0), b=(0.14, 0.12)) -> np.ndarray:
    """Eq. time-varying: ``Delta_1 = 1 - 0.14 sin(0.01 t)``, ``Delta_2 = 1 - 0.12 cos(0.01 t)`` (a, b variable)."""
    return np.array([a[0] - b[0] * math.sin(0.01 * t), a[1] - b[1] * math.cos(0.01 * t)])


def reference(tau: float) -> np.ndarray:
    """``q_d = 1 / (1 + e^-t)`` for both joints, stacked ``[y, y', y'']`` per output."""
    s = 1.0 / (1.0 + math.exp(-tau))
    d1 = s * (1 - s)
    d2 = d1 * (1 - 2 * s)
    return np.array([s, d1, d2, s, d1, d2])


def controller(x, yd, dh) -> np.ndarray:
    """Case 1 law ``u = H v + C q' + G`` with ``v = yd'' - 1.5 e - 2 e' - delta_hat`` (see ``hand_case1.c``)."""
    s1, c1 = np.sin(x[0]), np.cos(x[0])
    s2, c2 = np.sin(x[1]), np.cos(x[1])
    c12 = c1 * c2 - s1 * s2
    e = np.array([x[0] - yd[0], x[1] - yd[3]])
    de = np.array([x[2] - yd[1], x[3] - yd[4]])
    v = np.array([yd[2], yd[5]]) - 1.5 * e - 2.0 * de - dh
    H = np.array([[10.0 + 5.0 * c2, 5.0 / 3.0 + 2.5 * c2], [5.0 / 3.0 + 2.5 * c2, 5.0 / 3.0]])
    h = 2.5 * s2
    Cdq = np.array([-h * (2.0 * x[2] + x[3]) * x[3], h * x[2] * x[2]])
    G = np.array([98.0 * c1 + 49.0 * c12, 24.5 * c12])
    return H @ v + Cdq + G


def controller_batch(X, YD, DH) -> np.ndarray:
    """:func:`controller` at N points at once (columns of X 4xN, YD 6xN, DH 2xN): 2xN."""
    s1, c1, s2, c2 = np.sin(X[0]), np.cos(X[0]), np.sin(X[1]), np.cos(X[1])
    c12 = c1 * c2 - s1 * s2
    v1 = YD[2] - 1.5 * (X[0] - YD[0]) - 2.0 * (X[2] - YD[1]) - DH[0]
    v2 = YD[5] - 1.5 * (X[1] - YD[3]) - 2.0 * (X[3] - YD[4]) - DH[1]
    h12 = 5.0 / 3.0 + 2.5 * c2
    h = 2.5 * s2
    g2 = 24.5 * c12
    return np.vstack([(10.0 + 5.0 * c2) * v1 + h12 * v2 - h * (2.0 * X[2] + X[3]) * X[3] + 98.0 * c1 + 2.0 * g2,
                      h12 * v1 + (5.0 / 3.0) * v2 + h * X[2] * X[2] + g2])


def mes_step(k: float, J: float, state) -> Tuple[np.ndarray, np.ndarray]:
    """Discrete eq. esa_gen: ``d(k+1) = d(k) + t_f sqrt(w) (alpha cos(w t_f k) - kappa sin(w t_f k) J)``."""
    ph = OMEGA * T_F * k
    nxt = np.asarray(state, dtype=float) + _GAIN_A * np.cos(ph) - _GAIN_K * np.sin(ph) * J
    return nxt, nxt


def _ref_scalar(tau: float):
    s = 1.0 / (1.0 + math.exp(-tau))
    d1 = s * (1 - s)
    return s, d1, d1 * (1 - 2 * s)


def closed_loop_rhs(dh, t0: float, a=(1.0, 1.0), b=(0.14, 0.12)) -> Callable:
    """``f(tau, [x; J])`` of one cycle: plant with the true ``Delta(t0 + tau)``, the law, ``F = Q |e|^2 + Q |e'|^2``.

    Scalar arithmetic on Python floats (a 2 x 2 system needs no array machinery):
    the plant inverts ``H`` by its closed form, independently of the law's
    computed-torque form.
    """
    d1h, d2h = float(dh[0]), float(dh[1])

    def rhs(tau, s):
        q1, q2, dq1, dq2 = float(s[0]), float(s[1]), float(s[2]), float(s[3])
        r, r1, r2 = _ref_scalar(tau)
        s1, c1, s2, c2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
        c12 = c1 * c2 - s1 * s2
        e1, e2, de1, de2 = q1 - r, q2 - r, dq1 - r1, dq2 - r1
        v1 = r2 - 1.5 * e1 - 2.0 * de1 - d1h
        v2 = r2 - 1.5 * e2 - 2.0 * de2 - d2h
        h11, h12, h22 = 10.0 + 5.0 * c2, 5.0 / 3.0 + 2.5 * c2, 5.0 / 3.0
        h = 2.5 * s2
        n1 = -h * (2.0 * dq1 + dq2) * dq2 + 98.0 * c1 + 49.0 * c12  # C q' + G
        n2 = h * dq1 * dq1 + 24.5 * c12
        u1 = h11 * v1 + h12 * v2 + n1
        u2 = h12 * v1 + h22 * v2 + n2
        det = h11 * h22 - h12 * h12
        r1_, r2_ = u1 - n1, u2 - n2
        t = t0 + tau
        qdd1 = (h22 * r1_ - h12 * r2_) / det + a[0] - b[0] * math.sin(0.01 * t)
        qdd2 = (h11 * r2_ - h12 * r1_) / det + a[1] - b[1] * math.cos(0.01 * t)
        F = Q_COST * (e1 * e1 + e2 * e2 + de1 * de1 + de2 * de2)
        return np.array([dq1, dq2, qdd1, qdd2, F])

    return rhs


def _error_matrices():
    """``Acl = At - Bt Bt' P`` for ``z = [e1, e1', e2, e2']`` and ``Bt``: per joint ``e'' = -1.5 e - 2 e' + e_D``."""
    block = np.array([[0.0, 1.0], [-1.5, -2.0]])
    Acl = np.zeros((4, 4))
    Acl[:2, :2] = Acl[2:, 2:] = block
    Bt = np.zeros((4, 2))
    Bt[1, 0] = Bt[3, 1] = 1.0
    return Acl, Bt


class ExactCase1:
    """Exact ``J`` of a cycle of the Case 1 loop (see the module docstring), for one true ``Delta(t)``.

    State ``xi = [z (4); s; c; 1; delta_hat (2)]`` with ``s = sin(0.01 t)``,
    ``c = cos(0.01 t)``, ``e_D = [a1 - b1 s - dh1, a2 - b2 c - dh2]``: the cycle's
    dynamics ``xi' = M xi`` do not depend on the cycle, so one matrix
    exponential gives ``W`` with ``J = xi0' W xi0`` for every cycle
    (Van Loan: ``expm([[-M', Q], [0, M]] t_f) = [[., F12], [0, F22]]``,
    ``int_0^t_f e^{M't} Q e^{Mt} dt = F22' F12``).
    """

    def __init__(self, a=(1.0, 1.0), b=(0.14, 0.12)):
        from scipy.linalg import expm

        Acl, Bt = _error_matrices()
        M = np.zeros((9, 9))
        M[:4, :4] = Acl
        ED = np.zeros((2, 5))  # e_D = ED @ [s, c, 1, dh1, dh2]
        ED[0, 0], ED[0, 2], ED[0, 3] = -b[0], a[0], -1.0
        ED[1, 1], ED[1, 2], ED[1, 4] = -b[1], a[1], -1.0
        M[:4, 4:] = Bt @ ED
        M[4, 5], M[5, 4] = 0.01, -0.01  # s' = 0.01 c, c' = -0.01 s
        Q = np.zeros((9, 9))
        Q[:4, :4] = Q_COST * np.eye(4)
        big = np.zeros((18, 18))
        big[:9, :9], big[:9, 9:], big[9:, 9:] = -M.T, Q, M
        E = expm(big * T_F)
        W = E[9:, 9:].T @ E[:9, 9:]
        self.W = 0.5 * (W + W.T)

    def cost(self, k: int, dh, z0=None) -> float:
        """``J`` of cycle ``k`` (global time ``k t_f``) run with ``dh`` from ``z(0) = z0`` (default 0)."""
        t0 = k * T_F
        xi0 = np.empty(9)
        xi0[:4] = 0.0 if z0 is None else z0
        xi0[4], xi0[5], xi0[6] = math.sin(0.01 * t0), math.cos(0.01 * t0), 1.0
        xi0[7:] = dh
        return float(xi0 @ self.W @ xi0)


def learning_run(cost_of_cycle: Callable[[int, np.ndarray], float], iterations: int = 100):
    """The MES loop around ``cost_of_cycle(k, delta_hat) -> J``: the J sequence and the estimates."""
    state = np.zeros(2)
    dh = state.copy()
    Js, Ds = [], []
    for k in range(iterations):
        J = cost_of_cycle(k, dh)
        Js.append(J)
        Ds.append(dh)
        state, dh = mes_step(k, J, state)
    return np.array(Js), np.array(Ds)


# -- the state-dependent example (Sec. 5.2: eq. case2 with L = G, Delta = diag(-1, -3), Table 2) ------------------

SD_DELTA = np.array([-1.0, -3.0])
SD_Q = 5.0
SD_A = np.array([0.05, 0.04])
SD_OMEGA = np.array([7.4, 7.5])


def sd_closed_loop_rhs(dh) -> Callable:
    """``f(tau, [x; J])`` of the state-dependent example: ``u = H (v_s - rho) + C q' + G``, eq. case2 with
    ``rho = w |G|^2 + |dh| |G| sign(w)``; plant ``q'' = H^-1 (u - C q' - G) + diag(-1, -3) G``."""
    ndh = math.hypot(float(dh[0]), float(dh[1]))

    def sign(v):
        return (v > 0) - (v < 0)

    def rhs(tau, s):
        q1, q2, dq1, dq2 = float(s[0]), float(s[1]), float(s[2]), float(s[3])
        r, r1, r2 = _ref_scalar(tau)
        s1, c1, s2, c2 = math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2)
        c12 = c1 * c2 - s1 * s2
        e1, e2, de1, de2 = q1 - r, q2 - r, dq1 - r1, dq2 - r1
        g1, g2 = 98.0 * c1 + 49.0 * c12, 24.5 * c12
        nG = math.hypot(g1, g2)
        w1, w2 = 0.5 * e1 + de1, 0.5 * e2 + de2
        rho1 = w1 * nG * nG + ndh * nG * sign(w1)
        rho2 = w2 * nG * nG + ndh * nG * sign(w2)
        h11, h12, h22 = 10.0 + 5.0 * c2, 5.0 / 3.0 + 2.5 * c2, 5.0 / 3.0
        h = 2.5 * s2
        n1 = -h * (2.0 * dq1 + dq2) * dq2 + g1
        n2 = h * dq1 * dq1 + g2
        v1, v2 = r2 - e1 - de1 - rho1, r2 - e2 - de2 - rho2
        u1 = h11 * v1 + h12 * v2 + n1
        u2 = h12 * v1 + h22 * v2 + n2
        det = h11 * h22 - h12 * h12
        r1_, r2_ = u1 - n1, u2 - n2
        qdd1 = (h22 * r1_ - h12 * r2_) / det + SD_DELTA[0] * g1
        qdd2 = (h11 * r2_ - h12 * r1_) / det + SD_DELTA[1] * g2
        F = SD_Q * (e1 * e1 + e2 * e2 + de1 * de1 + de2 * de2)
        return np.array([dq1, dq2, qdd1, qdd2, F])

    return rhs


def sd_mes_step(k: float, J: float, state):
    """Discrete eq. esa (Table 2): ``x+ = x + a t_f sin(w t_f k + pi/2) J``, ``d+ = x+ + a sin(w t_f k - pi/2)``."""
    ph = SD_OMEGA * T_F * k
    nxt = np.asarray(state, dtype=float) + SD_A * T_F * np.sin(ph + math.pi / 2) * J
    return nxt, nxt + SD_A * np.sin(ph - math.pi / 2)


def learning_run_with(cost_of_cycle: Callable[[int, np.ndarray], float], step: Callable, iterations: int):
    """As :func:`learning_run` with another MES ``step(k, J, state) -> (state, delta_hat)``."""
    state = np.zeros(2)
    dh = np.zeros(2)
    Js = []
    for k in range(iterations):
        J = cost_of_cycle(k, dh)
        Js.append(J)
        state, dh = step(k, J, state)
    return np.array(Js)
