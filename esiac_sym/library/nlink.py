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
the output ``y = q``; ``H^{-1}`` enters ``f`` and ``g`` through CasADi's
symbolic linear solve, whose cost grows as n^3.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..model import System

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
    f = ca.vertcat(dq, -ca.solve(H, ca.mtimes(C, dq) + G))
    gmat = ca.vertcat(ca.SX.zeros(n, n), ca.solve(H, ca.SX.eye(n)))
    system = System(
        name=name or f"arm{n}", x=x, f=f, g=gmat, h=q,
        domain=([-q_max] * n + [-dq_max] * n, [q_max] * n + [dq_max] * n),
        state_names=[f"q{i + 1}" for i in range(n)] + [f"dq{i + 1}" for i in range(n)],
        input_names=[f"tau{i + 1}" for i in range(n)], output_names=[f"q{i + 1}" for i in range(n)],
    )
    params = {"masses": m.tolist(), "lengths": lv.tolist(), "com": lc.tolist(), "inertias": inertia.tolist(), "g": g}
    return PlanarManipulator(system=system, n_links=n, H=H, C=C, G=G, params=params)
