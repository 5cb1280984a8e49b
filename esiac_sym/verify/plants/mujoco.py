"""Verification stage: a MuJoCo model of the robot as a scenario's plant (``Scenario(plant=es.MuJoCoPlant(...))``).

:class:`MuJoCoPlant` says which model (a URDF or an MJCF file) and how to run
it; :func:`load` builds the ``mujoco.MjModel`` the run steps
(:mod:`esiac_sym.verify.targets.mujoco`) and a :class:`MuJoCoSetup` of what it read
and set, for the report:

* a URDF is read as text first: ``<visual>``/``<collision>`` elements whose
  mesh files are absent are dropped (named in the report; with contact off no
  geometry takes part in the dynamics), present meshes get absolute paths,
  movable joints that are not the design's are made fixed (locked at zero,
  their bodies kept as payload, as :func:`esiac_sym.library.from_urdf` does),
  and ``<mujoco><compiler discardvisual="true" inertiafromgeom="false"/>`` makes
  MuJoCo take the inertias from the ``<inertial>`` elements only. An MJCF file
  is loaded as it is;
* the joints map to the design's ``q`` by name (the design's first ``nq`` state
  names, ``x = [q; q']``), else by index (MuJoCo's order), stated in the report;
  input ``i`` is the generalized force of joint ``i`` (``System.mechanical``
  with ``gB = [0; I]``, as ``from_urdf`` builds it), applied as
  ``qfrc_applied``; the file's actuators are disabled;
* settings: the integrator (RK4 by default) and its time step, gravity
  (default: the design model's; the file's own when it gives the design
  model's accelerations at rest, else fitted to them by least squares over
  states of the domain, the residual reported: a URDF carries no gravity),
  contact off (``mjDSBL_CONTACT``) unless asked, MuJoCo's automatic
  reset off (a bad acceleration is a fault, not a silent restart); joint
  damping, armature, friction loss and stiffness and the joint-limit
  constraints are read from the model and reported, and kept or zeroed
  (``passive``, ``limits``);
* a check of the model against the design model: MuJoCo's smooth accelerations
  ``qacc_smooth`` and the design's ``f + g u`` (velocity rows) at states of the
  domain and seeded random inputs, and the mass matrices.

``mujoco`` (``pip install 'esiac_sym[mujoco]'``) is imported only by the
functions that load or run a model; :class:`MuJoCoPlant` itself needs nothing.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence, Tuple, Union

import casadi as ca
import numpy as np

from ...numbers import round_sig
from ...errors import DesignError, ModelError
from ...model.expressions import resolve_path
from ...model.payload import Payload
from ...synthesis.lie import LinearizationOptions, sample_domain

__all__ = ["MuJoCoPlant", "MuJoCoSetup", "INTEGRATORS", "INJECTIONS", "import_mujoco", "load", "CHECK_STATES"]

#: ``MuJoCoPlant.integrator`` -> MuJoCo's ``mjtIntegrator`` member.
INTEGRATORS = {"RK4": "mjINT_RK4", "Euler": "mjINT_EULER", "implicit": "mjINT_IMPLICIT",
               "implicitfast": "mjINT_IMPLICITFAST"}
#: Where the matched uncertainty is evaluated: at every RK4 stage, or once per step (held over its stages).
INJECTIONS = ("stage", "step")
#: States of the domain at which the MuJoCo model is checked against the design model (and gravity fitted).
CHECK_STATES = 16
_INSTALL = "pip install 'esiac_sym[mujoco]'"


def import_mujoco():
    """The ``mujoco`` module, or a one-line :class:`~esiac_sym.errors.DesignError` saying how to install it."""
    try:
        import mujoco
    except ImportError:
        raise DesignError(f"a MuJoCo plant needs the mujoco package: {_INSTALL}") from None
    return mujoco


@dataclass(frozen=True)
class MuJoCoPlant:
    """A MuJoCo model of the robot as the scenario's plant (see the module docstring).

    The scenario then runs its CasADi sampled run (the compiled runtime with a
    zero-order hold, :mod:`esiac_sym.verify.targets.sampled`) and the MuJoCo run: the
    same compiled runtime computes the torques every ``T_s`` from MuJoCo's
    state, MuJoCo steps between samples, every cycle restarts at the
    scenario's ``x0`` with MuJoCo's time at ``k t_f``, and the scenario's true
    uncertainty enters as the generalized force ``M(q) Delta f_v`` (``Delta f_v``
    the velocity rows of the matched ``Delta f``, ``M`` MuJoCo's own mass
    matrix, ``mj_mulM``). The report compares the two runs per iteration.

    Parameters
    ----------
    path : str
        A URDF (``<robot>``) or MJCF (``<mujoco>``) file. Relative: to the model
        file's folder (to the working directory outside a model file).
    gravity : None, "file" or 3 floats
        None (default): the design model's gravity: the vector its dynamics
        were built with when it states one (``from_urdf(gravity=...)``, kept in
        ``System.form.gravity``); else the file's own when it gives the design
        model's accelerations at rest, else the least-squares fit to them over
        states of the domain (the residual is reported, and the report says a
        fit also absorbs a mass the two models do not share); ``"file"``:
        MuJoCo's value for the file (MJCF ``<option gravity>``, MuJoCo's
        ``(0, 0, -9.81)`` for a URDF); 3 numbers in m/s^2, world frame.
    timestep : float, optional
        MuJoCo's step. Default: the sampled run's plant step (``T_s`` over its
        RK4 steps per sample): the two integrations are the same scheme on the
        same grid. It must divide ``T_s``.
    integrator : {"RK4", "Euler", "implicit", "implicitfast"}
        MuJoCo's integrator (RK4 is the sampled run's).
    contact : bool
        Keep contacts (default off, ``mjDSBL_CONTACT``: the design model has none).
    passive : bool
        Keep the model's joint damping, armature, friction loss and stiffness
        (default); False zeroes them. Either way they are reported.
    limits : bool
        Keep the joint-limit constraints (default); False disables them.
    injection : {"stage", "step"}
        The uncertainty's generalized force at every RK4 stage (default, as the
        CasADi plant evaluates it; a control callback) or once per step.
    joints : sequence of str, optional
        The MuJoCo joint of each entry of the design's ``q``. Default: by name,
        else by index.
    rtol : float
        The relative agreement of ``J`` per iteration the report judges (1e-3).
    base : str, optional
        The folder a relative ``path`` starts from (default: the model file's
        folder, or the working directory).
    payload : es.library.Payload, optional
        A load of known mass fixed to one of the URDF's links (added to the file
        MuJoCo loads as a body on a fixed joint): the robot carrying what its
        gripper holds. The CasADi runs of the scenario then integrate the same
        robot with the same payload (``from_urdf(path, payload=...)``), so the
        sampled run and the MuJoCo run stay comparable.

    Raises
    ------
    DesignError
        A malformed option, or ``path`` names no file.

    Examples
    --------
    The plant is only described here (the file must exist; nothing imports
    ``mujoco`` until a run loads it):

    >>> import os, shutil, tempfile
    >>> import esiac_sym as es
    >>> folder = tempfile.mkdtemp()
    >>> with open(os.path.join(folder, "arm.xml"), "w") as f:
    ...     _ = f.write("<mujoco/>")
    >>> plant = es.MuJoCoPlant("arm.xml", base=folder, timestep=1e-4)
    >>> plant.to_dict()["integrator"], os.path.basename(plant.file)
    ('RK4', 'arm.xml')
    >>> es.MuJoCoPlant("absent.urdf", base=folder)
    Traceback (most recent call last):
    ...
    esiac_sym.errors.DesignError: MuJoCoPlant: absent.urdf is not a file (looked for .../absent.urdf)
    >>> shutil.rmtree(folder)

    In a model file next to ``urdf/two_link_arm.urdf`` (examples/two_link_urdf.py; needs the
    mujoco package and a C compiler, so it is not run here):

    >>> es.Scenario("mujoco", delta=delta_t, iterations=20,                     # doctest: +SKIP
    ...             plant=es.MuJoCoPlant("urdf/two_link_arm.urdf"))
    >>> vr = es.verify_design(result)                                          # doctest: +SKIP
    >>> vr.scenarios[0].mujoco.J_relative_difference.max() < 1e-3             # doctest: +SKIP
    True
    """

    path: str
    gravity: Union[None, str, Sequence[float]] = None
    timestep: Optional[float] = None
    integrator: str = "RK4"
    contact: bool = False
    passive: bool = True
    limits: bool = True
    injection: str = "stage"
    joints: Optional[Sequence[str]] = None
    rtol: float = 1e-3
    base: Optional[str] = field(default=None, repr=False, compare=False)
    payload: Optional[Payload] = None

    def __post_init__(self) -> None:
        what = "MuJoCoPlant"
        if self.payload is not None:
            if not isinstance(self.payload, Payload):
                raise DesignError(f"{what} payload must be an es.library.Payload, got {type(self.payload).__name__}")
            if self.payload.uncertain:
                raise DesignError(f"{what} payload: a plant carries a known mass, got the range {self.payload.mass} "
                                  "kg (give the true mass: Payload(..., mass=2.0))")
        if not isinstance(self.path, (str, os.PathLike)) or not os.fspath(self.path):
            raise DesignError(f"{what} path must be a URDF or MJCF file name, got {self.path!r}")
        object.__setattr__(self, "path", os.fspath(self.path))
        if self.base is None:
            object.__setattr__(self, "base", os.path.abspath(resolve_path(".")))
        if not os.path.isfile(self.file):
            raise DesignError(f"{what}: {self.path} is not a file (looked for {self.file})")
        g = self.gravity
        if g is not None and g != "file":
            try:
                arr = np.asarray(g, dtype=float).ravel()
            except (TypeError, ValueError):
                arr = np.zeros(0)
            if isinstance(g, str) or arr.size != 3 or not np.all(np.isfinite(arr)):
                raise DesignError(f"{what} gravity must be None (fitted to the design model), 'file' or 3 finite "
                                  f"numbers in m/s^2, got {g!r}")
            object.__setattr__(self, "gravity", tuple(float(v) for v in arr))
        if self.timestep is not None and (isinstance(self.timestep, bool) or not isinstance(self.timestep, (int, float))
                                          or not math.isfinite(self.timestep) or self.timestep <= 0):
            raise DesignError(f"{what} timestep must be a positive number or None (the sampled run's step), got "
                              f"{self.timestep!r}")
        if self.integrator not in INTEGRATORS:
            raise DesignError(f"{what} integrator must be one of {', '.join(INTEGRATORS)}, got {self.integrator!r}")
        for nm in ("contact", "passive", "limits"):
            if not isinstance(getattr(self, nm), bool):
                raise DesignError(f"{what} {nm} must be True or False, got {getattr(self, nm)!r}")
        if self.injection not in INJECTIONS:
            raise DesignError(f"{what} injection must be 'stage' (every RK4 stage) or 'step', got {self.injection!r}")
        if self.joints is not None:
            if isinstance(self.joints, str) or not all(isinstance(j, str) for j in self.joints):
                raise DesignError(f"{what} joints must be a list of MuJoCo joint names, got {self.joints!r}")
            object.__setattr__(self, "joints", tuple(self.joints))
        if isinstance(self.rtol, bool) or not isinstance(self.rtol, (int, float)) or not 0 < self.rtol < 1:
            raise DesignError(f"{what} rtol must be a number in (0, 1), got {self.rtol!r}")

    @property
    def file(self) -> str:
        """The model file's absolute path."""
        return os.path.normpath(os.path.join(self.base, self.path))

    def to_dict(self) -> dict:
        """The options as data (the path as given: no absolute path in a committed report)."""
        d = {k: v for k, v in self.__dict__.items() if k != "base"}
        d["kind"] = "MuJoCoPlant"
        d["gravity"] = list(self.gravity) if isinstance(self.gravity, tuple) else self.gravity
        d["joints"] = None if self.joints is None else list(self.joints)
        if self.payload is None:
            d.pop("payload")
        else:
            d["payload"] = self.payload.to_dict()
        return d


@dataclass(frozen=True)
class MuJoCoSetup:
    """The MuJoCo model as the run steps it, and what was read from the file (per design joint)."""

    model: Any = field(repr=False)
    path: str
    format: str
    mujoco_version: str
    actuators: int
    joints: Tuple[str, ...]
    mapping: str
    qpos_address: Tuple[int, ...]
    dof_address: Tuple[int, ...]
    locked: Tuple[str, ...]
    dropped: Tuple[str, ...]
    gravity: Tuple[float, float, float]
    gravity_source: str
    gravity_residual: Optional[float]
    timestep: Optional[float]
    integrator: str
    contact: bool
    damping: Tuple[float, ...]
    armature: Tuple[float, ...]
    frictionloss: Tuple[float, ...]
    stiffness: Tuple[float, ...]
    passive: bool
    limits: Tuple[Optional[Tuple[float, float]], ...]
    limits_on: bool
    acceleration_difference: float
    mass_matrix_difference: float

    @property
    def has_passive(self) -> bool:
        """Does the file give any joint damping, armature, friction loss or stiffness?"""
        return any(v != 0 for v in self.damping + self.armature + self.frictionloss + self.stiffness)

    def to_dict(self) -> dict:
        # the release of MuJoCo is provenance (the record's "provenance"), not a setting of the run
        d = {k: v for k, v in self.__dict__.items() if k not in ("model", "qpos_address", "dof_address",
                                                                "mujoco_version")}
        d["limits"] = [None if lim is None else list(lim) for lim in self.limits]
        for k in ("joints", "locked", "dropped", "gravity", "damping", "armature", "frictionloss", "stiffness"):
            d[k] = list(d[k])
        return d


# -- the file -------------------------------------------------------------------------------------------------
def _mesh_file(filename: str, folder: str) -> Optional[str]:
    """A mesh reference of a URDF as an absolute path when the file is there (``package://pkg/rel`` tried as
    ``rel`` and ``pkg/rel`` from the URDF's folder and its parents); else None."""
    cands = []
    if filename.startswith("package://"):
        rest = filename[len("package://"):]
        pkg_rel = rest.split("/", 1)[1] if "/" in rest else rest
        for up in range(4):
            base = os.path.join(folder, *[".."] * up)
            cands += [os.path.join(base, pkg_rel), os.path.join(base, rest)]
    elif filename.startswith("file://"):
        cands.append(filename[len("file://"):])
    else:
        cands.append(filename if os.path.isabs(filename) else os.path.join(folder, filename))
    return next((os.path.abspath(c) for c in cands if os.path.isfile(c)), None)


def _urdf_text(plant: MuJoCoPlant, root: ET.Element, keep: Optional[Sequence[str]]) -> Tuple[str, list, list]:
    """The URDF as MuJoCo loads it: absent meshes dropped, other joints locked, inertias from <inertial>."""
    folder = os.path.dirname(plant.file)
    dropped, locked = [], []
    for link in root.findall("link"):
        for kind in ("visual", "collision"):
            for el in link.findall(kind):
                mesh = el.find("geometry/mesh")
                if mesh is None:
                    continue
                found = _mesh_file(mesh.get("filename", ""), folder)
                if found is None:
                    link.remove(el)
                    dropped.append(f"{link.get('name')} {kind} ({os.path.basename(mesh.get('filename', ''))})")
                else:
                    mesh.set("filename", found)
    if keep is not None:
        for j in root.findall("joint"):
            if j.get("type") in ("revolute", "continuous", "prismatic") and j.get("name") not in keep:
                j.set("type", "fixed")
                locked.append(j.get("name"))
    for old in root.findall("mujoco"):
        root.remove(old)
    mj = ET.SubElement(root, "mujoco")
    ET.SubElement(mj, "compiler", {"discardvisual": "true", "inertiafromgeom": "false", "strippath": "false"})
    return ET.tostring(root, encoding="unicode"), dropped, locked


def _read(plant: MuJoCoPlant, design_q: Sequence[str]):
    """``(MjModel, format, dropped, locked)``: the file loaded (URDF rewritten as the module docstring says)."""
    mujoco = import_mujoco()
    try:
        root = ET.parse(plant.file).getroot()
    except (ET.ParseError, OSError) as exc:
        raise DesignError(f"MuJoCoPlant {plant.path}: not a readable XML file ({exc})") from None
    try:
        if root.tag == "robot":
            names = [j.get("name") for j in root.findall("joint")
                     if j.get("type") in ("revolute", "continuous", "prismatic")]
            keep = plant.joints if plant.joints is not None else (design_q if set(design_q) <= set(names) else None)
            if plant.payload is not None:
                try:
                    plant.payload.add_to_urdf(root, plant.path)
                except ModelError as exc:
                    raise DesignError(f"MuJoCoPlant {exc}") from None
            text, dropped, locked = _urdf_text(plant, root, keep)
            return mujoco.MjModel.from_xml_string(text), "URDF", dropped, locked
        if root.tag == "mujoco":
            if plant.payload is not None:
                raise DesignError(f"MuJoCoPlant {plant.path}: a payload is added to a URDF; in an MJCF file, add the "
                                  "body to the file")
            return mujoco.MjModel.from_xml_path(plant.file), "MJCF", [], []
    except ValueError as exc:  # mujoco's compile errors
        raise DesignError(f"MuJoCoPlant {plant.path}: MuJoCo cannot load it: {' '.join(str(exc).split())}") from None
    raise DesignError(f"MuJoCoPlant {plant.path}: neither a URDF (<robot>) nor an MJCF (<mujoco>) file, its root is "
                      f"<{root.tag}>")


# -- the design model -----------------------------------------------------------------------------------------
def _joint_count(result, path: str) -> int:
    s = result.system
    nq = s.p
    if s.n != 2 * nq:
        raise DesignError(f"MuJoCoPlant {path}: the design model has n = {s.n} states and p = {s.p} inputs; a MuJoCo "
                          "plant needs x = [q; q'] with one torque per joint (n = 2 p), as System.mechanical or "
                          "es.library.from_urdf build it")
    rng = np.random.default_rng(0)
    fg = ca.Function("fg", [s.x], [s.f[:nq], s.g[:nq, :]])
    for _ in range(4):
        x = rng.uniform(s.domain[0], s.domain[1])
        f, g = (np.array(v) for v in fg(x))
        if np.max(np.abs(f.ravel() - x[nq:])) > 1e-12 * (1 + np.max(np.abs(x))) or np.max(np.abs(g)) > 0:
            raise DesignError(f"MuJoCoPlant {path}: the design model's state is not x = [q; q'] (its first {nq} rows "
                              "must be q' with no input), as System.mechanical or es.library.from_urdf build it")
    if s.form is not None:
        try:
            gB = np.array(ca.evalf(s.form.gB))
        except RuntimeError:  # gB depends on x
            gB = None
        if gB is None or not np.array_equal(gB, np.vstack([np.zeros((nq, nq)), np.eye(nq)])):
            raise DesignError(f"MuJoCoPlant {path}: the design model's input must be the joint torques (gB = [0; I] "
                              "of System.mechanical)")
    return nq


def _mapping(plant, model, mujoco, design_q, locked) -> Tuple[list, str]:
    hinge, slide = int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)
    names = [model.joint(i).name for i in range(model.njnt)]
    bad = [nm or f"#{i}" for i, nm in enumerate(names) if int(model.jnt_type[i]) not in (hinge, slide)]
    if bad:
        raise DesignError(f"MuJoCoPlant {plant.path}: joint(s) {', '.join(bad)} are not hinge or slide joints (a "
                          "fixed-base serial arm has only those)")
    nq = len(design_q)
    if plant.joints is not None:
        missing = [j for j in plant.joints if j not in names]
        if missing or len(plant.joints) != nq:
            raise DesignError(f"MuJoCoPlant {plant.path}: joints {list(plant.joints)} must be {nq} of the model's "
                              f"joints {names}")
        order, how = [names.index(j) for j in plant.joints], "as given (MuJoCoPlant joints)"
    elif set(design_q) <= set(names):
        order, how = [names.index(j) for j in design_q], "by name"
    else:
        order = list(range(len(names)))
        how = (f"by index: the design's joint names ({', '.join(design_q)}) are not the model's "
               f"({', '.join(names)})")
    if model.njnt != nq or len(order) != nq:
        extra = [nm for i, nm in enumerate(names) if i not in order]
        raise DesignError(f"MuJoCoPlant {plant.path}: the model has {model.njnt} joints ({', '.join(names)}) but the "
                          f"design model {nq}" + (f"; {', '.join(extra)} are not the design's" if extra else ""))
    return order, how + (f"; locked at zero (fixed, payload kept): {', '.join(locked)}" if locked else "")


def _design_acc(s):
    u = ca.SX.sym("u", s.p)
    return ca.Function("xdot", [s.x, u], [s.f + ca.mtimes(s.g, u)])


def _states(s) -> np.ndarray:
    return sample_domain(*s.domain, LinearizationOptions(random_points=CHECK_STATES, grid_points=1, max_corners=1,
                                                         seed=5))[:, -CHECK_STATES:]


def _set_state(model, data, qadr, dadr, x) -> None:
    nq = len(qadr)
    data.qpos[:] = model.qpos0
    data.qvel[:] = 0.0
    data.qpos[list(qadr)] = x[:nq]
    data.qvel[list(dadr)] = x[nq:]


def _fit_gravity(result, model, mujoco, qadr, dadr) -> Tuple[Tuple[float, float, float], float, bool]:
    """The gravity that makes MuJoCo's accelerations at rest the design model's: ``(gravity, residual, file's)``.

    The file's own gravity when it already does (residual at round-off: a horizontal arm, a URDF designed with
    MuJoCo's default); else the least-squares gravity, of least norm in the directions that move no joint.
    """
    X = _states(result.system)
    nq = len(qadr)
    X[nq:] = 0.0
    data = mujoco.MjData(model)
    xdot = _design_acc(result.system)
    saved = model.opt.gravity.copy()
    rows, rhs = [], []
    for j in range(X.shape[1]):
        cols = []
        for i in range(3):
            model.opt.gravity[:] = np.eye(3)[i]
            _set_state(model, data, qadr, dadr, X[:, j])
            mujoco.mj_forward(model, data)
            res = np.zeros(model.nv)
            mujoco.mj_solveM(model, data, res.reshape(1, -1), (-data.qfrc_bias).reshape(1, -1))
            cols.append(res[list(dadr)])
        rows.append(np.array(cols).T)
        rhs.append(np.array(xdot(X[:, j], np.zeros(result.system.p))).ravel()[nq:])
    model.opt.gravity[:] = saved
    A, b = np.vstack(rows), np.concatenate(rhs)

    def resid(g):
        return float(np.max(np.abs(A @ g - b)) / max(1.0, float(np.max(np.abs(b)))))

    if resid(saved) <= 1e-9:
        return tuple(float(v) for v in saved), resid(saved), True
    g = np.linalg.lstsq(A, b, rcond=None)[0]
    scale = max(float(np.max(np.abs(g))), 1e-300)
    g = np.where(np.abs(g) < 1e-12 * scale, 0.0, g)  # round-off components: 0, the same on any CPU
    g = np.array([round_sig(float(v), 12) for v in g])
    return (float(g[0]), float(g[1]), float(g[2])), resid(g), False


def _check_model(s, model, mujoco, qadr, dadr) -> Tuple[float, float]:
    """Largest differences of MuJoCo's smooth accelerations and mass matrix from the System ``s``'s (relative)."""
    X = _states(s)
    nq = len(qadr)
    data = mujoco.MjData(model)
    xdot = _design_acc(s)
    Mfn = ca.Function("M", [s.x], [s.form.M]) if s.form is not None else None
    rng = np.random.default_rng(7)
    acc = mass = 0.0
    for j in range(X.shape[1]):
        u = rng.uniform(-10.0, 10.0, s.p)
        _set_state(model, data, qadr, dadr, X[:, j])
        data.qfrc_applied[:] = 0.0
        data.qfrc_applied[list(dadr)] = u
        mujoco.mj_forward(model, data)
        ref = np.array(xdot(X[:, j], u)).ravel()[nq:]
        got = data.qacc_smooth[list(dadr)]
        acc = max(acc, float(np.max(np.abs(got - ref)) / max(1.0, float(np.max(np.abs(ref))))))
        if Mfn is not None:  # M column by column (mj_mulM has one signature in every mujoco >= 3.1)
            Mm = np.zeros((nq, nq))
            for c, k in enumerate(dadr):
                e, col = np.zeros(model.nv), np.zeros(model.nv)
                e[k] = 1.0
                mujoco.mj_mulM(model, data, col, e)
                Mm[:, c] = col[list(dadr)]
            Md = np.array(Mfn(X[:, j]))
            mass = max(mass, float(np.max(np.abs(Mm - Md)) / max(1.0, float(np.max(np.abs(Md))))))
    data.qfrc_applied[:] = 0.0
    return acc, (mass if Mfn is not None else float("nan"))


def load(plant: MuJoCoPlant, result, timestep: Optional[float] = None, passive: Optional[bool] = None,
         limits: Optional[bool] = None, reference=None) -> MuJoCoSetup:
    """Load ``plant`` for the design ``result`` with its settings applied (see the module docstring).

    ``timestep`` (None: the plant's, else MuJoCo's), ``passive`` and ``limits`` (None: the plant's) let the
    run's measurements change one setting without another :class:`MuJoCoPlant`. ``reference``: the System the
    model's accelerations and mass matrix are compared with (the CasADi runs' plant, e.g. the design model
    carrying the plant's payload; None: the design model).

    Raises
    ------
    DesignError
        No mujoco package, a file MuJoCo cannot load, joints that do not map to the design's, a design model
        that is not ``x = [q; q']`` with joint torques as inputs.
    """
    mujoco = import_mujoco()
    s = result.system
    nq = _joint_count(result, plant.path)
    design_q = list(s.state_names[:nq])
    model, fmt, dropped, locked = _read(plant, design_q)
    order, how = _mapping(plant, model, mujoco, design_q, locked)
    qadr = tuple(int(model.jnt_qposadr[i]) for i in order)
    dadr = tuple(int(model.jnt_dofadr[i]) for i in order)
    read = {k: tuple(float(v) for v in np.asarray(getattr(model, a))[list(ix)])
            for k, a, ix in (("damping", "dof_damping", dadr), ("armature", "dof_armature", dadr),
                             ("frictionloss", "dof_frictionloss", dadr), ("stiffness", "jnt_stiffness", order))}
    lims = tuple((float(model.jnt_range[i][0]), float(model.jnt_range[i][1])) if model.jnt_limited[i] else None
                 for i in order)
    keep_passive = plant.passive if passive is None else passive
    keep_limits = plant.limits if limits is None else limits
    if not keep_passive:
        for a in ("dof_damping", "dof_armature", "dof_frictionloss", "jnt_stiffness"):
            getattr(model, a)[:] = 0.0
    flags = mujoco.mjtDisableBit
    # actuation stays enabled (MuJoCo calls mjcb_control only then): the file's actuators are made forceless
    model.actuator_gainprm[:] = 0.0
    model.actuator_biasprm[:] = 0.0
    off = (0 if plant.contact else int(flags.mjDSBL_CONTACT)) | (0 if keep_limits else int(flags.mjDSBL_LIMIT))
    if hasattr(flags, "mjDSBL_AUTORESET"):
        off |= int(flags.mjDSBL_AUTORESET)
    model.opt.disableflags |= off
    model.opt.integrator = int(getattr(mujoco.mjtIntegrator, INTEGRATORS[plant.integrator]))
    form = result.system.form
    stated = None if form is None else form.gravity
    if plant.gravity is None and stated is not None:
        grav, resid, src = stated, None, "the design model's (the gravity its dynamics were built with)"
    elif plant.gravity is None:
        grav, resid, own = _fit_gravity(result, model, mujoco, qadr, dadr)
        src = ("the file's (MuJoCo's), which gives the design model's gravity accelerations at rest" if own else
               "fitted to the design model's gravity accelerations (least squares at rest over states of the domain: "
               "the design model states no gravity vector; a fit also absorbs any mass the two models do not share, "
               "give MuJoCoPlant(gravity=...) to fix it)")
    elif plant.gravity == "file":
        grav, resid, src = tuple(float(v) for v in model.opt.gravity), None, "the file's (MuJoCo's)"
    else:
        grav, resid, src = plant.gravity, None, "given"
    model.opt.gravity[:] = grav
    step = timestep if timestep is not None else plant.timestep
    if step is not None:
        model.opt.timestep = float(step)
    acc, mass = _check_model(reference if reference is not None else result.system, model, mujoco, qadr, dadr)
    return MuJoCoSetup(
        model=model, path=plant.path, format=fmt, mujoco_version=str(mujoco.__version__), actuators=int(model.nu),
        joints=tuple(model.joint(i).name for i in order), mapping=how, qpos_address=qadr, dof_address=dadr,
        locked=tuple(locked), dropped=tuple(dropped), gravity=tuple(float(v) for v in grav), gravity_source=src,
        gravity_residual=resid, timestep=None if step is None else float(step), integrator=plant.integrator,
        contact=plant.contact, passive=keep_passive, limits=lims, limits_on=keep_limits,
        acceleration_difference=acc, mass_matrix_difference=mass, **read)
