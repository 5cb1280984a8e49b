"""Ready-made models of robot arms, each built as an :class:`esiac_sym.System` in mechanical form (``.system``).

Ready-made models: the paper's two-link manipulator (Sec. 5), a planar n-link arm, and any fixed-base
serial arm from its URDF (:func:`from_urdf`, with the ``urdf`` extra).

Examples
--------
>>> import esiac_sym as es
>>> arm = es.library.two_link_manipulator()
>>> arm.system.name, arm.system.n, arm.system.p, arm.system.state_names
('manipulator', 4, 2, ('q1', 'q2', 'dq1', 'dq2'))
>>> es.library.planar_manipulator(3).system.n
6
"""

from .manipulator import TABLE_1, ManipulatorParams, TwoLinkManipulator, two_link_manipulator, uniform_rod_arm
from .nlink import PlanarManipulator, planar_manipulator
from ..model.payload import Payload
from .urdf import URDFJoint, URDFRobot, from_urdf, load_urdf

__all__ = ["TABLE_1", "ManipulatorParams", "TwoLinkManipulator", "two_link_manipulator",
           "PlanarManipulator", "planar_manipulator", "uniform_rod_arm", "from_urdf", "load_urdf", "URDFRobot",
           "URDFJoint", "Payload"]
