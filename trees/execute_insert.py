"""Execute one insertion (paper Sec. IV-D, Algorithm 1): pi_tac aligns the part, pi_vis servoes it in, d_z at a time.

Algorithm 1, line by line, and the node that does it (names carry the line number):

    1  input: o_rho, o_psi, pi_tac, pi_vis, T~_R_h, z_min, eps, d_z   -> blackboard + InsertParams
       (project) TareWrench in free air, so that F_z is the contact force
    2  T_p_G = pi_tac(o_rho(t))               L2 ReadTactile (median of 5), L2 QueryPiTac
    3  move gripper to T~_R_h T_p_G + 2 z_min L3 AlignmentGoal, L3 AlignGuard -> L3 MoveToAlignment
                                              (T_p_G = grasp_offset(x, z, beta); raised along +z of F_R)
    4  attempts = 0                           L4 ResetAttempts
    6  while True:                            L6 WhileTrue (DoUntil: body, then the exit test)
    5/10   (dx, dy, dbeta) = pi_vis(...)      L5 ReadCamera, L5 QueryPiVis (pi_vis sees the gripper relative to its goal: gripper_from_goal)
    7      while ||(dx, dy)|| > eps and attempts < H:   L7 ServoWhile (While: condition, body)
           (project) and the part above the opening   L7 PartAboveReceptacle? (TCP higher than z_min - 1 mm above
                                              T~_R_h T_p_G; below, the walls guide the part: no lateral moves)
    8          move gripper by (dx, dy)       L8 ServoGuard -> L8 MoveBy(dx,dy) in F_R (dbeta unused)
    9          attempts += 1                  L9 IncrementAttempts
    10         (dx, dy, dbeta) = pi_vis(...)  L10 ReadCamera, L10 QueryPiVis
    11     translate by d_z along the insertion axis    L11 Step: DescendGuard -> L11 Descend (z of F_h, in F_R; slower
                                              when it starts pressing or near the bottom, at a middle
                                              speed where it may meet the face, project), or
                                              L11 StoppedBySeatingForce? (the step's reflex/guard stopped it
                                              with F_z > 15 N: the criterion met within the step)
    12     F_z = measured force along z       L12 MeasureFz (the stop wrench, or the wrench read now)
    13     if F_z > 15 N or attempts >= H: terminate    L13 Terminate?
       (project) hold where the arm stands    L13 HoldHere (StopArm: the commanded overtravel of the last
                                              blocked descent is released; the part stays where it is)
       (project) the outcome                  L14 SeatingForceReached (FAILURE when the horizon ended it)

One reading choice: the pseudo-code queries pi_vis once before the outer loop (line 5) and then only
inside the servo loop, so after the first convergence it would descend without ever looking again;
the text says "lower the gripper ... and continue to query pi_vis until the force constraint is
satisfied", so here the query of line 5 runs at the top of every outer iteration.

Safety: every motion sits under a WrenchGuard (alignment and servo at the paper's 15 N; the descent at
``descent_limit`` > 15 N, because F_z > 15 N after a descent is the seating criterion and the descent's
guard and reflex must let it be reached); the procedure runs under a cell-clock budget and guarded(),
so any fault (guard trip, reflex, bad policy output, budget) ends in the safe retreat with the arm
stopped, and the root reports FAILURE with the cause.

Run (sim, shipped checkpoints): ``python trees/execute_insert.py``. With no arguments: the cell state
(teach, refine, z_min, via trees/teach.py, refine_target.py, find_zmin.py) is computed on first use and
cached in ``recordings/sim/cell_state.json`` (``--state DIR``); the grasp is drawn from the paper's test
ranges with a printed seed; the policies come from ``--checkpoints DIR`` (default models/checkpoints;
exit 2 when they are missing). ``--policy standin`` runs the tree with image-blind stand-ins: a dry run
of the procedure, never a policy result. Exit status 0 inserted, 1 failed, 2 bad usage or input.

Grasps (x, z, beta) are the paper's, in F_G relative to the grasp at which the target was taught (the
labels of the alignment set are offsets from T~_R_h). The sim's calibration here teaches at the
alignment collection's grasp (trees/collect_align.py SIM_TEACH_GRASP) and records it in the state; a
state taught by trees/teach.py was taught at the scenario's default grasp. A trial grasp g is set up
as the sim grasp grasp_offset(teach grasp) @ grasp_offset(g).
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import secrets
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterator, List, Optional

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours import keys, params as bp
from behaviours.base import BadInput, Leaf, check_finite_vector, check_pose, check_wrench
from behaviours.composites import DoUntil, While
from behaviours.conditions import AttemptsBelow, IncrementAttempts, ResetAttempts
from behaviours.guard_check import checked
from behaviours.guards import CellTimeout, WrenchGuard, stop_wrench
from behaviours.introspect import deepest_failure
from behaviours.motion import MoveBy, MoveTo, StopArm, action_to_offset
from behaviours.policies import QueryPiTac, QueryPiVis
from behaviours.retreat import guarded
from behaviours.sensing import ReadCamera, ReadTactile, TareWrench
from drivers import frames
from drivers.protocol import Frame, WrenchLimit
from behaviours.sampling import draw_uniform

PROCEDURE = "trees/execute_insert.py"

# --- blackboard keys of this procedure (besides behaviours.keys) ------------------------------------------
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

# --- the paper's test set (Sec. V-A) and the sim's teach grasp -----------------------------------------------
#: paper: beta in [-pi/20, pi/20] rad (5 values on the grid).
TEST_BETA_RANGE_RAD = (-math.pi / 20, math.pi / 20)
#: paper: x in [-3, 3] mm in F_h (3 values).
TEST_X_RANGE_M = (-0.003, 0.003)
#: paper: z in [-6, -2] mm in F_h (3 values).
TEST_Z_RANGE_M = (-0.006, -0.002)


def teach_grasp() -> tuple:
    """The sim grasp (x_m, z_m, beta_rad) with which trees/teach.py teaches the target: the scenario default."""
    from drivers.sim.scenario import Scenario

    return tuple(Scenario().initial_grasp)


def sim_grasp(grasp_h, teach=None) -> tuple:
    """A grasp relative to the taught grasp -> the sim's initial_grasp (relative to its reference grasp)."""
    t = teach_grasp() if teach is None else teach
    return frames.grasp_params(frames.grasp_offset(*t) @ frames.grasp_offset(*grasp_h))


def grasp_in_h(sim_g, teach=None) -> tuple:
    """Inverse of :func:`sim_grasp`: a sim grasp -> relative to the taught grasp."""
    t = teach_grasp() if teach is None else teach
    return frames.grasp_params(frames.inv(frames.grasp_offset(*t)) @ frames.grasp_offset(*sim_g))


@dataclass(frozen=True)
class InsertParams:
    """Algorithm 1's parameters (paper, Sec. IV-D) and the project's motion and safety settings."""

    #: paper: action norm threshold epsilon on ||(dx, dy)|| (m).
    epsilon_m: float = bp.ACTION_EPSILON_M
    #: paper: step d_z along the insertion axis (m).
    d_z_m: float = bp.INSERTION_STEP_D_Z_M
    #: paper: horizon H (servo attempts).
    horizon: int = bp.HORIZON_H
    #: paper: terminate when F_z exceeds this (N): the seating criterion.
    seat_force_n: float = bp.INSERTION_FORCE_LIMIT_N
    #: paper: the alignment pose is raised by this factor times z_min above T~_R_h T_p_G.
    start_height_factor: float = 2.0
    #: project (not in the paper): servo (lines 7-10) only while the TCP stands more than z_min minus this
    #: above T~_R_h T_p_G along the insertion axis (L7 PartAboveReceptacle?). Below, the part's tip is inside
    #: the receptacle (z_min is where it leaves the walls, Sec. IV-B), the walls guide it, and a lateral move
    #: of a stiff arm only presses them (the sim's servo reflex tripped there, issue 6). One z_min step (1 mm)
    #: of margin. A negative margin stops the servo above z_min (-1 mm: once the TCP is within z_min + 1 mm,
    #: T_unplug's height, where the insertion set's images end). None: the paper's loop, servo at every height.
    servo_engaged_margin_m: Optional[float] = 1e-3
    #: paper (15 N): guard and reflex of the alignment move and of every servo move.
    move_limit: WrenchLimit = WrenchLimit(force_n=bp.INSERTION_FORCE_LIMIT_N, torque_nm=1.5)
    #: project: guard and reflex of the d_z descent: above seat_force_n (a step stopped there with F_z > 15 N
    #: has met the criterion: L11 StoppedBySeatingForce?), and below the safe retreat's guard (25 N), so the
    #: retreat can start from wherever a descent's reflex stopped the arm (a fault: |f| over it, F_z not).
    descent_limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    #: project: speed scales of the alignment move, the servo moves and the descent, in (0, 1]. The d_z
    #: steps well above the receptacle run at descent_speed_scale (1.0: 0.1 s per 1.5 mm); a step that would
    #: end less than z_min + descent_face_margin_m above the seated goal, where the part's tip can meet the
    #: face or the walls, at descent_receptacle_speed_scale (0.25: 0.19 s; on the sim, steps at 1.0 there
    #: struck the face of a target off by the +-1 mm noise over 15 N at once: paper45 with noise 10/45 against
    #: 16/45); the steps that may meet the bottom at descent_contact_speed_scale (below).
    align_speed_scale: float = 1.0
    servo_speed_scale: float = 1.0
    descent_speed_scale: float = 1.0
    descent_receptacle_speed_scale: float = 0.25
    descent_face_margin_m: float = 1e-3
    #: project: a d_z step that starts with the part pressing (F_z at or above descent_contact_force_n, N) or
    #: that would end less than descent_bottom_margin_m above the seated goal T~_R_h T_p_G (where it may meet
    #: the receptacle's bottom; with d_z 1.5 mm: starting within 2 mm) runs at descent_contact_speed_scale.
    #: On the sim a step at 0.25 into the bottom peaked 13.8 N over the 3.3 N it ended at (paper45 trial 27:
    #: 17.2 N, before the final descent); at 0.1, 12.7 N. Inside the receptacle, above the bottom, F_z
    #: stays under 0.2 N.
    descent_contact_force_n: float = 1.0
    descent_bottom_margin_m: float = 0.5e-3
    descent_contact_speed_scale: float = 0.1
    #: project: cell-time budget of the whole procedure (s); on expiry: safe retreat, FAILURE.
    budget_s: float = 120.0
    #: project: loop safety nets (iterations of the outer loop; the servo loop is bounded by H).
    max_outer_iterations: int = 1000
    #: project: tare the wrench in free air before line 2 (F_z is then the contact force).
    tare_first: bool = True
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def __post_init__(self):
        for k in ("epsilon_m", "d_z_m", "seat_force_n", "start_height_factor", "budget_s"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"InsertParams.{k}: expected a positive number, got {v!r}")
        if not (isinstance(self.horizon, int) and self.horizon >= 1):
            raise ValueError(f"InsertParams.horizon: expected an integer >= 1, got {self.horizon!r}")
        if self.descent_limit.force_n <= self.seat_force_n:
            raise ValueError(f"InsertParams.descent_limit ({self.descent_limit}) must allow more than the seating "
                             f"force {self.seat_force_n:g} N, or F_z > {self.seat_force_n:g} N can never be seen")
        if self.descent_limit.force_n >= self.safety.retreat.limit.force_n:
            raise ValueError(f"InsertParams.descent_limit ({self.descent_limit}) must stay below the safe retreat's "
                             f"guard ({self.safety.retreat.limit}), or a retreat from a stopped descent trips at once")
        m = self.servo_engaged_margin_m
        if m is not None and not (isinstance(m, (int, float)) and math.isfinite(m)):
            raise ValueError(f"InsertParams.servo_engaged_margin_m: expected None or a finite number (m), got {m!r}")
        for k in ("descent_contact_force_n", "descent_bottom_margin_m", "descent_face_margin_m"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"InsertParams.{k}: expected a finite number >= 0, got {v!r}")
        for k in ("align_speed_scale", "servo_speed_scale", "descent_speed_scale", "descent_receptacle_speed_scale",
                  "descent_contact_speed_scale"):
            v = getattr(self, k)
            if not (0.0 < v <= 1.0):
                raise ValueError(f"InsertParams.{k}: expected a number in (0, 1], got {v!r}")


# --- leaves specific to Algorithm 1 -------------------------------------------------------------------
class AlignmentGoal(Leaf):
    """Line 3: goal T_R_G = Trans_R(0, 0, factor * z_min) @ T~_R_h @ grasp_offset(x, z, beta)."""

    def __init__(self, name: str, *, factor: float, grasp_key: str = keys.PI_TAC_GRASP,
                 target_key: str = keys.TARGET_T_R_H, z_min_key: str = KEY_Z_MIN, goal_key: str = keys.GOAL_T_R_G,
                 seated_key: str = KEY_SEATED_GOAL):
        super().__init__(name)
        self.factor, self.grasp_key, self.target_key, self.z_min_key, self.goal_key = (
            float(factor), grasp_key, target_key, z_min_key, goal_key)
        self.seated_key = seated_key
        self.reads(grasp_key, target_key, z_min_key)
        self.writes(goal_key, seated_key)

    def step(self) -> Status:
        x, z, beta = check_finite_vector(self.read(self.grasp_key), 3, f"blackboard key {self.grasp_key}")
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
        self.feedback_message = (f"goal ({p[0]:+.2f}, {p[1]:+.2f}, {p[2]:+.2f}) mm: T~_R_h T_p_G raised by "
                                 f"{self.factor:g} z_min = {raise_m * 1e3:.2f} mm")
        return Status.SUCCESS


class ActionNormAbove(Leaf):
    """Line 7, first half: SUCCESS while ||(dx, dy)|| > epsilon (not yet converged), else FAILURE."""

    def __init__(self, name: str, *, epsilon_m: float, key: str = keys.PI_VIS_ACTION):
        super().__init__(name)
        self.epsilon_m, self.key = float(epsilon_m), key
        self.reads(key)

    def step(self) -> Status:
        a = check_finite_vector(self.read(self.key), 3, f"blackboard key {self.key}")
        n = float(np.hypot(a[0], a[1]))
        above = n > self.epsilon_m
        self.feedback_message = f"||(dx, dy)|| = {n * 1e3:.4f} mm {'>' if above else '<='} eps {self.epsilon_m * 1e3:g} mm"
        return Status.SUCCESS if above else Status.FAILURE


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

    Writes the reason to KEY_OUTCOME and the TCP pose to KEY_FINAL_POSE when it terminates.
    """

    def __init__(self, name: str, arm, *, seat_force_n: float, horizon: int, wrench_key: str = keys.WRENCH,
                 attempts_key: str = keys.ATTEMPTS):
        super().__init__(name)
        self.arm, self.seat_force_n, self.horizon = arm, float(seat_force_n), int(horizon)
        self.wrench_key, self.attempts_key = wrench_key, attempts_key
        self.reads(wrench_key, attempts_key)
        self.writes(KEY_OUTCOME, KEY_FINAL_POSE)

    def step(self) -> Status:
        w = check_wrench(self.read(self.wrench_key), f"blackboard key {self.wrench_key}")
        n = self.read(self.attempts_key)
        fz = float(w.force_n[2])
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


class StoppedBySeatingForce(Leaf):
    """L11 (project): a d_z step stopped by its reflex or its guard with F_z above the seating force met line 13's
    criterion within the step (the stiff arm adds ~9 N per blocked 1.5 mm step, and the housing's impact on the
    face spikes higher): SUCCESS, and the stop wrench is the step's F_z. Any other stop is a fault: FAILURE.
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
    """L12: F_z of the step: the stop wrench when the force stopped the step, else the wrench read now."""

    def __init__(self, name: str, arm, guard: WrenchGuard, *, key: str = keys.WRENCH, stop_key: str = KEY_STOP_WRENCH):
        super().__init__(name)
        self.arm, self.guard, self.key, self.stop_key = arm, guard, key, stop_key
        self.writes(key)
        self.reads(stop_key)

    def step(self) -> Status:
        if self.guard.status == Status.SUCCESS:
            w, how = check_wrench(self.arm.wrench(), "arm wrench"), "read after the step"
        else:
            w, how = check_wrench(self.read(self.stop_key), f"blackboard key {self.stop_key}"), "at the stop"
        self.write(self.key, w)
        self.feedback_message = f"F_z = {w.force_n[2]:+.2f} N ({how})"
        return Status.SUCCESS


class SeatingForceReached(Leaf):
    """After the loop: SUCCESS when it terminated on the seating force, FAILURE when on the horizon H."""

    def __init__(self, name: str, *, horizon: int):
        super().__init__(name)
        self.horizon = int(horizon)
        self.reads(KEY_OUTCOME)

    def step(self) -> Status:
        outcome = self.read(KEY_OUTCOME)
        if outcome == "seating_force":
            self.feedback_message = "terminated on the seating force"
            return Status.SUCCESS
        self.feedback_message = f"terminated on the horizon H={self.horizon} without the seating force"
        return Status.FAILURE


# --- the tree ------------------------------------------------------------------------------------------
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
    free-air one (see InsertParams.descent_speed_scale and descent_contact_force_n)."""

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


def algorithm1(cell, p: InsertParams, pi_tac, pi_vis) -> py_trees.behaviour.Behaviour:
    """Algorithm 1 as a Sequence (not guarded, not checked; ``build_tree`` does both)."""
    arm = cell.arm

    def query_vis(line: str):
        return [ReadCamera(f"{line} ReadCamera", cell.camera), QueryPiVis(f"{line} QueryPiVis", pi_vis, arm)]

    servo_move = MoveBy("L8 MoveBy(dx,dy)", arm, p.move_limit, offset_key=keys.PI_VIS_ACTION,
                        convert=action_to_offset, frame=Frame.ROBOT, speed_scale=p.servo_speed_scale)
    servo = While(
        "L7 ServoWhile",
        condition=py_trees.composites.Sequence("L7 NotConverged&BelowH", memory=True, children=[
            *([] if p.servo_engaged_margin_m is None else
              [PartAboveReceptacle("L7 PartAboveReceptacle?", arm, margin_m=p.servo_engaged_margin_m)]),
            ActionNormAbove("L7 ||(dx,dy)||>eps", epsilon_m=p.epsilon_m),
            AttemptsBelow("L7 attempts<H", horizon=p.horizon),
        ]),
        body=py_trees.composites.Sequence("ServoStep", memory=True, children=[
            WrenchGuard("L8 ServoGuard", servo_move, arm, p.move_limit),
            IncrementAttempts("L9 attempts+=1"),
            *query_vis("L10"),
        ]),
        max_iterations=p.horizon + 1)
    # along the insertion axis, z of F_h (T~_R_h), in F_R: not +z of F_G, which the alignment tilted by beta
    descend = InsertionDescent("L11 Descend(d_z)", arm, p.descent_limit, d_z_m=p.d_z_m,
                               speed_scale=p.descent_speed_scale,
                               receptacle_speed_scale=p.descent_receptacle_speed_scale,
                               face_margin_m=p.descent_face_margin_m, contact_force_n=p.descent_contact_force_n,
                               bottom_margin_m=p.descent_bottom_margin_m,
                               contact_speed_scale=p.descent_contact_speed_scale)
    descend_guard = WrenchGuard("L11 DescendGuard", descend, arm, p.descent_limit)
    iteration = py_trees.composites.Sequence("Iteration", memory=True, children=[
        *query_vis("L5"),
        servo,
        py_trees.composites.Selector("L11 Step", memory=True, children=[
            descend_guard,
            StoppedBySeatingForce("L11 StoppedBySeatingForce?", arm, descend_guard, seat_force_n=p.seat_force_n),
        ]),
        CountDescent("L11 descents+=1"),
        MeasureFz("L12 MeasureFz", arm, descend_guard),
    ])
    align = MoveTo("L3 MoveToAlignment", arm, p.move_limit, target_key=keys.GOAL_T_R_G,
                   speed_scale=p.align_speed_scale)
    children = [TareWrench("L1 TareInFreeAir", arm)] if p.tare_first else []
    children += [
        ReadTactile("L2 ReadTactile(median5)", cell.tactile),
        QueryPiTac("L2 QueryPiTac", pi_tac),
        AlignmentGoal("L3 AlignmentGoal", factor=p.start_height_factor),
        WrenchGuard("L3 AlignGuard", align, arm, p.move_limit),
        ResetAttempts("L4 attempts=0"),
        CountDescent("L4 descents=0", reset=True),
        DoUntil("L6 WhileTrue", body=iteration,
                until=Terminate("L13 Terminate?", arm, seat_force_n=p.seat_force_n, horizon=p.horizon),
                max_iterations=p.max_outer_iterations),
        StopArm("L13 HoldHere", arm),
        SeatingForceReached("L14 SeatingForceReached", horizon=p.horizon),
    ]
    return py_trees.composites.Sequence("Algorithm1", memory=True, children=children)


def build_tree(cell, params: Optional[InsertParams] = None, pi_tac=None, pi_vis=None) -> py_trees.behaviour.Behaviour:
    """Algorithm 1 under a cell-clock budget and guarded(), statically checked.

    Reads T~_R_h from /vt/target/T_R_h and z_min from /vt/exec/z_min_m at tick time. Without policies
    the image-blind stand-ins are used (the static check and dry runs).
    """
    p = params or InsertParams()
    if pi_tac is None or pi_vis is None:
        from trees._policies import standin_policies

        s_tac, s_vis, _ = standin_policies()
        pi_tac, pi_vis = pi_tac or s_tac, pi_vis or s_vis
    budget = CellTimeout("Budget", algorithm1(cell, p, pi_tac, pi_vis), cell.clock, p.budget_s)
    root = guarded(budget, cell.arm, cell.clock, p.safety.retreat, name="ExecuteInsert")
    return checked(root, p.safety.max_guard_limit)


def find_node(root, name: str):
    for n in root.iterate():
        if n.name == name:
            return n
    raise KeyError(name)


# --- running one trial -------------------------------------------------------------------------------------
@dataclass
class TrialSetup:
    """Everything one trial needs besides the cell."""

    T_R_h: np.ndarray  # refined target T~_R_h (F_R)
    z_min_m: float
    grasp_h: tuple  # commanded grasp (x_m, z_m, beta_rad) relative to the taught grasp
    seed: int
    target_noise_m: float = 0.0
    policy: str = ""
    #: sim only: the sim grasp (relative to the reference grasp) at which T~_R_h was taught
    teach_grasp: Optional[tuple] = None


def noisy_target(T_R_h: np.ndarray, noise_m: float, seed: int) -> tuple:
    """(T~_R_h shifted by uniform +-noise in x and y of F_h, (dx_m, dy_m)); seeded by ``seed``."""
    if noise_m <= 0:
        return T_R_h.copy(), (0.0, 0.0)
    dx, dy = draw_uniform(seed, 1, [(-noise_m, noise_m), (-noise_m, noise_m)])
    return T_R_h @ frames.translation(dx, dy, 0.0), (dx, dy)


def _mm(v) -> dict:
    x, z, b = v
    return {"x_mm": float(x) * 1e3, "z_mm": float(z) * 1e3, "beta_rad": float(b)}


class TrialProbe:
    """Runner hook: wrench trace per tick, the peak before each descent, ground truth at termination."""

    #: nodes whose every SUCCESS is reported live (with ``phase_print``): one line per phase / iteration
    PHASE_NODES = ("L2 QueryPiTac", "L3 AlignmentGoal", "L3 MoveToAlignment", "L7 ServoWhile", "L12 MeasureFz",
                   "L13 Terminate?")

    def __init__(self, cell, root, phase_print: Optional[Callable[[str], None]] = None):
        self.cell, self.root = cell, root
        self.phase_print = phase_print
        self._phase = [find_node(root, n) for n in self.PHASE_NODES] if phase_print else []
        self._phase_prev = {n.name: n.status for n in self._phase}
        self.terminate = find_node(root, "L13 Terminate?")
        self.descend = find_node(root, "L11 Descend(d_z)")
        self.trace: List[tuple] = []  # (cell time s, F_z N, |f| N)
        self.peak_f_n = 0.0
        self.peak_f_before_last_descent_n = 0.0
        self.peak_contact_before_last_descent_n = 0.0
        self.at_termination: Optional[dict] = None
        self._descend_was_running = False
        self.t0 = cell.clock.now()

    def __call__(self, ticks, root) -> None:
        w = self.cell.arm.wrench()
        t = self.cell.clock.now() - self.t0
        self.trace.append((t, float(w.force_n[2]), w.force_norm_n))
        running = self.descend.status == Status.RUNNING
        if running and not self._descend_was_running:
            sc = self.cell.scoring
            between_ticks_n = sc.peak_measured_force_n() if sc is not None else 0.0  # the sim: every physics step
            self.peak_f_before_last_descent_n = max(self.peak_f_n, between_ticks_n)  # before this descent's force
            if sc is not None:
                self.peak_contact_before_last_descent_n = sc.peak_contact_force_n()
        self._descend_was_running = running
        self.peak_f_n = max(self.peak_f_n, w.force_norm_n)
        for n in self._phase:
            if n.status == Status.SUCCESS and (self._phase_prev[n.name] != Status.SUCCESS or n.name == "L12 MeasureFz"
                                               and n.feedback_message != getattr(n, "_last_print", None)):
                self.phase_print(f"[insert] t={t:6.2f} s {n.name}: {n.feedback_message}")
                n._last_print = n.feedback_message
            self._phase_prev[n.name] = n.status
        if self.at_termination is None and self.terminate.status == Status.SUCCESS:
            self.at_termination = snapshot_ground_truth(self.cell)
            self.at_termination["robot_s"] = t


class PiVisTruthLog:
    """Wraps pi_vis so that each query's (dx, dy) is logged against the true one (sim scoring only): the move
    in F_R that puts the TCP over the pose that seats the part, with the TCP's height above that pose. The
    policy's error where the tree used it; the tree sees only the policy's output."""

    def __init__(self, cell):
        self.cell, self.t0 = cell, cell.clock.now()
        self.queries: List[dict] = []

    def true_correction(self) -> tuple:
        """(true (dx, dy) in F_R, TCP height above the seating pose), both m, from the sim's scoring."""
        T_seated, T = self.cell.scoring.T_R_G_seated(), self.cell.arm.pose()
        return (T_seated[:3, 3] - T[:3, 3])[:2], float(T[2, 3] - T_seated[2, 3])

    def record(self, out) -> None:
        """Log the answer ``out`` (dx, dy, ...) of a query made now against the true correction."""
        true, height_m = self.true_correction()
        pred = np.asarray(out, dtype=float).reshape(-1)[:2]
        self.queries.append({
            "t_s": self.cell.clock.now() - self.t0, "height_mm": height_m * 1e3,
            "pred_mm": [float(v) * 1e3 for v in pred], "true_mm": [float(v) * 1e3 for v in true],
            "error_mm": float(np.linalg.norm(pred - true)) * 1e3})

    def wrap(self, pi_vis):
        def observed(image, g):
            out = pi_vis(image, g)
            if self.cell.scoring is not None:
                self.record(out)
            return out

        return observed


def snapshot_ground_truth(cell) -> dict:
    """Scoring at this instant (sim only; an empty dict elsewhere): seated, depth, lateral error, TCP distance."""
    sc = cell.scoring
    if sc is None:
        return {}
    T_R_G_seated = sc.T_R_G_seated()
    d_tcp = float(np.linalg.norm(T_R_G_seated[:3, 3] - cell.arm.pose()[:3, 3]))
    return {"seated": bool(sc.is_seated()), "depth_mm": sc.insertion_depth_m() * 1e3,
            "lateral_error_mm": sc.lateral_error_m() * 1e3,
            "lateral_offset_mm": [float(v) * 1e3 for v in sc.lateral_offset_m()], "tcp_to_seated_pose_mm": d_tcp * 1e3,
            "slip_mm": sc.slip_since_grasp_m() * 1e3, "peak_contact_force_n": sc.peak_contact_force_n()}


def run_trial(cell, setup: TrialSetup, params: InsertParams, pi_tac, pi_vis, *, period_s: float = bp.TICK_PERIOD_S,
              max_ticks: int = 200_000, show_tree_every: int = 0, print_fn: Callable[[str], None] = print,
              print_tree: bool = True, print_phases: bool = False) -> tuple:
    """Run Algorithm 1 once on ``cell``; (record dict, wrench trace). The cell stays open."""
    from behaviours.runner import run

    py_trees.blackboard.Blackboard.clear()
    T_given, (ndx, ndy) = noisy_target(np.asarray(setup.T_R_h, dtype=float), setup.target_noise_m, setup.seed)
    bb = py_trees.blackboard.Blackboard
    bb.set(keys.TARGET_T_R_H, T_given)
    bb.set(KEY_Z_MIN, float(setup.z_min_m))
    vis_log = PiVisTruthLog(cell)
    root = build_tree(cell, params, pi_tac, vis_log.wrap(pi_vis) if pi_vis is not None else None)
    if print_tree:
        print_fn(py_trees.display.unicode_tree(root))
    probe = TrialProbe(cell, root, print_fn if print_phases else None)
    if cell.scoring is not None:
        cell.scoring.reset_peak()
    t_wall = time.perf_counter()
    result = run(root, cell.clock, period_s=period_s, max_ticks=max_ticks, arm=cell.arm,
                 show_tree_every=show_tree_every, on_tick=probe, print_fn=print_fn)
    wall = time.perf_counter() - t_wall
    pred = bb.get(keys.PI_TAC_GRASP) if bb.exists(keys.PI_TAC_GRASP) else None
    attempts = int(bb.get(keys.ATTEMPTS)) if bb.exists(keys.ATTEMPTS) else 0
    descents = int(bb.get(KEY_DESCENTS)) if bb.exists(KEY_DESCENTS) else 0
    outcome = bb.get(KEY_OUTCOME) if bb.exists(KEY_OUTCOME) else "fault"
    wrench = bb.get(keys.WRENCH) if bb.exists(keys.WRENCH) else None
    gt = probe.at_termination if probe.at_termination is not None else snapshot_ground_truth(cell)
    end = snapshot_ground_truth(cell)
    tree_ok = result.succeeded
    if cell.scoring is not None:
        success = bool(end.get("seated", False)) and tree_ok
        # paper: gripper within 5 mm of the target (the pose that seats the part) after at most H iterations
        paper = bool(probe.at_termination is not None and gt["tcp_to_seated_pose_mm"] <= 5.0
                     and attempts <= params.horizon)
    else:
        success, paper = tree_ok, None
        if probe.at_termination is not None and bb.exists(KEY_FINAL_POSE):
            T_goal = T_given @ frames.grasp_offset(*setup.grasp_h)
            d = float(np.linalg.norm(np.asarray(bb.get(KEY_FINAL_POSE))[:3, 3] - T_goal[:3, 3]))
            paper = bool(d <= 0.005 and attempts <= params.horizon)
    failure = None
    note = find_node(root, "NoteFailure")
    cause = (f"{note.cause.path}: {note.cause.message}" if getattr(note, "cause", None) is not None
             and note.cause.path else None)
    if not success:
        if not tree_ok:
            # guarded() reports the procedure's cause, and the retreat's too when the retreat failed
            failure = f"{result.failed_node}: {result.message}" if result.failed_node else (result.message or str(result))
        else:
            failure = (f"tree terminated on the seating force but the part is not seated (depth "
                       f"{end.get('depth_mm', float('nan')):.2f} mm, lateral {end.get('lateral_error_mm', float('nan')):.3f} mm)")
    peak_f_n = max(probe.peak_f_n, wrench.force_norm_n if wrench is not None else 0.0)  # incl. a stop wrench
    if cell.scoring is not None:  # the sim: the reading at every physics step, not only at the ticks
        peak_f_n = max(peak_f_n, cell.scoring.peak_measured_force_n())
    # The 15 N bar holds for every motion but the final seating check: the descent whose F_z ended the loop.
    # A trial that a fault or the horizon ended had no seating check, so all of its motions count.
    seating_check = outcome == "seating_force"
    true_g = None
    if cell.scoring is not None:
        true_g = grasp_in_h(cell.scoring.true_grasp(), setup.teach_grasp)
    record = {
        "grasp": _mm(setup.grasp_h),
        "predicted_grasp": _mm(pred) if pred is not None else None,
        "tactile_error": ({k: v - _mm(setup.grasp_h)[k] for k, v in _mm(pred).items()} if pred is not None else None),
        "true_grasp_at_end": _mm(true_g) if true_g is not None else None,
        "success": success,
        "paper_criterion": paper,
        "outcome": outcome,
        "tree_status": result.status.value,
        "depth_mm": end.get("depth_mm"),
        "lateral_error_mm": end.get("lateral_error_mm"),
        "lateral_offset_mm": end.get("lateral_offset_mm"),
        "at_termination": probe.at_termination,
        "iterations": attempts,
        "descents": descents,
        "final_fz_n": float(wrench.force_n[2]) if wrench is not None else None,
        "peak_force_n": peak_f_n,
        "peak_force_outside_seating_check_n": probe.peak_f_before_last_descent_n if seating_check else peak_f_n,
        "peak_contact_force_n": end.get("peak_contact_force_n"),
        "peak_contact_force_outside_seating_check_n": (
            (probe.peak_contact_before_last_descent_n if seating_check else end.get("peak_contact_force_n"))
            if cell.scoring is not None else None),
        "slip_mm": end.get("slip_mm"),
        "pi_vis_queries": vis_log.queries,
        "wall_s": wall,
        "robot_s": result.cell_time_s,
        "ticks": result.ticks,
        "failure_reason": failure,
        "procedure_failure": cause,
        "seed": setup.seed,
        "z_min_mm": float(setup.z_min_m) * 1e3,
        "target_noise_mm": setup.target_noise_m * 1e3,
        "target_offset_mm": [ndx * 1e3, ndy * 1e3],
        "policy": setup.policy,
        "teach_grasp_sim": list(setup.teach_grasp) if setup.teach_grasp is not None else None,
        "driver": cell.name,
    }
    return record, probe.trace


# --- cell state -------------------------------------------------------------------------------------------
def sim_teach_grasp_default() -> tuple:
    """The sim grasp at which this module teaches: the alignment collection's (trees/collect_align.py)."""
    try:
        from trees.collect_align import SIM_TEACH_GRASP

        return tuple(float(v) for v in SIM_TEACH_GRASP)
    except (ImportError, AttributeError):
        return (0.0, 0.0, 0.0)


def teach_grasp_of(state) -> tuple:
    """The sim grasp the state's target was taught at: recorded by :func:`calibrate_sim`; a state taught by
    trees/teach.py (no record) was taught at the scenario's default grasp."""
    par = state.taught.obtained.parameters if state.taught is not None else {}
    g = par.get("sim_initial_grasp") if isinstance(par, dict) else None
    if g is not None and len(g) == 3:
        return tuple(float(v) for v in g)
    return teach_grasp()


def calibrate_sim(path: Path, seed: int, print_fn=print, teach_grasp: Optional[tuple] = None, refine_params=None):
    """Teach (at ``teach_grasp``, default ``sim_teach_grasp_default()``), refine (``refine_params``, default
    RefineParams()) and find z_min on one sim cell with the existing trees (teach, refine_target, find_zmin);
    write the cell state to ``path``."""
    import argparse as _ap

    from behaviours.runner import run
    from drivers.sim import make_sim_cell
    from recordings import cell_state as cs
    from trees import find_zmin as fz, refine_target as rt, teach as tt

    g = tuple(teach_grasp) if teach_grasp is not None else sim_teach_grasp_default()
    bb = py_trees.blackboard.Blackboard
    ns = _ap.Namespace(driver="sim", seed=seed)
    cell = make_sim_cell(seed=seed, initial_grasp=g)
    try:
        st = cs.CellState(cell=cell.name)

        def run_one(root, what):
            t0 = time.perf_counter()
            r = run(root, cell.clock, arm=cell.arm, max_ticks=500_000, print_fn=print_fn)
            print_fn(f"[insert]   {what}: {r}; wall {time.perf_counter() - t0:.1f} s")
            if not r.succeeded:
                raise CalibrationFailed(f"calibration step {what} at the sim teach grasp {g} failed: {r}")

        bb.clear()
        tp = tt.TeachParams()
        run_one(tt.build_tree(cell, tp), "teach (trees/teach.py tree)")
        st.set_taught(bb.get(keys.TARGET_T_R_H),
                      tt.obtained(tt.PROCEDURE, {"params": tp, "sim_initial_grasp": list(g),
                                                 "by": PROCEDURE}, ns, cell.clock.now()))
        rp = refine_params if refine_params is not None else rt.RefineParams()
        run_one(rt.build_tree(cell, rp), "refine (trees/refine_target.py tree)")
        k = rt.RefineKeys.with_prefix()
        T_ref = bb.get(k.result)
        st.set_refined(T_ref, bb.get(k.aligned), bb.get(k.measurements), bb.get(k.best),
                       tt.obtained(rt.PROCEDURE, rp, ns, cell.clock.now()))
        zk = fz.ZminKeys.with_prefix()
        bb.set(zk.start, T_ref)
        zp = fz.ZminParams()
        run_one(fz.build_tree(cell, zp, zk), "z_min (trees/find_zmin.py tree)")
        st.set_z_min(float(bb.get(zk.z_min)), bb.get(zk.steps), tt.obtained(fz.PROCEDURE, zp, ns, cell.clock.now()))
        cs.save_state(st, path)
        return st
    finally:
        cell.close()
        bb.clear()


class CalibrationFailed(RuntimeError):
    """A calibration tree failed on the sim (the message names the step and its cause)."""


def calibration_refine_params(checkpoint_dir: Optional[str]):
    """The refinement settings of the cell state shipped with the checkpoints in ``checkpoint_dir`` (default
    models/checkpoints), so that a first-use sim calibration reproduces the target their labels are relative
    to; None (the defaults) when the folder ships no state. A state from before ``centre_estimate`` existed
    was refined by the argmin of Eq. (1)."""
    from models.ship import CELL_STATE
    from recordings import cell_state as cs
    from trees import refine_target as rt
    from trees._policies import DEFAULT_CHECKPOINT_DIR

    shipped = Path(checkpoint_dir or DEFAULT_CHECKPOINT_DIR) / CELL_STATE
    if not shipped.is_file():
        return None
    st = cs.load_state(shipped)
    params = st.refined.obtained.parameters if st.refined is not None else {}
    estimate = params.get("centre_estimate", "argmin") if isinstance(params, dict) else "argmin"
    return replace(rt.RefineParams(), centre_estimate=estimate)


def ensure_sim_state(state_dir: Optional[str], print_fn=print, calibration_seed: int = 0,
                     teach_grasp: Optional[tuple] = None, refine_params=None):
    """The sim's cell state (T~_R_h, z_min): loaded when complete, else computed once (refined with
    ``refine_params``, default RefineParams()) and cached."""
    from recordings import cell_state as cs

    d = Path(state_dir) if state_dir else cs.default_state_dir("sim")
    path = cs.state_path(d)
    st = cs.load_or_new(path, "sim")
    if st.taught is None or st.refined is None or st.z_min is None:
        g = tuple(teach_grasp) if teach_grasp is not None else sim_teach_grasp_default()
        print_fn(f"[insert] phase 0: no complete cell state in {path}: computing it once (teach at the sim grasp "
                 f"{g}, refine, z_min; calibration seed {calibration_seed}); cached for later runs")
        st = calibrate_sim(path, calibration_seed, print_fn, g, refine_params)
    print_fn(f"[insert] phase 0: cell state {path}: T~_R_h refined {st.refined.obtained.utc}, "
             f"z_min {st.z_min.z_min_m * 1e3:.1f} mm, taught at sim grasp {teach_grasp_of(st)}")
    return st, path


# --- command line -----------------------------------------------------------------------------------------
def parse_grasp(text: str) -> tuple:
    """'X_MM,Z_MM,BETA_RAD' -> (x_m, z_m, beta_rad)."""
    parts = [s.strip() for s in str(text).split(",")]
    if len(parts) != 3:
        raise ValueError(f"--grasp: expected X_MM,Z_MM,BETA_RAD (three numbers), got {text!r}")
    try:
        x, z, b = (float(s) for s in parts)
    except ValueError:
        raise ValueError(f"--grasp: expected three numbers X_MM,Z_MM,BETA_RAD, got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, z, b)):
        raise ValueError(f"--grasp: expected finite numbers, got {text!r}")
    return x * 1e-3, z * 1e-3, b


def draw_test_grasp(seed: int) -> tuple:
    """A grasp uniform over the paper's test ranges (x, z, beta), draw 0 of ``seed``."""
    x, z, b = draw_uniform(seed, 0, [TEST_X_RANGE_M, TEST_Z_RANGE_M, TEST_BETA_RANGE_RAD])
    return x, z, b


def add_params_args(parser: argparse.ArgumentParser) -> None:
    d = InsertParams()
    g = parser.add_argument_group("Algorithm 1 (defaults are the paper's unless marked project)")
    g.add_argument("--epsilon-m", type=float, default=d.epsilon_m, help=f"action norm threshold, m (paper {d.epsilon_m})")
    g.add_argument("--d-z-m", type=float, default=d.d_z_m, help=f"descent step, m (paper {d.d_z_m})")
    g.add_argument("--horizon", type=int, default=d.horizon, help=f"horizon H, attempts (paper {d.horizon})")
    g.add_argument("--seat-force-n", type=float, default=d.seat_force_n,
                   help=f"terminate when F_z exceeds this, N (paper {d.seat_force_n:g})")
    g.add_argument("--start-height-factor", type=float, default=d.start_height_factor,
                   help=f"alignment pose raised by this times z_min (paper {d.start_height_factor:g})")
    g.add_argument("--move-limit-n", type=float, default=d.move_limit.force_n,
                   help=f"guard of the alignment and servo moves, N (paper {d.move_limit.force_n:g})")
    g.add_argument("--descent-limit-n", type=float, default=d.descent_limit.force_n,
                   help=f"guard of the d_z descent, N; must exceed --seat-force-n (project {d.descent_limit.force_n:g})")
    g.add_argument("--descent-speed-scale", type=float, default=d.descent_speed_scale,
                   help="speed scale of the d_z steps well above the receptacle, (0, 1] "
                        f"(project {d.descent_speed_scale:g})")
    g.add_argument("--descent-receptacle-speed-scale", type=float, default=d.descent_receptacle_speed_scale,
                   help="speed scale of a d_z step that would end less than z_min + --descent-face-margin-m above "
                        f"the seated goal, (0, 1] (project {d.descent_receptacle_speed_scale:g})")
    g.add_argument("--descent-face-margin-m", type=float, default=d.descent_face_margin_m,
                   help=f"see --descent-receptacle-speed-scale, m (project {d.descent_face_margin_m:g})")
    g.add_argument("--descent-contact-force-n", type=float, default=d.descent_contact_force_n,
                   help="a d_z step that starts with F_z at or above this (N) runs at --descent-contact-speed-scale "
                        f"(project {d.descent_contact_force_n:g})")
    g.add_argument("--descent-bottom-margin-m", type=float, default=d.descent_bottom_margin_m,
                   help="a d_z step that would end less than this above the seated goal (m) runs at "
                        f"--descent-contact-speed-scale (project {d.descent_bottom_margin_m:g})")
    g.add_argument("--descent-contact-speed-scale", type=float, default=d.descent_contact_speed_scale,
                   help="speed scale of a d_z step that starts pressing or may meet the bottom, (0, 1] "
                        f"(project {d.descent_contact_speed_scale:g})")
    g.add_argument("--budget-s", type=float, default=d.budget_s, help=f"cell-time budget, s (project {d.budget_s:g})")
    g.add_argument("--servo-engaged-margin-m", type=float, default=d.servo_engaged_margin_m,
                   help="servo only while the TCP is more than z_min minus this above the seated goal, m; "
                        f"negative: stop the servo above z_min (project {d.servo_engaged_margin_m})")
    g.add_argument("--servo-at-every-height", action="store_true",
                   help="the paper's loop: servo at every height, also with the part inside the receptacle")


def params_from_args(args: argparse.Namespace) -> InsertParams:
    d = InsertParams()
    return replace(d, epsilon_m=args.epsilon_m, d_z_m=args.d_z_m, horizon=args.horizon, seat_force_n=args.seat_force_n,
                   start_height_factor=args.start_height_factor,
                   move_limit=WrenchLimit(args.move_limit_n, d.move_limit.torque_nm),
                   descent_limit=WrenchLimit(args.descent_limit_n, d.descent_limit.torque_nm), budget_s=args.budget_s,
                   descent_speed_scale=args.descent_speed_scale,
                   descent_receptacle_speed_scale=args.descent_receptacle_speed_scale,
                   descent_face_margin_m=args.descent_face_margin_m,
                   descent_contact_force_n=args.descent_contact_force_n,
                   descent_contact_speed_scale=args.descent_contact_speed_scale,
                   descent_bottom_margin_m=args.descent_bottom_margin_m,
                   servo_engaged_margin_m=None if args.servo_at_every_height else args.servo_engaged_margin_m)


def add_policy_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoints", metavar="DIR", default=None,
                        help="folder with pi_tac.pt and pi_vis.pt (default models/checkpoints)")
    parser.add_argument("--policy-threads", type=_positive_int, default=None, metavar="N",
                        help="torch intra-op threads of the policies (default: the cores, at most 4); give 1 to each "
                             "of several processes sharing the cores (two processes of 2 threads on 2 cores: pi_vis "
                             "queries took 36-40 ms median, 140 ms p90, against 18 / 20 ms alone or at 1 thread each)")
    parser.add_argument("--policy", choices=("checkpoints", "standin"), default="checkpoints",
                        help="'standin': DRY RUN with image-blind stand-in policies (tests the tree, never the "
                             "method; its numbers are not policy results)")
    parser.add_argument("--state", metavar="DIR", default=None,
                        help="folder of the cell state file (default recordings/<cell>/)")
    parser.add_argument("--teach-grasp", metavar="X_MM,Z_MM,BETA_RAD", default=None,
                        help="sim only, when the cell state must be computed: the grasp (from the sim's reference "
                             "grasp) at which the target is taught (default: trees/collect_align.py SIM_TEACH_GRASP)")
    parser.add_argument("--target-noise-mm", type=float, default=0.0, metavar="R",
                        help="uniform +-R mm noise on x and y of the target given to the policies (Sec. VI-B)")


def get_policies(args):
    from trees import _policies

    if args.policy == "standin":
        return _policies.standin_policies()
    return _policies.load_policies(args.checkpoints, args.policy_threads)


def sim_camera_mismatch(args, pi_vis) -> Optional[str]:
    """Why pi_vis cannot read the sim camera's images (its training images had another size), or None.
    Without --sim-camera-px, the sim camera is set to render the size pi_vis was trained on."""
    from trees import cli

    trained = getattr(getattr(pi_vis, "policy", None), "image_shape", None)
    if args.driver != "sim" or trained is None:
        return None
    if getattr(args, "sim_camera_px", None) is None:
        args.sim_camera_px = (int(trained[1]), int(trained[0]))
    rendered = cli.sim_camera_shape(args)
    if tuple(trained) == rendered:
        return None
    return (f"pi_vis was trained on {trained[1]}x{trained[0]} px camera images; the sim camera renders "
            f"{rendered[1]}x{rendered[0]}: pass --sim-camera-px {trained[1]},{trained[0]}")


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def warn_if_state_differs(args, state, print_fn=print) -> None:
    """Warn when the checkpoints are shipped with another refined target than the cell state's."""
    if args.policy != "checkpoints":
        return
    from models.ship import state_mismatch
    from trees._policies import DEFAULT_CHECKPOINT_DIR

    why = state_mismatch(Path(args.checkpoints) if args.checkpoints else DEFAULT_CHECKPOINT_DIR, state)
    if why:
        print_fn(f"[insert] WARNING: {why}")


def fake_setup():
    """A dry-run cell of fakes with a consistent target: (cell, T~_R_h, z_min). No ground truth."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell

    T_R_h = frames.translation(z_m=-0.05) @ DEFAULT_START_POSE
    cell = make_fake_cell(arm=dict(contact_height_m=float(T_R_h[2, 3]), contact_stiffness_n_per_m=4000.0,
                                   max_step_m=0.002))
    return cell, T_R_h, 0.01


def main(argv=None) -> int:
    from trees import cli
    from trees._policies import NoCheckpoints

    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    parser.set_defaults(seed=None, max_ticks=200_000)
    parser.add_argument("--grasp", metavar="X_MM,Z_MM,BETA_RAD", default=None,
                        help="initial grasp relative to the taught grasp (default: drawn from the paper's test ranges)")
    parser.add_argument("--out", metavar="FILE.json", default=None, help="write the result record here")
    add_policy_args(parser)
    add_params_args(parser)
    args = parser.parse_args(argv)
    try:
        p = params_from_args(args)
        grasp = parse_grasp(args.grasp) if args.grasp is not None else None
        teach_grasp_arg = parse_grasp(args.teach_grasp) if args.teach_grasp is not None else None
    except ValueError as e:
        parser.error(str(e))
    if args.target_noise_mm < 0 or not math.isfinite(args.target_noise_mm):
        parser.error(f"--target-noise-mm: expected a number >= 0, got {args.target_noise_mm}")
    seed = args.seed if args.seed is not None else secrets.randbelow(2 ** 31)
    print(f"[insert] seed {seed} (rerun with --seed {seed})")
    if grasp is None:
        grasp = draw_test_grasp(seed)
        print("[insert] grasp drawn from the paper's test ranges (x in [-3, 3] mm, z in [-6, -2] mm, "
              "beta in [-pi/20, pi/20])")
    print(f"[insert] grasp x={grasp[0] * 1e3:+.3f} mm z={grasp[1] * 1e3:+.3f} mm beta={grasp[2]:+.4f} rad "
          "(relative to the taught grasp)")
    try:
        pi_tac, pi_vis, policy_desc = get_policies(args)
    except NoCheckpoints as e:
        print(f"execute_insert: {e}", file=sys.stderr)
        return 2
    mismatch = sim_camera_mismatch(args, pi_vis)
    if mismatch:
        print(f"execute_insert: {mismatch}", file=sys.stderr)
        return 2
    print(f"[insert] policies: {policy_desc}")
    from recordings import cell_state as cs

    teach_g = None
    try:
        if args.driver == "sim":
            st, path = ensure_sim_state(args.state, teach_grasp=teach_grasp_arg, refine_params=(
                calibration_refine_params(args.checkpoints) if args.policy == "checkpoints" else None))
            T_R_h, z_min, teach_g = st.refined.T_R_h, st.z_min.z_min_m, teach_grasp_of(st)
            try:
                cell = cli.make_cell(argparse.Namespace(**{**vars(args), "seed": seed}),
                                     initial_grasp=sim_grasp(grasp, teach_g),
                                     start_height_m=p.start_height_factor * z_min)
            except ValueError as e:
                print(f"execute_insert: cannot set up this grasp on the sim: {e}", file=sys.stderr)
                return 2
        elif args.driver == "hardware":
            cell = cli.make_cell(args)
            path = cs.state_path(Path(args.state) if args.state else cs.default_state_dir(cell.name))
            st = cs.load_state(path)
            if st.refined is None or st.z_min is None:
                print(f"execute_insert: {path}: needs the refined target and z_min (run trees/teach.py, "
                      "refine_target.py, find_zmin.py on this cell)", file=sys.stderr)
                cell.close()
                return 2
            T_R_h, z_min = st.refined.T_R_h, st.z_min.z_min_m
        else:
            cell, T_R_h, z_min = fake_setup()
    except (cs.CellStateError, CalibrationFailed) as e:
        print(f"execute_insert: {e}", file=sys.stderr)
        return 2
    if args.driver != "fake":
        warn_if_state_differs(args, st)
    try:
        print(f"[insert] target T~_R_h at {np.round(T_R_h[:3, 3] * 1e3, 3).tolist()} mm, z_min {z_min * 1e3:.2f} mm; "
              f"start {p.start_height_factor:g} z_min above; eps {p.epsilon_m * 1e3:g} mm, d_z {p.d_z_m * 1e3:g} mm, "
              f"H {p.horizon}, stop at F_z > {p.seat_force_n:g} N")
        setup = TrialSetup(T_R_h=T_R_h, z_min_m=z_min, grasp_h=grasp, seed=seed,
                           target_noise_m=args.target_noise_mm * 1e-3, policy=policy_desc,
                           teach_grasp=teach_g)
        record, _ = run_trial(cell, setup, p, pi_tac, pi_vis, period_s=args.period, max_ticks=args.max_ticks,
                              show_tree_every=args.show_tree, print_phases=True)
    finally:
        cell.close()
    _print_phases(record)
    record["params"] = _jsonable(p)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(record, indent=1, default=float) + "\n")
        print(f"[insert] record written to {args.out}")
    return 0 if record["success"] else 1


def _jsonable(v):
    from trees.teach import jsonable

    return jsonable(v)


def _print_phases(r: dict) -> None:
    pg = r["predicted_grasp"]
    if pg is not None:
        e = r["tactile_error"]
        print(f"[insert] line 2 (pi_tac): predicted x={pg['x_mm']:+.3f} mm z={pg['z_mm']:+.3f} mm "
              f"beta={pg['beta_rad']:+.4f} rad; error {e['x_mm']:+.3f} mm, {e['z_mm']:+.3f} mm, {e['beta_rad']:+.4f} rad")
    print(f"[insert] lines 5-10 (pi_vis servo): {r['iterations']} attempts; line 11: {r['descents']} descents of d_z")
    fz = r["final_fz_n"]
    print(f"[insert] line 13: terminated on {r['outcome']}" + (f", F_z {fz:+.2f} N" if fz is not None else ""))
    if r["depth_mm"] is not None:
        print(f"[insert] ground truth (scoring): depth {r['depth_mm']:.2f} mm, lateral {r['lateral_error_mm']:.3f} mm, "
              f"slip {r['slip_mm']:.3f} mm, peak contact {r['peak_contact_force_n']:.2f} N")
    print(f"[insert] peak |f| {r['peak_force_n']:.2f} N ({r['peak_force_outside_seating_check_n']:.2f} N outside the "
          f"final seating check); wall {r['wall_s']:.2f} s, robot {r['robot_s']:.2f} s")
    print(f"[insert] outcome: {'INSERTED' if r['success'] else 'FAILED'}; paper criterion: {r['paper_criterion']}"
          + (f"; failure: {r['failure_reason']}" if r["failure_reason"] else ""))


if __name__ == "__main__":
    sys.exit(main())
