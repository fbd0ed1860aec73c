"""Condition leaves of Algorithm 1 (WrenchBelow, ActionNormAbove, AttemptsBelow), the bounds on the policies'
answers (GraspWithinBounds, ActionNormAtMost) and the attempt counter."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from py_trees.common import Status

from . import keys, params
from .base import BadInput, Leaf, check_finite_vector, check_pose, check_wrench
from .grasp_sets import TRAINING_BETA_RANGE_RAD, TRAINING_X_RANGE_M, TRAINING_Z_RANGE_M

#: Axis names WrenchBelow understands: components in F_G, and the two norms.
WRENCH_AXES = {"fx": 0, "fy": 1, "fz": 2, "tx": 3, "ty": 4, "tz": 5, "|f|": None, "|tau|": None}


class WrenchBelow(Leaf):
    """SUCCESS when every chosen axis of the blackboard wrench is below its limit, else FAILURE.

    ``limits`` maps an axis name of :data:`WRENCH_AXES` to a limit in N or N·m; components are compared
    by absolute value unless ``absolute=False`` (then signed: Algorithm 1's ``F_z > 15 N``).
    """

    def __init__(self, name: str, *, limits: Mapping[str, float] = None, absolute: bool = True,
                 key: str = keys.WRENCH):
        super().__init__(name)
        limits = dict(limits if limits is not None else {"fz": params.INSERTION_FORCE_LIMIT_N})
        for ax, lim in limits.items():
            if ax not in WRENCH_AXES:
                raise ValueError(f"{name}: unknown axis {ax!r}; choose from {sorted(WRENCH_AXES)}")
            if not (isinstance(lim, (int, float)) and math.isfinite(lim)):
                raise ValueError(f"{name}: limit for {ax} must be a finite number, got {lim!r}")
        if not limits:
            raise ValueError(f"{name}: give at least one axis limit")
        self.limits, self.absolute, self.key = limits, absolute, key
        self.reads(key)

    def step(self) -> Status:
        w = check_wrench(self.read(self.key), f"blackboard key {self.key}")
        a = w.as_array()
        over = []
        for ax, lim in self.limits.items():
            i = WRENCH_AXES[ax]
            v = w.force_norm_n if ax == "|f|" else w.torque_norm_nm if ax == "|tau|" else a[i]
            if (abs(v) if self.absolute else v) >= lim:
                over.append(f"{ax}={v:+.3f} (limit {lim:g})")
        if over:
            self.feedback_message = "not below: " + ", ".join(over)
            return Status.FAILURE
        self.feedback_message = "below: " + ", ".join(f"{ax}<{lim:g}" for ax, lim in self.limits.items())
        return Status.SUCCESS


class ActionNormAbove(Leaf):
    """Line 7, first half: SUCCESS while ||(dx, dy)|| of the pi_vis action is above epsilon (m), the servo not yet
    converged; FAILURE at or below it (a strict bound: the loop moves only while the norm exceeds epsilon)."""

    def __init__(self, name: str, *, epsilon_m: float = params.ACTION_EPSILON_M, key: str = keys.PI_VIS_ACTION):
        super().__init__(name)
        if not (math.isfinite(epsilon_m) and epsilon_m > 0):
            raise ValueError(f"{name}: epsilon_m must be a positive number, got {epsilon_m!r}")
        self.epsilon_m, self.key = float(epsilon_m), key
        self.reads(key)

    def step(self) -> Status:
        a = check_finite_vector(self.read(self.key), 3, f"blackboard key {self.key}")
        n = float(np.hypot(a[0], a[1]))
        above = n > self.epsilon_m
        self.feedback_message = f"||(dx, dy)|| = {n * 1e3:.4f} mm {'>' if above else '<='} eps {self.epsilon_m * 1e3:g} mm"
        return Status.SUCCESS if above else Status.FAILURE


class ActionNormAtMost(Leaf):
    """(project) After each pi_vis query: SUCCESS when ||(dx, dy)|| of its action is at most ``max_step_m``, a move
    the insertion set taught; FAILURE above it: a fault of the policy, never a move (the procedure's retreat)."""

    def __init__(self, name: str, *, max_step_m: float = params.MAX_PI_VIS_STEP_M, key: str = keys.PI_VIS_ACTION):
        super().__init__(name)
        if not (math.isfinite(max_step_m) and max_step_m > 0):
            raise ValueError(f"{name}: max_step_m must be a positive number, got {max_step_m!r}")
        self.max_step_m, self.key = float(max_step_m), key
        self.reads(key)

    def step(self) -> Status:
        a = check_finite_vector(self.read(self.key), 3, f"blackboard key {self.key}")
        n = float(np.hypot(a[0], a[1]))
        ok = n <= self.max_step_m
        self.feedback_message = (f"pi_vis's step ||(dx, dy)|| = {n * 1e3:.3f} mm "
                                 + (f"<= {self.max_step_m * 1e3:g} mm" if ok else
                                    f"exceeds {self.max_step_m * 1e3:g} mm: a fault, not a move"))
        return Status.SUCCESS if ok else Status.FAILURE


class WithinServoRange(Leaf):
    """(project) Before each servo move: SUCCESS when the TCP, moved by the pi_vis action (dx, dy in F_R), stays
    within ``max_offset_m`` of the alignment goal in x and in y of F_h (the target's frame); FAILURE beyond: the
    servo has walked out of the range the insertion set covers (a stale image, a policy that keeps asking for the
    same move), a fault and the retreat, never a move."""

    def __init__(self, name: str, arm, *, max_offset_m: float = params.MAX_SERVO_OFFSET_M,
                 action_key: str = keys.PI_VIS_ACTION, goal_key: str = keys.GOAL_T_R_G,
                 target_key: str = keys.TARGET_T_R_H):
        super().__init__(name)
        if not (math.isfinite(max_offset_m) and max_offset_m > 0):
            raise ValueError(f"{name}: max_offset_m must be a positive number, got {max_offset_m!r}")
        self.arm, self.max_offset_m = arm, float(max_offset_m)
        self.action_key, self.goal_key, self.target_key = action_key, goal_key, target_key
        self.reads(action_key, goal_key, target_key)

    def step(self) -> Status:
        a = check_finite_vector(self.read(self.action_key), 3, f"blackboard key {self.action_key}")
        T_R_h, goal = self.read_pose(self.target_key), self.read_pose(self.goal_key)
        p_after = check_pose(self.arm.pose(), "arm pose")[:3, 3] + np.array([a[0], a[1], 0.0])
        dx, dy = (T_R_h[:3, :3].T @ (p_after - goal[:3, 3]))[:2]
        ok = max(abs(dx), abs(dy)) <= self.max_offset_m
        self.feedback_message = (f"after the move ({dx * 1e3:+.2f}, {dy * 1e3:+.2f}) mm from the alignment goal in F_h, "
                                 + (f"within +-{self.max_offset_m * 1e3:g} mm" if ok else
                                    f"beyond +-{self.max_offset_m * 1e3:g} mm: the servo left the trained range, a fault"))
        return Status.SUCCESS if ok else Status.FAILURE


def grasp_bounds(margin_m: float = params.PI_TAC_RANGE_MARGIN_M,
                 margin_rad: float = params.PI_TAC_RANGE_MARGIN_RAD) -> tuple:
    """The (x, z, beta) ranges a pi_tac grasp may take: the alignment set's (the paper's), widened by the margins."""
    return tuple((lo - m, hi + m) for (lo, hi), m in zip(
        (TRAINING_X_RANGE_M, TRAINING_Z_RANGE_M, TRAINING_BETA_RANGE_RAD), (margin_m, margin_m, margin_rad)))


class GraspWithinBounds(Leaf):
    """(project) After pi_tac: SUCCESS when its grasp (x_m, z_m, beta_rad) lies within ``bounds`` (default
    :func:`grasp_bounds`), one it was trained near; FAILURE outside, naming the value: a fault of the policy, never
    an alignment goal (the procedure's retreat)."""

    def __init__(self, name: str, *, bounds: tuple = grasp_bounds(), key: str = keys.PI_TAC_GRASP):
        super().__init__(name)
        b = np.asarray(bounds, dtype=float)
        if b.shape != (3, 2) or not np.all(np.isfinite(b)) or not np.all(b[:, 0] <= b[:, 1]):
            raise ValueError(f"{name}: bounds must be three finite (low, high) pairs for x_m, z_m, beta_rad, "
                             f"got {bounds!r}")
        self.bounds, self.key = tuple(map(tuple, b)), key
        self.reads(key)

    def step(self) -> Status:
        g = check_finite_vector(self.read(self.key), 3, f"blackboard key {self.key}")
        for name, v, (lo, hi) in zip(("x_m", "z_m", "beta_rad"), g, self.bounds):
            if not lo <= v <= hi:
                self.feedback_message = (f"pi_tac's {name} = {v:+.4f} outside [{lo:+.4f}, {hi:+.4f}] (the alignment "
                                         "set's range and margin): a fault, not an alignment goal")
                return Status.FAILURE
        self.feedback_message = "grasp within the alignment set's range and margin"
        return Status.SUCCESS


def _read_count(leaf: Leaf, key: str) -> int:
    v = leaf.read(key)
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
        raise BadInput(f"blackboard key {key}: expected a non-negative int, got {v!r}")
    return int(v)


class AttemptsBelow(Leaf):
    """SUCCESS while the attempt counter is below the horizon H (Algorithm 1), else FAILURE."""

    def __init__(self, name: str, *, horizon: int = params.HORIZON_H, key: str = keys.ATTEMPTS):
        super().__init__(name)
        if int(horizon) < 1:
            raise ValueError(f"{name}: horizon must be >= 1, got {horizon!r}")
        self.horizon, self.key = int(horizon), key
        self.reads(key)

    def step(self) -> Status:
        n = _read_count(self, self.key)
        self.feedback_message = f"attempts {n} {'<' if n < self.horizon else '>='} H={self.horizon}"
        return Status.SUCCESS if n < self.horizon else Status.FAILURE


class ResetAttempts(Leaf):
    """Set the attempt counter to zero (Algorithm 1 line 4)."""

    def __init__(self, name: str, *, key: str = keys.ATTEMPTS):
        super().__init__(name)
        self.key = key
        self.writes(key)

    def step(self) -> Status:
        self.write(self.key, 0)
        self.feedback_message = "attempts = 0"
        return Status.SUCCESS


class IncrementAttempts(Leaf):
    """Add one to the attempt counter (Algorithm 1 line 9)."""

    def __init__(self, name: str, *, key: str = keys.ATTEMPTS):
        super().__init__(name)
        self.key = key
        self.writes(key)
        self.reads(key)

    def step(self) -> Status:
        n = _read_count(self, self.key) + 1
        self.write(self.key, n)
        self.feedback_message = f"attempts = {n}"
        return Status.SUCCESS
