"""A rigid payload fixed to a robot's link: what a gripper holds (:class:`Payload`).

Declared on a URDF robot (:func:`esiac_sym.library.from_urdf` ``payload=``) with a mass range, the payload's
mass is an uncertain physical parameter of the model (:class:`esiac_sym.Parameters`, prior = the range,
nominal = its lower end unless given): the rigid-body dynamics are affine in it, and
:class:`esiac_sym.PhysicalParameters` designs the certainty-equivalence controller that learns it. With a
single mass it is part of the robot (a known load), and a :class:`esiac_sym.MuJoCoPlant` carries it in
MuJoCo (a fixed body added to the URDF it loads).

The payload is a body of mass ``m`` whose centre of mass is at ``offset`` in ``link``'s frame, with the
rotational inertia ``inertia`` about its centre of mass (default 0: a point mass). Its spatial inertia,
added to the link's in the recursive Newton-Euler algorithm, in adam's order (linear part first)::

    m [[I3, -S(c)], [S(c), -S(c) S(c)]] + [[0, 0], [0, I_c]],   S(c) the cross-product matrix of c,

linear in ``m`` for a given ``c`` and ``I_c``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple, Union

import casadi as ca
import numpy as np

from ..errors import ModelError
from .expressions import check_c_identifier

__all__ = ["Payload"]

#: the largest payload mass accepted [kg] (a unit error above)
MAX_PAYLOAD = 1e4


@dataclass(frozen=True)
class Payload:
    """A rigid body fixed to ``link``: a known mass, or a mass range the design learns (not in the paper).

    Parameters
    ----------
    link : str
        The URDF link it is fixed to (e.g. ``"panda_link8"``, the flange).
    mass : float or (float, float)
        Its mass in kg: one number (a known load), or ``(lower, upper)``, the prior range of an unknown
        mass (an uncertain parameter of the model, :class:`esiac_sym.Parameters`).
    offset : 3 floats
        Its centre of mass in ``link``'s frame [m] (default: the link's origin).
    inertia : 3 x 3, optional
        Rotational inertia about its centre of mass [kg m^2], fixed (default 0, a point mass).
    nominal : float, optional
        With a mass range: the mass of the design model (default: the range's lower end).
    name : str
        The parameter's name (default ``"payload_mass"``).

    Raises
    ------
    ModelError
        A mass that is negative, not finite or above :data:`MAX_PAYLOAD` kg, a range with lower > upper,
        an offset of other than 3 finite numbers, an inertia that is not a symmetric positive
        semidefinite 3 x 3 matrix, or a name that is not an identifier.

    Examples
    --------
    >>> import esiac_sym as es
    >>> p = es.library.Payload("panda_link8", mass=(0.0, 5.0), offset=(0, 0, 0.1))
    >>> p.uncertain, p.prior, p.nominal_mass
    (True, (0.0, 5.0), 0.0)
    """

    link: str
    mass: Union[float, Tuple[float, float]]
    offset: Sequence[float] = (0.0, 0.0, 0.0)
    inertia: Optional[Sequence[Sequence[float]]] = None
    nominal: Optional[float] = None
    name: str = "payload_mass"

    def __post_init__(self) -> None:
        where = f"payload on {self.link!r}"
        if not isinstance(self.link, str) or not self.link:
            raise ModelError(f"payload: link must be a link's name, got {self.link!r}")
        check_c_identifier(self.name, f"{where}: name")
        rng = self.mass if isinstance(self.mass, (tuple, list)) else None
        vals = rng if rng is not None else (self.mass,)
        try:
            vals = tuple(float(v) for v in vals)
        except (TypeError, ValueError):
            raise ModelError(f"{where}: mass must be a number or (lower, upper) in kg, got {self.mass!r}") from None
        if len(vals) not in (1, 2) or (rng is not None and len(vals) != 2):
            raise ModelError(f"{where}: mass must be a number or (lower, upper) in kg, got {self.mass!r}")
        for v in vals:
            if not math.isfinite(v) or v < 0 or v > MAX_PAYLOAD:
                raise ModelError(f"{where}: mass {v} kg must be finite, >= 0 and at most {MAX_PAYLOAD:g} kg")
        if len(vals) == 2 and vals[0] > vals[1]:
            raise ModelError(f"{where}: mass range ({vals[0]}, {vals[1]}) kg has lower > upper")
        object.__setattr__(self, "mass", vals if len(vals) == 2 else vals[0])
        try:
            off = tuple(float(v) for v in np.asarray(self.offset, dtype=float).ravel())
        except (TypeError, ValueError):
            raise ModelError(f"{where}: offset must be 3 numbers [m], got {self.offset!r}") from None
        if len(off) != 3 or not all(math.isfinite(v) and abs(v) <= 1e3 for v in off):
            raise ModelError(f"{where}: offset must be 3 finite numbers [m] (|.| <= 1000), got {self.offset!r}")
        object.__setattr__(self, "offset", off)
        if self.inertia is not None:
            try:
                In = np.asarray(self.inertia, dtype=float)
            except (TypeError, ValueError):
                raise ModelError(f"{where}: inertia must be a 3 x 3 matrix [kg m^2]") from None
            if In.shape != (3, 3) or not np.all(np.isfinite(In)) or not np.allclose(In, In.T, atol=1e-12) \
                    or np.linalg.eigvalsh(In).min() < -1e-12:
                raise ModelError(f"{where}: inertia must be a symmetric positive semidefinite 3 x 3 matrix [kg m^2]")
            object.__setattr__(self, "inertia", tuple(tuple(float(v) for v in row) for row in In))
        if self.nominal is not None:
            if rng is None:
                raise ModelError(f"{where}: nominal is the design model's mass within a mass range; this payload's "
                                 "mass is known")
            nom = float(self.nominal)
            if not math.isfinite(nom) or nom < 0:
                raise ModelError(f"{where}: nominal {nom} kg must be finite and >= 0")
            object.__setattr__(self, "nominal", nom)

    @property
    def uncertain(self) -> bool:
        """Whether the mass is a range (an uncertain parameter) rather than a known number."""
        return isinstance(self.mass, tuple)

    @property
    def prior(self) -> Tuple[float, float]:
        """The mass range (a known mass: the same number twice)."""
        return self.mass if self.uncertain else (self.mass, self.mass)

    @property
    def nominal_mass(self) -> float:
        """The design model's mass: ``nominal``, else the range's lower end, else the known mass."""
        if not self.uncertain:
            return self.mass
        return self.nominal if self.nominal is not None else self.mass[0]

    def spatial_inertia(self, m) -> ca.SX:
        """6 x 6 spatial inertia (adam's order, linear part first) of the payload of mass ``m`` (number or SX)."""
        c = ca.DM(list(self.offset))
        S = ca.skew(c)
        top = ca.horzcat(ca.SX.eye(3) * m, -S * m)
        Ic = ca.DM(self.inertia) if self.inertia is not None else ca.DM.zeros(3, 3)
        bottom = ca.horzcat(S * m, -ca.mtimes(S, S) * m + Ic)
        return ca.vertcat(top, bottom)

    def with_mass(self, mass: float) -> "Payload":
        """The same payload with a known mass (e.g. a true plant's)."""
        return Payload(self.link, mass=float(mass), offset=self.offset, inertia=self.inertia, name=self.name)

    def add_to_urdf(self, robot: ET.Element, path: str) -> None:
        """Add the payload (known mass) to a parsed URDF as a link on a fixed joint (for MuJoCo)."""
        if self.uncertain:
            raise ModelError(f"{path}: a payload added to a plant needs a known mass, got the range {self.mass}")
        links = {el.get("name") for el in robot.findall("link")}
        if self.link not in links:
            raise ModelError(f"{path}: payload link {self.link!r} is not a link of the URDF")
        name = f"esiac_{self.name}"
        link = ET.SubElement(robot, "link", {"name": name})
        ine = ET.SubElement(link, "inertial")
        ET.SubElement(ine, "origin", {"xyz": " ".join(repr(v) for v in self.offset), "rpy": "0 0 0"})
        ET.SubElement(ine, "mass", {"value": repr(float(self.mass))})
        In = np.zeros((3, 3)) if self.inertia is None else np.asarray(self.inertia)
        ET.SubElement(ine, "inertia", {k: repr(float(In[i, j])) for k, (i, j) in (("ixx", (0, 0)), ("ixy", (0, 1)),
                                   ("ixz", (0, 2)), ("iyy", (1, 1)), ("iyz", (1, 2)), ("izz", (2, 2)))})
        joint = ET.SubElement(robot, "joint", {"name": f"{name}_joint", "type": "fixed"})
        ET.SubElement(joint, "parent", {"link": self.link})
        ET.SubElement(joint, "child", {"link": name})
        ET.SubElement(joint, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})

    def to_dict(self) -> dict:
        return {"link": self.link, "mass": list(self.mass) if self.uncertain else self.mass,
                "offset": list(self.offset), "inertia": None if self.inertia is None else [list(r) for r in self.inertia],
                "name": self.name, **({"nominal": self.nominal_mass} if self.uncertain else {})}
