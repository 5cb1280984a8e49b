"""A planar n-link revolute manipulator built from link parameters (Spong, Ch. 7).

Joint angles ``q_i`` are relative (``theta_k = q_1 + ... + q_k`` is link k's
absolute angle from the horizontal); gravity acts along ``-y``. From the
link masses ``m_i``, lengths ``l_i``, centre-of-mass distances ``lc_i`` and
inertias ``I_i`` about the centre of mass:

* ``H = sum_i m_i J_vi' J_vi + I_i J_wi' J_wi`` (``J_vi = d p_ci / d q``,
  ``J_wi = [1 .. 1 0 .. 0]`` with i ones);
* ``C_kj = sum_i c_ijk q_i'``, Christoffel symbols
  ``c_ijk = (dH_kj/dq_i + dH_ki/dq_j - dH_ij/dq_k) / 2``;
* ``G = dP/dq`` with ``P = g sum_i m_i y_ci``.

For n = 2 this is the textbook arm, i.e. :func:`two_link_manipulator` with
``gravity="spong"``. The state is ``x = [q; q']``, the input the joint torques,
the output ``y = q``. The system is built with
:meth:`~esiac_sym.System.mechanical` (``M = H``): ``H^{-1}`` enters ``f`` and
``g`` through CasADi's symbolic linear solve (cost ~ n^3) for simulation, but
the linearization and the controller never use it: ``u = H (v - rho) + C q' + G``
is evaluated by recursive Newton-Euler (O(n) operations, one sin/cos pair per
link), given to the form as its inverse dynamics.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..model.system import System

__all__ = ["PlanarManipulator", "planar_manipulator"]


@dataclass(frozen=True)
class PlanarManipulator:
    """An n-link arm's ``System`` and its symbolic ``H``, ``C``, ``G`` (in ``system.x``)."""

    system: System
    n_links: int
    H: ca.SX = field(repr=False)
    C: ca.SX = field(repr=False)
    G: ca.SX = field(repr=False)
    params: dict = field(default_factory=dict)


def _param(value, n: int, what: str, default: float) -> np.ndarray:
    arr = np.full(n, default, dtype=float) if value is None else np.asarray(value, dtype=float).ravel()
    if arr.size == 1 and n > 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ModelError(f"planar manipulator: {what} has {arr.size} entries but there are {n} links")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ModelError(f"planar manipulator: {what} must be finite and non-negative, got {arr.tolist()}")
    return arr


def _cross(a, b):
    """z-component of the planar cross product."""
    return a[0] * b[1] - a[1] * b[0]


def _rnea(q: ca.SX, dq: ca.SX, ddq: ca.SX, m, lv, lc, inertia, g: float) -> ca.SX:
    """Planar recursive Newton-Euler: ``tau = H(q) ddq + C(q, dq) dq + G(q)`` in O(n) operations.

    Gravity enters as an upward acceleration ``g`` of the base; one sin/cos pair per
    link angle ``theta_i = q_1 + ... + q_i``.
    """
    n = q.size1()
    theta, omega, alpha = 0, 0, 0
    a = [ca.SX(0), ca.SX(g)]
    r, rc, F, al = [], [], [], []
    for i in range(n):
        theta, omega, alpha = theta + q[i], omega + dq[i], alpha + ddq[i]
        c, s = ca.cos(theta), ca.sin(theta)
        ri, rci = (lv[i] * c, lv[i] * s), (lc[i] * c, lc[i] * s)
        w2 = omega * omega
        ac = (a[0] - alpha * rci[1] - w2 * rci[0], a[1] + alpha * rci[0] - w2 * rci[1])
        a = [a[0] - alpha * ri[1] - w2 * ri[0], a[1] + alpha * ri[0] - w2 * ri[1]]
        r.append(ri)
        rc.append(rci)
        F.append((m[i] * ac[0], m[i] * ac[1]))
        al.append(alpha)
    f_next, n_next = (ca.SX(0), ca.SX(0)), ca.SX(0)
    tau = [None] * n
    for i in reversed(range(n)):
        n_i = n_next + _cross(rc[i], F[i]) + _cross(r[i], f_next) + inertia[i] * al[i]
        f_next = (f_next[0] + F[i][0], f_next[1] + F[i][1])
        tau[i] = n_next = n_i
    return ca.vertcat(*tau)


def planar_manipulator(n: int, masses: Optional[Sequence[float]] = None, lengths: Optional[Sequence[float]] = None,
                       com: Optional[Sequence[float]] = None, inertias: Optional[Sequence[float]] = None,
                       g: float = 9.8, name: Optional[str] = None, q_max: float = np.pi,
                       dq_max: float = 10.0) -> PlanarManipulator:
    """Build a planar n-link manipulator.

    Parameters
    ----------
    n : int
        Number of links (>= 1).
    masses, lengths, com, inertias : sequence of float, optional
        Per link (or one value for all). Defaults: uniform rods of 1 kg and
        1 m, ``lc = l / 2``, ``I = m l^2 / 12``.
    g : float
        Gravity [m/s^2].
    name : str, optional
        Model name, default ``arm<n>``.
    q_max, dq_max : float
        The domain: ``|q_i| <= q_max``, ``|q_i'| <= dq_max``.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ModelError(f"planar manipulator: n must be a positive int, got {n!r}")
    n = int(n)
    m = _param(masses, n, "masses", 1.0)
    lv = _param(lengths, n, "lengths", 1.0)
    lc = _param(com, n, "com", 0.5) if com is not None else lv / 2
    inertia = _param(inertias, n, "inertias", 0.0) if inertias is not None else m * lv ** 2 / 12
    if np.any(m <= 0):
        raise ModelError("planar manipulator: masses must be positive")
    x = ca.SX.sym("x", 2 * n)
    q, dq = x[:n], x[n:]
    theta = [ca.sum1(q[: i + 1]) for i in range(n)]
    H = ca.SX.zeros(n, n)
    P = 0
    for i in range(n):
        px = sum(lv[j] * ca.cos(theta[j]) for j in range(i)) + lc[i] * ca.cos(theta[i])
        py = sum(lv[j] * ca.sin(theta[j]) for j in range(i)) + lc[i] * ca.sin(theta[i])
        Jv = ca.jacobian(ca.vertcat(px, py), q)
        Jw = ca.DM([[1.0] * (i + 1) + [0.0] * (n - i - 1)])
        H += m[i] * ca.mtimes(Jv.T, Jv) + inertia[i] * ca.mtimes(Jw.T, Jw)
        P += m[i] * g * py
    H = ca.simplify(H)
    dH = [ca.jacobian(H[:, j], q) for j in range(n)]  # dH[j][k, i] = dH_kj / dq_i
    C = ca.SX.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sum(0.5 * (dH[j][k, i] + dH[i][k, j] - dH[j][i, k]) * dq[i] for i in range(n))
    G = ca.gradient(P, q)
    # C q' through the identity C q' = H' q' - (1/2) d(q' H q')/dq: the same vector as C times q'
    # at a fraction of the operations (the Christoffel sums are O(n^3) terms each)
    Cdq = ca.mtimes(ca.jtimes(H, q, dq), dq) - 0.5 * ca.gradient(ca.mtimes([dq.T, H, dq]), q)
    def inverse_dynamics(w: ca.SX) -> ca.SX:
        return _rnea(q, dq, w, m, lv, lc, inertia, g)

    system = System.mechanical(
        name=name or f"arm{n}", x=x, f0=ca.vertcat(dq, ca.SX.zeros(n, 1)),
        gB=ca.vertcat(ca.SX.zeros(n, n), ca.SX.eye(n)), M=H, fM=-(Cdq + G), h=q, inverse_dynamics=inverse_dynamics,
        domain=([-q_max] * n + [-dq_max] * n, [q_max] * n + [dq_max] * n),
        state_names=[f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)],
        input_names=[f"tau{i + 1}" for i in range(n)], output_names=[f"q{i + 1}" for i in range(n)],
        state_units=["rad"] * n + ["rad/s"] * n, input_units=["N m"] * n, output_units=["rad"] * n,
    )
    params = {"masses": m.tolist(), "lengths": lv.tolist(), "com": lc.tolist(), "inertias": inertia.tolist(), "g": g}
    return PlanarManipulator(system=system, n_links=n, H=H, C=C, G=G, params=params)
