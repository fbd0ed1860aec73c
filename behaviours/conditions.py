"""Condition leaves of Algorithm 1 (WrenchBelow, ActionNormAbove, AttemptsBelow) and the attempt counter."""
from __future__ import annotations

import math
from typing import Mapping

import numpy as np
from py_trees.common import Status

from . import keys, params
from .base import BadInput, Leaf, check_finite_vector, check_wrench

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
