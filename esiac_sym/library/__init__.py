"""Ready-made models: the paper's two-link manipulator (Sec. 5) and a planar n-link arm."""

from .manipulator import TABLE_1, ManipulatorParams, TwoLinkManipulator, two_link_manipulator, uniform_rod_arm
from .nlink import PlanarManipulator, planar_manipulator

__all__ = ["TABLE_1", "ManipulatorParams", "TwoLinkManipulator", "two_link_manipulator",
           "PlanarManipulator", "planar_manipulator", "uniform_rod_arm"]
