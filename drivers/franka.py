"""The Franka arm and hand on franky-control 2.x, behind ``drivers.protocol.Arm`` and ``Gripper``.

Poses: franky reports ``O_T_EE``, the pose of the end-effector frame EE configured in Desk (``F_T_EE``
in the flange frame F). The project's TCP F_G is ``T_flange_tcp`` in F (from the cell file), so
``T_R_G = O_T_EE @ inv(F_T_EE) @ T_flange_tcp``, and each Cartesian target is sent for that frame via
franky's ``ee_frame = inv(F_T_EE) @ T_flange_tcp``. Every target is computed here as an absolute
``T_R_G`` (``ReferenceType.Absolute``) so that exactly the pose checked against the workspace box is
the pose the robot is sent to.

Wrench: libfranka's ``O_F_ext_hat_K`` is the wrench the robot applies to the environment at the
stiffness frame K, in base axes (the protocol's sign: pressing down reads negative z in F_R and
positive z in a downward-pointing F_G). It is moved to the TCP (``tau_G = tau_K + (p_K - p_G) x f``)
and rotated into F_G.

Safety: each motion carries a franky ``Reaction`` on the force norm (franky's ``Measure.FORCE_X/Y/Z``
read ``O_F_ext_hat_K``), so the robot switches to a stop motion inside its 1 kHz loop; franky has no
torque measure, so the torque limit is checked here at every ``motion_state`` poll, and the robot's own
collision thresholds (cell file) are the in-loop backstop for torques.
"""
from __future__ import annotations

import sys
import threading
from typing import Callable, Optional

import franky as fk
import numpy as np

from drivers import frames
from drivers.cell_file import GripperSettings, RobotSettings, WorkspaceBox
from drivers.protocol import (PAPER_GRASP_FORCE_N, Clock, Frame, MotionState, MotionStatus,
                              Stiffness, Wrench, WrenchLimit)

#: franky and libfranka errors a motion or a connection can raise.
FRANKY_ERRORS = (fk.Exception, fk.InvalidMotionTypeException, fk.GripperException)
#: How long a finished motion waits for its reaction callback (franky runs callbacks off the control
#: thread) before it is judged to have ended without a reflex, s.
REFLEX_CALLBACK_GRACE_S = 0.05
#: How long switching between pose control and torque (impedance) control may take, s; franky's
#: TorqueStopMotion ends within its max_duration of 2 s.
CONTROL_SWITCH_TIMEOUT_S = 3.0
#: The Franka Hand's largest grasp force, N (70 N continuous, 140 N peak).
MAX_GRASP_FORCE_N = 140.0


def affine_from_matrix(T: np.ndarray) -> fk.Affine:
    """A franky Affine from a 4x4 homogeneous transform."""
    return fk.Affine(np.asarray(T, dtype=float))


def matrix_from_affine(a: fk.Affine) -> np.ndarray:
    """The 4x4 homogeneous transform of a franky Affine."""
    return np.array(a.matrix, dtype=float)


def tcp_pose(O_T_EE: np.ndarray, F_T_EE: np.ndarray, T_F_G: np.ndarray) -> np.ndarray:
    """``T_R_G`` from libfranka's end-effector pose, its flange-to-EE transform and the TCP in F."""
    return O_T_EE @ frames.inv(F_T_EE) @ T_F_G


def wrench_at_tcp(O_F_ext_hat_K: np.ndarray, T_R_K: np.ndarray, T_R_G: np.ndarray) -> Wrench:
    """The protocol's wrench (on the environment, at the TCP, in F_G) from libfranka's ``O_F_ext_hat_K``."""
    F = np.asarray(O_F_ext_hat_K, dtype=float).reshape(6)
    f_R, tau_K_R = F[:3], F[3:]
    tau_G_R = tau_K_R + np.cross(T_R_K[:3, 3] - T_R_G[:3, 3], f_R)
    R_G_R = T_R_G[:3, :3].T
    return Wrench(R_G_R @ f_R, R_G_R @ tau_G_R)


def force_limit_condition(force_n: float, offset_R_n: np.ndarray) -> fk.Condition:
    """franky condition: the tared force norm exceeds ``force_n`` (offset in base axes, as Measure reads)."""
    ox, oy, oz = (float(v) for v in offset_R_n)
    norm_sq = ((fk.Measure.FORCE_X - ox) ** 2 + (fk.Measure.FORCE_Y - oy) ** 2
               + (fk.Measure.FORCE_Z - oz) ** 2)
    return norm_sq > float(force_n) ** 2


def confirm_by_enter() -> None:
    """Wait for the operator to press Enter on stdin."""
    input("Free-drive the arm (hold the guiding buttons at the hand), then press Enter to record the pose: ")


def confirm_by_pilot(desk) -> Callable[[], None]:
    """A confirm that waits for the check button of the arm's pilot, read through an open franky Desk."""
    def confirm() -> None:
        print("Free-drive the arm (hold the guiding buttons), then press the pilot's check button.",
              file=sys.stderr)
        while True:
            for event in desk.poll_buttons(timeout=None):
                if event.button == fk.PilotButton.CHECK and event.pressed:
                    return
    return confirm


class FrankaArm:
    """``drivers.protocol.Arm`` on a franky ``Robot`` (injected, so tests pass a fake)."""

    def __init__(self, robot, settings: RobotSettings, workspace: WorkspaceBox, clock: Clock,
                 confirm: Callable[[], None] = confirm_by_enter):
        self._robot = robot
        self._settings = settings
        self._workspace = workspace
        self._clock = clock
        self._confirm = confirm
        self._offset = Wrench.zero()
        self._state = MotionState(MotionStatus.IDLE)
        self._target: Optional[np.ndarray] = None
        self._force_limit_n = np.inf
        self._torque_limit_nm = np.inf
        self._compliant = False
        self._reflex_wrench: Optional[Wrench] = None
        self._reflex_event = threading.Event()

    # --- state -----------------------------------------------------------------------------------
    def _T_EE_G(self, state) -> np.ndarray:
        return frames.inv(matrix_from_affine(state.F_T_EE)) @ self._settings.T_flange_tcp

    def _pose_of(self, state) -> np.ndarray:
        return tcp_pose(matrix_from_affine(state.O_T_EE), matrix_from_affine(state.F_T_EE),
                        self._settings.T_flange_tcp)

    def _raw_wrench_of(self, state) -> Wrench:
        T_R_K = matrix_from_affine(state.O_T_EE) @ matrix_from_affine(state.EE_T_K)
        return wrench_at_tcp(np.asarray(state.O_F_ext_hat_K), T_R_K, self._pose_of(state))

    def _tared(self, w: Wrench) -> Wrench:
        return Wrench(w.force_n - self._offset.force_n, w.torque_nm - self._offset.torque_nm)

    def pose(self) -> np.ndarray:
        return self._pose_of(self._robot.state)

    def wrench(self) -> Wrench:
        return self._tared(self._raw_wrench_of(self._robot.state))

    def tare(self) -> None:
        self._offset = self._raw_wrench_of(self._robot.state)

    # --- motions ---------------------------------------------------------------------------------
    def move_to(self, T_R_G: np.ndarray, limit: WrenchLimit, *, speed_scale: float = 1.0,
                stiffness: Optional[Stiffness] = None) -> None:
        self._start(frames.check_pose(T_R_G, "move_to T_R_G"), limit, speed_scale, stiffness)

    def move_by(self, T_offset: np.ndarray, frame: Frame, limit: WrenchLimit, *,
                speed_scale: float = 1.0, stiffness: Optional[Stiffness] = None) -> None:
        T_offset = frames.check_pose(T_offset, "move_by T_offset")
        T_now = self.pose()
        if frame == Frame.GRIPPER:
            target = T_now @ T_offset
        elif frame == Frame.ROBOT:
            target = np.eye(4)
            target[:3, :3] = T_offset[:3, :3] @ T_now[:3, :3]
            target[:3, 3] = T_now[:3, 3] + T_offset[:3, 3]
        else:
            raise ValueError(f"move_by frame: expected Frame.ROBOT or Frame.GRIPPER, got {frame!r}")
        self._start(target, limit, speed_scale, stiffness)

    def _start(self, T_R_G: np.ndarray, limit: WrenchLimit, speed_scale: float,
               stiffness: Optional[Stiffness]) -> None:
        if not 0.0 < speed_scale <= 1.0:
            raise ValueError(f"speed_scale: expected a number in (0, 1], got {speed_scale!r}")
        why = self._workspace.violation(T_R_G)
        if why:
            if self._robot.is_in_control:
                self._halt()
            self._end(MotionStatus.REFUSED, f"refused before moving: {why}")
            return
        force_n = min(limit.force_n, self._settings.max_force_limit_n)
        try:
            if self._robot.has_errors:
                self._robot.recover_from_errors()
            state = self._robot.state
            offset_R = self._pose_of(state)[:3, :3] @ self._offset.force_n
            motion, stop, signal = self._motion(T_R_G, state, speed_scale, stiffness)
            reaction = fk.Reaction(force_limit_condition(force_n, offset_R), stop)
            reaction.register_callback(self._on_reflex)
            motion.add_reaction(reaction)
            self._end_other_control(signal)
            self._reflex_wrench = None
            self._reflex_event.clear()
            self._target = T_R_G
            self._torque_limit_nm = min(limit.torque_nm, self._settings.max_torque_limit_nm)
            self._compliant = stiffness is not None
            self._force_limit_n = force_n
            self._state = MotionState(MotionStatus.RUNNING)
            self._robot.move(motion, asynchronous=True)
        except FRANKY_ERRORS as e:
            self._end(MotionStatus.FAILED, f"franky refused or aborted the motion: {e}")

    def _motion(self, T_R_G: np.ndarray, state, speed_scale: float, stiffness: Optional[Stiffness]):
        """(motion, its stop motion, its control signal type) for a target of the TCP."""
        T_EE_G = self._T_EE_G(state)
        if stiffness is None:
            motion = fk.CartesianMotion(affine_from_matrix(T_R_G), fk.ReferenceType.Absolute,
                                        fk.RelativeDynamicsFactor(speed_scale),
                                        ee_frame=affine_from_matrix(T_EE_G))
            return motion, fk.CartesianStopMotion(), fk.ControlSignalType.CartesianPose
        k_t = min(stiffness.translational_n_per_m, self._settings.max_translational_stiffness_n_per_m)
        k_r = min(stiffness.rotational_nm_per_rad, self._settings.max_rotational_stiffness_nm_per_rad)
        motion = fk.CartesianImpedanceMotion(affine_from_matrix(T_R_G @ frames.inv(T_EE_G)),
                                             translational_stiffness=k_t, rotational_stiffness=k_r)
        return motion, fk.TorqueStopMotion(), fk.ControlSignalType.Torques

    def _on_reflex(self, robot_state, rel_time, abs_time) -> None:
        """Reaction callback (franky's callback thread): keep the wrench at the moment it fired."""
        self._reflex_wrench = self._tared(self._raw_wrench_of(robot_state))
        self._reflex_event.set()

    def _end_other_control(self, signal) -> None:
        """Bring a running motion of another control signal type (pose vs torque) to rest first."""
        if self._robot.is_in_control and self._robot.current_control_signal_type != signal:
            self._halt()
            try:
                ended = self._robot.join_motion(timeout=CONTROL_SWITCH_TIMEOUT_S)
            except fk.ControlException:
                ended = True
            if not ended:
                raise fk.InvalidMotionTypeException(
                    f"the previous motion did not come to rest within {CONTROL_SWITCH_TIMEOUT_S} s")

    def _halt(self) -> None:
        """Preempt the running motion with the stop motion of its control type (holds the pose)."""
        signal = self._robot.current_control_signal_type
        if signal == fk.ControlSignalType.Torques:
            self._robot.move(fk.TorqueStopMotion(), asynchronous=True)
        elif signal == fk.ControlSignalType.CartesianPose:
            self._robot.move(fk.CartesianStopMotion(), asynchronous=True)
        else:
            self._robot.stop()

    def _end(self, status: MotionStatus, reason: str = "", wrench: Optional[Wrench] = None) -> MotionState:
        self._state = MotionState(status, reason, wrench, self._clock.now())
        return self._state

    def _reached(self) -> bool:
        d_m, d_rad = frames.distance(self.pose(), self._target)
        return d_m <= self._settings.done_tolerance_m and d_rad <= self._settings.done_tolerance_rad

    def motion_state(self) -> MotionState:
        if self._state.status != MotionStatus.RUNNING:
            return self._state
        if self._reflex_wrench is not None:
            return self._reflexed()
        try:
            moving = self._robot.poll_motion()
            w = self.wrench()
        except FRANKY_ERRORS as e:
            return self._end(MotionStatus.FAILED, f"controller error (run recover): {e}")
        if w.torque_norm_nm > self._torque_limit_nm:
            self._halt()
            return self._end(MotionStatus.STOPPED_BY_REFLEX,
                             f"|tau| = {w.torque_norm_nm:.3f} N·m above {self._torque_limit_nm:g} N·m "
                             f"(host-side check at poll)", w)
        if not moving:
            if self._reached() or not self._reflex_event.wait(REFLEX_CALLBACK_GRACE_S):
                return self._end(MotionStatus.DONE)
            return self._reflexed()
        if self._compliant and self._reached():
            return self._end(MotionStatus.DONE, "compliant motion within tolerance; it keeps holding")
        return self._state

    def _reflexed(self) -> MotionState:
        return self._end(MotionStatus.STOPPED_BY_REFLEX,
                         f"|f| above {self._force_limit_n:g} N: franky Reaction stopped the arm in its "
                         f"control loop", self._reflex_wrench)

    def stop(self) -> None:
        if self._robot.is_in_control:
            self._halt()
        if self._state.status == MotionStatus.RUNNING:
            self._end(MotionStatus.STOPPED, "stop() called")

    def teach(self) -> np.ndarray:
        if self._robot.is_in_control:
            self._halt()
            self._robot.join_motion(timeout=CONTROL_SWITCH_TIMEOUT_S)
        self._robot.set_guiding_mode([True] * 6, True)
        self._confirm()
        return self.pose()


class FrankaGripper:
    """``drivers.protocol.Gripper`` on a franky ``Gripper`` (injected); actions run asynchronously."""

    def __init__(self, gripper, settings: GripperSettings):
        self._gripper = gripper
        self._settings = settings
        self._future = None

    def open(self, width_m: float) -> None:
        max_width = float(self._gripper.max_width)
        if not 0.0 <= width_m <= max_width:
            raise ValueError(f"open width_m: expected a width in [0, {max_width:g}] m, got {width_m!r}")
        self._future = self._gripper.move_async(width_m, self._settings.speed_m_per_s)

    def grasp(self, force_n: float = PAPER_GRASP_FORCE_N) -> None:
        if not 0.0 < force_n <= MAX_GRASP_FORCE_N:
            raise ValueError(f"grasp force_n: expected a force in (0, {MAX_GRASP_FORCE_N:g}] N, got {force_n!r}")
        s = self._settings
        self._future = self._gripper.grasp_async(s.grasp_width_m, s.speed_m_per_s, force_n,
                                                 s.epsilon_inner_m, s.epsilon_outer_m)

    def is_busy(self) -> bool:
        return self._future is not None and not self._future.wait(0.0)

    def width(self) -> float:
        return float(self._gripper.width)

    def is_holding(self) -> bool:
        return bool(self._gripper.is_grasped)


def connect_robot(settings: RobotSettings):
    """A franky Robot at the cell's host, recovered from errors, with the cell's dynamics and thresholds."""
    try:
        robot = fk.Robot(settings.host,
                         relative_dynamics_factor=fk.RelativeDynamicsFactor(*settings.relative_dynamics_factor))
        robot.recover_from_errors()
        robot.set_collision_behavior(list(settings.collision_torque_thresholds_nm),
                                     list(settings.collision_force_thresholds))
    except FRANKY_ERRORS as e:
        raise ConnectionError(
            f"Franka at robot.host = {settings.host!r}: cannot connect ({e}). Check the network, that FCI is "
            f"active in Desk, the real-time limits, and that the franky-control wheel matches the robot's "
            f"server version (README.md, 'Running on a real cell').") from e
    return robot


def connect_gripper(settings: RobotSettings):
    """A franky Gripper (the Franka Hand) at the cell's host."""
    try:
        return fk.Gripper(settings.host)
    except FRANKY_ERRORS as e:
        raise ConnectionError(f"Franka Hand at robot.host = {settings.host!r}: cannot connect ({e})") from e
