"""The simulated arm: the protocol's Arm on top of the impedance controller, with the per-motion reflex
checked inside the 1 kHz loop, right after each physics step."""
from __future__ import annotations

from typing import Callable, Optional

import numpy as np

from drivers import frames
from drivers.protocol import Frame, MotionState, MotionStatus, Stiffness, Wrench, WrenchLimit
from drivers.sim.controller import CartesianTrajectory, ImpedanceController
from drivers.sim.world import SimWorld
from drivers.sim.wrench_sensor import ContactWrenchSensor


class SimArm:
    def __init__(self, world: SimWorld, controller: ImpedanceController, sensor: ContactWrenchSensor,
                 teach_fn: Callable[[], np.ndarray]):
        self.world = world
        self.controller = controller
        self.sensor = sensor
        self._teach_fn = teach_fn
        self._traj: Optional[CartesianTrajectory] = None
        self._t0 = 0.0
        self._limit: Optional[WrenchLimit] = None
        self._traj_end_s = 0.0
        self._state = MotionState(MotionStatus.IDLE)
        world.add_controller(self._control)
        world.add_monitor(self._monitor)

    # --- protocol ----------------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        return self.world.T_R_G()

    def move_to(self, T_R_G: np.ndarray, limit: WrenchLimit, *, speed_scale: float = 1.0,
                stiffness: Optional[Stiffness] = None) -> None:
        T_R_G = frames.check_pose(T_R_G, "move_to: T_R_G")
        if not isinstance(limit, WrenchLimit):
            raise ValueError(f"move_to: limit must be a WrenchLimit, got {limit!r}")
        if not (0.0 < speed_scale <= 1.0):
            raise ValueError(f"move_to: speed_scale must be in (0, 1], got {speed_scale}")
        if stiffness is None:
            self.controller.set_stiffness(None)
        else:
            self.controller.set_stiffness(stiffness.translational_n_per_m, stiffness.rotational_nm_per_rad)
        self._traj = CartesianTrajectory(self.controller.T_d, T_R_G, self.world.config.limits, speed_scale)
        self._t0 = self.world.time_s
        self._traj_end_s = self._t0 + self._traj.duration_s
        self._limit = limit
        self._state = MotionState(MotionStatus.RUNNING)

    def move_by(self, T_offset: np.ndarray, frame: Frame, limit: WrenchLimit, *, speed_scale: float = 1.0,
                stiffness: Optional[Stiffness] = None) -> None:
        T_offset = frames.check_pose(T_offset, "move_by: T_offset")
        T_ref = self.controller.T_d  # relative to the commanded pose, so repeated steps do not drift
        if Frame(frame) is Frame.GRIPPER:
            target = T_ref @ T_offset
        else:
            target = np.eye(4)
            target[:3, :3] = T_offset[:3, :3] @ T_ref[:3, :3]
            target[:3, 3] = T_ref[:3, 3] + T_offset[:3, 3]
        self.move_to(target, limit, speed_scale=speed_scale, stiffness=stiffness)

    def motion_state(self) -> MotionState:
        return self._state

    def stop(self) -> None:
        if self._state.status is MotionStatus.RUNNING:
            self._end(MotionStatus.STOPPED, "stop() called")
        else:
            self.controller.hold(self.world.T_R_G())

    def wrench(self) -> Wrench:
        return self.sensor.reading()

    def tare(self) -> None:
        self.sensor.tare()

    def teach(self) -> np.ndarray:
        T = self._teach_fn()
        self._traj = None
        self.controller.set_stiffness(None)
        self.controller.hold(self.world.T_R_G())
        self._state = MotionState(MotionStatus.IDLE)
        return T

    # --- the 1 kHz loop ----------------------------------------------------------------------
    def _hold_here(self) -> None:
        """Between motions the arm holds where it is, at the default stiffness (as a Franka does after a
        motion): a contact spring relaxes, and a compliant motion's softness does not outlive it."""
        self.controller.set_stiffness(None)
        self.controller.hold(self.world.T_R_G())

    def _end(self, status: MotionStatus, reason: str, wrench: Optional[Wrench] = None) -> None:
        self._traj = None
        self._hold_here()
        self._state = MotionState(status, reason, wrench, self.world.time_s)

    def _control(self) -> None:
        if self._traj is not None:
            c = self.controller
            c.T_d, c.v_d, c.w_d, c.a_d, c.alpha_d = self._traj.at(self.world.time_s - self._t0)
        self.controller.update()

    def _monitor(self) -> None:
        self.sensor.update()
        if self._traj is None:
            return
        reading = self.sensor.reading()
        if self._limit.exceeded_by(reading):
            self._end(MotionStatus.STOPPED_BY_REFLEX,
                      f"reflex: measured {reading} exceeds {self._limit}", reading)
            return
        now = self.world.time_s
        if now >= self._traj_end_s:
            self.controller.v_d = np.zeros(3)
            self.controller.w_d = np.zeros(3)
            self.controller.a_d = np.zeros(3)
            self.controller.alpha_d = np.zeros(3)
            dp, dr = self.controller.tracking_error()
            c = self.controller.config
            if dp <= c.done_position_tolerance_m and dr <= c.done_rotation_tolerance_rad:
                self._state = MotionState(MotionStatus.DONE, "reached the target", None, now)
                self._traj = None
            elif now - self._traj_end_s >= c.settle_timeout_s:
                self._state = MotionState(
                    MotionStatus.DONE, f"trajectory ended; TCP {dp * 1e3:.3f} mm / {np.degrees(dr):.3f} deg "
                    "from the target (blocked or compliant)", None, now)
                self._traj = None
                if self.controller.is_compliant():
                    self._hold_here()
