"""Ready-made models: the paper's two-link manipulator (Sec. 5), a planar n-link arm, and any fixed-base
serial arm from its URDF (:func:`from_urdf`, with the ``urdf`` extra)."""

from .manipulator import TABLE_1, ManipulatorParams, TwoLinkManipulator, two_link_manipulator, uniform_rod_arm
from .nlink import PlanarManipulator, planar_manipulator
from .urdf import URDFJoint, URDFRobot, from_urdf, load_urdf

__all__ = ["TABLE_1", "ManipulatorParams", "TwoLinkManipulator", "two_link_manipulator",
           "PlanarManipulator", "planar_manipulator", "uniform_rod_arm", "from_urdf", "load_urdf", "URDFRobot",
           "URDFJoint"]
