"""Algorithm 1 (paper Sec. IV-D) as a subtree, and its parameters: what trees/execute_insert.py runs once and
trees/evaluate.py runs per trial. trees/execute_insert.py's docstring maps each line of the paper to its node.

    algorithm1(cell, p, pi_tac, pi_vis)          the Sequence "Algorithm1" (not guarded, not checked)
    insertion_procedure(cell, p, pi_tac, pi_vis) Algorithm 1 under the cell-clock budget and guarded(), checked

Its parts, which the noisy-target ablation's approaches (behaviours/approaches.py, paper Sec. V-E) reuse:
``align_children`` (lines 1-3), ``servo_insert_children`` (lines 4-14), ``descent_step`` (lines 11-12) and
``guarded_procedure`` (the budget, guarded() and the static check).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional

import py_trees

from drivers.protocol import Frame, WrenchLimit

from . import keys, params as bp
from .composites import DoUntil, While
from .conditions import (ActionNormAbove, ActionNormAtMost, AttemptsBelow, GraspWithinBounds, IncrementAttempts,
                         ResetAttempts, WithinServoRange, grasp_bounds)
from .frame_checks import RepeatWatch
from .guard_check import checked
from .guards import CellTimeout, WrenchGuard
from .insertion import (AlignmentGoal, AtSeatedHeight, CountDescent, InsertionDescent, MeasureFz,
                        PartAboveReceptacle, SeatingForceReached, SeatingForceStop, StoppedBySeatingForce, Terminate)
from .motion import MoveBy, MoveTo, StopArm, action_to_offset
from .policies import QueryPiTac, QueryPiVis, predicts_of
from .retreat import guarded
from .sensing import ReadCamera, ReadTactile, TareWrench


@dataclass(frozen=True)
class Algorithm1Params:
    """Algorithm 1's parameters (paper, Sec. IV-D) and the project's motion and safety settings."""

    #: Action norm threshold epsilon on ||(dx, dy)||, m (paper); a receptacle locator for pi_vis converges at
    #: locator_epsilon_m instead.
    epsilon_m: float = bp.ACTION_EPSILON_M
    #: Step d_z along the insertion axis, m (paper).
    d_z_m: float = bp.INSERTION_STEP_D_Z_M
    #: Horizon H, servo attempts (paper).
    horizon: int = bp.HORIZON_H
    #: Terminate when F_z exceeds this, N: the seating criterion (paper).
    seat_force_n: float = bp.INSERTION_FORCE_LIMIT_N
    #: The alignment pose is raised by this factor times z_min above T~_R_h T_p_G (paper).
    start_height_factor: float = 2.0
    #: Servo (lines 7-10) only while the TCP stands more than z_min minus this above T~_R_h T_p_G along the
    #: insertion axis, m; none: the paper's loop, servo at every height (project). Below, the part's tip is
    #: inside the receptacle (z_min is where it leaves the walls, Sec. IV-B), the walls guide it, and a lateral
    #: move of a stiff arm only presses them; one z_min step (1 mm) of margin. A negative margin stops the
    #: servo that far above z_min (-1 mm: at T_unplug's height, where the insertion set's images end). A receptacle
    #: locator for pi_vis takes locator_servo_engaged_margin_m instead.
    servo_engaged_margin_m: Optional[float] = 1e-3
    #: The same where pi_vis is a receptacle locator (models/locator.py: it says where the gripper is over the
    #: receptacle), in every approach: -1 mm, servo only above T_unplug (z_min + the insertion collection's unplug
    #: margin, 1 mm), the lowest height of the images it was fitted on. Below, a part that rests on the rim shifts
    #: in the grasp and in the image, and a lateral move presses it against the rim; straight down, the walls'
    #: chamfer guides it (the Tactile Only descent) (project).
    locator_servo_engaged_margin_m: Optional[float] = -1e-3
    #: The action norm threshold where pi_vis is a receptacle locator, m; None: epsilon_m (project). The locator
    #: reads the gripper's position to a few hundredths of a mm, and the paper's 0.5 mm left a target error under
    #: it uncorrected: the servo never moved and the part met the rim.
    locator_epsilon_m: Optional[float] = 1e-4
    #: How far pi_tac's grasp may lie outside the alignment set's ranges (the paper's: x in [-3, 3] mm, z in
    #: [-8, -2] mm, beta in [-pi/15, pi/15]) in x and z, m, before it is a fault that ends the procedure
    #: (L2 GraspWithinBounds?) instead of an alignment goal (project).
    pi_tac_range_margin_m: float = bp.PI_TAC_RANGE_MARGIN_M
    #: The same margin for pi_tac's beta, rad (project).
    pi_tac_range_margin_rad: float = bp.PI_TAC_RANGE_MARGIN_RAD
    #: The largest lateral step ||(dx, dy)|| pi_vis may ask for, m; a larger answer is a fault that ends the
    #: procedure (L5/L10 ||(dx,dy)||<=max), never a move (project).
    max_pi_vis_step_m: float = bp.MAX_PI_VIS_STEP_M
    #: The servo may take the gripper at most this far from the alignment goal in x and in y of F_h, m (the
    #: insertion set's +-5 mm); a move beyond is a fault that ends the procedure (L8 WithinServoRange?) (project).
    max_servo_offset_m: float = bp.MAX_SERVO_OFFSET_M
    #: Guard and reflex of the alignment move and of every servo move (force: the paper's 15 N; torque: project).
    move_limit: WrenchLimit = WrenchLimit(force_n=bp.INSERTION_FORCE_LIMIT_N, torque_nm=1.5)
    #: Guard and reflex of the d_z descent (project): above seat_force_n, so that a step stopped there with
    #: F_z over it has met the criterion (L11 StoppedBySeatingForce?), and below the safe retreat's guard, so
    #: the retreat can start from wherever a descent's reflex stopped the arm.
    descent_limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    #: Speed scale of the alignment move, in (0, 1] (project).
    align_speed_scale: float = 1.0
    #: Speed scale of the servo moves, in (0, 1] (project).
    servo_speed_scale: float = 1.0
    #: Speed scale of the d_z steps well above the receptacle, in (0, 1] (project).
    descent_speed_scale: float = 1.0
    #: Speed scale of a d_z step that would end less than z_min + descent_face_margin_m above the seated goal,
    #: where the part's tip can meet the face or the walls, in (0, 1] (project).
    descent_receptacle_speed_scale: float = 0.25
    #: See descent_receptacle_speed_scale, m (project).
    descent_face_margin_m: float = 1e-3
    #: A d_z step that starts with F_z at or above this, N, runs at descent_contact_speed_scale (project).
    descent_contact_force_n: float = 1.0
    #: A d_z step that would end less than this above the seated goal T~_R_h T_p_G, m, where it may meet the
    #: receptacle's bottom, runs at descent_contact_speed_scale (project).
    descent_bottom_margin_m: float = 0.5e-3
    #: Speed scale of a d_z step that starts pressing or may meet the bottom, in (0, 1] (project).
    descent_contact_speed_scale: float = 0.1
    #: End a d_z step as soon as F_z exceeds seat_force_n (L11 SeatingForceStop), so that line 13 sees the step's
    #: F_z at the stop; False: the paper's reading after the whole step, which against a seated part presses on
    #: by the arm's stiffness times the rest of d_z (project).
    descent_stop_at_seat_force: bool = True
    #: After line 13, the TCP must stand within this of the seated goal T~_R_h T_p_G along the insertion axis, m,
    #: or the seating force was met where the part does not seat (on the rim, jammed, a force spike): FAILURE and
    #: the retreat (L14 AtSeatedHeight?); None: no check, the paper's loop (project). Vision Only, without a grasp
    #: estimate, takes it around the heights of the whole trained grasp range (behaviours/approaches.py).
    seated_height_tolerance_m: Optional[float] = 2e-3
    #: Cell-time budget of the whole procedure, s; on expiry: safe retreat, FAILURE (project).
    budget_s: float = 120.0
    #: Safety net on the iterations of the outer loop; the servo loop is bounded by H (project).
    max_outer_iterations: int = 1000
    #: Tare the wrench in free air before line 2, so that F_z is the contact force (project).
    tare_first: bool = True
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def __post_init__(self):
        name = type(self).__name__

        def require(fields, ok, expected: str) -> None:
            for k in fields:
                v = getattr(self, k)
                if not ok(v):
                    raise ValueError(f"{name}.{k}: expected {expected}, got {v!r}")

        def finite(v) -> bool:
            return isinstance(v, (int, float)) and math.isfinite(v)

        require(("epsilon_m", "d_z_m", "seat_force_n", "start_height_factor", "budget_s", "max_pi_vis_step_m",
                 "max_servo_offset_m"),
                lambda v: finite(v) and v > 0, "a positive number")
        require(("horizon",), lambda v: isinstance(v, int) and v >= 1, "an integer >= 1")
        if self.descent_limit.force_n <= self.seat_force_n:
            raise ValueError(f"{name}.descent_limit ({self.descent_limit}) must allow more than the seating "
                             f"force {self.seat_force_n:g} N, or F_z > {self.seat_force_n:g} N can never be seen")
        if self.descent_limit.force_n >= self.safety.retreat.limit.force_n:
            raise ValueError(f"{name}.descent_limit ({self.descent_limit}) must stay below the safe retreat's "
                             f"guard ({self.safety.retreat.limit}), or a retreat from a stopped descent trips at once")
        require(("servo_engaged_margin_m", "locator_servo_engaged_margin_m"), lambda v: v is None or finite(v),
                "None or a finite number (m)")
        require(("seated_height_tolerance_m", "locator_epsilon_m"), lambda v: v is None or (finite(v) and v > 0),
                "None or a positive number (m)")
        require(("descent_stop_at_seat_force", "tare_first"), lambda v: isinstance(v, bool), "true or false")
        require(("descent_contact_force_n", "descent_bottom_margin_m", "descent_face_margin_m", "pi_tac_range_margin_m",
                 "pi_tac_range_margin_rad"),
                lambda v: finite(v) and v >= 0, "a finite number >= 0")
        require(("align_speed_scale", "servo_speed_scale", "descent_speed_scale", "descent_receptacle_speed_scale",
                 "descent_contact_speed_scale"), lambda v: 0.0 < v <= 1.0, "a number in (0, 1]")


def descent_step(cell, p: Algorithm1Params) -> tuple:
    """Lines 11-12 after the servo: (the Selector "L11 Step" (a d_z step along the insertion axis under its guard,
    ended at the seating force unless ``p.descent_stop_at_seat_force`` is False, or a stop by the force over the
    seating force), its guard "L11 DescendGuard", the nodes after the Step: "L11 descents+=1", "L12 MeasureFz")."""
    arm = cell.arm
    # along the insertion axis, z of F_h (T~_R_h), in F_R: not +z of F_G, which the alignment tilted by beta
    descend = InsertionDescent("L11 Descend(d_z)", arm, p.descent_limit, d_z_m=p.d_z_m,
                               speed_scale=p.descent_speed_scale,
                               receptacle_speed_scale=p.descent_receptacle_speed_scale,
                               face_margin_m=p.descent_face_margin_m, contact_force_n=p.descent_contact_force_n,
                               bottom_margin_m=p.descent_bottom_margin_m,
                               contact_speed_scale=p.descent_contact_speed_scale)
    seat_stop = (SeatingForceStop("L11 SeatingForceStop", descend, arm, seat_force_n=p.seat_force_n)
                 if p.descent_stop_at_seat_force else None)
    descend_guard = WrenchGuard("L11 DescendGuard", seat_stop or descend, arm, p.descent_limit)
    step = py_trees.composites.Selector("L11 Step", memory=True, children=[
        descend_guard,
        StoppedBySeatingForce("L11 StoppedBySeatingForce?", arm, descend_guard, seat_force_n=p.seat_force_n),
    ])
    return step, descend_guard, [CountDescent("L11 descents+=1"),
                                 MeasureFz("L12 MeasureFz", arm, descend_guard, seat_stop=seat_stop)]


def seated_check(cell, p: Algorithm1Params, seated_heights_m: tuple = (0.0, 0.0)) -> list:
    """After line 14: "L14 AtSeatedHeight?" (the part seats ``seated_heights_m`` above the seated goal) where
    ``p.seated_height_tolerance_m`` is set, else nothing."""
    tol = p.seated_height_tolerance_m
    return [] if tol is None else [AtSeatedHeight("L14 AtSeatedHeight?", cell.arm, tolerance_m=tol,
                                                  seated_heights_m=seated_heights_m)]


def align_children(cell, p: Algorithm1Params, pi_tac) -> list:
    """Lines 1-3: (project) the tare in free air, the tactile image (median of 5), pi_tac's grasp T_p_G, and the
    guarded move to T~_R_h T_p_G raised by ``start_height_factor`` z_min (the Tactile Only approach's alignment,
    Sec. V-E)."""
    arm = cell.arm
    align = MoveTo("L3 MoveToAlignment", arm, p.move_limit, target_key=keys.GOAL_T_R_G,
                   speed_scale=p.align_speed_scale)
    children = [TareWrench("L1 TareInFreeAir", arm)] if p.tare_first else []
    return children + [
        ReadTactile("L2 ReadTactile(median5)", cell.tactile),
        QueryPiTac("L2 QueryPiTac", pi_tac),
        GraspWithinBounds("L2 GraspWithinBounds?",
                          bounds=grasp_bounds(p.pi_tac_range_margin_m, p.pi_tac_range_margin_rad)),
        AlignmentGoal("L3 AlignmentGoal", factor=p.start_height_factor),
        WrenchGuard("L3 AlignGuard", align, arm, p.move_limit),
    ]


def servo_params(p: Algorithm1Params, pi_vis) -> Algorithm1Params:
    """``p``, with ``locator_servo_engaged_margin_m`` and ``locator_epsilon_m`` as the servo's floor and threshold
    where ``pi_vis`` is a receptacle locator (it predicts the gripper's position in F_h)."""
    if predicts_of(pi_vis) != "gripper_in_h":
        return p
    return dataclasses.replace(p, servo_engaged_margin_m=p.locator_servo_engaged_margin_m,
                               epsilon_m=p.epsilon_m if p.locator_epsilon_m is None else p.locator_epsilon_m)


def servo_insert_children(cell, p: Algorithm1Params, pi_vis, seated_heights_m: tuple = (0.0, 0.0)) -> list:
    """Lines 4-14: attempts = 0, then while True: pi_vis (lines 5, 10), the servo while ||(dx, dy)|| > eps and
    attempts < H (lines 7-9), a d_z step (line 11), F_z (line 12), until F_z > 15 N or attempts >= H (line 13);
    hold, and the outcome, and whether it was met where the part seats (``seated_heights_m``: see
    :func:`seated_check`). Reads the goal pi_vis steers to from keys.GOAL_T_R_G. A receptacle locator for pi_vis
    (:func:`servo_params`) servoes with the locator's floor and threshold."""
    arm = cell.arm
    p = servo_params(p, pi_vis)

    watch = RepeatWatch()  # one camera: L5's and L10's reads are checked against each other

    def query_vis(line: str):
        return [ReadCamera(f"{line} ReadCamera", cell.camera, arm=arm, watch=watch),
                QueryPiVis(f"{line} QueryPiVis", pi_vis, arm),
                ActionNormAtMost(f"{line} ||(dx,dy)||<=max", max_step_m=p.max_pi_vis_step_m)]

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
            WithinServoRange("L8 WithinServoRange?", arm, max_offset_m=p.max_servo_offset_m),
            WrenchGuard("L8 ServoGuard", servo_move, arm, p.move_limit),
            IncrementAttempts("L9 attempts+=1"),
            *query_vis("L10"),
        ]),
        max_iterations=p.horizon + 1)
    step, _, after_step = descent_step(cell, p)
    iteration = py_trees.composites.Sequence("Iteration", memory=True, children=[
        *query_vis("L5"),
        servo,
        step,
        *after_step,
    ])
    return [
        ResetAttempts("L4 attempts=0"),
        CountDescent("L4 descents=0", reset=True),
        DoUntil("L6 WhileTrue", body=iteration,
                until=Terminate("L13 Terminate?", arm, seat_force_n=p.seat_force_n, horizon=p.horizon),
                max_iterations=p.max_outer_iterations),
        StopArm("L13 HoldHere", arm),
        SeatingForceReached("L14 SeatingForceReached", horizon=p.horizon),
        *seated_check(cell, p, seated_heights_m),
    ]


def algorithm1(cell, p: Algorithm1Params, pi_tac, pi_vis) -> py_trees.behaviour.Behaviour:
    """Algorithm 1 as a Sequence (not guarded, not checked; ``insertion_procedure`` does both)."""
    return py_trees.composites.Sequence("Algorithm1", memory=True, children=[
        *align_children(cell, p, pi_tac), *servo_insert_children(cell, p, pi_vis)])


def guarded_procedure(cell, p: Algorithm1Params, procedure: py_trees.behaviour.Behaviour) -> py_trees.behaviour.Behaviour:
    """``procedure`` under the cell-clock budget ``p.budget_s`` and guarded() (any fault ends in the safe retreat),
    statically checked: the root "ExecuteInsert" every insertion approach runs under."""
    budget = CellTimeout("Budget", procedure, cell.clock, p.budget_s)
    root = guarded(budget, cell.arm, cell.clock, p.safety.retreat, name="ExecuteInsert")
    return checked(root, p.safety.max_guard_limit)


def insertion_procedure(cell, p: Algorithm1Params, pi_tac, pi_vis) -> py_trees.behaviour.Behaviour:
    """Algorithm 1 under a cell-clock budget and guarded() (any fault ends in the safe retreat), statically checked.

    Reads T~_R_h from /vt/target/T_R_h and z_min from /vt/exec/z_min_m at tick time.
    """
    return guarded_procedure(cell, p, algorithm1(cell, p, pi_tac, pi_vis))
