"""The simulated parallel gripper: coupled fingers, position moves to open, force-controlled grasps.

A grasp drives both fingers closed with a velocity motor whose force saturates at the commanded
grasp force, so once the pads meet the part they squeeze with exactly that force; the part is then
held by friction only, never welded.
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from drivers.protocol import PAPER_GRASP_FORCE_N
from drivers.sim.config import GripperConfig
from drivers.sim.world import SimWorld


class SimGripper:
    def __init__(self, world: SimWorld, config: GripperConfig):
        self.world = world
        self.config = config
        self._mode = "idle"
        self._started_s = 0.0
        self._still_since_s = None
        self._holding = False
        self._target_q = None
        self._force_n = 0.0
        #: Called when a grasp ends on an object (the scoring interface records the grasp pose).
        self.on_grasped = []
        world.add_controller(self._control)
        world.add_monitor(self._monitor)

    def _q(self):
        return self.world.joint_positions(self.world.finger_joints)

    def width(self) -> float:
        return float(np.sum(self._q()))

    def is_busy(self) -> bool:
        return self._mode in ("opening", "grasping")

    def is_holding(self) -> bool:
        return self._holding

    def open(self, width_m: float) -> None:
        if not (isinstance(width_m, (int, float)) and 0.0 <= width_m <= self.config.max_width_m):
            raise ValueError(f"open: width_m must be in [0, {self.config.max_width_m}] m, got {width_m!r}")
        self._target_q = width_m / 2
        self._mode = "opening"
        self._holding = False
        self._started_s = self.world.time_s

    def grasp(self, force_n: float = PAPER_GRASP_FORCE_N) -> None:
        if not (isinstance(force_n, (int, float)) and 0.0 < force_n <= 200.0 and math.isfinite(force_n)):
            raise ValueError(f"grasp: force_n must be in (0, 200] N, got {force_n!r}")
        self._force_n = float(force_n)
        self._mode = "grasping"
        self._holding = False
        self._started_s = self.world.time_s
        self._still_since_s = None

    def _control(self) -> None:
        w = self.world
        c = self.config
        if self._mode == "opening" or (self._mode == "idle" and self._target_q is not None and not self._holding):
            for j in w.finger_joints:
                pb.setJointMotorControl2(w.robot, j, pb.POSITION_CONTROL, targetPosition=self._target_q,
                                         force=c.move_force_n, maxVelocity=c.move_speed_m_s,
                                         physicsClientId=w.client)
        elif self._mode in ("grasping", "held"):
            for j in w.finger_joints:
                pb.setJointMotorControl2(w.robot, j, pb.VELOCITY_CONTROL, targetVelocity=-c.grasp_speed_m_s,
                                         force=self._force_n, physicsClientId=w.client)

    def _monitor(self) -> None:
        w = self.world
        c = self.config
        now = w.time_s
        if self._mode == "opening":
            if np.all(np.abs(self._q() - self._target_q) < 2e-4):
                self._mode = "idle"
            elif now - self._started_s > c.grasp_timeout_s:
                self._mode = "idle"
        elif self._mode == "grasping":
            speeds = [abs(s[1]) for s in pb.getJointStates(w.robot, w.finger_joints, physicsClientId=w.client)]
            if max(speeds) < c.grasp_settle_speed_m_s:
                self._still_since_s = now if self._still_since_s is None else self._still_since_s
            else:
                self._still_since_s = None
            settled = self._still_since_s is not None and now - self._still_since_s >= c.grasp_settle_s
            if settled or now - self._started_s > c.grasp_timeout_s:
                self._holding = self.width() > c.empty_width_m
                self._mode = "held"
                if self._holding:
                    for fn in self.on_grasped:
                        fn()
