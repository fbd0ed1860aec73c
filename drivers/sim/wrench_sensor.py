"""The wrist force-torque reading of the simulated cell.

The true value is the wrench of every contact between the environment (the board and receptacle)
and the gripper or the part it holds (while it touches the fingers), moved to the TCP and expressed
in F_G, with the sign of the protocol (the tool acting on the environment). That is what a Franka's
model-based external-wrench estimate (or a wrist F/T sensor after gravity compensation) measures in
quasi-static contact; on this project's machines the joint F/T of ``panda_hand_joint`` matched summed
contact forces to 1-2 %. On top: a slow Ornstein-Uhlenbeck bias drift and white noise, both seeded, a
tare offset, and the sensor's bandwidth (a first-order low-pass of the reading; the reflex and every
guard see the filtered value; the scoring's peak contact force stays the unfiltered contact force).
"""
from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from drivers.protocol import Wrench
from drivers.sim.config import WrenchSensorConfig
from drivers.sim.world import SimWorld


class ContactWrenchSensor:
    def __init__(self, world: SimWorld, config: WrenchSensorConfig, rng: np.random.Generator):
        self.world = world
        self.config = config
        self.rng = rng
        self.bias = np.concatenate([rng.normal(0, config.force_drift_std_n, 3),
                                    rng.normal(0, config.torque_drift_std_nm, 3)])
        self.offset = np.zeros(6)
        self.true_wrench = np.zeros(6)
        self.raw = np.zeros(6)
        #: Cell time of the last measurement (the physics step of the last ``update``): the reading's stamp.
        self.measured_at_s = world.time_s
        #: Largest part-or-gripper vs environment contact force since the last reset (scoring only).
        self.peak_contact_force_n = 0.0
        #: Largest |f| of the reading (filtered and tared: what the reflex and the guards see) at any physics
        #: step since the last reset (scoring only): a tree reads the wrench once per tick and can miss a peak.
        self.peak_measured_force_n = 0.0
        self._drift_std = np.array([config.force_drift_std_n] * 3 + [config.torque_drift_std_nm] * 3)
        self._noise_std = np.array([config.force_noise_std_n] * 3 + [config.torque_noise_std_nm] * 3)
        dt = world.config.physics.time_step_s
        self._a = math.exp(-dt / config.drift_time_constant_s)
        self._b = math.sqrt(1 - self._a ** 2)
        bw = config.bandwidth_hz
        if bw is not None and not (math.isfinite(bw) and bw > 0):
            raise ValueError(f"WrenchSensorConfig.bandwidth_hz: expected a positive number or None, got {bw!r}")
        #: Weight of the new sample in the low-pass (1: unfiltered).
        self._lowpass = 1.0 if bw is None else 1.0 - math.exp(-2.0 * math.pi * bw * dt)

    def _contact_wrench_on_tool_R(self, p_tcp: np.ndarray):
        """Force and torque (about the TCP) that the environment applies to the gripper, and to the part while
        it touches the gripper (a part let go of, e.g. left seated, is not felt at the wrist), in F_R; and for
        the scoring, felt or not, the largest of the total contact force on both and of any one contact."""
        w = self.world
        part = [c for env in w.environment for c in pb.getContactPoints(bodyA=w.plug, bodyB=env,
                                                                        physicsClientId=w.client)]
        tool = [c for env in w.environment for c in pb.getContactPoints(bodyA=w.robot, bodyB=env,
                                                                        physicsClientId=w.client)]
        contacts = part + tool
        if not contacts:
            return np.zeros(3), np.zeros(3), 0.0
        # All contacts at once (a loop over contacts cost about 0.25 ms per 1 kHz step).
        def field(i):
            return np.array([c[i] for c in contacts])

        normal_n = field(9)
        f = (normal_n[:, None] * field(7)  # field 7: the normal on B pointing to A
             + field(10)[:, None] * field(11) + field(12)[:, None] * field(13))  # the two friction directions
        peak = max(float(np.linalg.norm(f.sum(axis=0))), float(normal_n.max()))
        held = bool(part) and bool(pb.getContactPoints(bodyA=w.plug, bodyB=w.robot, physicsClientId=w.client))
        felt = slice(0 if held else len(part), None)
        torque = np.cross(field(5)[felt] - p_tcp, f[felt])
        return f[felt].sum(axis=0), torque.sum(axis=0), peak

    def update(self) -> None:
        """Once per physics step: measure, drift, add noise."""
        T = self.world.T_R_G()
        f_R, t_R, peak = self._contact_wrench_on_tool_R(T[:3, 3])
        R_GR = T[:3, :3].T
        # The tool exerts the opposite of what the environment exerts on it.
        self.true_wrench = np.concatenate([-R_GR @ f_R, -R_GR @ t_R])
        self.peak_contact_force_n = max(self.peak_contact_force_n, peak)
        self.bias = self._a * self.bias + self._b * self.rng.normal(0.0, self._drift_std)
        sample = self.true_wrench + self.bias + self.rng.normal(0.0, self._noise_std)
        self.raw = self.raw + self._lowpass * (sample - self.raw)
        measured_n = float(np.linalg.norm(self.raw[:3] - self.offset[:3]))
        self.peak_measured_force_n = max(self.peak_measured_force_n, measured_n)
        self.measured_at_s = self.world.time_s

    def reading(self) -> Wrench:
        w = self.raw - self.offset
        return Wrench(w[:3], w[3:], stamp_s=self.measured_at_s)

    def tare(self) -> None:
        self.offset = self.raw.copy()
