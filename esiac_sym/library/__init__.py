"""Ready-made models: the paper's two-link manipulator (Sec. 5)."""

from .manipulator import TABLE_1, ManipulatorParams, TwoLinkManipulator, two_link_manipulator

__all__ = ["TABLE_1", "ManipulatorParams", "TwoLinkManipulator", "two_link_manipulator"]
