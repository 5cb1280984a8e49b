"""The two-link robot manipulator of Sec. 5 (eqs. ``robot``, ``robot_c``, ``robot_g``, Table 1).

``H(q) q'' + C(q, q') q' + G(q) = tau``, written control-affine with
``x = [q1, q2, q1', q2']``: ``f = [q'; -H^{-1} (C q' + G)]``, ``g = [0; H^{-1}]``,
``y = q``, built with :meth:`~esiac_sym.System.mechanical` (``M = H``), so the
controller is the inverse-free computed-torque form.

The paper's ``G_1`` uses ``l_2 cos(q1 + q2)`` where Spong's textbook (and the
potential energy of the arm) has ``l_c2``: ``gravity="paper"`` (default)
keeps the paper's form, ``gravity="spong"`` the textbook's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..model.system import System

__all__ = ["ManipulatorParams", "TABLE_1", "TwoLinkManipulator", "two_link_manipulator", "uniform_rod_arm"]


@dataclass(frozen=True)
class ManipulatorParams:
    """Link parameters; the defaults are Table 1 of the paper (from Spong)."""

    I1: float = 10.0 / 12.0
    I2: float = 5.0 / 12.0
    m1: float = 10.0
    m2: float = 5.0
    l1: float = 1.0
    l2: float = 1.0
    lc1: float = 0.5
    lc2: float = 0.5
    g: float = 9.8

    def to_dict(self) -> dict:
        return dict(self.__dict__)


#: Table 1 of the paper.
TABLE_1 = ManipulatorParams()


@dataclass(frozen=True)
class TwoLinkManipulator:
    """The manipulator's ``System`` and its symbolic ``H``, ``C``, ``G`` (in ``system.x``)."""

    system: System
    q: ca.SX = field(repr=False)
    dq: ca.SX = field(repr=False)
    H: ca.SX = field(repr=False)
    C: ca.SX = field(repr=False)
    G: ca.SX = field(repr=False)
    params: ManipulatorParams = TABLE_1
    gravity: str = "paper"


def two_link_manipulator(name: str = "manipulator", params: ManipulatorParams = TABLE_1, gravity: str = "paper",
                         domain: Optional[Sequence[Sequence[float]]] = None) -> TwoLinkManipulator:
    """Build the two-link manipulator of Sec. 5.

    Parameters
    ----------
    name : str
        Model name (C prefix).
    params : ManipulatorParams
        Default Table 1.
    gravity : {"paper", "spong"}
        ``G_1`` with ``l_2 cos(q1 + q2)`` (paper, eq. ``robot_g``) or ``l_c2`` (Spong).
    domain : (lower, upper), optional
        Default ``q in [-pi, pi]^2``, ``q' in [-10, 10]^2`` rad/s.
    """
    if gravity not in ("paper", "spong"):
        raise ModelError(f"gravity must be 'paper' or 'spong', got {gravity!r}")
    p = params
    x = ca.SX.sym("x", 4)
    q, dq = x[0:2], x[2:4]
    c2 = ca.cos(q[1])
    H11 = p.m1 * p.lc1 ** 2 + p.I1 + p.m2 * (p.l1 ** 2 + p.lc2 ** 2 + 2 * p.l1 * p.lc2 * c2) + p.I2
    H12 = p.m2 * p.l1 * p.lc2 * c2 + p.m2 * p.lc2 ** 2 + p.I2
    H22 = p.m2 * p.lc2 ** 2 + p.I2
    H = ca.vertcat(ca.horzcat(H11, H12), ca.horzcat(H12, H22))
    hh = p.m2 * p.l1 * p.lc2 * ca.sin(q[1])
    C = ca.vertcat(ca.horzcat(-hh * dq[1], -hh * dq[0] - hh * dq[1]), ca.horzcat(hh * dq[0], 0))
    l_g1 = p.l2 if gravity == "paper" else p.lc2
    G1 = p.m1 * p.lc1 * p.g * ca.cos(q[0]) + p.m2 * p.g * (l_g1 * ca.cos(q[0] + q[1]) + p.l1 * ca.cos(q[0]))
    G2 = p.m2 * p.lc2 * p.g * ca.cos(q[0] + q[1])
    G = ca.vertcat(G1, G2)
    if domain is None:
        domain = ([-np.pi, -np.pi, -10.0, -10.0], [np.pi, np.pi, 10.0, 10.0])
    # f = [q'; -H^-1 (C q' + G)], g = [0; H^-1], kept in mechanical form (M = H)
    system = System.mechanical(name=name, x=x, f0=ca.vertcat(dq, 0, 0),
                               gB=ca.vertcat(ca.SX.zeros(2, 2), ca.SX.eye(2)), M=H,
                               fM=-(ca.mtimes(C, dq) + G), h=q, domain=domain,
                               state_names=["q1", "q2", "dq1", "dq2"], input_names=["tau1", "tau2"],
                               output_names=["q1", "q2"], state_units=["rad", "rad", "rad/s", "rad/s"],
                               input_units=["N m", "N m"], output_units=["rad", "rad"], time_unit="s")
    return TwoLinkManipulator(system=system, q=q, dq=dq, H=H, C=C, G=G, params=p, gravity=gravity)


def uniform_rod_arm(m1: float = 10.0, m2: float = 5.0, l1: float = 1.0, l2: float = 1.0, name: str = "manipulator",
                    gravity: str = "paper") -> System:
    """The two-link arm with links of masses ``m1, m2`` and lengths ``l1, l2``, each a uniform rod.

    Centres of mass at mid-link (``lc = l / 2``) and inertias ``I = m l^2 / 12``, as Table 1 (whose values are
    the defaults: the design model exactly). Made for a campaign's true plant
    (``es.Campaign(plant=es.library.uniform_rod_arm, vary={"plant.m1": ...})``); the arguments may be CasADi
    symbols there.
    """
    links = ManipulatorParams(m1=m1, m2=m2, l1=l1, l2=l2, lc1=l1 / 2, lc2=l2 / 2, I1=m1 * l1 ** 2 / 12,
                              I2=m2 * l2 ** 2 / 12)
    return two_link_manipulator(name=name, params=links, gravity=gravity).system
