"""Motion leaves: MoveTo (absolute pose), MoveBy (offset in F_G or F_R), StopArm. Algorithm 1's descent along
the insertion axis is ``behaviours.insertion.InsertionDescent``.

Each target comes from a fixed array, a zero-argument callable or a blackboard key (optionally through
a converter), is validated before anything moves, and is handed to the driver with a wrench limit that
the driver's 1 kHz reflex enforces. Preemption stops the arm in the same tick (see ``MotionLeaf``).
"""
from __future__ import annotations

from typing import Any, Callable, Optional, Union

import numpy as np
from py_trees.common import Status

from drivers import frames
from drivers.protocol import Frame, Stiffness, WrenchLimit

from .base import BadInput, Leaf, MotionLeaf, check_pose

PoseSource = Union[np.ndarray, Callable[[], Any], None]


def _check_speed(speed_scale: float, name: str) -> float:
    if not (0.0 < float(speed_scale) <= 1.0):
        raise ValueError(f"{name}: speed_scale must be in (0, 1], got {speed_scale!r}")
    return float(speed_scale)


class _PoseFromSource:
    """Resolve a pose from an array, a callable or a blackboard key (with an optional converter)."""

    def __init__(self, leaf: Leaf, what: str, value: PoseSource, key: Optional[str],
                 convert: Optional[Callable[[Any], np.ndarray]]):
        if (value is None) == (key is None):
            raise ValueError(f"{leaf.name}: give exactly one of {what} or {what}_key")
        self.leaf, self.what, self.value, self.key, self.convert = leaf, what, value, key, convert
        if key is not None:
            leaf.reads(key)
        elif not callable(value):
            try:  # a constant is checked at build time: a bad one is a programming error
                self.value = check_pose(value, f"{leaf.name}: {what}")
            except BadInput as e:
                raise ValueError(str(e)) from None

    def resolve(self) -> np.ndarray:
        if self.key is not None:
            raw, label = self.leaf.read(self.key), f"blackboard key {self.key}"
        elif callable(self.value):
            try:
                raw = self.value()
            except Exception as e:  # noqa: BLE001
                raise BadInput(f"{self.what} callable raised {type(e).__name__}: {e}") from None
            label = f"{self.what} callable"
        else:
            return self.value
        if self.convert is not None:
            try:
                raw = self.convert(raw)
            except Exception as e:  # noqa: BLE001
                raise BadInput(f"converting {label} raised {type(e).__name__}: {e}") from None
        return check_pose(raw, f"{self.what} from {label}")


class MoveTo(MotionLeaf):
    """Move the TCP to an absolute pose T_R_G (array, callable or blackboard key)."""

    def __init__(self, name: str, arm, limit: WrenchLimit, *, target: PoseSource = None,
                 target_key: Optional[str] = None, convert: Optional[Callable[[Any], np.ndarray]] = None,
                 speed_scale: float = 1.0, stiffness: Optional[Stiffness] = None,
                 until_contact: bool = False):
        super().__init__(name, arm, limit, speed_scale=_check_speed(speed_scale, name), stiffness=stiffness,
                         until_contact=until_contact)
        self.target = _PoseFromSource(self, "target", target, target_key, convert)

    def start_motion(self) -> None:
        T = self.target.resolve()
        self.arm.move_to(T, self.limit, speed_scale=self.speed_scale, stiffness=self.stiffness)


class MoveBy(MotionLeaf):
    """Move the TCP by an offset (4x4) expressed in F_G or F_R (see ``Arm.move_by``)."""

    def __init__(self, name: str, arm, limit: WrenchLimit, *, offset: PoseSource = None,
                 offset_key: Optional[str] = None, convert: Optional[Callable[[Any], np.ndarray]] = None,
                 frame: Frame = Frame.GRIPPER, speed_scale: float = 1.0,
                 stiffness: Optional[Stiffness] = None, until_contact: bool = False):
        super().__init__(name, arm, limit, speed_scale=_check_speed(speed_scale, name), stiffness=stiffness,
                         until_contact=until_contact)
        self.frame = Frame(frame)
        self.offset = _PoseFromSource(self, "offset", offset, offset_key, convert)

    def start_motion(self) -> None:
        T = self.offset.resolve()
        self.arm.move_by(T, self.frame, self.limit, speed_scale=self.speed_scale, stiffness=self.stiffness)


def action_to_offset(action: Any) -> np.ndarray:
    """pi_vis action (dx_m, dy_m, dbeta_rad) in F_R -> translation offset (dx, dy, 0) for MoveBy(F_R).

    The rotation is dropped on purpose: Algorithm 1 moves by (dx, dy) only; the alignment policy has
    already aligned the insertion axis (Sec. IV-D).
    """
    a = np.asarray(action, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"expected (dx_m, dy_m, dbeta_rad), got shape {a.shape}")
    return frames.translation(x_m=a[0], y_m=a[1])


class StopArm(Leaf):
    """Stop whatever the arm is doing (the first step of the safe retreat); always SUCCESS."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm

    def step(self) -> Status:
        self.arm.stop()
        self.feedback_message = "arm stopped"
        return Status.SUCCESS
