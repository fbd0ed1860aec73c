"""A scriptable fake cell implementing every drivers.protocol class, for tick-level tests and dry runs.

Everything advances only on ``FakeClock.advance`` (one call = one runner tick), so a test can say
"this motion takes 3 ticks" and get exactly that. Each device records its calls in ``calls`` as
``(name, args...)`` tuples. Scriptable:

* ``FakeArm``: motion duration in ticks (``motion_ticks``, or ``max_step_m`` per tick for long
  moves); a wrench sequence indexed by tick (held at its last value), or a ``wrench_fn(arm)``, each reading
  stamped with the clock's time unless it carries its own stamp; a flat
  contact plane at ``contact_height_m`` in F_R with a spring ``contact_stiffness_n_per_m`` (pressing
  down gives +fz in F_G when z_G points down); the reflex trips when the wrench exceeds the motion's
  limit at a tick, or by force after ``reflex_after_ticks``; ``refuse_next`` refuses one target.
* ``FakeGripper``: action durations in ticks, whether a grasp ends on an object.
* ``FakeTactile`` / ``FakeCamera``: frame sequences (held at the last) or a deterministic pattern.
"""
from __future__ import annotations

import math
from typing import Callable, List, Optional, Sequence

import numpy as np

from . import frames as tf
from .protocol import (CameraIntrinsics, Cell, Frame, MotionState, MotionStatus, Stiffness, Wrench,
                       WrenchLimit)

#: Default start pose: TCP 0.3 m above the base plane, z_G pointing down (top-down gripper).
DEFAULT_START_POSE = tf.translation(0.5, 0.0, 0.3) @ tf.rot_x(math.pi)


class FakeClock:
    """Cell time that moves only when ``advance`` is called; steps the registered devices."""

    def __init__(self, start_s: float = 0.0):
        self.t = float(start_s)
        self.ticks = 0
        self._listeners: List[Callable[[], None]] = []
        self.calls: list = []

    def subscribe(self, step: Callable[[], None]) -> None:
        self._listeners.append(step)

    def now(self) -> float:
        return self.t

    def advance(self, period_s: float) -> None:
        self.calls.append(("advance", period_s))
        self.t += float(period_s)
        self.ticks += 1
        for step in self._listeners:
            step()


class FakeArm:
    """A Cartesian arm whose motions last a scripted number of ticks, with a scripted wrench and reflex."""

    def __init__(self, clock: FakeClock, *, start_pose: np.ndarray = DEFAULT_START_POSE, motion_ticks: int = 3,
                 max_step_m: Optional[float] = None, wrench_sequence: Optional[Sequence[Wrench]] = None,
                 wrench_fn: Optional[Callable[["FakeArm"], Wrench]] = None,
                 contact_height_m: Optional[float] = None, contact_stiffness_n_per_m: float = 5000.0,
                 reflex_after_ticks: Optional[int] = None, teach_pose: Optional[np.ndarray] = None):
        self.clock = clock
        clock.subscribe(self._step)
        self._pose = tf.check_pose(start_pose, "start_pose").copy()
        self.motion_ticks, self.max_step_m = int(motion_ticks), max_step_m
        self.wrench_sequence = list(wrench_sequence) if wrench_sequence is not None else None
        self.wrench_fn = wrench_fn
        self.contact_height_m, self.contact_stiffness_n_per_m = contact_height_m, contact_stiffness_n_per_m
        self.reflex_after_ticks = reflex_after_ticks
        self.refuse_next = False
        self.teach_pose = teach_pose
        self._tare = np.zeros(6)
        self._state = MotionState(MotionStatus.IDLE)
        self._motion = None  # (start pose, target pose, limit, ticks total, ticks done)
        self.calls: list = []
        self.motions_started = 0

    # --- scripting helpers ------------------------------------------------------------------------
    def count(self, name: str) -> int:
        return sum(1 for c in self.calls if c[0] == name)

    def call_names(self) -> List[str]:
        return [c[0] for c in self.calls]

    def raw_wrench(self) -> Wrench:
        """The wrench before taring (what the script and the contact model say)."""
        if self.wrench_fn is not None:
            return self.wrench_fn(self)
        if self.wrench_sequence:
            return self.wrench_sequence[min(self.clock.ticks, len(self.wrench_sequence) - 1)]
        if self.contact_height_m is not None:
            pen = max(0.0, self.contact_height_m - self._pose[2, 3])
            return Wrench([0.0, 0.0, self.contact_stiffness_n_per_m * pen], np.zeros(3))
        return Wrench.zero()

    # --- protocol ---------------------------------------------------------------------------------
    def pose(self) -> np.ndarray:
        return self._pose.copy()

    def _start(self, target: np.ndarray, limit: WrenchLimit) -> None:
        self.motions_started += 1
        if self.refuse_next:
            self.refuse_next = False
            self._motion = None
            self._state = MotionState(MotionStatus.REFUSED, "scripted refusal", ended_at_s=self.clock.now())
            return
        dist = float(np.linalg.norm(target[:3, 3] - self._pose[:3, 3]))
        n = self.motion_ticks
        if self.max_step_m:
            n = max(n, int(math.ceil(dist / self.max_step_m - 1e-9)))
        self._motion = [self._pose.copy(), target, limit, n, 0]
        self._state = MotionState(MotionStatus.RUNNING)
        if n == 0:
            self._finish_motion()

    def move_to(self, T_R_G, limit, *, speed_scale=1.0, stiffness: Optional[Stiffness] = None) -> None:
        T = tf.check_pose(T_R_G, "T_R_G")
        self.calls.append(("move_to", T.copy(), limit, speed_scale, stiffness))
        self._start(T, limit)

    def move_by(self, T_offset, frame, limit, *, speed_scale=1.0, stiffness: Optional[Stiffness] = None) -> None:
        T_off = tf.check_pose(T_offset, "T_offset")
        frame = Frame(frame)
        self.calls.append(("move_by", T_off.copy(), frame, limit, speed_scale, stiffness))
        if frame == Frame.GRIPPER:
            target = self._pose @ T_off
        else:
            target = np.eye(4)
            target[:3, :3] = T_off[:3, :3] @ self._pose[:3, :3]
            target[:3, 3] = self._pose[:3, 3] + T_off[:3, 3]
        self._start(target, limit)

    def motion_state(self) -> MotionState:
        return self._state

    def stop(self) -> None:
        self.calls.append(("stop",))
        if self._state.status == MotionStatus.RUNNING:
            self._motion = None
            self._state = MotionState(MotionStatus.STOPPED, "stop() called", ended_at_s=self.clock.now())

    def wrench(self) -> Wrench:
        """The tared wrench, stamped with the clock's time, or with the scripted reading's own stamp (a script
        of readings that keep one stamp is a frozen sensor)."""
        w = self.raw_wrench()
        a = w.as_array() - self._tare
        return Wrench(a[:3], a[3:], stamp_s=self.clock.now() if w.stamp_s is None else w.stamp_s)

    def tare(self) -> None:
        self.calls.append(("tare",))
        a = self.raw_wrench().as_array()
        self._tare = np.where(np.isfinite(a), a, 0.0)

    def teach(self) -> np.ndarray:
        self.calls.append(("teach",))
        return (self.teach_pose if self.teach_pose is not None else self._pose).copy()

    # --- the fake 'control loop', one step per tick -----------------------------------------------
    def _finish_motion(self) -> None:
        self._pose = self._motion[1].copy()
        self._motion = None
        self._state = MotionState(MotionStatus.DONE, ended_at_s=self.clock.now())

    def _step(self) -> None:
        if self._motion is None:
            return
        start, target, limit, n, k = self._motion
        k += 1
        self._motion[4] = k
        frac = min(1.0, k / n)
        self._pose = start.copy()
        self._pose[:3, 3] = start[:3, 3] + frac * (target[:3, 3] - start[:3, 3])
        w = self.wrench()
        if limit.exceeded_by(w) or (self.reflex_after_ticks is not None and k >= self.reflex_after_ticks):
            self._motion = None
            why = "wrench limit crossed" if limit.exceeded_by(w) else "scripted reflex trip"
            self._state = MotionState(MotionStatus.STOPPED_BY_REFLEX, why, wrench_at_stop=w,
                                      ended_at_s=self.clock.now())
            return
        if k >= n:
            self._finish_motion()


class FakeGripper:
    """A gripper whose open/grasp last ``action_ticks`` ticks; ``holds_object`` decides a grasp's end."""

    def __init__(self, clock: FakeClock, *, action_ticks: int = 2, holds_object: bool = True,
                 object_width_m: float = 0.012, open_width_m: float = 0.04):
        clock.subscribe(self._step)
        self.action_ticks, self.holds_object, self.object_width_m = int(action_ticks), holds_object, object_width_m
        self._width, self._busy_left, self._holding, self._pending = open_width_m, 0, False, None
        self.calls: list = []

    def count(self, name: str) -> int:
        return sum(1 for c in self.calls if c[0] == name)

    def open(self, width_m: float) -> None:
        self.calls.append(("open", width_m))
        self._holding, self._pending, self._busy_left = False, ("open", width_m), self.action_ticks
        if self.action_ticks == 0:
            self._complete()

    def grasp(self, force_n: float = 70.0) -> None:
        self.calls.append(("grasp", force_n))
        self._pending, self._busy_left = ("grasp", force_n), self.action_ticks
        if self.action_ticks == 0:
            self._complete()

    def _complete(self) -> None:
        kind, value = self._pending
        if kind == "open":
            self._width = value
        else:
            self._holding = self.holds_object
            self._width = self.object_width_m if self.holds_object else 0.0
        self._pending = None

    def _step(self) -> None:
        if self._busy_left > 0:
            self._busy_left -= 1
            if self._busy_left == 0:
                self._complete()

    def is_busy(self) -> bool:
        return self._busy_left > 0

    def width(self) -> float:
        return self._width

    def is_holding(self) -> bool:
        return self._holding


#: The grey levels of the fake's pattern frames: a lit, textured band (a pattern frame is never blank, see
#: behaviours/frame_checks.py) of PATTERN_LEVELS levels from PATTERN_DARKEST up.
PATTERN_DARKEST = 64
PATTERN_LEVELS = 128


def pattern_frame(shape: tuple, index: int) -> np.ndarray:
    """A deterministic uint8 frame that differs with ``index`` (for median tests), never blank."""
    h, w, c = shape
    ramp = (np.arange(h * w * c, dtype=np.int64).reshape(h, w, c) + 7 * index) % PATTERN_LEVELS
    return (PATTERN_DARKEST + ramp).astype(np.uint8)


class _FrameSource:
    def __init__(self, shape: tuple, frames_: Optional[Sequence]):
        self._shape, self._frames, self.reads = tuple(shape), list(frames_) if frames_ is not None else None, 0
        self.calls: list = []

    def read(self) -> np.ndarray:
        self.calls.append(("read",))
        i = self.reads
        self.reads += 1
        if self._frames:
            f = self._frames[min(i, len(self._frames) - 1)]
            return None if f is None else np.array(f, copy=True)
        return pattern_frame(self._shape, i)


class FakeTactile(_FrameSource):
    """A DIGIT-like sensor (240x320x3 at 30 Hz by default) returning scripted or pattern frames."""

    def __init__(self, *, frame_shape: tuple = (240, 320, 3), rate_hz: float = 30.0, frames: Optional[Sequence] = None):
        super().__init__(frame_shape, frames)
        self.frame_shape, self.rate_hz = tuple(frame_shape), rate_hz


class FakeCamera(_FrameSource):
    """A wrist camera (small 64x48 default) returning scripted or pattern frames."""

    def __init__(self, *, width: int = 64, height: int = 48, frames: Optional[Sequence] = None,
                 T_G_C: Optional[np.ndarray] = None):
        super().__init__((height, width, 3), frames)
        self.intrinsics = CameraIntrinsics(width, height, fx=50.0, fy=50.0, cx=width / 2, cy=height / 2)
        self.T_G_C = tf.translation(0.0, -0.06, -0.05) if T_G_C is None else T_G_C


def make_fake_cell(*, arm: Optional[dict] = None, gripper: Optional[dict] = None, tactile: Optional[dict] = None,
                   camera: Optional[dict] = None, start_s: float = 0.0) -> Cell:
    """A Cell of fakes; each dict holds that device's keyword arguments."""
    clock = FakeClock(start_s)
    return Cell(arm=FakeArm(clock, **(arm or {})), gripper=FakeGripper(clock, **(gripper or {})),
                tactile=FakeTactile(**(tactile or {})), camera=FakeCamera(**(camera or {})), clock=clock,
                name="fake")


def make_fake_insertion_cell() -> tuple:
    """(cell, T~_R_h, z_min_m): a fake cell for dry runs of Algorithm 1, its target 5 cm below the start pose
    (top-down) and a contact plane at the target's height, stiff enough that the seating force (15 N) is met
    within 2 mm of it (Algorithm1Params.seated_height_tolerance_m); no ground truth."""
    T_R_h = tf.translation(z_m=-0.05) @ DEFAULT_START_POSE
    cell = make_fake_cell(arm=dict(contact_height_m=float(T_R_h[2, 3]), contact_stiffness_n_per_m=1e4,
                                   max_step_m=4e-4))
    return cell, T_R_h, 0.01
