"""The leaves of Algorithm 1 (paper Sec. IV-D) that are not generic conditions, sensing or motion.

    AlignmentGoal            line 3's goal: T~_R_h T_p_G raised by a factor of z_min along +z of F_R
    PartAboveReceptacle      (project) line 7: servo only while the part's tip is above the opening
    InsertionDescent         line 11: d_z along the insertion axis (z of F_h), at one of three speeds
    SeatingForceStop         (project) line 11: a step ends as soon as F_z exceeds the seating force
    StoppedBySeatingForce    line 11: a step stopped by the force with F_z over the seating force met line 13
    CountDescent             the d_z descents, for the record
    MeasureFz                line 12: F_z of the step
    Terminate                line 13: F_z > seating force or attempts >= H
    SeatingForceReached      the outcome: SUCCESS on the seating force, FAILURE on the horizon
    AtSeatedHeight           (project) after line 13: the seating force was met where the part seats

The assembly is ``behaviours.algorithm1``. The blackboard keys below are this procedure's, besides
``behaviours.keys``.
"""
from __future__ import annotations

import functools
import math
from typing import Optional

import numpy as np
import py_trees
from py_trees.common import Status

from drivers import frames
from drivers.protocol import Frame, Wrench, WrenchLimit

from . import keys
from .base import BadInput, Leaf, check_finite_vector, check_pose, check_wrench
from .guards import WrenchGuard, stop_wrench
from .motion import MoveBy

#: z_min (m), from the cell state.
KEY_Z_MIN = "/vt/exec/z_min_m"
#: Why the loop terminated: "seating_force" (F_z > limit) or "horizon" (attempts >= H).
KEY_OUTCOME = "/vt/exec/outcome"
#: TCP pose T_R_G when the loop terminated (F_R).
KEY_FINAL_POSE = "/vt/exec/T_R_G_final"
#: Number of descents of d_z so far.
KEY_DESCENTS = "/vt/exec/descents"
#: The wrench at which the force stopped the last d_z step (F_G).
KEY_STOP_WRENCH = "/vt/exec/descent_stop_wrench"
#: T~_R_h T_p_G: the TCP pose that seats the part as pi_tac sees the grasp (line 3's goal before the raise).
KEY_SEATED_GOAL = "/vt/exec/T_R_G_seated_goal"


class AlignmentGoal(Leaf):
    """Line 3: goal T_R_G = Trans_R(0, 0, factor * z_min) @ T~_R_h @ grasp_offset(x, z, beta).

    ``grasp_key`` None: no grasp correction, T_p_G = identity (the Vision Only approach, Sec. V-E, starts above
    T~_R_h itself)."""

    def __init__(self, name: str, *, factor: float, grasp_key: Optional[str] = keys.PI_TAC_GRASP,
                 target_key: str = keys.TARGET_T_R_H, z_min_key: str = KEY_Z_MIN, goal_key: str = keys.GOAL_T_R_G,
                 seated_key: str = KEY_SEATED_GOAL):
        super().__init__(name)
        self.factor, self.grasp_key, self.target_key, self.z_min_key, self.goal_key = (
            float(factor), grasp_key, target_key, z_min_key, goal_key)
        self.seated_key = seated_key
        self.reads(*([grasp_key] if grasp_key is not None else []), target_key, z_min_key)
        self.writes(goal_key, seated_key)

    def step(self) -> Status:
        x, z, beta = ((0.0, 0.0, 0.0) if self.grasp_key is None else
                      check_finite_vector(self.read(self.grasp_key), 3, f"blackboard key {self.grasp_key}"))
        T_R_h = self.read_pose(self.target_key)
        z_min = self.read(self.z_min_key)
        if isinstance(z_min, bool) or not isinstance(z_min, (int, float)) or not (math.isfinite(z_min) and z_min > 0):
            raise BadInput(f"blackboard key {self.z_min_key}: expected a positive z_min in m, got {z_min!r}")
        raise_m = self.factor * float(z_min)
        seated = check_pose(T_R_h @ frames.grasp_offset(x, z, beta), "seated goal T~_R_h T_p_G")
        goal = frames.translation(z_m=raise_m) @ seated
        self.write(self.seated_key, seated)
        self.write(self.goal_key, check_pose(goal, "alignment goal"))
        p = goal[:3, 3] * 1e3
        self.feedback_message = (f"goal ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f}) mm: "
                                 f"{'T~_R_h (T_p_G = I)' if self.grasp_key is None else 'T~_R_h T_p_G'} raised by "
                                 f"{self.factor:g} z_min = {raise_m * 1e3:.2f} mm")
        return Status.SUCCESS


def height_above_seated(leaf: Leaf, arm, seated_key: str, target_key: str) -> float:
    """The TCP's measured height above the seated goal T~_R_h T_p_G along the insertion axis (z of T~_R_h), m."""
    seated = leaf.read_pose(seated_key)
    axis = leaf.read_pose(target_key)[:3, 2]
    T = check_pose(arm.pose(), "arm pose")
    return float(-np.dot(T[:3, 3] - seated[:3, 3], axis))


class PartAboveReceptacle(Leaf):
    """L7 (project): SUCCESS while the TCP stands more than z_min - margin above T~_R_h T_p_G along the
    insertion axis (z of T~_R_h, pointing into the receptacle): the part's tip is still above the opening,
    where a lateral move can place it. FAILURE below: the tip is inside, the walls guide it; servo no more.
    A negative margin ends the servo that far above z_min.

    The height is measured (the arm's pose), so a part resting on the face (a blocked descent) is still
    above the opening and keeps its servo.
    """

    def __init__(self, name: str, arm, *, margin_m: float, seated_key: str = KEY_SEATED_GOAL,
                 target_key: str = keys.TARGET_T_R_H, z_min_key: str = KEY_Z_MIN):
        super().__init__(name)
        if not math.isfinite(margin_m):
            raise ValueError(f"{name}: margin_m must be a finite number (m), got {margin_m!r}")
        self.arm, self.margin_m = arm, float(margin_m)
        self.seated_key, self.target_key, self.z_min_key = seated_key, target_key, z_min_key
        self.reads(seated_key, target_key, z_min_key)

    def step(self) -> Status:
        height = height_above_seated(self, self.arm, self.seated_key, self.target_key)
        z_min = float(self.read(self.z_min_key))
        floor = z_min - self.margin_m
        above = height > floor
        self.feedback_message = (f"TCP {height * 1e3:.2f} mm above the seated goal, "
                                 f"{'>' if above else '<='} z_min - margin = {floor * 1e3:.2f} mm"
                                 + ("" if above else ": the part is inside the receptacle"))
        return Status.SUCCESS if above else Status.FAILURE


class CountDescent(Leaf):
    """Count the d_z descents (for the record); SUCCESS."""

    def __init__(self, name: str, *, key: str = KEY_DESCENTS, reset: bool = False):
        super().__init__(name)
        self.key, self.reset = key, reset
        self.writes(key)
        if not reset:
            self.reads(key)

    def step(self) -> Status:
        n = 0 if self.reset else int(self.read(self.key)) + 1
        self.write(self.key, n)
        self.feedback_message = f"descents = {n}"
        return Status.SUCCESS


class Terminate(Leaf):
    """Line 13: SUCCESS (terminate) when F_z > seat_force_n or attempts >= H; else FAILURE (loop on).
    ``horizon`` None: on the force alone (an approach without servo attempts: Tactile Only, Sec. V-E).

    Writes the reason to KEY_OUTCOME and the TCP pose to KEY_FINAL_POSE when it terminates.
    """

    def __init__(self, name: str, arm, *, seat_force_n: float, horizon: Optional[int], wrench_key: str = keys.WRENCH,
                 attempts_key: str = keys.ATTEMPTS):
        super().__init__(name)
        self.arm, self.seat_force_n = arm, float(seat_force_n)
        self.horizon = None if horizon is None else int(horizon)
        self.wrench_key, self.attempts_key = wrench_key, attempts_key
        self.reads(wrench_key, *([attempts_key] if horizon is not None else []))
        self.writes(KEY_OUTCOME, KEY_FINAL_POSE)

    def step(self) -> Status:
        w = check_wrench(self.read(self.wrench_key), f"blackboard key {self.wrench_key}")
        fz = float(w.force_n[2])
        if self.horizon is None:
            if fz > self.seat_force_n:
                self.write(KEY_OUTCOME, "seating_force")
                self.write(KEY_FINAL_POSE, check_pose(self.arm.pose(), "arm pose"))
                self.feedback_message = f"terminate (seating_force): F_z = {fz:+.2f} N > {self.seat_force_n:g} N"
                return Status.SUCCESS
            self.feedback_message = f"go on: F_z = {fz:+.2f} N <= {self.seat_force_n:g} N"
            return Status.FAILURE
        n = self.read(self.attempts_key)
        if fz > self.seat_force_n or n >= self.horizon:
            outcome = "seating_force" if fz > self.seat_force_n else "horizon"
            self.write(KEY_OUTCOME, outcome)
            self.write(KEY_FINAL_POSE, check_pose(self.arm.pose(), "arm pose"))
            self.feedback_message = (f"terminate ({outcome}): F_z = {fz:+.2f} N "
                                     f"{'>' if fz > self.seat_force_n else '<='} {self.seat_force_n:g} N, "
                                     f"attempts {n} {'>=' if n >= self.horizon else '<'} H={self.horizon}")
            return Status.SUCCESS
        self.feedback_message = f"go on: F_z = {fz:+.2f} N <= {self.seat_force_n:g} N, attempts {n} < H={self.horizon}"
        return Status.FAILURE


class SeatingForceStop(py_trees.decorators.Decorator):
    """L11 (project): end the d_z step (the child) as soon as F_z exceeds ``seat_force_n``: line 13's criterion is
    met within the step, and the rest of a step against a seated part only presses harder (a stiff arm adds its
    stiffness times what is left of d_z). SUCCESS, with the wrench of that tick kept in ``seat_wrench`` for line
    12; otherwise the child's own status. A non-finite or stale wrench is the step's WrenchGuard's (above) to refuse;
    a wrench that cannot be read at all is FAILURE here too (fail safe)."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, arm, *, seat_force_n: float):
        super().__init__(name=name, child=child)
        if not (isinstance(seat_force_n, (int, float)) and math.isfinite(seat_force_n) and seat_force_n > 0):
            raise ValueError(f"{name}: seat_force_n must be a positive number (N), got {seat_force_n!r}")
        self.arm, self.seat_force_n = arm, float(seat_force_n)
        #: The wrench at which this step stopped on the seating force; None when it ran to its end.
        self.seat_wrench = None

    def initialise(self) -> None:
        self.seat_wrench = None
        self.feedback_message = ""

    def tick(self):
        if self.status != Status.RUNNING:
            self.initialise()
        try:
            w = self.arm.wrench()
        except Exception as e:  # noqa: BLE001 - fail safe: no reading, no step
            self.feedback_message = f"could not read the wrench ({type(e).__name__}: {e})"
            self.stop(Status.FAILURE)
            yield self
            return
        fz = float(w.force_n[2]) if isinstance(w, Wrench) and w.is_finite() else float("nan")
        if fz > self.seat_force_n:
            self.seat_wrench = w
            moved = self.decorated.status == Status.RUNNING
            self.feedback_message = (f"stopped the step on F_z = {fz:+.2f} N > {self.seat_force_n:g} N"
                                     + ("" if moved else ", before it moved"))
            self.stop(Status.SUCCESS)  # a RUNNING child is stopped (INVALID): its terminate stops the arm now
            yield self
            return
        yield from self.decorated.tick()
        self.feedback_message = self.decorated.feedback_message
        if self.decorated.status != Status.RUNNING:
            self.stop(self.decorated.status)
        self.status = self.decorated.status
        yield self

    def update(self) -> Status:  # not used by tick(); defined for completeness
        return self.decorated.status


class StoppedBySeatingForce(Leaf):
    """L11 (project): a d_z step stopped by its reflex or its guard with F_z above the seating force met line 13's
    criterion within the step (a blocked step of a stiff arm, or the housing's impact on the face, can cross it
    before the step ends): SUCCESS, and the stop wrench is the step's F_z. Any other stop is a fault: FAILURE.
    """

    def __init__(self, name: str, arm, guard: WrenchGuard, *, seat_force_n: float, key: str = KEY_STOP_WRENCH):
        super().__init__(name)
        self.arm, self.guard, self.seat_force_n, self.key = arm, guard, float(seat_force_n), key
        self.writes(key)

    def step(self) -> Status:
        w = stop_wrench(self.arm, self.guard)
        if w is None:
            self.feedback_message = f"the descent failed, not on a force: {self.guard.feedback_message}"
            return Status.FAILURE
        fz = float(w.force_n[2])
        if not fz > self.seat_force_n:
            self.feedback_message = (f"the descent was stopped at {w} with F_z = {fz:+.2f} N <= {self.seat_force_n:g} N: "
                                     "a fault, not the seating force")
            return Status.FAILURE
        self.write(self.key, w)
        self.feedback_message = f"stopped on F_z = {fz:+.2f} N > {self.seat_force_n:g} N within the step"
        return Status.SUCCESS


class MeasureFz(Leaf):
    """L12: F_z of the step: the wrench at the stop when the force stopped the step (its reflex or guard, or
    ``seat_stop``, the step's SeatingForceStop), else the wrench read now."""

    def __init__(self, name: str, arm, guard: WrenchGuard, *, seat_stop: Optional[SeatingForceStop] = None,
                 key: str = keys.WRENCH, stop_key: str = KEY_STOP_WRENCH):
        super().__init__(name)
        self.arm, self.guard, self.seat_stop, self.key, self.stop_key = arm, guard, seat_stop, key, stop_key
        self.writes(key)
        self.reads(stop_key)

    def step(self) -> Status:
        if self.guard.status != Status.SUCCESS:
            w, how = check_wrench(self.read(self.stop_key), f"blackboard key {self.stop_key}"), "at the stop"
        elif self.seat_stop is not None and self.seat_stop.seat_wrench is not None:
            w, how = check_wrench(self.seat_stop.seat_wrench, "the seating-force stop's wrench"), "at the seating-force stop"
        else:
            w, how = check_wrench(self.arm.wrench(), "arm wrench"), "read after the step"
        self.write(self.key, w)
        self.feedback_message = f"F_z = {w.force_n[2]:+.2f} N ({how})"
        return Status.SUCCESS


class SeatingForceReached(Leaf):
    """After the loop: SUCCESS when it terminated on the seating force, FAILURE when on the horizon H (``horizon``
    None: a loop without one, which ends only on the force)."""

    def __init__(self, name: str, *, horizon: Optional[int]):
        super().__init__(name)
        self.horizon = None if horizon is None else int(horizon)
        self.reads(KEY_OUTCOME)

    def step(self) -> Status:
        outcome = self.read(KEY_OUTCOME)
        if outcome == "seating_force":
            self.feedback_message = "terminated on the seating force"
            return Status.SUCCESS
        self.feedback_message = (f"terminated on the horizon H={self.horizon} without the seating force"
                                 if self.horizon is not None else f"terminated ({outcome}) without the seating force")
        return Status.FAILURE


class AtSeatedHeight(Leaf):
    """After line 13 (project): SUCCESS when the TCP stands within ``tolerance_m`` of where the part seats along the
    insertion axis: ``seated_heights_m`` (low, high) above the seated goal T~_R_h T_p_G, (0, 0) where pi_tac gave the
    grasp; FAILURE (a fault: the retreat follows) otherwise. Line 13 terminates on F_z alone, so a part stopped on
    the rim, jammed, or a force spike would read as inserted; the seated height is known from the refined target
    and the grasp (Vision Only, without a grasp estimate: the heights of the trained grasp range)."""

    def __init__(self, name: str, arm, *, tolerance_m: float, seated_heights_m: tuple = (0.0, 0.0),
                 seated_key: str = KEY_SEATED_GOAL, target_key: str = keys.TARGET_T_R_H):
        super().__init__(name)
        if not (isinstance(tolerance_m, (int, float)) and math.isfinite(tolerance_m) and tolerance_m > 0):
            raise ValueError(f"{name}: tolerance_m must be a positive number (m), got {tolerance_m!r}")
        lo, hi = (float(v) for v in seated_heights_m)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"{name}: seated_heights_m must be (low, high) in m, got {seated_heights_m!r}")
        self.arm, self.tolerance_m, self.seated_heights_m = arm, float(tolerance_m), (lo, hi)
        self.seated_key, self.target_key = seated_key, target_key
        self.reads(seated_key, target_key)

    def step(self) -> Status:
        height = height_above_seated(self, self.arm, self.seated_key, self.target_key)
        lo, hi = self.seated_heights_m
        ok = lo - self.tolerance_m <= height <= hi + self.tolerance_m
        where = "" if lo == hi == 0.0 else f" ({lo * 1e3:+.1f} to {hi * 1e3:+.1f} mm where it seats)"
        self.feedback_message = (f"TCP {height * 1e3:+.2f} mm from the seated goal along the insertion axis{where}, "
                                 f"{'within' if ok else 'beyond'} {self.tolerance_m * 1e3:g} mm"
                                 + ("" if ok else ": the seating force was met where the part does not seat"))
        return Status.SUCCESS if ok else Status.FAILURE


def insertion_step(T_R_h, d_z_m: float) -> np.ndarray:
    """Line 11's offset in F_R: d_z along the insertion axis, z of F_h (the target's z axis).

    Not +z of F_G: line 3 turns the gripper by beta so that the *part* is aligned with the insertion axis,
    so the gripper's own z axis is tilted by beta from it (0.157 rad at the test set's edge: a 22 mm
    descent along z_G would drift 3.5 mm sideways).
    """
    T = check_pose(T_R_h, "T~_R_h")
    return frames.translation(*(T[:3, 2] * float(d_z_m)))


class InsertionDescent(MoveBy):
    """L11: d_z along the insertion axis (``insertion_step``), at one of three speeds: the slowest when the
    step starts with the part pressing (F_z of F_G at or above ``contact_force_n``) or would end less than
    ``bottom_margin_m`` above the seated goal, where it may meet the bottom; the middle one when it would end
    less than z_min + ``face_margin_m`` above it, where the tip can meet the face or the walls; else the
    free-air one (see Algorithm1Params.descent_speed_scale and descent_contact_force_n)."""

    def __init__(self, name: str, arm, limit: WrenchLimit, *, d_z_m: float, speed_scale: float,
                 receptacle_speed_scale: float, face_margin_m: float,
                 contact_force_n: float, bottom_margin_m: float, contact_speed_scale: float,
                 seated_key: str = KEY_SEATED_GOAL, target_key: str = keys.TARGET_T_R_H,
                 z_min_key: str = KEY_Z_MIN):
        super().__init__(name, arm, limit, offset_key=target_key,
                         convert=functools.partial(insertion_step, d_z_m=d_z_m), frame=Frame.ROBOT,
                         speed_scale=speed_scale)
        self.free_speed_scale = self.speed_scale
        self.d_z_m = float(d_z_m)
        for label, v in (("receptacle_speed_scale", receptacle_speed_scale),
                         ("contact_speed_scale", contact_speed_scale)):
            if not (isinstance(v, (int, float)) and 0.0 < v <= 1.0):
                raise ValueError(f"{name}: {label} must be in (0, 1], got {v!r}")
        for label, v in (("face_margin_m", face_margin_m), ("bottom_margin_m", bottom_margin_m),
                         ("contact_force_n", contact_force_n)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: {label} must be a finite number >= 0, got {v!r}")
        self.receptacle_speed_scale, self.face_margin_m = float(receptacle_speed_scale), float(face_margin_m)
        self.contact_force_n, self.bottom_margin_m = float(contact_force_n), float(bottom_margin_m)
        self.contact_speed_scale = float(contact_speed_scale)
        self.seated_key, self.target_key, self.z_min_key = seated_key, target_key, z_min_key
        self.reads(seated_key, z_min_key)

    def start_motion(self) -> None:
        f_z = float(check_wrench(self.arm.wrench(), "arm wrench").force_n[2])
        end_height = height_above_seated(self, self.arm, self.seated_key, self.target_key) - self.d_z_m
        if f_z >= self.contact_force_n or end_height <= self.bottom_margin_m:
            self.speed_scale = self.contact_speed_scale
        elif end_height <= float(self.read(self.z_min_key)) + self.face_margin_m:
            self.speed_scale = self.receptacle_speed_scale
        else:
            self.speed_scale = self.free_speed_scale
        super().start_motion()
