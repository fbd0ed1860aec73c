"""Leaves both data collections use (trees/collect_align.py, trees/collect_insert.py): open the store once its
metadata is known, have the operator seat the part, re-grasp the seated part, and check whether the gripper
holds it.

The store is any object with the interface of ``recordings.store`` (``open``, ``append``, ``reject``,
``len``, ``n_rejected``); the sample itself is recorded by ``behaviours.recording.StoreSample``.
"""
from __future__ import annotations

from typing import Any, Callable

from py_trees.common import Status

from drivers import frames
from drivers.protocol import Frame, WrenchLimit

from .base import BadInput, Leaf, check_pose
from .guards import WrenchGuard
from .motion import MoveBy, MoveTo
from .sensing import TareWrench


def from_source(source: Callable[[], Any], what: str) -> Any:
    """``source()``, a value known only at tick time (a target, a calibration); BadInput naming ``what`` when
    it raises."""
    try:
        return source()
    except BadInput:
        raise
    except Exception as e:  # noqa: BLE001
        raise BadInput(f"{what} source raised {type(e).__name__}: {e}") from None


class OpenStore(Leaf):
    """Open the store once the value at ``key`` is known: its metadata, ``metadata_fn(value)``, records it
    (the target, the calibration every label refers to). Once opened, SUCCESS on every tick."""

    def __init__(self, name: str, store, metadata_fn: Callable[[Any], dict], *, key: str):
        super().__init__(name)
        self.store, self.metadata_fn, self.key = store, metadata_fn, key
        self.reads(key)
        self.opened = False

    def step(self) -> Status:
        if not self.opened:
            value = self.read(self.key)
            try:
                self.store.open(self.metadata_fn(value))
            except (ValueError, FileExistsError, RuntimeError, OSError) as e:
                raise BadInput(f"cannot open the store: {e}") from None
            self.opened = True
        self.feedback_message = f"store open: {len(self.store)} samples, {self.store.n_rejected} rejected"
        return Status.SUCCESS


class SeatByOperator(Leaf):
    """Ask the operator to seat the held part (``arm.teach()``); the pose it reports is not used."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm

    def step(self) -> Status:
        check_pose(self.arm.teach(), "pose from arm.teach()")
        self.feedback_message = "part seated by the operator"
        return Status.SUCCESS


class NotHolding(Leaf):
    """SUCCESS when the last grasp closed on nothing (the gripper is not holding), else FAILURE."""

    def __init__(self, name: str, gripper):
        super().__init__(name)
        self.gripper = gripper

    def step(self) -> Status:
        if self.gripper.is_holding():
            self.feedback_message = "holding the part"
            return Status.FAILURE
        self.feedback_message = f"not holding (width {self.gripper.width():.4f} m)"
        return Status.SUCCESS


class IsHolding(NotHolding):
    """SUCCESS when the gripper holds the part, else FAILURE."""

    def step(self) -> Status:
        return Status.FAILURE if super().step() == Status.SUCCESS else Status.SUCCESS


def regrasp_moves(arm, limit: WrenchLimit, p, *, key: str, grasp_pose: Callable[[Any], Any]) -> tuple:
    """The guarded motions of a re-grasp of the seated part, each under ``limit``, to the grasp pose
    ``grasp_pose(value at key)``: back out along -z of F_G by ``p.retract_m`` (OutGuard -> MoveOut), over to
    the grasp pose raised by as much (OverGuard -> MoveOver), tare (TareWrench), in to ``p.contact_zone_m``
    above it (NearGuard -> MoveNear) and slowly the rest (InGuard -> MoveIn). ``p``: the collection's
    parameters (retract_m, contact_zone_m and the speed scales of the moves)."""
    back = frames.translation(z_m=-p.retract_m)
    near = frames.translation(z_m=-p.contact_zone_m)

    def guarded_move(guard_name, move):
        return WrenchGuard(guard_name, move, arm, limit)

    return (
        guarded_move("OutGuard", MoveBy("MoveOut", arm, limit, offset=back, frame=Frame.GRIPPER,
                                        speed_scale=p.move_speed_scale)),
        guarded_move("OverGuard", MoveTo("MoveOver", arm, limit, target_key=key,
                                         convert=lambda v: grasp_pose(v) @ back, speed_scale=p.move_speed_scale)),
        TareWrench("TareWrench", arm),
        guarded_move("NearGuard", MoveTo("MoveNear", arm, limit, target_key=key,
                                         convert=lambda v: grasp_pose(v) @ near, speed_scale=p.approach_speed_scale)),
        guarded_move("InGuard", MoveTo("MoveIn", arm, limit, target_key=key, convert=grasp_pose,
                                       speed_scale=p.contact_speed_scale)),
    )
