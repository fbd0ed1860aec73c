"""Base classes: a leaf that turns bad inputs into FAILURE, blackboard access helpers, the motion leaf.

Every leaf of the library derives from :class:`Leaf`: its ``update`` runs ``step()`` and turns any
:class:`BadInput` (or an unexpected exception) into FAILURE with a feedback message naming the input,
so that no exception escapes the tree. Motion leaves derive from :class:`MotionLeaf`, whose class
attribute ``is_motion = True`` is what the static guard check looks for.
"""
from __future__ import annotations

import logging
from typing import Any, Optional

import numpy as np
import py_trees
from py_trees.common import Access, Status

from drivers import frames
from drivers.protocol import MotionStatus, Wrench, WrenchLimit

_log = logging.getLogger(__name__)


class BadInput(Exception):
    """An input (blackboard value, sensor reading, policy output) was missing or malformed."""


class Leaf(py_trees.behaviour.Behaviour):
    """A leaf whose failures are statuses with messages, never exceptions escaping ``tick``."""

    is_motion = False

    def __init__(self, name: str):
        super().__init__(name=name)
        self.bb = self.attach_blackboard_client(name=name)

    # --- blackboard helpers ----------------------------------------------------------------------
    def reads(self, *keys: str) -> None:
        for k in keys:
            self.bb.register_key(key=k, access=Access.READ)

    def writes(self, *keys: str) -> None:
        for k in keys:
            self.bb.register_key(key=k, access=Access.WRITE)

    def read(self, key: str) -> Any:
        """The value of ``key``, or BadInput naming the key when it was never written."""
        try:
            return self.bb.get(key)
        except KeyError:
            raise BadInput(f"blackboard key {key} is missing (nothing wrote it yet)") from None

    def read_pose(self, key: str) -> np.ndarray:
        return check_pose(self.read(key), f"blackboard key {key}")

    def write(self, key: str, value: Any) -> None:
        self.bb.set(key, value, overwrite=True)

    # --- the tick ---------------------------------------------------------------------------------
    def update(self) -> Status:
        try:
            return self.step()
        except BadInput as e:
            self.feedback_message = f"{self.name}: bad input: {e}"
        except Exception as e:  # noqa: BLE001 - the tree must never see an exception
            _log.exception("%s: unexpected error", self.name)
            self.feedback_message = f"{self.name}: unexpected {type(e).__name__}: {e}"
        self.on_error()
        return Status.FAILURE

    def step(self) -> Status:
        raise NotImplementedError

    def on_error(self) -> None:
        """Hook run when ``step`` raised; motion leaves stop the arm here."""


def check_pose(T: Any, what: str) -> np.ndarray:
    """``T`` as a valid 4x4 transform, or BadInput naming ``what``."""
    try:
        return frames.check_pose(T, what)
    except (ValueError, TypeError) as e:
        msg = str(e)
        raise BadInput(msg if msg.startswith(what) else f"{what}: not a 4x4 transform ({msg})") from None


def check_wrench(w: Any, what: str = "wrench") -> Wrench:
    if not isinstance(w, Wrench):
        raise BadInput(f"{what}: expected a drivers.protocol.Wrench, got {type(w).__name__}")
    if not w.is_finite():
        raise BadInput(f"{what}: contains NaN or inf ({w})")
    return w


def check_image(img: Any, what: str, shape: Optional[tuple] = None) -> np.ndarray:
    """A uint8 (H, W, 3) image, optionally of exactly ``shape``, or BadInput naming ``what``."""
    if img is None:
        raise BadInput(f"{what}: got None instead of an image")
    a = np.asarray(img)
    if a.size == 0:
        raise BadInput(f"{what}: empty frame (shape {a.shape})")
    if a.ndim != 3 or a.shape[2] != 3:
        raise BadInput(f"{what}: expected shape (H, W, 3), got {a.shape}")
    if shape is not None and tuple(a.shape) != tuple(shape):
        raise BadInput(f"{what}: expected shape {tuple(shape)}, got {a.shape}")
    if a.dtype != np.uint8:
        raise BadInput(f"{what}: expected dtype uint8, got {a.dtype}")
    return a


def check_finite_vector(v: Any, n: int, what: str) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise BadInput(f"{what}: expected {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise BadInput(f"{what}: expected {n} numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise BadInput(f"{what}: contains NaN or inf ({a})")
    return a


class MotionLeaf(Leaf):
    """Base of every leaf that moves the arm: start on the first tick, poll, stop on preemption.

    RUNNING while the arm moves, SUCCESS when the driver reports DONE, FAILURE when the reflex (or
    anything else) ended the motion, with a message saying why and naming the wrench. With
    ``until_contact`` the reflex stop is the goal (SUCCESS) and reaching the target is FAILURE. ``terminate``
    calls ``arm.stop()`` exactly once when the leaf leaves RUNNING with a motion still in flight
    (preemption by a guard, a timeout or a higher-priority branch). Put motions under memory=True
    composites: a memory=False parent re-ticks a finished leaf, which then starts its motion again.
    """

    is_motion = True

    def __init__(self, name: str, arm, limit: WrenchLimit, *, speed_scale: float = 1.0,
                 stiffness=None, until_contact: bool = False):
        super().__init__(name)
        if not isinstance(limit, WrenchLimit):
            raise TypeError(f"{name}: limit must be a drivers.protocol.WrenchLimit, got {type(limit).__name__}")
        self.arm = arm
        #: The reflex limit handed to the driver with the motion (the static check reads it).
        self.limit = limit
        self.speed_scale = speed_scale
        self.stiffness = stiffness
        #: Move until contact: a reflex stop is SUCCESS ("contact"), reaching the target is FAILURE.
        self.until_contact = until_contact
        self._in_flight = False
        self.last_state = None

    def initialise(self) -> None:
        self._in_flight = False
        self.last_state = None
        self.feedback_message = ""

    def start_motion(self) -> None:
        """Validate inputs and start the motion on the driver (raise BadInput on a bad input)."""
        raise NotImplementedError

    def step(self) -> Status:
        if not self._in_flight and self.last_state is None:
            self.start_motion()
            self._in_flight = True
        state = self.arm.motion_state()
        self.last_state = state
        if state.status == MotionStatus.RUNNING:
            self.feedback_message = "moving"
            return Status.RUNNING
        self._in_flight = False
        if state.status == MotionStatus.DONE:
            if self.until_contact:
                self.feedback_message = "reached the end of the motion without contact"
                return Status.FAILURE
            self.feedback_message = "reached target"
            return Status.SUCCESS
        if state.status == MotionStatus.STOPPED_BY_REFLEX:
            w = state.wrench_at_stop
            why = f"stopped by the reflex ({self.limit}) at {w if w is not None else 'unknown wrench'}"
            if state.reason:
                why += f": {state.reason}"
            self.feedback_message = ("contact: " if self.until_contact else "") + why
            return Status.SUCCESS if self.until_contact else Status.FAILURE
        self.feedback_message = f"motion ended {state.status.value}" + (f": {state.reason}" if state.reason else "")
        return Status.FAILURE

    def on_error(self) -> None:
        self._stop_if_in_flight()

    def terminate(self, new_status: Status) -> None:
        self._stop_if_in_flight()

    def _stop_if_in_flight(self) -> None:
        if self._in_flight:
            self._in_flight = False
            self.arm.stop()
            if not self.feedback_message or self.feedback_message == "moving":
                self.feedback_message = "preempted: arm stopped"
