"""es.library.from_urdf: URDF to a mechanical System, checked against Pinocchio, MuJoCo and the library's arm."""

import dataclasses
import os
import subprocess
import sys
import textwrap

import casadi as ca
import numpy as np
import pytest

import mujoco  # the independent implementations: the test extra installs both
import pinocchio as pin

import esiac_sym as es
from esiac_sym.library.urdf import DEFAULT_VELOCITY, load_urdf
from pinocchio_reference import PRISMATIC, RTOL, _check_against_pinocchio, _ours, _states  # tests/pinocchio_reference


ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
URDF = os.path.join(ROOT, "examples", "urdf")
PANDA = os.path.join(URDF, "panda.urdf")
TWO_LINK = os.path.join(URDF, "two_link_arm.urdf")


@pytest.fixture(scope="module")
def panda():
    return load_urdf(PANDA, tip="panda_hand")


def test_panda_against_pinocchio_at_1000_states(panda):
    """H, C q', G and the inverse dynamics of the 7-joint Panda (fingers locked) against Pinocchio: 1e-9 relative."""
    assert panda.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    assert panda.locked == ("panda_finger_joint1", "panda_finger_joint2")
    assert panda.gravity == tuple(pin.Model().gravity.linear)  # the default gravity is Pinocchio's (and MuJoCo's)
    err = _check_against_pinocchio(panda, PANDA, seed=16)
    assert max(err.values()) < RTOL, err


def test_panda_against_mujoco(panda):
    """A second, independent implementation: MuJoCo's mass matrix (mj_fullM) and bias forces (mj_rne) of the URDF."""
    m = mujoco.MjModel.from_xml_path(PANDA)
    assert tuple(m.opt.gravity) == panda.gravity  # the default gravity is MuJoCo's
    d = mujoco.MjData(m)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    idx = np.array([m.jnt_dofadr[names.index(j)] for j in panda.joint_names])
    n, parts, _ = _ours(panda)
    Q, V = _states(-2.5, 2.5, n, 3)[:200], _states(-3, 3, n, 4)[:200]
    worst = 0.0
    for q, v in zip(Q, V):
        d.qpos[:], d.qvel[:] = 0, 0
        d.qpos[idx], d.qvel[idx] = q, v
        mujoco.mj_forward(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        Hm, Cd, Gm = (np.array(a).ravel() for a in parts(np.concatenate([q, v])))
        ref_H = M[np.ix_(idx, idx)].ravel(order="F")
        ref_b = d.qfrc_bias[idx]
        worst = max(worst, np.abs(Hm - ref_H).max() / np.abs(ref_H).max(),
                    np.abs(Cd + Gm - ref_b).max() / np.abs(ref_b).max())
    assert worst < RTOL, worst




@pytest.fixture(scope="module")
def rpr(tmp_path_factory):
    path = tmp_path_factory.mktemp("urdf") / "rpr.urdf"
    path.write_text(PRISMATIC)
    return str(path)


def test_prismatic_continuous_and_tilted_axes_against_pinocchio(rpr):
    """A model of our own: continuous, prismatic and revolute joints on tilted, unnormalized axes, a tilted mount,
    products of inertia, gravity not along an axis."""
    robot = load_urdf(rpr, gravity=(1.0, -2.0, -9.0))
    assert robot.joint_names == ("yaw", "slide", "roll") and robot.root == "world"
    err = _check_against_pinocchio(robot, rpr, seed=5, qlim=1.0)
    assert max(err.values()) < RTOL, err
    s = robot.system
    # domain: continuous -> [-pi, pi] and the default velocity; the prismatic and revolute joints' limits
    assert s.domain[0] == (-np.pi, -0.3, -2.0, -DEFAULT_VELOCITY, -0.7, -DEFAULT_VELOCITY)
    assert s.domain[1] == (np.pi, 0.5, 2.0, DEFAULT_VELOCITY, 0.7, DEFAULT_VELOCITY)
    assert s.input_limits == ((-np.inf, -80.0, -10.0), (np.inf, 80.0, 10.0))
    assert s.state_units == ("rad", "m", "rad", "rad/s", "m/s", "rad/s") and s.input_units == ("N m", "N", "N m")
    assert s.state_names[:3] == ("yaw", "slide", "roll") and s.input_names == ("tau_yaw", "tau_slide", "tau_roll")
    # the URDF's damping is read (and reported by a MuJoCo plant), not put into the model
    assert [j.damping for j in robot.joints] == [0.0, 0.0, 0.5]
    assert es.library.from_urdf(rpr, input_limits=None).input_limits is None
    # a user-given output: joint names, or a callable of (q, dq)
    sel = es.library.from_urdf(rpr, output=["roll", "slide"])
    assert sel.output_names == ("roll", "slide") and sel.output_units == ("rad", "m")
    xv = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6])
    assert np.array(ca.Function("h", [sel.x], [sel.h])(xv)).ravel().tolist() == [0.3, 0.2]
    tip_x = es.library.from_urdf(rpr, output=lambda q, dq: q[0] + 2 * q[2], output_names=["combo"])
    assert tip_x.output_names == ("combo",) and float(ca.Function("h", [tip_x.x], [tip_x.h])(xv)) == 0.1 + 0.6
    with pytest.raises(es.ModelError, match=r"output joint 'wrist' is not one of the joints \(yaw, slide, roll\)"):
        es.library.from_urdf(rpr, output=["wrist"])


def test_joint_order_and_subchain(rpr):
    """joints= sets the order of q (H permuted); root= below the mount gives the chain's dynamics in its frame."""
    a = load_urdf(rpr)
    b = load_urdf(rpr, joints=["roll", "yaw", "slide"])
    perm = [2, 0, 1]
    xa = np.array([0.3, 0.1, -0.7, 0.2, -0.4, 0.9])
    xb = np.concatenate([xa[:3][perm], xa[3:][perm]])
    Ha = np.array(ca.Function("h", [a.system.x], [a.H])(xa))
    Hb = np.array(ca.Function("h", [b.system.x], [b.H])(xb))
    np.testing.assert_allclose(Hb, Ha[np.ix_(perm, perm)], rtol=1e-13, atol=1e-14)
    # root="base": the mount's tilt no longer rotates gravity; with gravity given in base's frame it is the same arm
    R = _rpy(0.3, -0.2, 0.5)
    g_world = np.array([1.0, -2.0, -9.0])
    c = load_urdf(rpr, root="base", gravity=R.T @ g_world)
    d = load_urdf(rpr, gravity=g_world)
    bc = np.array(ca.Function("b", [c.system.x], [c.bias])(xa)).ravel()
    bd = np.array(ca.Function("b", [d.system.x], [d.bias])(xa)).ravel()
    np.testing.assert_allclose(bc, bd, rtol=1e-12, atol=1e-12)
    # tip= selects the joints up to it; the rest are locked at 0 and keep their mass
    e = load_urdf(rpr, tip="l2")
    assert e.joint_names == ("yaw", "slide") and e.locked == ("roll",)


def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@pytest.mark.parametrize("which", ["H", "C", "G", "f", "g"])
def test_two_link_urdf_is_the_library_arm(which):
    """examples/urdf/two_link_arm.urdf gives es.library.two_link_manipulator(gravity="spong")'s H, C q', G to rounding."""
    robot = load_urdf(TWO_LINK, gravity=(0, -9.8, 0))
    arm = es.library.two_link_manipulator(gravity="spong")
    x = robot.system.x
    lib = {"H": arm.H, "C": ca.mtimes(arm.C, arm.dq), "G": arm.G, "f": arm.system.f, "g": arm.system.g}[which]
    ours = {"H": robot.H, "C": robot.bias - robot.G, "G": robot.G, "f": robot.system.f, "g": robot.system.g}[which]
    lib = ca.substitute(lib, ca.vertcat(arm.q, arm.dq), x)
    diff = ca.Function("d", [x], [ours - lib, lib])
    X = _states(-np.pi, np.pi, 4, 7)[:300] * np.array([1, 1, 3, 3])
    d, ref = (np.array(v) for v in diff.map(300)(X.T))
    assert np.abs(d).max() <= 1e-12 * max(1.0, np.abs(ref).max()), np.abs(d).max()
    assert robot.system.domain == arm.system.domain


def test_paper_gravity_is_not_a_potential():
    """Why the URDF matches gravity="spong", not the paper: the paper's G_1 differs by m2 g (l2 - lc2) cos(q1 + q2)."""
    paper = es.library.two_link_manipulator(gravity="paper")
    robot = load_urdf(TWO_LINK, gravity=(0, -9.8, 0))
    q = np.array([0.4, -1.1])
    Gp = np.array(ca.Function("g", [paper.system.x], [paper.G])(np.r_[q, 0, 0])).ravel()
    Gu = np.array(ca.Function("g", [robot.system.x], [robot.G])(np.r_[q, 0, 0])).ravel()
    p = es.library.TABLE_1
    np.testing.assert_allclose(Gp - Gu, [p.m2 * p.g * (p.l2 - p.lc2) * np.cos(q.sum()), 0.0], rtol=1e-12, atol=1e-12)


def _write(tmp_path, body, name="bad.urdf"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return str(path)


LINK = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>' \
       '</inertial></link>'


def _robot(*joints, links=("a", "b", "c")):
    out = ['<robot name="r">'] + [LINK.format(ln) for ln in links]
    for nm, typ, par, chi, extra in joints:
        out.append(f'<joint name="{nm}" type="{typ}"><parent link="{par}"/><child link="{chi}"/>{extra}</joint>')
    return "\n".join(out + ["</robot>"])


LIM = '<limit lower="-1" upper="1" effort="1" velocity="1"/>'


@pytest.mark.parametrize("body, kw, match", [
    (_robot(("free", "floating", "a", "b", ""), ("j2", "revolute", "b", "c", LIM)), {},
     r"joint 'free' is floating: a floating base"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("flat", "planar", "b", "c", "")), {}, r"joint 'flat' is planar"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM), ("loop", "revolute", "a", "c", LIM)),
     {}, r"joint 'loop' makes link 'c' the child of a second joint \(joint 'j2' is the first\): a closed kinematic"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM + '<mimic joint="j1"/>')), {},
     r"joint 'j2' mimics joint 'j1'"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM + '<mimic joint="j1"/>')),
     {"joints": ["j1"]}, r"joint 'j2' mimics the selected joint 'j1'"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "a", "c", LIM)), {},
     r"joints 'j\d' and 'j\d' are on different branches"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM)), {"joints": ["j1", "nope"]},
     r"joint 'nope' is not in the URDF \(movable joints: j1, j2\)"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "fixed", "b", "c", "")), {"joints": ["j2"]},
     r"joint 'j2' is fixed, not revolute"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM)), {"root": "zz"},
     r"root link 'zz' is not in the URDF"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM)), {"tip": "zz"},
     r"tip link 'zz' is not in the URDF below root 'a'"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM)), {"root": "b", "joints": ["j1"]},
     r"joint 'j1' is not below root 'b'"),
    (_robot(("j1", "fixed", "a", "b", ""), ("j2", "fixed", "b", "c", "")), {},
     r"no revolute, continuous or prismatic joint below root 'a'"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "fixed", "a", "c", "")), {"tip": "c"},
     r"no revolute, continuous or prismatic joint between root 'a' and tip 'c'"),
    (_robot(("j1", "revolute", "a", "b", '<limit lower="1" upper="1" effort="1" velocity="1"/>'),
            ("j2", "revolute", "b", "c", LIM)), {}, r"joint 'j1': limit lower 1.0 is not below upper 1.0"),
    (_robot(("j1", "prismatic", "a", "b", '<limit effort="1" velocity="1"/>'), links=("a", "b")), {},
     r"joint 'j1' \(prismatic\) has no <limit lower=... upper=...>; give domain="),
    (_robot(("j1", "revolute", "a", "b", LIM + '<axis xyz="0 0 0"/>'), links=("a", "b")), {},
     r"joint 'j1': axis xyz='0 0 0' is not a nonzero 3-vector"),
    (_robot(("j1", "hinge", "a", "b", LIM), links=("a", "b")), {}, r"joint 'j1' has type 'hinge'"),
    (_robot(("j1", "revolute", "a", "q", LIM), links=("a", "b")), {},
     r"joint 'j1' refers to link 'q', which the URDF does not define"),
    (_robot(("j1", "revolute", "a", "b", LIM), ("j2", "revolute", "b", "c", LIM)), {"gravity": (0, 9.8)},
     r"gravity must be 3 finite numbers"),
    ('<mujoco model="m"><worldbody/></mujoco>', {}, r"not a URDF: its root element is <mujoco>.*es.MuJoCoPlant"),
    ("<robot name='r'><link name='a'>", {}, r"not valid XML"),
])
def test_errors_name_the_joint(tmp_path, body, kw, match):
    path = _write(tmp_path, body)
    with pytest.raises(es.ModelError, match=r"bad\.urdf: " + match):
        es.library.from_urdf(path, **kw)


def _arm(**swap):
    """examples/urdf/two_link_arm.urdf with text replaced (key: what, value: (old, new))."""
    with open(TWO_LINK, encoding="utf-8") as fh:
        body = fh.read()
    for old, new in swap.values():
        assert old in body, old
        body = body.replace(old, new)
    return body


I2 = 'ixx="0.005" ixy="0" ixz="0" iyy="0.4166666666666667" iyz="0" izz="0.4166666666666667"'
ZERO_I = 'ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"'
INERTIAL1 = (open(TWO_LINK, encoding="utf-8").read().split('<link name="link1">')[1].split("</link>")[0])  # noqa: SIM115


@pytest.mark.parametrize("swap, match", [
    # a link that is not a rigid body: named with the element and the rule, before any symbolic work
    ({"i": (I2, I2.replace('ixy="0"', 'ixy="0.3"'))},
     r"link 'link2': <inertial> <inertia> \(ixx=0.005 ixy=0.3 .*\) is not positive semidefinite: principal moment "
     r"-0.15\d* kg m\^2 < 0"),
    ({"i": (I2, I2.replace('ixx="0.005"', 'ixx="2"'))},
     r"link 'link2': <inertial> <inertia> \(ixx=2 .*\) breaks the triangle inequality: principal moments 0.416667 \+ "
     r"0.416667 < 2 kg m\^2, which no rigid body has \(inertia_rules='semidefinite' designs it as given\)"),
    ({"m": ('<mass value="5"/>', '<mass value="-5"/>')},
     r"link 'link2': <inertial> <mass> value=-5 kg is negative"),
    ({"m": ('<mass value="5"/>', '<mass value="0"/>')},
     r"link 'link2': <inertial> has mass 0 but an inertia \(ixx=0.005 .*\): a body without mass has none"),
    ({"m": ('<mass value="5"/>', '<mass value="0"/>'), "i": (I2, ZERO_I)},
     r"joint 'q2' moves no mass: the links after it \('link2'\) have no <inertial> or mass 0, so H\(q\) is singular"),
    ({"l": (INERTIAL1, ""), "m": ('<mass value="5"/>', '<mass value="0"/>'), "i": (I2, ZERO_I)},
     r"joint 'q1' moves no mass"),
    ({"c": ('<origin xyz="0.5 0 0" rpy="0 0 0"/>\n      <mass value="5"/>',
            '<origin xyz="0 0 0" rpy="0 0 0"/>\n      <mass value="5"/>'), "i": (I2, ZERO_I)},
     r"H\(q\) is singular at q = \[0, 0\] \(smallest eigenvalue .*\): joint 'q2' moves no inertia about its axis"),
    ({"o": ('<origin xyz="1 0 0"', '<origin xyz="nan 0 0"')}, r"joint 'q2': <origin> xyz='nan' is not finite"),
    ({"o": ('<origin xyz="1 0 0"', '<origin xyz="1e308 0 0"')},
     r"joint 'q2': <origin> xyz='1e308': \|value\| above 1e\+06 is not a robot's \(a unit error\?\)"),
    ({"o": ('<origin xyz="1 0 0" rpy="0 0 0"/>', '<origin xyz="1 0 0" rpy="0 0"/>')},
     r"joint 'q2': <origin> rpy='0 0' is not 3 numbers"),
    ({"m": ('<mass value="5"/>', '<mass value="1e308"/>')},
     r"link 'link2': <inertial> <mass> value='1e308': \|value\| above 1e\+06 kg"),
    ({"m": ('<mass value="5"/>', '<mass value="NaN"/>')}, r"link 'link2': <inertial> <mass> value='NaN' is not finite"),
    ({"m": ('<mass value="5"/>', '<mass/>')}, r"link 'link2': <inertial> has no <mass value=...>"),
    ({"i": (I2, 'ixx="0.005"')}, r"link 'link2': <inertial> <inertia> has no ixy, ixz, iyy, iyz, izz"),
    ({"c": ('<origin xyz="0.5 0 0" rpy="0 0 0"/>\n      <mass value="5"/>',
            '<origin xyz="0.5 0 0" rpy="0 inf 0"/>\n      <mass value="5"/>')},
     r"link 'link2': <inertial> <origin> rpy='inf' is not finite"),
])
def test_links_that_are_not_rigid_bodies_are_named_before_symbolic_work(tmp_path, monkeypatch, swap, match):
    import esiac_sym.library.urdf as mod

    def no_symbolic_work(*args, **kwargs):
        raise AssertionError("adam was called: the defect was not found first")

    if "singular" not in match:  # H(q) singular at a state: found on the numeric H, after the model is built
        monkeypatch.setattr(mod, "_adam", no_symbolic_work)
    path = _write(tmp_path, _arm(**swap))
    with pytest.raises(es.ModelError, match=r"^" + str(tmp_path).replace("\\", "\\\\") + r"/bad\.urdf: " + match):
        es.library.from_urdf(path, gravity=(0, -9.8, 0))


def test_inertia_rules_semidefinite_designs_a_broken_triangle_with_a_note(tmp_path):
    """The same dynamics as Pinocchio's (which does not check), with the rule's breach in the design's warnings."""
    path = _write(tmp_path, _arm(i=(I2, I2.replace('ixx="0.005"', 'ixx="2"'))))
    with pytest.raises(es.ModelError, match="breaks the triangle inequality"):
        es.library.from_urdf(path)
    robot = load_urdf(path, gravity=(0, -9.8, 0), inertia_rules="semidefinite")
    assert len(robot.system.notes) == 1 and robot.system.notes[0].startswith(
        "bad.urdf: link 'link2': <inertial> <inertia> (ixx=2 "), robot.system.notes
    err = _check_against_pinocchio(robot, path, seed=5, n_states=100)
    assert max(err.values()) < RTOL, err
    res = es.design(robot.system)
    assert res.warnings()[0] == robot.system.notes[0]
    assert res.to_dict()["system"]["notes"] == list(robot.system.notes)
    with pytest.raises(es.ModelError, match=r"inertia_rules must be 'physical' or 'semidefinite', got 'loose'"):
        es.library.from_urdf(path, inertia_rules="loose")


def test_fixed_joints_may_carry_a_zero_axis_and_a_mimic(tmp_path):
    """xacro writes axis "0 0 0" (and Talos a <mimic>) on fixed joints: they mean nothing there."""
    body = _robot(("j1", "revolute", "a", "b", LIM + '<axis xyz="0 0 1"/>'),
                  ("tool", "fixed", "b", "c", '<axis xyz="0 0 0"/><mimic joint="j1"/>'))
    s = es.library.from_urdf(_write(tmp_path, body))
    assert s.state_names == ("j1", "dj1")
    with pytest.raises(es.ModelError, match=r"joint 'j1': axis xyz='0 0 0' is not a nonzero 3-vector"):
        es.library.from_urdf(_write(tmp_path, body.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>')))


def test_a_massless_link_mid_chain_is_a_rigid_body_of_its_neighbours(tmp_path):
    """No <inertial> on link1 (URDF: massless): designed, and Pinocchio agrees."""
    path = _write(tmp_path, _arm(l=(INERTIAL1, "")))
    robot = load_urdf(path, gravity=(0, -9.8, 0))
    err = _check_against_pinocchio(robot, path, seed=9, n_states=100)
    assert max(err.values()) < RTOL, err


def _chain(n):
    links = ['<link name="l0"/>']
    joints = []
    for i in range(1, n + 1):
        joints.append(f'<joint name="j{i}" type="revolute"><parent link="l{i - 1}"/><child link="l{i}"/>'
                      f'<origin xyz="0 0 0.1"/><axis xyz="0 {i % 2} {1 - i % 2}"/>{LIM}</joint>')
        links.append(LINK.format(f"l{i}"))
    return '<robot name="chain">' + "".join(links + joints) + "</robot>"


def test_a_chain_beyond_the_budget_is_refused_up_front(tmp_path, monkeypatch):
    """500 joints grew to 9.8 GB: refused in one line naming the size and the limit, before any symbolic work."""
    import esiac_sym.library.urdf as mod

    monkeypatch.setattr(mod, "_adam", lambda *a, **k: pytest.fail("adam was called for a chain beyond the budget"))
    path = _write(tmp_path, _chain(500))
    with pytest.raises(es.ModelError, match=r"bad\.urdf: 500 joints selected; from_urdf designs at most 64 \(the "
                                            r"symbolic design's time and memory grow as n\^3"):
        es.library.from_urdf(path)
    monkeypatch.setattr(mod, "MAX_BYTES", 1000)
    with pytest.raises(es.ModelError, match=r"bad\.urdf: the file has \d+ bytes; from_urdf reads URDFs up to 1000"):
        es.library.from_urdf(path)


def test_the_largest_chain_of_the_budget_loads(tmp_path):
    """64 joints (the limit) load: the budget is not a refusal of what it states."""
    s = es.library.from_urdf(_write(tmp_path, _chain(es.library.urdf.MAX_JOINTS)))
    assert s.n == 2 * es.library.urdf.MAX_JOINTS


@pytest.mark.parametrize("doc, match", [
    ('<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"/>',
     r"not valid XML: reference to external entity"),
    ('<!DOCTYPE r [<!ENTITY a "aaaaaaaaaa">'
     + "".join(f'<!ENTITY {chr(98 + i)} "' + ("&" + chr(97 + i) + ";") * 10 + '">' for i in range(8))
     + ']><robot name="&i;"/>',
     r"not valid XML: limit on input amplification factor"),
])
def test_external_entities_and_expansion_bombs_are_refused(tmp_path, monkeypatch, doc, match):
    """The parser never reads a file the URDF points to, and stops a billion-laughs document (1e9 bytes from
    0.4 kB) before it grows, in one line."""
    import esiac_sym.library.urdf as mod

    monkeypatch.setattr(mod, "_adam", lambda *a, **k: pytest.fail("adam was called"))
    path = _write(tmp_path, '<?xml version="1.0"?>' + doc)
    with pytest.raises(es.ModelError, match=r"bad\.urdf: " + match):
        es.library.from_urdf(path)


def test_missing_file_and_missing_adam(tmp_path, monkeypatch):
    with pytest.raises(es.ModelError, match=r"nowhere\.urdf: cannot read the URDF: No such file"):
        es.library.from_urdf(str(tmp_path / "nowhere.urdf"))
    import builtins

    real = builtins.__import__

    def no_adam(name, *args, **kwargs):
        if name.startswith("adam"):
            raise ImportError("No module named 'adam'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_adam)
    with pytest.raises(es.ModelError, match=r"pip install 'esiac_sym\[urdf\]'"):
        es.library.from_urdf(TWO_LINK)


THREE_LINES = """\
import esiac_sym as es
system = es.library.from_urdf("arm.urdf", gravity=(0, -9.8, 0), name="urdf_arm")
design = es.Design(uncertainty=es.Case1())
"""


@pytest.mark.slow
def test_model_file_around_a_urdf(tmp_path):
    """A three-line model file next to its URDF, designed from another folder: the URDF's path is the model file's."""
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "arm.urdf").write_text(open(TWO_LINK).read())
    (folder / "model.py").write_text(THREE_LINES)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "esiac_cli.main", os.path.join("robot", "model.py"), "--out", str(out)]
    proc = subprocess.run(cmd, cwd=str(tmp_path), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (out / "design.json").exists() and (out / "urdf_arm_esiac.c").exists(), sorted(os.listdir(out))
    mf = es.load_model_file(str(folder / "model.py"))
    assert mf.system.name == "urdf_arm" and mf.system.state_names == ("q1", "q2", "dq1", "dq2")


THREE_LINES_VERIFIED = "\n".join([  # the model file: three lines (the third split here for its length only)
    "import esiac_sym as es",
    'system = es.library.from_urdf("arm.urdf", gravity=(0, -9.8, 0), name="urdf_arm3")',
    "design = es.Design(reference=es.Reference.symbolic(lambda t: [0.5 * t * t / (1 + t * t), 0.3]), "
    'scenarios=[es.Scenario("mujoco", delta=[1.0, 1.0], iterations=3, plant=es.MuJoCoPlant("arm.urdf"), add_delta=True)])',
]) + "\n"


@pytest.mark.slow
def test_three_lines_around_a_urdf_design_verify_mujoco_and_python_control(tmp_path):
    """Issue 16's "done when": a model file of three lines around a URDF is designed, generated, verified, verified
    against MuJoCo, and handed to python-control."""
    import control as ct

    import re

    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as fh:
        shown = [b for b in re.findall(r"```text\n(.*?)```", fh.read(), re.S) if 'from_urdf("arm.urdf"' in b]
    assert shown == [THREE_LINES_VERIFIED], "the README shows another three-line model file than the one tested"
    folder = tmp_path / "robot"
    folder.mkdir()
    (folder / "arm.urdf").write_text(open(TWO_LINK).read())
    (folder / "model.py").write_text(THREE_LINES_VERIFIED)
    assert len(THREE_LINES_VERIFIED.strip().splitlines()) == 3
    cmd = [sys.executable, "-m", "esiac_cli.main", str(folder / "model.py"), "--verify", "--out", str(tmp_path / "gen"),
           "--reports", str(tmp_path / "rep")]
    proc = subprocess.run(cmd, cwd=str(tmp_path), capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "gen" / "urdf_arm3.c").exists()
    import json

    rec = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert rec["passed"] is True
    mj = rec["scenarios"][0]["mujoco"]
    assert mj["agrees"] is True, mj
    mf = es.load_model_file(str(folder / "model.py"))
    res = es.design(mf.system, mf.design)
    loop = es.to_control(res, "closed_loop", scenario=dataclasses.replace(mf.design.scenarios[0], plant=None))
    assert loop.input_labels == ["delta_hat1", "delta_hat2"] and loop.output_labels == ["q1", "q2", "tau_q1", "tau_q2"]
    T = np.linspace(0.0, 1.0, 11)
    sc = dataclasses.replace(mf.design.scenarios[0], plant=None)
    out = ct.input_output_response(loop, T, U=np.ones((2, T.size)), X0=es.control_initial_state(res, "plant", sc))
    assert np.all(np.isfinite(out.outputs))
