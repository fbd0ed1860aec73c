"""Teach (Sec. IV-B1): the one human input, the operator's inserted target pose T_R_h.

``Teach`` asks the cell for it (``arm.teach()``: free-drive and confirm on hardware, the simulated operator
on the sim); ``teach_tree`` is the guarded procedure around it that trees/teach.py runs (and the sim
calibration, behaviours/calibration.py): tare in free air, take the pose, hold it, let the wrench settle.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import py_trees
from py_trees.common import Status

from drivers.protocol import Frame, WrenchLimit

from . import keys, params as bp
from .base import Leaf, check_pose
from .guard_check import checked
from .guards import WrenchGuard
from .motion import MoveBy
from .retreat import guarded
from .sensing import TareWrench, WaitWrenchSettled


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


@dataclass(frozen=True)
class TeachParams:
    """Parameters of the teach procedure (project values: the paper gives none here)."""

    #: project: guard of the zero move that takes over the pose the operator left; the operator's
    #: push may leave a few N in the contact.
    hold_limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    #: project: when the wrench at the taught pose counts as settled.
    settle: bp.SettleParams = field(default_factory=bp.SettleParams)
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)


def teach_tree(cell, params: Optional[TeachParams] = None) -> py_trees.behaviour.Behaviour:
    """The guarded teach procedure for ``cell`` (writes T_R_h to /vt/target/T_R_h), statically checked."""
    p = params or TeachParams()
    arm = cell.arm
    hold = MoveBy("HoldTaughtPose", arm, p.hold_limit, offset=np.eye(4), frame=Frame.GRIPPER)
    procedure = py_trees.composites.Sequence("TeachProcedure", memory=True, children=[
        TareWrench("TareInFreeAir", arm),
        Teach("Teach", arm, key=keys.TARGET_T_R_H),
        WrenchGuard("HoldGuard", hold, arm, p.hold_limit),
        WaitWrenchSettled("WaitWrenchSettled", arm, cell.clock, settle=p.settle, key=keys.WRENCH),
    ])
    root = guarded(procedure, arm, cell.clock, p.safety.retreat, name="Teach")
    return checked(root, p.safety.max_guard_limit)
