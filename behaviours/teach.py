"""Teach: ask the cell for the operator's target pose (arm.teach()) and store it as T_R_h."""
from __future__ import annotations

from py_trees.common import Status

from . import keys
from .base import Leaf, check_pose


class Teach(Leaf):
    """Store ``arm.teach()`` (free-drive and confirm on hardware) at ``key`` (F_R, m)."""

    def __init__(self, name: str, arm, *, key: str = keys.TARGET_T_R_H):
        super().__init__(name)
        self.arm, self.key = arm, key
        self.writes(key)

    def step(self) -> Status:
        T = check_pose(self.arm.teach(), "taught pose from arm.teach()")
        self.write(self.key, T)
        p = T[:3, 3]
        self.feedback_message = f"T_R_h at ({p[0]:+.4f}, {p[1]:+.4f}, {p[2]:+.4f}) m"
        return Status.SUCCESS
