"""A fixed-base serial manipulator from a URDF file (``es.library.from_urdf``).

``H(q) q'' + C(q, q') q' + G(q) = tau`` of the URDF's rigid bodies, as a
:meth:`~esiac_sym.System.mechanical` system with ``x = [q; q']``,
``M = H``, ``fM = -(C q' + G)`` and ``y = q`` (or a given output), the
recursive Newton-Euler algorithm as its inverse dynamics (the controller
``u = H (v - rho) + C q' + G`` is evaluated by it) and the URDF's position and
velocity limits as the default domain.

Built on adam-robotics (``pip install 'esiac_sym[urdf]'``, imported only
here), with its CasADi backend. Why adam and not urdf2casadi (both agree with
Pinocchio to 1e-15 on the UR5 of example-robot-data): adam is maintained
(release 0.5.0 in 2025-12; urdf2casadi's last is 1.2.0 of 2022-03, on
urdf_parser_py 0.0.4 of 2021) and models trees (locked branches keep their
mass); urdf2casadi's inverse dynamics takes 676 operations on the UR5 against
735 here, not a reason to build on an unmaintained parser. What each part comes from:

* the URDF's links and joints are read here (ElementTree) to check the
  structure and to name precisely what is not a fixed-base serial chain;
  adam parses the subtree handed to it (inertials, origins), with the joints
  not actuated made fixed at 0;
* the inverse dynamics ``tau(q, q', q'')``: adam's recursive Newton-Euler
  carries no joint accelerations (its ``rnea`` is the reduced one, for bias
  forces), so :func:`_rnea` runs the algorithm (Featherstone, *Rigid Body
  Dynamics Algorithms*, Table 5.1) over adam's tree with adam's link spatial
  inertias and joint transforms, plus the ``S_i q''_i`` term; 735 operations for
  the UR5, 868 for the Panda;
* ``H = d tau / d q''`` (exact: tau is affine in ``q''``), ``C q' + G = tau(q, q', 0)``,
  ``G = tau(q, 0, 0)``; :meth:`System.mechanical` checks ``tau`` against ``H w - fM``;
* two defects of adam 0.5.0 for prismatic joints are worked around here: its
  motion subspace has 12 rows, and its transform translates along the axis
  before the joint origin's rotation (wrong for ``rpy != 0``); the tests check
  prismatic joints on tilted origins against Pinocchio.

Choices (each a parameter):

* the model is the subtree of ``root`` (default: the URDF's root link), fixed to
  the world; ``gravity`` is in ``root``'s frame (default ``(0, 0, -9.81)``
  m/s^2, z up as ROS's REP 103, the default of Pinocchio and MuJoCo);
* the joints are ``joints`` (in that order), or the movable joints from ``root``
  to ``tip``, or (neither given) every movable joint of the subtree, which must
  then be one chain. Every other movable joint is locked at its zero position,
  and the bodies behind it stay on as a rigid payload (as Pinocchio's
  ``buildReducedModel``): a gripper past ``tip`` keeps its mass;
* the domain: ``[lower, upper]`` of each joint's ``<limit>`` and ``|q'| <=
  velocity``; a continuous joint (no position limit) gets ``[-pi, pi]``, so does a
  revolute one with ``lower = upper = 0`` (URDF writers' "no limit"; said in
  ``System.notes``, the design's warnings), and a missing or zero velocity limit
  ``DEFAULT_VELOCITY``;
* ``input_limits="effort"``: the joints' ``effort`` limits become the
  actuator limits (the runtime saturates there, the report draws them).

Floating and planar joints, closed chains (a link that is the child of two
joints), mimic joints among the selected ones, and branches are errors that
name the joint. The axis and ``<mimic>`` of a fixed joint mean nothing and are
not read (xacro writes ``axis xyz="0 0 0"`` there).

What is checked before any symbolic work, each defect one line naming the file,
the link or joint, the element and the rule:

* every number (origins, masses, inertias, limits) is finite, and masses,
  lengths and inertias are at most :data:`MAX_MAGNITUDE` (SI units);
* every link a selected joint moves is a rigid body: mass >= 0, no inertia
  without mass, the inertia about its centre of mass positive semidefinite (a
  point mass is allowed) with principal moments ``I1 + I2 >= I3``
  (``inertia_rules="semidefinite"`` designs a broken triangle inequality as
  given, with a note: ``H`` stays positive definite);
* every selected joint moves some mass; then ``H(q)`` is checked positive
  definite at 17 points of the domain (a revolute joint moving only point
  masses on its axis);
* the size: at most :data:`MAX_JOINTS` joints and :data:`MAX_BYTES` of file.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import casadi as ca
import numpy as np

from ..errors import ModelError
from ..model.expressions import resolve_path
from ..model.parameters import Parameters
from ..model.system import System
from ..model.payload import Payload

__all__ = ["URDFJoint", "URDFRobot", "from_urdf", "load_urdf", "DEFAULT_GRAVITY", "DEFAULT_VELOCITY", "MAX_JOINTS",
           "MAX_BYTES", "MAX_MAGNITUDE"]

#: Gravity in the root link's frame: 9.81 m/s^2 along -z (REP 103, z up), Pinocchio's and MuJoCo's default.
DEFAULT_GRAVITY = (0.0, 0.0, -9.81)
#: |q'| bound of the domain for a joint whose URDF gives no (or a zero) velocity limit [rad/s or m/s].
DEFAULT_VELOCITY = 10.0

_MOVABLE = ("revolute", "continuous", "prismatic")
_KNOWN = _MOVABLE + ("fixed", "floating", "planar")


@dataclass(frozen=True)
class URDFJoint:
    """One ``<joint>`` of the URDF, as read."""

    name: str
    type: str
    parent: str
    child: str
    lower: Optional[float] = None
    upper: Optional[float] = None
    velocity: Optional[float] = None
    effort: Optional[float] = None
    damping: float = 0.0
    friction: float = 0.0
    mimic: Optional[str] = None
    axis: Tuple[float, float, float] = (1.0, 0.0, 0.0)

    @property
    def movable(self) -> bool:
        return self.type in _MOVABLE


@dataclass(frozen=True)
class URDFRobot:
    """What :func:`load_urdf` built: the ``System`` and the parts it was built from (in ``system.x``)."""

    system: System
    path: str
    joints: Tuple[URDFJoint, ...]
    locked: Tuple[str, ...]
    root: str
    gravity: Tuple[float, float, float]
    H: ca.SX = field(repr=False)
    bias: ca.SX = field(repr=False)  # C(q, q') q' + G(q)
    G: ca.SX = field(repr=False)
    rnea: ca.Function = field(repr=False)  # (q, dq, ddq) -> tau

    @property
    def joint_names(self) -> Tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def to_dict(self) -> dict:
        return {"path": self.path, "root": self.root, "joints": list(self.joint_names), "locked": list(self.locked),
                "gravity": list(self.gravity)}


def _fail(path: str, msg: str) -> ModelError:
    return ModelError(f"{path}: {msg}")


def _float(el, attr: str, path: str, where: str, default=None) -> Optional[float]:
    v = el.get(attr) if el is not None else None
    if v is None:
        return default
    try:
        x = float(v)
    except ValueError:
        raise _fail(path, f"{where}: {attr}={v!r} is not a number") from None
    if not math.isfinite(x):
        raise _fail(path, f"{where}: {attr}={v!r} is not finite")
    if abs(x) > MAX_MAGNITUDE:
        raise _fail(path, f"{where}: {attr}={v!r}: |value| above {MAX_MAGNITUDE:g} is not a robot's (a unit error?); "
                          "from_urdf takes SI units")
    return x


#: Most joints from_urdf designs: the symbolic design's time and memory grow as n^2 to n^3 (a serial chain of 64
#: joints: design and C in 11.5 s and 486 MiB, ``python -m benchmarks --sections 11``; 128 joints: 17 s and 2 GB
#: for the model alone, measured once by hand; 500 joints: 9.8 GB after 90 s, unfinished, issue 27).
MAX_JOINTS = 64
#: Largest URDF file read [bytes]: a robot's URDF without meshes is well under 1 MB (the Talos humanoid: 0.2 MB).
MAX_BYTES = 32 * 2 ** 20
#: Largest magnitude of a mass [kg], length [m] or inertia [kg m^2] in a URDF: beyond it, a number is a typo or a
#: unit error (mm for m, g for kg), and products in the dynamics lose every digit or overflow (1e308).
MAX_MAGNITUDE = 1e6
#: Tolerance of the inertia rules (positive semidefinite, triangle inequality) on the principal moments: relative to
#: their sum, plus an absolute 1e-12 kg m^2 (a 1 g ball of 1 mm radius has 4e-10), for CAD exports' rounding.
INERTIA_RTOL = 1e-9
INERTIA_ATOL = 1e-12


@dataclass(frozen=True)
class _Inertial:
    """A link's ``<inertial>``: mass [kg], the principal moments of its inertia about the centre of mass
    [kg m^2], ascending, and the tensor's entries (for the message)."""

    mass: float
    moments: Tuple[float, float, float]
    entries: Tuple[float, ...]

    @property
    def massless(self) -> bool:
        return self.mass == 0.0 and not any(self.entries)


def _number(text, path: str, where: str, limit: float = MAX_MAGNITUDE, unit: str = "") -> float:
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise _fail(path, f"{where}={text!r} is not a number") from None
    if not math.isfinite(x):
        raise _fail(path, f"{where}={text!r} is not finite")
    if abs(x) > limit:
        raise _fail(path, f"{where}={text!r}: |value| above {limit:g}{unit} is not a robot's (a unit error?); "
                          f"from_urdf takes SI units (kg, m, kg m^2)")
    return x


def _triple(el, attr: str, path: str, where: str, limit: float = MAX_MAGNITUDE) -> Tuple[float, float, float]:
    text = el.get(attr)
    if text is None:
        return (0.0, 0.0, 0.0)
    parts = text.split()
    if len(parts) != 3:
        raise _fail(path, f"{where} {attr}={text!r} is not 3 numbers")
    return tuple(_number(v, path, f"{where} {attr}", limit) for v in parts)


def _origin(el, path: str, where: str) -> None:
    """Check an ``<origin xyz= rpy=>``: 3 finite numbers each, lengths within :data:`MAX_MAGNITUDE` m."""
    if el is not None:
        _triple(el, "xyz", path, where)
        _triple(el, "rpy", path, where)


def _inertial(link: ET.Element, path: str) -> Optional[_Inertial]:
    """The link's ``<inertial>``, its numbers checked (None without one: a massless link, URDF's rule)."""
    el = link.find("inertial")
    if el is None:
        return None
    where = f"link {link.get('name')!r}: <inertial>"
    _origin(el.find("origin"), path, f"{where} <origin>")
    m = el.find("mass")
    if m is None or m.get("value") is None:
        raise _fail(path, f"{where} has no <mass value=...>")
    mass = _number(m.get("value"), path, f"{where} <mass> value", unit=" kg")
    it = el.find("inertia")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    if it is None:
        raise _fail(path, f"{where} has no <inertia ixx= ixy= ixz= iyy= iyz= izz=>")
    missing = [k for k in keys if it.get(k) is None]
    if missing:
        raise _fail(path, f"{where} <inertia> has no {', '.join(missing)}")
    e = [_number(it.get(k), path, f"{where} <inertia> {k}", unit=" kg m^2") for k in keys]
    J = np.array([[e[0], e[1], e[2]], [e[1], e[3], e[4]], [e[2], e[4], e[5]]])
    return _Inertial(mass=mass, moments=tuple(float(v) for v in np.linalg.eigvalsh(J)), entries=tuple(e))


def _physical(path: str, name: str, ine: _Inertial, rules: str = "physical") -> Tuple[str, ...]:
    """The rigid-body rules for a link that moves: mass >= 0, no inertia without mass, the inertia about the centre
    of mass positive semidefinite (a point mass, zero tensor, is allowed) with principal moments satisfying the
    triangle inequality ``I1 + I2 >= I3`` (within :data:`INERTIA_RTOL`, :data:`INERTIA_ATOL`). With ``rules =
    "semidefinite"`` a broken triangle inequality is a note (returned), not an error: ``H(q)`` stays positive definite
    with any positive semidefinite inertia, so the dynamics is well posed, only not a rigid body's."""
    where = f"link {name!r}: <inertial>"
    if ine.mass < 0:
        raise _fail(path, f"{where} <mass> value={ine.mass:g} kg is negative: a moving link needs mass >= 0")
    i1, i2, i3 = ine.moments
    tol = INERTIA_RTOL * (abs(i1) + abs(i2) + abs(i3)) + INERTIA_ATOL
    tensor = "ixx={:g} ixy={:g} ixz={:g} iyy={:g} iyz={:g} izz={:g}".format(*ine.entries)
    if ine.mass == 0 and i3 > tol:
        raise _fail(path, f"{where} has mass 0 but an inertia ({tensor}): a body without mass has none")
    if i1 < -tol:
        raise _fail(path, f"{where} <inertia> ({tensor}) is not positive semidefinite: principal moment {i1:.6g} "
                          "kg m^2 < 0")
    if i1 + i2 < i3 - tol:
        what = (f"{where} <inertia> ({tensor}) breaks the triangle inequality: principal moments {i1:.6g} + "
                f"{i2:.6g} < {i3:.6g} kg m^2, which no rigid body has")
        if rules == "physical":
            raise _fail(path, what + " (inertia_rules='semidefinite' designs it as given)")
        return (f"{os.path.basename(path)}: {what}; designed as given (inertia_rules='semidefinite')",)
    return ()


def _read(path: str) -> Tuple[ET.Element, Dict[str, URDFJoint], List[str], Dict[str, Optional[_Inertial]]]:
    """Parse the URDF: its XML root, joints by name (file order kept), link names and the links' inertials."""
    try:
        size = os.path.getsize(path)
        if size > MAX_BYTES:
            raise _fail(path, f"the file has {size} bytes; from_urdf reads URDFs up to {MAX_BYTES} bytes (meshes are "
                              "separate files: a robot's URDF is well under 1 MB)")
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as exc:
        raise _fail(path, f"cannot read the URDF: {exc.strerror or exc}") from None
    try:
        robot = ET.fromstring(data)
    except ET.ParseError as exc:
        raise _fail(path, f"not valid XML: {exc}") from None
    if robot.tag != "robot":
        hint = " (an MJCF model: from_urdf reads URDF; es.MuJoCoPlant runs MJCF)" if robot.tag == "mujoco" else ""
        raise _fail(path, f"not a URDF: its root element is <{robot.tag}>, not <robot>{hint}")
    links, inertials = [], {}
    for el in robot.findall("link"):
        nm = el.get("name")
        if not nm:
            raise _fail(path, "a <link> has no name")
        if nm in links:
            raise _fail(path, f"link {nm!r} is defined twice")
        links.append(nm)
        inertials[nm] = _inertial(el, path)
    joints: Dict[str, URDFJoint] = {}
    child_of: Dict[str, str] = {}
    for el in robot.findall("joint"):
        nm, typ = el.get("name"), el.get("type")
        if not nm:
            raise _fail(path, "a <joint> has no name")
        where = f"joint {nm!r}"
        if nm in joints:
            raise _fail(path, f"{where} is defined twice")
        if typ not in _KNOWN:
            raise _fail(path, f"{where} has type {typ!r}; URDF joints are {', '.join(_KNOWN)}")
        par, chi = el.find("parent"), el.find("child")
        parent = par.get("link") if par is not None else None
        child = chi.get("link") if chi is not None else None
        if not parent or not child:
            raise _fail(path, f"{where} needs <parent link=...> and <child link=...>")
        for ln in (parent, child):
            if ln not in links:
                raise _fail(path, f"{where} refers to link {ln!r}, which the URDF does not define")
        if child in child_of:
            raise _fail(path, f"{where} makes link {child!r} the child of a second joint (joint {child_of[child]!r} is "
                              "the first): a closed kinematic chain; from_urdf models fixed-base serial chains")
        child_of[child] = nm
        lim, dyn, mim, ax = el.find("limit"), el.find("dynamics"), el.find("mimic"), el.find("axis")
        _origin(el.find("origin"), path, f"{where}: <origin>")
        axis = (1.0, 0.0, 0.0)  # URDF's default
        if typ in _MOVABLE and ax is not None and ax.get("xyz") is not None:
            # a fixed (or floating, planar) joint's axis means nothing: xacro often writes "0 0 0" there
            try:
                axis = tuple(float(v) for v in ax.get("xyz").split())
            except ValueError:
                axis = ()
            norm = math.sqrt(sum(v * v for v in axis)) if len(axis) == 3 else 0.0
            if not (math.isfinite(norm) and norm > 0):
                raise _fail(path, f"{where}: axis xyz={ax.get('xyz')!r} is not a nonzero 3-vector")
            axis = tuple(v / norm for v in axis)
        for attr in ("velocity", "effort"):
            v = _float(lim, attr, path, where)
            if v is not None and v < 0:
                raise _fail(path, f"{where}: <limit> {attr}={lim.get(attr)!r} is negative: it is a magnitude (|q'| or "
                                  "|tau| at most it; 0 or none: no limit)")
        joints[nm] = URDFJoint(
            name=nm, type=typ, parent=parent, child=child,
            lower=_float(lim, "lower", path, where), upper=_float(lim, "upper", path, where),
            velocity=_float(lim, "velocity", path, where), effort=_float(lim, "effort", path, where),
            damping=_float(dyn, "damping", path, where, 0.0), friction=_float(dyn, "friction", path, where, 0.0),
            mimic=None if mim is None else (mim.get("joint") or "?"), axis=axis)
    return robot, joints, links, inertials


def _tree(path: str, joints: Dict[str, URDFJoint], links: List[str], root: Optional[str]):
    """The root link, each link's parent joint, and the subtree of the root (links in depth-first order)."""
    parent_joint = {j.child: j for j in joints.values()}
    roots = [ln for ln in links if ln not in parent_joint]
    if not roots:
        raise _fail(path, "every link is the child of a joint: the joints form a closed loop")
    if root is None:
        if len(roots) > 1:
            raise _fail(path, f"the URDF has {len(roots)} root links ({', '.join(roots)}); give root=")
        root = roots[0]
    elif root not in links:
        raise _fail(path, f"root link {root!r} is not in the URDF (links: {', '.join(links)})")
    children: Dict[str, List[URDFJoint]] = {}
    for j in joints.values():
        children.setdefault(j.parent, []).append(j)
    order, stack, seen = [], [root], set()
    while stack:
        ln = stack.pop()
        if ln in seen:  # unreachable after the two-parents check, kept as a guard against loops
            raise _fail(path, f"link {ln!r} is reached twice: a closed kinematic chain")
        seen.add(ln)
        order.append(ln)
        stack.extend(j.child for j in reversed(children.get(ln, [])))
    return root, parent_joint, order


def _path_joints(parent_joint, root: str, link: str) -> List[URDFJoint]:
    """The joints from ``root`` down to ``link`` (root first)."""
    out = []
    while link != root:
        j = parent_joint[link]
        out.append(j)
        link = j.parent
    return out[::-1]


def _select(path, joints, parent_joint, root, subtree, names, tip) -> List[URDFJoint]:
    """The actuated joints, checked to be one serial chain of revolute/prismatic joints."""
    inside = {parent_joint[ln].name for ln in subtree if ln != root}
    for nm in sorted(inside):
        j = joints[nm]
        if j.type in ("floating", "planar"):
            raise _fail(path, f"joint {nm!r} is {j.type}: a floating base or planar joint is not a fixed-base serial "
                              "chain of revolute and prismatic joints (give root= below it to fix the base there)")
    if tip is not None:
        if tip not in subtree:
            raise _fail(path, f"tip link {tip!r} is not in the URDF below root {root!r}")
        chain = [j for j in _path_joints(parent_joint, root, tip) if j.movable]
        if names is None:
            names = [j.name for j in chain]
    if names is None:
        names = [parent_joint[ln].name for ln in subtree if ln != root and parent_joint[ln].movable]
    names = list(names)
    if not names:
        between = f"between root {root!r} and tip {tip!r}" if tip is not None else f"below root {root!r}"
        raise _fail(path, f"no revolute, continuous or prismatic joint {between}")
    for nm in names:
        if not isinstance(nm, str):
            raise _fail(path, f"joints must be joint names (strings), got {nm!r}")
        if nm not in joints:
            raise _fail(path, f"joint {nm!r} is not in the URDF (movable joints: "
                              f"{', '.join(j.name for j in joints.values() if j.movable)})")
        if nm not in inside:
            raise _fail(path, f"joint {nm!r} is not below root {root!r}")
        if not joints[nm].movable:
            raise _fail(path, f"joint {nm!r} is {joints[nm].type}, not revolute, continuous or prismatic")
    if len(set(names)) != len(names):
        raise _fail(path, f"joints lists a joint twice: {names}")
    sel = [joints[nm] for nm in names]
    # one chain: sorted by depth, each joint lies on the path from the root to the deepest one
    depth = {j.name: len(_path_joints(parent_joint, root, j.child)) for j in sel}
    deepest = max(sel, key=lambda j: depth[j.name])
    on_path = {j.name for j in _path_joints(parent_joint, root, deepest.child)}
    for j in sel:
        if j.name not in on_path:
            raise _fail(path, f"joints {j.name!r} and {deepest.name!r} are on different branches: from_urdf models "
                              "one serial chain; choose its end with tip= (or list its joints with joints=)")
    selected = set(names)
    for j in joints.values():
        if j.mimic is None or not j.movable:  # a fixed joint's <mimic> moves nothing (xacro leaves them)
            continue
        if j.name in selected:
            raise _fail(path, f"joint {j.name!r} mimics joint {j.mimic!r}: mimic (coupled) joints are not modelled; "
                              "leave it out of joints= (it is then locked at 0)")
        if j.mimic in selected and j.name in inside:
            raise _fail(path, f"joint {j.name!r} mimics the selected joint {j.mimic!r}: it would have to move with it; "
                              "coupled joints are not modelled (remove it from the URDF)")
    return sel


def _below(parent_joint, subtree: List[str], joint: URDFJoint) -> List[str]:
    """The links ``joint`` moves: its child and every link after it (in ``subtree``'s order)."""
    out, inside = [], {joint.child}
    for ln in subtree:
        if ln == joint.child or (ln in parent_joint and parent_joint[ln].parent in inside):
            inside.add(ln)
            out.append(ln)
    return out


def _check_bodies(path, parent_joint, subtree, sel: Sequence[URDFJoint], inertials, rules) -> Tuple[str, ...]:
    """Before any symbolic work: every link a selected joint moves obeys :func:`_physical` (its notes are returned),
    and every selected joint moves some mass (else ``H(q)`` has a zero row)."""
    checked, notes = set(), []
    for j in sel:
        moved = _below(parent_joint, subtree, j)
        for ln in moved:
            if ln not in checked and inertials.get(ln) is not None:
                notes.extend(_physical(path, ln, inertials[ln], rules))
            checked.add(ln)
        if all(inertials.get(ln) is None or inertials[ln].massless for ln in moved):
            shown = ", ".join(repr(v) for v in moved[:4]) + (", ..." if len(moved) > 4 else "")
            raise _fail(path, f"joint {j.name!r} moves no mass: the links after it ({shown}) have no <inertial> or "
                              "mass 0, so H(q) is singular; give a link past it its mass and inertia, or lock it "
                              "(leave it out of joints=)")
    return tuple(notes)


def _check_H(path, H: ca.SX, q: ca.SX, sel: Sequence[URDFJoint], lo, up) -> None:
    """``H(q)`` positive definite at the centre of the position domain and 16 fixed points of it (a revolute joint
    moving only point masses on its axis passes :func:`_check_bodies` and has no inertia about that axis)."""
    n = q.numel()
    fun = ca.Function("H", [q], [H])
    rng = np.random.default_rng(0)
    lo_, up_ = np.asarray(lo[:n], float), np.asarray(up[:n], float)
    for k in range(17):
        qk = (lo_ + up_) / 2 if k == 0 else lo_ + (up_ - lo_) * rng.random(n)
        Hk = np.array(fun(qk), dtype=float)
        ev, vec = np.linalg.eigh(Hk)
        if not (np.all(np.isfinite(ev)) and ev[0] > 1e-12 * max(1.0, abs(ev[-1]))):
            j = sel[int(np.argmax(np.abs(vec[:, 0])))]
            raise _fail(path, f"H(q) is singular at q = [{', '.join(f'{v:.4g}' for v in qk)}] (smallest eigenvalue "
                              f"{ev[0]:.3g}): joint {j.name!r} moves no inertia about its axis there (its links' "
                              "masses lie on the axis with no <inertia>); give them their inertia")


def _pruned(robot: ET.Element, subtree: List[str], root: str, selected: Dict[str, URDFJoint]) -> str:
    """The URDF of ``root``'s subtree for adam: links (inertials only: no meshes) and joints, those not
    ``selected`` made fixed at their zero position, the selected ones with their axis normalized."""
    keep = set(subtree)
    out = ET.Element("robot", {"name": robot.get("name") or "robot"})
    for el in robot.findall("link"):
        if el.get("name") in keep:
            ln = ET.SubElement(out, "link", {"name": el.get("name")})
            inertial = el.find("inertial")
            if inertial is not None:
                if inertial.find("origin") is None:  # URDF's default; adam 0.5.0 needs it written
                    ET.SubElement(inertial, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
                ln.append(inertial)
    for el in robot.findall("joint"):
        chi = el.find("child")
        if chi is not None and chi.get("link") in keep and chi.get("link") != root:
            sel = selected.get(el.get("name"))
            j = ET.SubElement(out, "joint", {"name": el.get("name"), "type": sel.type if sel else "fixed"})
            for tag in ("origin", "parent", "child"):
                sub = el.find(tag)
                if sub is not None:
                    j.append(sub)
            if el.find("origin") is None:  # URDF's default; adam 0.5.0 needs it written
                ET.SubElement(j, "origin", {"xyz": "0 0 0", "rpy": "0 0 0"})
            if sel:  # limits do not enter the dynamics; urdf_parser_py wants a complete <limit>
                ET.SubElement(j, "axis", {"xyz": " ".join(repr(v) for v in sel.axis)})
                ET.SubElement(j, "limit", {"lower": "-1", "upper": "1", "effort": "1", "velocity": "1"})
    return ET.tostring(out, encoding="unicode")


def _adam(urdf: str, names: Sequence[str]):
    """adam's parsed model of the (pruned) URDF, with its CasADi spatial algebra."""
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            from adam.casadi.casadi_like import SpatialMath
            from adam.model import Model, build_model_factory
    except ImportError as exc:
        raise ModelError(f"from_urdf needs adam-robotics with its CasADi backend: pip install 'esiac_sym[urdf]' "
                         f"({exc})") from None
    math_ = SpatialMath()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        model = Model.build(factory=build_model_factory(description=urdf, math=math_), joints_name_list=list(names))
    return model, math_


def _crm(v: ca.SX) -> ca.SX:
    """Spatial motion cross product ``v x`` (adam's order: linear part first)."""
    lin, ang = v[0:3], v[3:6]
    return ca.vertcat(ca.horzcat(ca.skew(ang), ca.skew(lin)), ca.horzcat(ca.SX.zeros(3, 3), ca.skew(ang)))


#: Constants of the joints' fixed transforms and the links' inertias below this (relative to the matrix's largest
#: entry) are taken as exact zeros: the rounding of cos(pi/2) = 6e-17 in an rpy of pi/2, which would otherwise cost
#: a multiplication each in every product of the recursion.
ZERO = 1e-14


def _snap(m) -> ca.DM:
    a = np.array(ca.DM(m), dtype=float)
    a[np.abs(a) <= ZERO * max(1.0, np.abs(a).max())] = 0.0
    return ca.DM(a)


def _transform(math_, joint, sel: Optional[URDFJoint], qk) -> ca.SX:
    """The joint's spatial transform ``X_J(q) X_T`` (Featherstone's ``X_i``, parent to child coordinates).

    ``X_T``: the fixed origin (adam's ``X_fixed_joint``), its rounding-level constants zeroed (:data:`ZERO`);
    ``X_J``: the motion in the joint frame, a rotation by ``q`` about the axis (adam's ``X_revolute_joint`` at the
    origin) or a translation by ``q`` along it (the axis is in the joint frame, URDF: adam 0.5.0's
    ``X_prismatic_joint`` translates along the unrotated axis, wrong when the origin has a rotation).
    """
    X_T = _snap(math_.X_fixed_joint(joint.origin.xyz, joint.origin.rpy).array)
    if sel is None or qk is None:  # fixed, or locked at 0
        return ca.SX(X_T)
    zero = math_.asarray(np.zeros(3))
    if sel.type == "prismatic":
        X_J = ca.SX(math_.X_fixed_joint(math_.asarray(ca.SX(list(sel.axis)) * qk), zero).array)
    else:
        X_J = ca.SX(math_.X_revolute_joint(zero, zero, math_.asarray(np.array(sel.axis)), math_.asarray(qk)).array)
    return ca.mtimes(X_J, X_T)


def _rnea(model, math_, sel: Sequence[URDFJoint], q: ca.SX, dq: ca.SX, ddq: ca.SX, gravity,
          extra: Optional[Dict[str, ca.SX]] = None) -> ca.SX:
    """Fixed-base recursive Newton-Euler with joint accelerations over adam's tree (Featherstone, Table 5.1).

    ``extra``: spatial inertias added to the named links' (a payload's, possibly in a symbol: tau stays affine in
    it). Gravity enters as the base's acceleration ``-g``. The motion subspace ``S`` of joint ``i`` is
    ``[0; a_i]`` (revolute) or ``[a_i; 0]`` (prismatic) in adam's order (linear part first), built
    here: adam 0.5.0's ``motion_subspace`` of a prismatic joint has 12 rows.
    """
    axes = {j.name: j for j in sel}
    n = q.numel()
    nodes = list(model.tree)
    index = {nd.name: i for i, nd in enumerate(nodes)}
    X, S, I, v, a, f, par, jidx = ([None] * len(nodes) for _ in range(8))
    a0 = ca.vertcat(*[-float(c) for c in gravity], 0, 0, 0)
    for i, nd in enumerate(nodes):
        link, joint, parent = nd.get_elements()
        I[i] = ca.SX(_snap(link.spatial_inertia().array))
        if extra and nd.name in extra:
            I[i] = I[i] + extra[nd.name]
        if joint is None:  # the root, fixed to the world
            v[i], a[i], par[i] = ca.SX.zeros(6), a0, -1
            f[i] = ca.mtimes(I[i], a[i])
            continue
        k = joint.idx
        dqi, ddqi = (dq[k], ddq[k]) if k is not None else (0, 0)
        X[i] = _transform(math_, joint, axes.get(joint.name), q[k] if k is not None else None)
        if k is None:
            S[i] = ca.SX.zeros(6)
        else:
            ax, zeros = ca.SX(list(axes[joint.name].axis)), ca.SX.zeros(3)
            S[i] = ca.vertcat(ax, zeros) if axes[joint.name].type == "prismatic" else ca.vertcat(zeros, ax)
        par[i], jidx[i] = index[parent.name], k
        vj = S[i] * dqi
        v[i] = ca.mtimes(X[i], v[par[i]]) + vj
        a[i] = ca.mtimes(X[i], a[par[i]]) + S[i] * ddqi + ca.mtimes(_crm(v[i]), vj)
        Iv = ca.mtimes(I[i], v[i])
        f[i] = ca.mtimes(I[i], a[i]) - ca.mtimes(_crm(v[i]).T, Iv)  # v x* (I v) = -(v x)' I v
    tau = [ca.SX(0)] * n
    for i in reversed(range(len(nodes))):
        if par[i] < 0:
            continue
        if jidx[i] is not None:
            tau[jidx[i]] = ca.mtimes(S[i].T, f[i])
        f[par[i]] = f[par[i]] + ca.mtimes(X[i].T, f[i])
    return ca.vertcat(*tau)


def _inertia_matrix(tau: ca.SX, ddq: ca.SX) -> ca.SX:
    """``H = d tau / d q''``, exact (tau is affine in ``q''``), symmetric by construction (its upper triangle)."""
    H = ca.jacobian(tau, ddq)
    return ca.triu(H) + ca.triu(H, False).T


def _domain(path, sel: Sequence[URDFJoint]):  # path: the errors'; the notes name the file alone
    """The default domain and its notes: ``[lower, upper]``, ``[-pi, pi]`` for a continuous joint, a revolute one
    without position limits or with ``lower = upper = 0`` (URDF's writers put ``0 0`` for "no limit"), and
    ``|q'| <= velocity`` or :data:`DEFAULT_VELOCITY`."""
    lo, up, notes = [], [], []
    for j in sel:
        if j.type == "continuous" or (j.lower is None and j.upper is None and j.type == "revolute"):
            ql, qu = -math.pi, math.pi
        elif j.type == "revolute" and j.lower == 0.0 and j.upper == 0.0:
            ql, qu = -math.pi, math.pi
            notes.append(f"{os.path.basename(path)}: joint {j.name!r}: <limit lower=0 upper=0> states no range; "
                         "its domain is [-pi, pi] rad (give domain= for another)")
        else:
            if j.lower is None or j.upper is None:
                raise _fail(path, f"joint {j.name!r} ({j.type}) has no <limit lower=... upper=...>; give domain=")
            ql, qu = j.lower, j.upper
            if not ql < qu:
                raise _fail(path, f"joint {j.name!r}: limit lower {ql} is not below upper {qu}; give domain=")
        lo.append(ql)
        up.append(qu)
    vel = [j.velocity if j.velocity else DEFAULT_VELOCITY for j in sel]
    return (lo + [-v for v in vel], up + vel), tuple(notes)


def _c_name(text: str) -> str:
    out = "".join(c if c.isalnum() or c == "_" else "_" for c in text)[:35] or "robot"
    return out if not out[0].isdigit() else "r" + out[:34]


def load_urdf(path: str, joints: Optional[Sequence[str]] = None, root: Optional[str] = None,
              tip: Optional[str] = None, gravity: Sequence[float] = DEFAULT_GRAVITY, domain=None,
              output: Optional[Callable[[ca.SX, ca.SX], ca.SX]] = None, output_names: Optional[Sequence[str]] = None,
              name: Optional[str] = None, input_limits: Optional[str] = "effort",
              inertia_rules: str = "physical", payload: Optional[Payload] = None) -> URDFRobot:
    """Build the manipulator of a URDF and keep its parts (see :func:`from_urdf` for the parameters)."""
    path = resolve_path(path)
    robot, urdf_joints, links, inertials = _read(path)
    root, parent_joint, subtree = _tree(path, urdf_joints, links, root)
    sel = _select(path, urdf_joints, parent_joint, root, subtree, joints, tip)
    if len(sel) > MAX_JOINTS:
        raise _fail(path, f"{len(sel)} joints selected; from_urdf designs at most {MAX_JOINTS} (the symbolic "
                          f"design's time and memory grow as n^3 and more: README, Trust); choose a chain with tip= "
                          "or joints=")
    if inertia_rules not in ("physical", "semidefinite"):
        raise _fail(path, f"inertia_rules must be 'physical' or 'semidefinite', got {inertia_rules!r}")
    notes = _check_bodies(path, parent_joint, subtree, sel, inertials, inertia_rules)
    if domain is None:
        domain, more = _domain(path, sel)
        notes += more
    try:
        grav = tuple(float(v) for v in np.asarray(gravity, dtype=float).ravel())
    except (TypeError, ValueError):
        raise _fail(path, f"gravity must be 3 numbers (m/s^2, in the root link's frame), got {gravity!r}") from None
    if len(grav) != 3 or not all(math.isfinite(v) for v in grav):
        raise _fail(path, f"gravity must be 3 finite numbers (m/s^2, in the root link's frame), got {gravity!r}")
    if input_limits not in ("effort", None):
        raise _fail(path, f"input_limits must be 'effort' (the URDF's effort limits) or None, got {input_limits!r}")
    if payload is not None and not isinstance(payload, Payload):
        raise _fail(path, f"payload must be an es.library.Payload, got {type(payload).__name__}")
    names = [j.name for j in sel]
    model, math_ = _adam(_pruned(robot, subtree, root, {j.name: j for j in sel}), names)
    n = len(sel)
    x = ca.SX.sym("x", 2 * n)
    q, dq = x[:n], x[n:]
    w = ca.SX.sym("ddq", n)
    theta, extra = None, {}
    if payload is not None:
        if payload.link not in {nd.name for nd in model.tree}:
            raise _fail(path, f"payload link {payload.link!r} is not a link of the model (the subtree of {root!r}: "
                              f"{', '.join(nd.name for nd in model.tree)})")
        theta = ca.SX.sym(payload.name) if payload.uncertain else None
        extra[payload.link] = payload.spatial_inertia(theta if theta is not None else payload.mass)
    tau_theta = _rnea(model, math_, sel, q, dq, w, grav, extra)
    tau = tau_theta if theta is None else ca.substitute(tau_theta, theta, ca.SX(payload.nominal_mass))
    rnea = ca.Function("rnea", [q, dq, w], [tau], ["q", "dq", "ddq"], ["tau"])
    zero = ca.SX.zeros(n)
    H = _inertia_matrix(tau, w)
    bias = rnea(q, dq, zero)
    G = rnea(q, zero, zero)
    H_theta, bias_theta = H, bias
    if theta is not None:
        H_theta, bias_theta = _inertia_matrix(tau_theta, w), ca.substitute(tau_theta, w, zero)
    try:
        lo_q, up_q = System._check_domain(domain, 2 * n)
    except ModelError:
        lo_q = up_q = None  # System names the defect below
    if lo_q is not None:
        _check_H(path, H, q, sel, lo_q, up_q)
    unit_q = ["m" if j.type == "prismatic" else "rad" for j in sel]
    out_units = unit_q
    if output is None:
        h, out_names = q, names
    elif callable(output):
        h, out_names, out_units = output(q, dq), output_names, None
    elif not isinstance(output, str) and all(isinstance(v, str) for v in output) and len(output) > 0:
        missing = [v for v in output if v not in names]
        if missing:
            raise _fail(path, f"output joint {missing[0]!r} is not one of the joints ({', '.join(names)})")
        pick = [names.index(v) for v in output]
        h, out_names, out_units = ca.vertcat(*[q[i] for i in pick]), list(output), [unit_q[i] for i in pick]
    else:
        raise _fail(path, f"output must be a callable (q, dq) -> SX or a list of joint names, got {output!r}")
    lim = None
    if input_limits == "effort":
        eff = [j.effort if j.effort else math.inf for j in sel]
        lim = ([-e for e in eff], eff)
    kw = dict(state_names=names + [f"d{nm}" for nm in names], input_names=[f"tau_{nm}" for nm in names],
              output_names=out_names, state_units=unit_q + [u + "/s" for u in unit_q],
              input_units=["N" if u == "m" else "N m" for u in unit_q],
              output_units=out_units, time_unit="s", input_limits=lim, notes=notes)

    def inverse_dynamics(acc: ca.SX) -> ca.SX:
        return ca.substitute(tau_theta, w, acc) if theta is not None else rnea(q, dq, acc)

    par = None
    if theta is not None:
        par = Parameters(theta, prior=([payload.mass[0]], [payload.mass[1]]), nominal=[payload.nominal_mass],
                         names=[payload.name], units=["kg"], source=payload)
    try:
        system = System.mechanical(
            name=name or _c_name(robot.get("name") or os.path.splitext(os.path.basename(path))[0]), x=x,
            f0=ca.vertcat(dq, ca.SX.zeros(n, 1)), gB=ca.vertcat(ca.SX.zeros(n, n), ca.SX.eye(n)), M=H_theta,
            fM=-bias_theta, h=h, domain=domain, inverse_dynamics=inverse_dynamics, gravity=grav, parameters=par, **kw)
    except ModelError as exc:  # what the System refuses (a given domain, output, name): said with the file
        raise _fail(path, str(exc)) from None
    locked = tuple(parent_joint[ln].name for ln in subtree
                   if ln != root and parent_joint[ln].movable and parent_joint[ln].name not in set(names))
    return URDFRobot(system=system, path=path, joints=tuple(sel), locked=locked, root=root, gravity=grav, H=H,
                     bias=bias, G=G, rnea=rnea)


def from_urdf(path: str, joints: Optional[Sequence[str]] = None, root: Optional[str] = None,
              tip: Optional[str] = None, gravity: Sequence[float] = DEFAULT_GRAVITY, domain=None,
              output: Optional[Callable[[ca.SX, ca.SX], ca.SX]] = None, output_names: Optional[Sequence[str]] = None,
              name: Optional[str] = None, input_limits: Optional[str] = "effort",
              inertia_rules: str = "physical", payload: Optional[Payload] = None) -> System:
    """The fixed-base manipulator of a URDF as a mechanical ``System`` (see the module docstring).

    Parameters
    ----------
    path : str or path
        The URDF file. In a model file, a relative path is taken from the model file's folder.
    joints : sequence of str, optional
        The actuated joints, in the order of ``q`` (one serial chain).
        Default: the movable joints from ``root`` to ``tip``.
    root, tip : str, optional
        The base link (fixed to the world; default the URDF's root link) and the
        chain's last link (default: the subtree must be one chain).
    gravity : 3 floats
        In ``root``'s frame, m/s^2 (default ``(0, 0, -9.81)``).
    domain : (lower, upper), optional
        The ``2 n`` bounds of ``x = [q; q']``; default from the URDF's limits.
    output : callable or sequence of str, optional
        ``(q, dq) -> SX`` with ``output_names``, or joint names (their
        positions); default ``y = q``.
    name : str, optional
        Model name (the C prefix); default the URDF's robot name.
    input_limits : {"effort", None}
        Actuator limits from the joints' ``effort`` (default) or none.
    inertia_rules : {"physical", "semidefinite"}
        The rules for every link a selected joint moves (module docstring):
        ``"physical"`` (default) refuses a rotational inertia that breaks the
        triangle inequality, ``"semidefinite"`` designs it as given with a note
        (``H(q)`` stays positive definite). Either refuses a negative mass, a
        negative principal moment and inertia without mass.
    payload : Payload, optional
        A rigid body fixed to one of the model's links (:class:`Payload`):
        with a known mass, part of the robot; with a mass range, the System
        declares its mass an uncertain parameter (``system.parameters``,
        :class:`esiac_sym.Parameters`: prior = the range, the design model at
        the nominal mass), the dynamics exactly affine in it, for
        :class:`esiac_sym.PhysicalParameters`.

    Returns
    -------
    System
        ``System.mechanical`` with ``M = H(q)``, ``fM = -(C q' + G)``, the
        recursive Newton-Euler inverse dynamics; states ``q_j`` (the joint names)
        then ``d<joint>``, inputs ``tau_<joint>``.

    Raises
    ------
    ModelError
        Unreadable file, not a URDF, floating/planar joints, closed chains,
        mimic joints, branches, unknown joints or links, a missing adam; a
        number that is not finite or beyond :data:`MAX_MAGNITUDE`, a link that
        is not a rigid body, a joint that moves no mass, a singular ``H(q)``;
        more than :data:`MAX_JOINTS` joints or a file over :data:`MAX_BYTES`.
    """
    return load_urdf(path, joints=joints, root=root, tip=tip, gravity=gravity, domain=domain, output=output,
                     output_names=output_names, name=name, input_limits=input_limits,
                     inertia_rules=inertia_rules, payload=payload).system
