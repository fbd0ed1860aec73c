"""Decorators that keep a subtree safe: WrenchGuard (wrench limit) and CellTimeout (cell-clock timeout).

WrenchGuard reads the arm's wrench *before* ticking its child, so a crossing seen in this tick stops the
child (and with it the arm, through the motion leaf's ``terminate``) in this same tick. It also refuses a
reading that stopped updating (its stamp older than ``max_age_s`` on the cell clock): a frozen stream would
leave it blind. CellTimeout is py_trees' Timeout on the cell clock, so simulated runs stay deterministic and
as fast as the CPU allows.
"""
from __future__ import annotations

import math
import typing

import py_trees
from py_trees.common import Status

from drivers.protocol import MotionStatus, Wrench, WrenchLimit

from .params import TIME_EPS_S, WRENCH_MAX_AGE_S


def stop_wrench(arm, guard: "WrenchGuard") -> typing.Optional[Wrench]:
    """The wrench at which ``guard``'s motion was stopped on a force: the driver reflex's stop wrench, else
    the guard's trip wrench; None when the motion ended otherwise (a fault that is not a force)."""
    st = arm.motion_state()
    return st.wrench_at_stop if st.status == MotionStatus.STOPPED_BY_REFLEX else guard.tripped_wrench


class WrenchGuard(py_trees.decorators.Decorator):
    """Tick the child only while the arm's wrench is within ``limit``; else stop it and FAIL.

    A non-finite or unreadable wrench counts as a violation (fail safe), and so does a stale one: a reading
    whose ``stamp_s`` is more than ``max_age_s`` (``params.WRENCH_MAX_AGE_S``) older than the cell clock's
    now (the stream stopped updating). The age is judged on the cell clock the guard is given through
    py_trees' ``setup(clock=...)``, which the runner calls with its own (behaviours/runner.py); a guard that
    was not set up, or a reading without a stamp, is not judged for its age. ``limit`` is public: the static
    guard check reads it.
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, arm, limit: WrenchLimit):
        super().__init__(name=name, child=child)
        if not isinstance(limit, WrenchLimit):
            raise TypeError(f"{name}: limit must be a drivers.protocol.WrenchLimit, got {type(limit).__name__}")
        self.arm = arm
        self.limit = limit
        self.max_age_s = WRENCH_MAX_AGE_S
        #: The cell clock the wrench's age is judged on (``setup``); None: no age check.
        self.clock = None
        self.tripped_wrench: typing.Optional[Wrench] = None

    def setup(self, **kwargs: typing.Any) -> None:
        """Take the cell clock (``clock=``) on which the wrench's age is judged."""
        if kwargs.get("clock") is not None:
            self.clock = kwargs["clock"]

    def initialise(self) -> None:
        self.tripped_wrench = None
        self.feedback_message = ""

    def _violation(self) -> typing.Optional[str]:
        try:
            w = self.arm.wrench()
        except Exception as e:  # noqa: BLE001
            return f"could not read the wrench ({type(e).__name__}: {e})"
        if not isinstance(w, Wrench):
            return f"arm.wrench() returned {type(w).__name__}, not a Wrench"
        if not w.is_finite():
            self.tripped_wrench = w
            return f"non-finite wrench {w}"
        if self.clock is not None and w.stamp_s is not None:
            age_s = self.clock.now() - w.stamp_s
            if age_s > self.max_age_s + TIME_EPS_S:
                return (f"wrench not updated for {age_s:.3f} s (stale: measured at {w.stamp_s:.3f} s of cell "
                        f"time, limit {self.max_age_s:g} s)")
        if self.limit.exceeded_by(w):
            self.tripped_wrench = w
            return f"measured {w} exceeds {self.limit}"
        return None

    def tick(self) -> typing.Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:
            self.initialise()
        why = self._violation()
        if why is not None:
            self.feedback_message = f"guard tripped: {why}"
            self.logger.debug(f"{self.__class__.__name__}.tick() {self.feedback_message}")
            # Decorator.stop stops a RUNNING child with INVALID: its terminate stops the arm now.
            self.stop(Status.FAILURE)
            yield self
            return
        yield from self.decorated.tick()
        new_status = self.decorated.status
        said = _said(self.decorated)
        self.feedback_message = f"ok: {said}" if said else "ok"
        if new_status != Status.RUNNING:
            self.stop(new_status)
        self.status = new_status
        yield self

    def update(self) -> Status:  # not used by tick(); defined for completeness
        return self.decorated.status


def _said(node: py_trees.behaviour.Behaviour) -> str:
    """What ``node`` says of its last tick: its own message, else (a composite) that of the child it ended on."""
    if node.feedback_message:
        return node.feedback_message
    tip = node.tip()
    return tip.feedback_message if tip is not None else ""


class CellTimeout(py_trees.decorators.Decorator):
    """Fail (stopping the child) when it has run longer than ``duration_s`` of *cell* time."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, clock, duration_s: float):
        super().__init__(name=name, child=child)
        if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s) and duration_s > 0):
            raise ValueError(f"{name}: duration_s must be a positive number, got {duration_s!r}")
        self.clock, self.duration_s = clock, float(duration_s)
        self.finish_time_s = 0.0

    def initialise(self) -> None:
        self.finish_time_s = self.clock.now() + self.duration_s
        self.feedback_message = ""

    def update(self) -> Status:
        now = self.clock.now()
        if self.decorated.status == Status.RUNNING and now >= self.finish_time_s - TIME_EPS_S:
            self.feedback_message = f"timed out after {self.duration_s:g} s of cell time"
            self.decorated.stop(Status.INVALID)
            return Status.FAILURE
        if self.decorated.status == Status.RUNNING:
            self.feedback_message = f"{self.finish_time_s - now:.3f} s left"
        else:
            self.feedback_message = self.decorated.feedback_message
        return self.decorated.status
