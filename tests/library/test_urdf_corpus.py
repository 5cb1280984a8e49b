"""es.library.from_urdf on real robots: the URDFs of example-robot-data (a public collection the project does not
carry; the test extra installs it), not files written for the tests.

Two checks. The arms load and agree with Pinocchio (its model of the same file, the other joints locked) at 200
states each. And every serial chain of every URDF of the collection (from the root link, or from below a floating
joint, to each leaf link) either loads or is refused with a ModelError naming the file: never another exception.
"""

import glob
import importlib.metadata
import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pinocchio_reference import RTOL, _check_against_pinocchio  # tests/pinocchio_reference.py

import esiac_sym as es
from esiac_sym.library.urdf import load_urdf


def _collection() -> str:
    dist = importlib.metadata.distribution("example-robot-data")  # the test extra's; its absence is a failure
    robots = str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    assert os.path.isdir(robots), f"example-robot-data {dist.version} has no robots folder at {robots}"
    return robots


ROBOTS = _collection()

#: (file, root, tip): the arms of the collection, and the bench double pendulum. Five of these were refused before
#: issue 27: Kinova's, SO-101's, Talos's and TIAGo's fixed joints carry axis "0 0 0", the double pendulum's revolute
#: joints <limit lower="0" upper="0">; Talos's gripper has a fixed joint with <mimic>.
ARMS = [
    ("ur_description/urdf/ur3_robot.urdf", None, None, 6),
    ("ur_description/urdf/ur5_robot.urdf", None, None, 6),
    ("ur_description/urdf/ur10_robot.urdf", None, None, 6),
    ("ur_description/urdf/ur5_gripper.urdf", None, None, 6),
    ("xarm_description/urdf/xarm7.urdf", None, None, 7),
    ("z1_description/urdf/z1.urdf", None, None, 7),
    ("panda_description/urdf/panda.urdf", None, "panda_hand", 7),
    ("baxter_description/urdf/baxter.urdf", None, "left_hand_link", 7),
    ("kinova_description/robots/kinova.urdf", None, None, 6),
    ("so_arm_description/urdf/so101.urdf", None, None, 6),
    ("talos_data/robots/talos_left_arm.urdf", None, None, 7),
    ("tiago_description/robots/tiago_no_hand.urdf", None, "arm_7_link", 8),
    ("double_pendulum_description/urdf/double_pendulum.urdf", None, None, 2),
]


@pytest.mark.parametrize("rel, root, tip, joints", ARMS, ids=[os.path.basename(a[0])[:-5] for a in ARMS])
def test_real_arms_load_and_agree_with_pinocchio(rel, root, tip, joints):
    path = os.path.join(ROBOTS, rel)
    robot = load_urdf(path, root=root, tip=tip)
    assert len(robot.joints) == joints, robot.joint_names
    lo, up = robot.system.domain
    n = len(robot.joints)
    qlim = float(np.min(np.minimum(np.abs(lo[:n]), np.abs(up[:n]))))  # inside every joint's range (or pi)
    err = _check_against_pinocchio(robot, path, seed=len(rel), qlim=min(qlim, np.pi) or np.pi, n_states=200)
    assert max(err.values()) < RTOL, err


def test_double_pendulum_zero_limits_default_to_a_turn_with_a_note():
    """<limit lower="0" upper="0"> states no range: [-pi, pi], said in the design's warnings."""
    path = os.path.join(ROBOTS, "double_pendulum_description/urdf/double_pendulum.urdf")
    s = es.library.from_urdf(path)
    n = s.n // 2
    assert s.domain[0][:n] == (-np.pi,) * n and s.domain[1][:n] == (np.pi,) * n
    assert len(s.notes) == n and all("states no range; its domain is [-pi, pi] rad" in v for v in s.notes), s.notes
    assert all(v.startswith("double_pendulum.urdf: joint ") for v in s.notes)  # the file's name, not the machine's path
    assert s.to_dict()["notes"] == list(s.notes)
    assert "notes" not in es.library.from_urdf(path, domain=(s.domain[0], s.domain[1])).to_dict()


def _chains(path):
    """Every (root, tip) of the URDF with a distinct set of joints from root to tip."""
    robot = ET.parse(path).getroot()
    joints = robot.findall("joint")
    parent_of = {j.find("child").get("link"): j for j in joints}
    parents = {j.find("parent").get("link") for j in joints}
    links = [ln.get("name") for ln in robot.findall("link")]
    roots = [ln for ln in links if ln not in parent_of]
    if len(roots) != 1:
        return []
    root = roots[0]
    for j in joints:  # a floating base: fix it below its floating joint
        if j.get("type") == "floating" and j.find("parent").get("link") == root:
            root = j.find("child").get("link")
    out, seen = [], set()
    for tip in (ln for ln in links if ln not in parents and ln in parent_of):
        key, ln = [], tip
        while ln != root and ln in parent_of:
            j = parent_of[ln]
            if j.get("type") in ("revolute", "continuous", "prismatic"):
                key.append(j.get("name"))
            ln = j.find("parent").get("link")
        if ln == root and key and tuple(key) not in seen:
            seen.add(tuple(key))
            out.append((root, tip))
    return out


FILES = sorted(glob.glob(os.path.join(ROBOTS, "**", "*.urdf"), recursive=True))


def test_the_collection_is_there():
    assert len(FILES) > 60 and sum(len(_chains(p)) for p in FILES) > 300, len(FILES)


@pytest.mark.slow
@pytest.mark.parametrize("path", FILES, ids=[os.path.relpath(p, ROBOTS) for p in FILES])
def test_every_chain_loads_or_is_refused_in_one_line(path):
    """Each limb of each robot: loaded, or one line naming the file and the cause (a ModelError, exit 2 from the
    command line), never another exception."""
    for root, tip in _chains(path):
        try:
            system = es.library.from_urdf(path, root=root, tip=tip)
        except es.ModelError as exc:
            text = str(exc)
            assert text.startswith(path + ": ") and "\n" not in text, text
        else:
            lo, up = system.domain
            assert system.n % 2 == 0 and all(a < b for a, b in zip(lo, up))
