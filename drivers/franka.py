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
and rotated into F_G. Its stamp (``Wrench.stamp_s``) is the cell time at which the driver first read the
robot state it comes from, told apart by the state's ``time`` (libfranka's robot timestamp, 1 ms steps):
franky's ``Robot.state`` reads a new state (``readOnce``) outside a control loop and hands out the loop's
latest, updated every 1 kHz cycle, inside one, so a live reading is at most about a cycle old and a state
that stops streaming keeps its stamp while it ages.

Tare: the bias of ``O_F_ext_hat_K`` (a payload or gravity-model error) is mostly fixed in the base frame
(for a mass error its force is m*g along -z of F_R, whichever way the hand turns), so ``tare`` keeps the
offset as libfranka reports it, in base axes at K, and every reading subtracts it *before* the wrench is
moved to the TCP and rotated into F_G; the Reaction's offset is the same base-axes force.

Safety: each motion carries a franky ``Reaction`` on the force norm (franky's ``Measure.FORCE_X/Y/Z``
read ``O_F_ext_hat_K``), so the robot switches to a stop motion inside its 1 kHz loop; franky has no
torque measure, so the torque limit is checked here at every ``motion_state`` poll, and the robot's own
collision thresholds (cell file) are the in-loop backstop for torques. What the arm does when stopped:

* a pose motion (``CartesianMotion``): franky's ``CartesianStopMotion`` decelerates it to rest and holds
  there 50 ms, then the motion ends (the robot then keeps the pose);
* a compliant motion (``CartesianImpedanceMotion``): a hold, a ``CartesianImpedanceMotion`` whose target
  is the pose at the moment of the stop (franky resolves a relative target against ``O_T_EE`` when the
  motion starts), no stiffer than the motion itself nor than ``HOLD_STIFFNESS``. It keeps running: the arm
  stays where it stopped and yields to the contact only as the low stiffness says. (franky's
  ``TorqueStopMotion`` is not a hold: it blends the torque into pure joint damping, zero stiffness, for up
  to its ``max_duration``, during which the arm gives way along any contact force.)
* switching between the two control types, and ``teach``, end the running loop: a pose motion with
  ``CartesianStopMotion``; a torque loop with a ``TorqueStopMotion`` of ``TORQUE_STOP_RAMP_S`` ramp and at
  most ``TORQUE_STOP_MAX_S``, so the zero-stiffness phase lasts half a second at most.

Motion progress: ``robot.join_motion(timeout=0.0)`` is True once the motion has *finished* and re-raises
the error it ended with (franky 2.0.0, include/franky/robot.hpp:585-603). (``poll_motion`` is the same
call, whatever its docstring says: it is not "still moving".) Every franky error (``FRANKY_ERRORS``) ends
the motion FAILED instead of escaping.
"""
from __future__ import annotations

import dataclasses
import logging
import sys
import threading
from typing import Callable, Optional

import franky as fk
import numpy as np

from drivers import frames
from drivers.cell_file import GripperSettings, RobotSettings, WorkspaceBox
from drivers.protocol import (PAPER_GRASP_FORCE_N, Clock, Frame, MotionState, MotionStatus,
                              Stiffness, Wrench, WrenchLimit)

logger = logging.getLogger(__name__)


def _franky_errors() -> tuple:
    names = ("Exception", "InvalidMotionTypeException", "MotionReuseException", "ReactionRecursionException",
             "TorqueSignalTimeoutException", "GripperException")
    return tuple(getattr(fk, n) for n in names if hasattr(fk, n)) + (RuntimeError, ValueError)


#: What franky raises from a call or re-raises from its control thread, all turned into a FAILED motion (or
#: a ConnectionError at connect): libfranka's errors (``fk.Exception``: ControlException, CommandException,
#: NetworkException, ...); franky's own, which do not derive from it (python/bind_errors.cpp:87-95:
#: InvalidMotionTypeException, MotionReuseException, ReactionRecursionException, ...); and pybind11's
#: translations of std::invalid_argument (ValueError: a non-finite target, a bad stiffness) and
#: std::runtime_error (RuntimeError: a RelativeDynamicsFactor out of range).
FRANKY_ERRORS = _franky_errors()
#: How long a finished motion waits for its reaction callback (franky runs callbacks off the control
#: thread) before it is judged to have ended without a reflex, s.
REFLEX_CALLBACK_GRACE_S = 0.05
#: How long ending a control loop (switching between pose and torque control, ``teach``) may take, s;
#: the stop motions end within 0.1 s (pose) and ``TORQUE_STOP_MAX_S`` (torque).
CONTROL_SWITCH_TIMEOUT_S = 3.0
#: The ``TorqueStopMotion`` that ends a torque loop: ramp from the last torque into joint damping, s ...
TORQUE_STOP_RAMP_S = 0.1
#: ... and the longest it may last (zero stiffness: the arm yields to contact meanwhile), s.
TORQUE_STOP_MAX_S = 0.5
#: The hold after a compliant motion stops (reflex, torque check, ``stop``): at most this stiff (project value).
HOLD_STIFFNESS = Stiffness(translational_n_per_m=300.0, rotational_nm_per_rad=30.0)
#: The Franka Hand's largest grasp force, N (70 N continuous, 140 N peak).
MAX_GRASP_FORCE_N = 140.0


class ControlLoopStuck(RuntimeError):
    """The running control loop did not end within ``CONTROL_SWITCH_TIMEOUT_S``."""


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
        desk.poll_buttons(timeout=0.0)  # drop presses from before the prompt
        print("Free-drive the arm (hold the guiding buttons), then press the pilot's check button.",
              file=sys.stderr)
        while True:
            for event in desk.poll_buttons(timeout=None):
                if event.button == fk.PilotButton.CHECK and event.pressed:
                    return
    return confirm


class FrankaArm:
    """``drivers.protocol.Arm`` on a franky ``Robot`` (injected, so tests pass a fake).

    ``desk``: an open franky Desk session the arm owns (pilot-button confirm); ``close`` closes it.
    ``franky``: the module the arm builds its motions, conditions and Reactions from (default the installed
    franky; the dry run, drivers/dry_run.py, passes one whose Reactions it can watch fire).
    """

    def __init__(self, robot, settings: RobotSettings, workspace: WorkspaceBox, clock: Clock,
                 confirm: Callable[[], None] = confirm_by_enter, desk=None, franky=None):
        self._fk = fk if franky is None else franky
        self._robot = robot
        self._settings = settings
        self._workspace = workspace
        self._clock = clock
        self._confirm = confirm
        self._desk = desk
        #: The tare: ``O_F_ext_hat_K`` at the last ``tare`` (base axes, at K; see the module docstring).
        self._offset_R = np.zeros(6)
        #: The robot time (ms) of the last state ``wrench`` read, and the cell time it was first read at.
        self._state_time_ms: Optional[int] = None
        self._state_received_at_s = 0.0
        self._state = MotionState(MotionStatus.IDLE)
        self._target: Optional[np.ndarray] = None
        self._force_limit_n = np.inf
        self._torque_limit_nm = np.inf
        self._compliant = False
        self._hold = HOLD_STIFFNESS
        self._generation = 0  # counts motions, so a late reflex callback of an old one is ignored
        self._reflex_wrench: Optional[Wrench] = None
        self._reflex_event = threading.Event()
        #: The motion the current motion's Reaction switches to (kept so that a test can trip it on a fake).
        self._reaction_motion = None

    # --- state -----------------------------------------------------------------------------------
    def _T_EE_G(self, state) -> np.ndarray:
        return frames.inv(matrix_from_affine(state.F_T_EE)) @ self._settings.T_flange_tcp

    def _pose_of(self, state) -> np.ndarray:
        return tcp_pose(matrix_from_affine(state.O_T_EE), matrix_from_affine(state.F_T_EE),
                        self._settings.T_flange_tcp)

    def _wrench_of(self, state) -> Wrench:
        """The tared wrench of a robot state: offset off in base axes at K, then moved to the TCP in F_G."""
        T_R_K = matrix_from_affine(state.O_T_EE) @ matrix_from_affine(state.EE_T_K)
        F = np.asarray(state.O_F_ext_hat_K, dtype=float).reshape(6) - self._offset_R
        return wrench_at_tcp(F, T_R_K, self._pose_of(state))

    def pose(self) -> np.ndarray:
        return self._pose_of(self._robot.state)

    def wrench(self) -> Wrench:
        state = self._robot.state
        return dataclasses.replace(self._wrench_of(state), stamp_s=self._received_at_s(state))

    def _received_at_s(self, state) -> float:
        """The cell time at which this driver first read the robot state of ``state.time`` (libfranka's
        timestamp, strictly increasing while the robot's state streams): the stamp of its wrench."""
        t_ms = state.time.to_msec()
        if t_ms != self._state_time_ms:
            self._state_time_ms, self._state_received_at_s = t_ms, self._clock.now()
        return self._state_received_at_s

    def tare(self) -> None:
        self._offset_R = np.asarray(self._robot.state.O_F_ext_hat_K, dtype=float).reshape(6).copy()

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
            error = self._halt_safely()
            self._end(MotionStatus.REFUSED, f"refused before moving: {why}"
                      + (f" (stopping the previous motion: {error})" if error else ""))
            return
        force_n = min(limit.force_n, self._settings.max_force_limit_n)
        try:
            state = self._robot.state
            motion, stop, signal, hold = self._motion(T_R_G, state, speed_scale, stiffness)
            reaction = self._fk.Reaction(force_limit_condition(force_n, self._offset_R[:3]), stop)
            self._generation += 1
            generation = self._generation
            reaction.register_callback(
                lambda robot_state, rel_time, abs_time: self._on_reflex(robot_state, rel_time, abs_time,
                                                                        generation=generation))
            motion.add_reaction(reaction)
            self._end_other_control(signal)
            self._discard_stale_error()
            if self._robot.has_errors:
                self._robot.recover_from_errors()
            self._reflex_wrench = None
            self._reflex_event.clear()
            self._reaction_motion = stop
            self._target = T_R_G
            self._torque_limit_nm = min(limit.torque_nm, self._settings.max_torque_limit_nm)
            self._compliant = stiffness is not None
            self._hold = hold
            self._force_limit_n = force_n
            self._state = MotionState(MotionStatus.RUNNING)
            self._robot.move(motion, asynchronous=True)
        except FRANKY_ERRORS as e:
            self._end(MotionStatus.FAILED, f"franky refused or aborted the motion: {type(e).__name__}: {e}")

    def _motion(self, T_R_G: np.ndarray, state, speed_scale: float, stiffness: Optional[Stiffness]):
        """(motion, the motion its Reaction switches to, its control signal type, its hold stiffness)."""
        T_EE_G = self._T_EE_G(state)
        if stiffness is None:
            motion = self._fk.CartesianMotion(affine_from_matrix(T_R_G), self._fk.ReferenceType.Absolute,
                                              self._fk.RelativeDynamicsFactor(speed_scale),
                                              ee_frame=affine_from_matrix(T_EE_G))
            return motion, self._fk.CartesianStopMotion(), self._fk.ControlSignalType.CartesianPose, self._hold
        k_t = min(stiffness.translational_n_per_m, self._settings.max_translational_stiffness_n_per_m)
        k_r = min(stiffness.rotational_nm_per_rad, self._settings.max_rotational_stiffness_nm_per_rad)
        motion = self._fk.CartesianImpedanceMotion(affine_from_matrix(T_R_G @ frames.inv(T_EE_G)),
                                                   translational_stiffness=k_t, rotational_stiffness=k_r)
        hold = Stiffness(min(k_t, HOLD_STIFFNESS.translational_n_per_m),
                         min(k_r, HOLD_STIFFNESS.rotational_nm_per_rad))
        return motion, hold_motion(hold, self._fk), self._fk.ControlSignalType.Torques, hold

    def _on_reflex(self, robot_state, rel_time, abs_time, generation: Optional[int] = None) -> None:
        """Reaction callback (franky's callback thread): keep the wrench at the moment it fired."""
        if generation is not None and generation != self._generation:
            return  # the reflex of a motion that has been replaced since
        self._reflex_wrench = self._wrench_of(robot_state)
        self._reflex_event.set()

    def _end_other_control(self, signal) -> None:
        """End a running loop of another control signal type (pose vs torque) before this motion starts."""
        if self._robot.is_in_control and self._robot.current_control_signal_type != signal:
            error = self._end_control()
            if error is not None:
                logger.warning("the previous motion ended with an error while switching control: %s", error)

    def _end_control(self) -> Optional[BaseException]:
        """End the running control loop (see the module docstring); the error it ended with, if any.

        Raises ``ControlLoopStuck`` when it keeps running, and franky's errors from starting the stop motion.
        """
        if not self._robot.is_in_control:
            return None
        signal = self._robot.current_control_signal_type
        if signal == self._fk.ControlSignalType.Torques:
            self._robot.move(self._fk.TorqueStopMotion(ramp_duration=TORQUE_STOP_RAMP_S,
                                                       max_duration=TORQUE_STOP_MAX_S), asynchronous=True)
        elif signal == self._fk.ControlSignalType.CartesianPose:
            self._robot.move(self._fk.CartesianStopMotion(), asynchronous=True)
        else:
            self._robot.stop()
        try:
            ended = self._robot.join_motion(timeout=CONTROL_SWITCH_TIMEOUT_S)
        except FRANKY_ERRORS as e:
            return e
        if not ended:
            raise ControlLoopStuck(f"the previous motion did not come to rest within {CONTROL_SWITCH_TIMEOUT_S} s")
        return None

    def _discard_stale_error(self) -> None:
        """Take the error a loop that ended unwatched left behind (franky would raise it from ``move``)."""
        if self._robot.is_in_control:
            return
        try:
            self._robot.join_motion(timeout=0.0)
        except FRANKY_ERRORS as e:
            logger.warning("an earlier motion had ended with an error: %s: %s", type(e).__name__, e)

    def _halt(self) -> None:
        """Preempt the running motion in its control type: a pose motion with ``CartesianStopMotion``, a
        torque motion with the hold (it keeps running), anything else with libfranka's stop."""
        signal = self._robot.current_control_signal_type
        if signal == self._fk.ControlSignalType.Torques:
            self._robot.move(hold_motion(self._hold, self._fk), asynchronous=True)
        elif signal == self._fk.ControlSignalType.CartesianPose:
            self._robot.move(self._fk.CartesianStopMotion(), asynchronous=True)
        elif signal is not None:
            self._robot.stop()

    def _halt_safely(self) -> Optional[BaseException]:
        """``_halt`` if a loop runs; the franky error that came instead (a loop that just died re-raises its
        error from ``move``), else None."""
        try:
            if self._robot.is_in_control:
                self._halt()
        except FRANKY_ERRORS as e:
            return e
        return None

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
            finished = self._robot.join_motion(timeout=0.0)  # True once finished; re-raises its error
            w = self.wrench()
        except FRANKY_ERRORS as e:
            return self._end(MotionStatus.FAILED, f"controller error (run recover): {type(e).__name__}: {e}")
        if w.torque_norm_nm > self._torque_limit_nm:
            error = self._halt_safely()
            return self._end(MotionStatus.STOPPED_BY_REFLEX,
                             f"|tau| = {w.torque_norm_nm:.3f} N·m above {self._torque_limit_nm:g} N·m "
                             f"(host-side check at poll)" + (f"; stopping it: {error}" if error else ""), w)
        if finished:
            if self._reached() or not self._reflex_event.wait(REFLEX_CALLBACK_GRACE_S):
                return self._end(MotionStatus.DONE)
            return self._reflexed()
        if self._compliant and self._reached():
            return self._end(MotionStatus.DONE, "compliant motion within tolerance; it keeps holding")
        return self._state

    def _reflexed(self) -> MotionState:
        what = ("a compliant hold at the pose where it stopped" if self._compliant
                else "a stop motion")
        return self._end(MotionStatus.STOPPED_BY_REFLEX,
                         f"|f| above {self._force_limit_n:g} N: franky Reaction switched the arm to {what} in "
                         f"its control loop", self._reflex_wrench)

    def stop(self) -> None:
        error = self._halt_safely()
        if self._state.status == MotionStatus.RUNNING:
            if error is not None:
                self._end(MotionStatus.FAILED, f"controller error while stopping: {type(error).__name__}: {error}")
            else:
                self._end(MotionStatus.STOPPED, "stop() called")

    def teach(self) -> np.ndarray:
        """End any motion (free-drive needs the control loop ended), unlock guiding, wait for the confirm."""
        try:
            error = self._end_control()
        except FRANKY_ERRORS as e:
            error = e
        if self._state.status == MotionStatus.RUNNING:
            self._end(MotionStatus.FAILED if error else MotionStatus.STOPPED,
                      "teach() ended the motion" + (f": {type(error).__name__}: {error}" if error else ""))
        elif error is not None:
            logger.warning("teach: the last motion ended with an error: %s: %s", type(error).__name__, error)
        try:
            if self._robot.has_errors:
                self._robot.recover_from_errors()
        except FRANKY_ERRORS as e:
            raise RuntimeError(f"teach: the arm does not recover from its errors ({type(e).__name__}: {e}); "
                               f"clear them in Desk") from e
        if self._robot.is_in_control:
            raise RuntimeError("teach: a control loop still runs; free-drive is not possible")
        self._robot.set_guiding_mode([True] * 6, True)
        self._confirm()
        return self.pose()

    def close(self) -> None:
        """Close the Desk session this arm owns (the robot connection closes with the object)."""
        close_desk(self._desk)
        self._desk = None


def hold_motion(stiffness: Stiffness, franky=fk):
    """A compliant hold at the pose where it starts: a ``CartesianImpedanceMotion`` with the identity as a
    *relative* target (franky resolves it against ``O_T_EE`` when the motion starts; it never ends)."""
    return franky.CartesianImpedanceMotion(franky.Affine(), target_type=franky.ReferenceType.Relative,
                                           translational_stiffness=stiffness.translational_n_per_m,
                                           rotational_stiffness=stiffness.rotational_nm_per_rad)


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


def connect_robot(settings: RobotSettings, franky=fk):
    """A franky Robot at the cell's host, recovered from errors, with the cell's dynamics and thresholds
    (``franky``: the module whose ``Robot`` is built; the dry run passes its own)."""
    try:
        robot = franky.Robot(settings.host, relative_dynamics_factor=franky.RelativeDynamicsFactor(
            *settings.relative_dynamics_factor))
        robot.recover_from_errors()
        robot.set_collision_behavior(list(settings.collision_torque_thresholds_nm),
                                     list(settings.collision_force_thresholds))
    except FRANKY_ERRORS as e:
        raise ConnectionError(
            f"Franka at robot.host = {settings.host!r}: cannot connect ({e}). Check the network, that FCI is "
            f"active in Desk, the real-time limits, and that the franky-control wheel matches the robot's "
            f"server version (README.md, 'Running on a real cell').") from e
    return robot


def connect_gripper(settings: RobotSettings, franky=fk):
    """A franky Gripper (the Franka Hand) at the cell's host (``franky``: as in ``connect_robot``)."""
    try:
        return franky.Gripper(settings.host)
    except FRANKY_ERRORS as e:
        raise ConnectionError(f"Franka Hand at robot.host = {settings.host!r}: cannot connect ({e})") from e


#: ``robot.desk_api`` of the cell file -> the franky class of that Desk API (franky/desk.py at v2.0.0):
#: "system5" an FR3 on System 5 or later (``Desk``, HTTP basic auth); "legacy" a Panda or an FR3 before
#: System 5 (``DeskWebSession``, login token).
DESK_CLASSES = {"system5": "Desk", "legacy": "DeskWebSession"}


def open_desk(settings: RobotSettings, password: str, franky=fk):
    """An open franky Desk session for the pilot buttons; ConnectionError (nothing left open) if it fails
    (``franky``: the module whose Desk class is used; the dry run passes its own)."""
    cls = getattr(franky, DESK_CLASSES[settings.desk_api])
    desk = cls(settings.host, settings.desk_user, password)
    try:
        desk.open()
        desk.poll_buttons(timeout=0.0)  # connects the pilot's event socket now, so that a wrong API shows here
    except Exception as e:  # noqa: BLE001 - DeskError, OSError, http.client and websockets errors: all wrapped
        close_desk(desk)
        other = "legacy" if settings.desk_api == "system5" else "system5"
        raise ConnectionError(
            f"Franka Desk at robot.host = {settings.host!r} as robot.desk_user = {settings.desk_user!r} "
            f"(robot.desk_api = {settings.desk_api!r}, franky.{cls.__name__}): cannot open the session "
            f"({type(e).__name__}: {e}). Check the password in the environment, and the API: a Panda or an FR3 "
            f"before System 5 needs desk_api = \"legacy\", an FR3 on System 5 \"system5\" (try {other!r}); or "
            f"set desk_user = \"\" to confirm with Enter.") from e
    return desk


def close_desk(desk) -> None:
    """Close a franky Desk session if it is open (franky raises on closing a closed one); never raises."""
    if desk is None or not getattr(desk, "is_open", False):
        return
    try:
        desk.close()
    except Exception as e:  # noqa: BLE001 - closing is best effort (the session may be gone already)
        logger.warning("closing the Desk session: %s: %s", type(e).__name__, e)
