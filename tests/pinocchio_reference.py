"""Pinocchio as the reference of es.library.from_urdf: its model of the same URDF, the joints not chosen locked."""

import casadi as ca
import numpy as np
import pinocchio as pin

N_STATES = 1000
RTOL = 1e-9


def _rel(a, b, floor=1e-300):
    """Largest |a - b| over the largest |b| (at least ``floor``), per state (rows), then the worst state."""
    scale = np.maximum(np.abs(b).max(axis=1), floor)
    return float((np.abs(a - b).max(axis=1) / scale).max())


def _states(lo, hi, n, seed, count=N_STATES):
    rng = np.random.default_rng(seed)
    return rng.uniform(lo, hi, size=(count, n))


def _pin_reduced(path, joints, gravity):
    """Pinocchio's model of the URDF with every joint not in ``joints`` locked at 0 (its buildReducedModel)."""
    full = pin.buildModelFromUrdf(path)
    lock = [full.getJointId(full.names[i]) for i in range(1, full.njoints) if full.names[i] not in joints]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    model.gravity.linear = np.asarray(gravity, dtype=float)
    ids = [model.getJointId(j) for j in joints]
    assert [model.names[i] for i in ids] == list(joints)
    return model, model.createData(), ids


def _pin_q(model, ids, q):
    """Pinocchio's configuration for our joint angles (a continuous joint is (cos q, sin q) there)."""
    out = pin.neutral(model)
    for jid, v in zip(ids, q):
        jm = model.joints[jid]
        if jm.nq == 2:
            out[jm.idx_q:jm.idx_q + 2] = np.cos(v), np.sin(v)
        else:
            out[jm.idx_q] = v
    return out


def _ours(robot):
    """Batched evaluation of H, C q', G and the RNEA at many states."""
    s = robot.system
    n = s.n // 2
    fn = ca.Function("parts", [s.x], [ca.vec(robot.H), robot.bias - robot.G, robot.G])
    return n, fn, robot.rnea


def _check_against_pinocchio(robot, path, seed, qlim=np.pi, vlim=3.0, alim=10.0, n_states=N_STATES,
                              floor=1e-300):
    """Relative differences of H, C q', G and tau (``floor``: the magnitude below which a value counts as zero:
    a G that vanishes, gravity normal to every axis, is rounding on both sides)."""
    n, parts, rnea = _ours(robot)
    model, data, ids = _pin_reduced(path, robot.joint_names, robot.gravity)
    order = np.array([model.joints[j].idx_v for j in ids])
    Q = _states(-qlim, qlim, n, seed, n_states)
    V = _states(-vlim, vlim, n, seed + 1, n_states)
    A = _states(-alim, alim, n, seed + 2, n_states)
    Hm, Cd, Gm = (np.array(v).T for v in parts.map(n_states)(np.hstack([Q, V]).T))
    tau = np.array(rnea.map(n_states)(Q.T, V.T, A.T)).T
    ref = {k: np.zeros((n_states, n * n if k == "H" else n)) for k in ("H", "C", "G", "tau")}
    for k in range(n_states):
        qp = _pin_q(model, ids, Q[k])
        vp, ap = np.zeros(model.nv), np.zeros(model.nv)
        vp[order], ap[order] = V[k], A[k]
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        g = pin.computeGeneralizedGravity(model, data, qp).copy()
        nle = pin.nonLinearEffects(model, data, qp, vp).copy()
        ref["H"][k] = M[np.ix_(order, order)].ravel(order="F")
        ref["G"][k] = g[order]
        ref["C"][k] = (nle - g)[order]
        ref["tau"][k] = pin.rnea(model, data, qp, vp, ap)[order]
    return {k: _rel(ours, ref[k], floor) for k, ours in (("H", Hm), ("C", Cd), ("G", Gm), ("tau", tau))}


#: A 3-joint chain with a prismatic joint on tilted origins and axes, a fixed mount and a tool (tests/library).
PRISMATIC = """<?xml version="1.0"?>
<robot name="rpr">
  <link name="world"/>
  <joint name="mount" type="fixed"><parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 0.5"/></joint>
  <link name="base"><inertial><mass value="3"/>
    <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="yaw" type="continuous"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="0 0 2"/></joint>
  <link name="l1"><inertial><origin xyz="0.05 0.02 0.1" rpy="0.1 0.2 0.3"/><mass value="2.0"/>
    <inertia ixx="0.05" ixy="0.001" ixz="-0.002" iyy="0.04" iyz="0.003" izz="0.03"/></inertial></link>
  <joint name="slide" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.1 0 0.3" rpy="0 1.2 0"/><axis xyz="1 1 0"/>
    <limit lower="-0.3" upper="0.5" effort="80" velocity="0.7"/></joint>
  <link name="l2"><inertial><origin xyz="0.2 0 0" rpy="0 0 0"/><mass value="1.5"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.025"/></inertial></link>
  <joint name="roll" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.4 0 0" rpy="-0.4 0 0.2"/><axis xyz="0.3 -0.5 0.8"/>
    <limit lower="-2" upper="2" effort="10" velocity="0"/><dynamics damping="0.5"/></joint>
  <link name="l3"><inertial><origin xyz="0.1 0.05 0" rpy="0 0 0"/><mass value="0.8"/>
    <inertia ixx="0.01" ixy="0.002" ixz="0" iyy="0.012" iyz="0" izz="0.009"/></inertial></link>
  <joint name="tool" type="fixed"><parent link="l3"/><child link="tool"/><origin xyz="0.1 0 0"/></joint>
  <link name="tool"><inertial><mass value="0.4"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
</robot>
"""
