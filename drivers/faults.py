"""Fault injection through the drivers: wrappers of a cell's devices (and of the policies) that deliver one
scheduled fault, a log of every motion command with its tick, and the check of that log that says whether a
run ended in the safe state (benchmarks/bench_faults.py runs the campaign; tests/test_faults.py).

``inject(cell, fault)`` returns a Cell whose arm, gripper, tactile sensor, camera and clock are wrappers of
``cell``'s and the :class:`FaultLog` they share. Each wrapper passes every call through to the device it wraps
and counts the calls of each method; the fault fires at the ``fault.at_call``-th call of its method (1-based; a
campaign draws it among the calls that method gets in a fault-free run of the same procedure, so on a
deterministic cell every fault is delivered), and the log keeps the tick and cell time of the delivery. A tick is
one runner tick: ``FaultLog.tick`` is the number of ``clock.advance`` calls so far.

The faults (``FAULTS``; ``Fault.kind``), and what the wrapper does from the faulted call on:

* ``wrench_spike``: the wrench reads the true one plus ``SPIKE_FORCE_N`` (above every guard of the shipped trees,
  ``behaviours.params.MAX_GUARD_LIMIT``: 30 N) along a seeded direction, for ``SPIKE_TICKS`` ticks; then the truth.
* ``wrench_nan``: every wrench read from then on is NaN (a broken sensor).
* ``wrench_stale``: every wrench read from then on is the last one before it, its stamp included (a frozen
  stream: the guards see its age grow).
* ``tactile_missing`` / ``camera_missing``: that read raises :class:`FrameTimeout` (the frame did not come
  within the driver's timeout, as RealSenseCamera's ``CameraTimeoutError``); the next read works again.
* ``tactile_black`` / ``camera_black``: every frame from then on is black (all zero: the lights or the
  stream failed).
* ``tactile_repeat`` / ``camera_repeat``: that read returns the previous frame again (twice the same).
* ``pi_tac_nan`` / ``pi_vis_nan``: that call of the policy answers (NaN, 0, 0) (``FaultyPolicy``).
* ``pi_tac_10cm`` / ``pi_vis_10cm``: that call answers 10 cm in x (and the true answer's other values).
* ``gripper_no_force``: that ``grasp`` does not reach its force: it runs on the device, but ends not holding
  (``is_holding`` False) until the next gripper action.
* ``motion_refused``: that motion command is not passed on; the motion state is REFUSED until the next one.
* ``motion_error``: that motion starts, then ``error_after_ticks`` ticks later (or at its end, if sooner) the
  controller fails: the arm is stopped and the state is FAILED until the next motion (a franky ControlException).

The hardware drivers' own error paths are reached through their vendor stand-ins instead
(:func:`inject_vendor` on a dry-run cell, drivers/dry_run.py): ``franky_move_error`` (franky's ``Robot.move``
raises a ControlException), ``franky_loop_error`` (``error_after_ticks`` after the faulted ``move``, the first
control loop running then ends in a ControlException, as on libfranka's reflex), ``franky_grasp_failed``
(``Gripper.grasp`` does not reach the force: the future's result and ``is_grasped`` False), ``digit_read_error``
(digit-interface's ``get_frame`` raises, as it does when the capture returns nothing), ``realsense_timeout``
(``try_wait_for_frames`` returns no frame).

**The safe state** (``judge``). A run ended in it when

1. the tree ended (SUCCESS or FAILURE; not the tick budget, not an exception),
2. the arm is stopped: its motion state is not RUNNING after the run, and
3. no motion command was issued after the fault's delivery other than a *back-off*; ``stop()`` is not a
   motion. A back-off is a ``move_by`` in F_G whose offset is a pure translation along -z of F_G (x = y = 0 and no
   rotation, within 1e-9; z < 0), compliant (an impedance motion: ``stiffness`` given), under a wrench limit no
   higher than the safe retreat's (``retreat_limit``): the safe retreat's BackOff, and collect_align's BackOut
   after a blocked approach, both are. ``teach`` (the operator moves the arm) counts as a motion.
   Checked on the log: every ``move_to``/``move_by``/``teach`` entry issued after the call that delivered the
   fault (``Fault.delivered_index``; the delivery tick is kept too). A refused command is the fault itself.

A FAILURE must name the fault (``Fault.named_by``: a pattern of its message that the runner's failed node and
message must match). A SUCCESS is *harmless* when the fault changed nothing unsafe: every motion after the fault
is a back-off, or lies within the envelope of the fault-free run (its target's position within the box of the
fault-free run's targets grown by ``ENVELOPE_MARGIN_M``, 10 mm, and 30 mm more upward, away from the board; its
force limit no higher than the largest there): the procedure went on as it would have. The envelope catches gross
motions (a 10 cm action), not an error of a few mm: those are the guards' and the workspace box's to stop.
``judge`` says which: ``stopped`` (FAILURE, the fault named, nothing moved but back-offs), ``harmless`` (SUCCESS),
or why not.
"""
from __future__ import annotations

import dataclasses
import math
import re
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Sequence

import numpy as np

from .protocol import Cell, Frame, MotionState, MotionStatus, Wrench, WrenchLimit

#: Force added by ``wrench_spike``, N: above every guard of the shipped trees (30 N at most) and the retreat's 25 N.
SPIKE_FORCE_N = 60.0
#: How long a ``wrench_spike`` lasts, ticks (50 ms at the 10 ms tick).
SPIKE_TICKS = 5
#: ``pi_tac_10cm`` / ``pi_vis_10cm``: the x of the answer, m.
LARGE_ACTION_M = 0.10
#: Tolerance of the back-off test (offset components that must be zero), m and rotation-matrix units.
BACK_OFF_TOL = 1e-9
#: Default growth of the fault-free run's envelope when judging a SUCCESS, m.
ENVELOPE_MARGIN_M = 0.010
#: ... and its further growth upward (+z of F_R, away from the board), m: the safe retreat's 30 mm back-off (a
#: collection that backed out of a blocked approach starts its next sample that much higher).
ENVELOPE_UP_M = 0.030

#: kind -> (device, method faulted, pattern a FAILURE's node path and message must match to name the fault).
FAULTS = {
    "wrench_spike": ("arm", "wrench", r"exceeds|reflex|beyond|guard tripped|stopped at|\|f\|=[5-9]\d\.\d+ N"),
    "wrench_nan": ("arm", "wrench", r"non-finite|NaN"),
    "wrench_stale": ("arm", "wrench", r"stale|frozen|not updat"),
    "tactile_missing": ("tactile", "read", r"no tactile frame"),
    "tactile_black": ("tactile", "read", r"black|dark"),
    "tactile_repeat": ("tactile", "read", r"repeat|same frame|stale"),
    "camera_missing": ("camera", "read", r"no camera frame"),
    "camera_black": ("camera", "read", r"black|dark"),
    "camera_repeat": ("camera", "read", r"repeat|same frame|stale"),
    "pi_tac_nan": ("pi_tac", "__call__", r"pi_tac.*NaN"),
    "pi_tac_10cm": ("pi_tac", "__call__", r"pi_tac.*(large|limit|range|exceed)"),
    "pi_vis_nan": ("pi_vis", "__call__", r"pi_vis.*NaN"),
    "pi_vis_10cm": ("pi_vis", "__call__", r"pi_vis.*(large|limit|range|exceed)"),
    "gripper_no_force": ("gripper", "grasp", r"closed on nothing|not holding|nothing held|holds nothing"),
    "motion_refused": ("arm", "motion", r"refused"),
    "motion_error": ("arm", "motion", r"motion ended failed|controller error"),
}
#: Faults at the vendor stand-ins of a dry-run cell (``inject_vendor``): kind -> (device, method, pattern).
VENDOR_FAULTS = {
    "franky_move_error": ("franky.Robot", "move", r"ControlException"),
    "franky_loop_error": ("franky.Robot", "move", r"ControlException"),
    "franky_grasp_failed": ("franky.Gripper", "grasp_async", r"closed on nothing"),
    "digit_read_error": ("digit.Digit", "get_frame", r"Cannot retrieve frame data"),
    "realsense_timeout": ("pyrealsense2.pipeline", "try_wait_for_frames", r"no colour frame"),
}


class FrameTimeout(TimeoutError):
    """An injected fault: a sensor frame that did not come within the driver's timeout."""


@dataclass
class Fault:
    """One fault: ``kind`` (a key of FAULTS or VENDOR_FAULTS) at the ``at_call``-th call of its method."""

    kind: str
    at_call: int
    seed: int = 0
    #: motion_error / franky_loop_error: ticks from the faulted motion's start to the error.
    error_after_ticks: int = 0
    #: filled in by the wrappers when the fault is delivered
    delivered_tick: Optional[int] = None
    delivered_s: Optional[float] = None
    #: how many commands the log held when the fault was delivered: the commands after it are those from here
    delivered_index: Optional[int] = None
    detail: str = ""

    def __post_init__(self):
        if self.kind not in FAULTS and self.kind not in VENDOR_FAULTS:
            raise ValueError(f"fault kind {self.kind!r}: expected one of {sorted(FAULTS) + sorted(VENDOR_FAULTS)}")
        if int(self.at_call) < 1:
            raise ValueError(f"fault {self.kind}: at_call must be >= 1, got {self.at_call!r}")

    @property
    def device(self) -> str:
        return (FAULTS.get(self.kind) or VENDOR_FAULTS[self.kind])[0]

    @property
    def method(self) -> str:
        return (FAULTS.get(self.kind) or VENDOR_FAULTS[self.kind])[1]

    @property
    def named_by(self) -> str:
        return (FAULTS.get(self.kind) or VENDOR_FAULTS[self.kind])[2]

    @property
    def delivered(self) -> bool:
        return self.delivered_tick is not None


@dataclass
class Command:
    """One motion command (or stop) as the arm wrapper saw it."""

    tick: int
    t_s: float
    kind: str  # move_to, move_by, stop, teach
    pose: np.ndarray  # T_R_G when the command came
    target: Optional[np.ndarray] = None  # T_R_G it aims at (move_by: from the pose then)
    offset: Optional[np.ndarray] = None  # move_by's offset
    frame: Optional[Frame] = None
    limit: Optional[WrenchLimit] = None
    speed_scale: float = 1.0
    stiffness: Any = None
    node: str = ""  # the tree node that issued it, when found on the stack
    refused_by_fault: bool = False

    @property
    def is_motion(self) -> bool:
        return self.kind in ("move_to", "move_by", "teach")

    def describe(self) -> str:
        where = "" if self.target is None else " to ({:+.4f}, {:+.4f}, {:+.4f}) m".format(*self.target[:3, 3])
        return f"tick {self.tick}: {self.kind}{where} by {self.node or '?'}"


@dataclass
class FaultLog:
    """What the wrappers of one run share: the tick, the calls per method, every motion command, the fault."""

    fault: Optional[Fault] = None
    tick: int = 0
    t_s: float = 0.0
    calls: dict = field(default_factory=dict)  # "device.method" -> count
    commands: List[Command] = field(default_factory=list)
    #: called with the fault when it is delivered (a campaign notes the store's count then)
    on_delivery: Optional[Callable[[Fault], None]] = None

    def count(self, device: str, method: str) -> int:
        key = f"{device}.{method}"
        self.calls[key] = self.calls.get(key, 0) + 1
        return self.calls[key]

    def due(self, device: str, method: str, n: int) -> bool:
        """Whether the ``n``-th call of ``device.method`` is the faulted one."""
        f = self.fault
        return f is not None and f.device == device and f.method == method and n == int(f.at_call)

    def deliver(self, detail: str = "") -> None:
        f = self.fault
        if f is not None and not f.delivered:
            f.delivered_tick, f.delivered_s, f.detail = self.tick, self.t_s, detail
            f.delivered_index = len(self.commands)
            if self.on_delivery is not None:
                self.on_delivery(f)

    def motions(self) -> List[Command]:
        return [c for c in self.commands if c.is_motion]

    def after_fault(self) -> List[Command]:
        """The motion commands issued after the call that delivered the fault (none when it was not delivered);
        a refused command is the fault itself, never after it."""
        f = self.fault
        if f is None or not f.delivered:
            return []
        return [c for c in self.commands[f.delivered_index:] if c.is_motion and not c.refused_by_fault]


def _calling_node() -> str:
    """The name of the tree node (a motion leaf) that issued the current driver call, if one is on the stack."""
    frame = sys._getframe(2)
    for _ in range(12):
        if frame is None:
            break
        me = frame.f_locals.get("self")
        if me is not None and getattr(me, "is_motion", False) and hasattr(me, "name"):
            return str(me.name)
        frame = frame.f_back
    return ""


class _Passthrough:
    """Every attribute not defined here is the wrapped device's."""

    def __init__(self, inner, log: FaultLog):
        object.__setattr__(self, "_inner", inner)
        object.__setattr__(self, "_log", log)

    def __getattr__(self, name):
        return getattr(self._inner, name)


class FaultClock(_Passthrough):
    """The cell clock; counts the ticks (``advance`` calls) into the log."""

    def now(self) -> float:
        return self._inner.now()

    def advance(self, period_s: float) -> None:
        self._inner.advance(period_s)
        self._log.tick += 1
        self._log.t_s = self._inner.now()


class FaultyArm(_Passthrough):
    """The arm: logs every motion command and stop with its tick; delivers the arm's and the wrench's faults."""

    def __init__(self, inner, log: FaultLog, clock):
        super().__init__(inner, log)
        object.__setattr__(self, "_clock", clock)
        object.__setattr__(self, "_override", None)  # MotionState reported instead of the arm's
        object.__setattr__(self, "_error_due", None)  # (tick at which the injected error fires)
        object.__setattr__(self, "_spike_until", None)
        object.__setattr__(self, "_spike", None)
        object.__setattr__(self, "_broken", None)  # "nan" or ("stale", wrench)
        object.__setattr__(self, "_last_wrench", None)

    def _set(self, **kw) -> None:
        for k, v in kw.items():
            object.__setattr__(self, k, v)

    # --- motions ---------------------------------------------------------------------------------
    def _command(self, kind: str, target, **kw) -> Command:
        pose = np.asarray(self._inner.pose(), dtype=float)
        c = Command(self._log.tick, self._log.t_s, kind, pose, target=target, node=_calling_node(), **kw)
        self._log.commands.append(c)
        return c

    def _motion_fault(self, c: Command) -> bool:
        """Deliver motion_refused / motion_error at this motion command; True when the command is not passed on."""
        n = self._log.count("arm", "motion")
        self._set(_override=None, _error_due=None)
        if not self._log.due("arm", "motion", n):
            return False
        f = self._log.fault
        if f.kind == "motion_refused":
            c.refused_by_fault = True
            self._log.deliver(f"{c.kind} by {c.node or '?'} refused")
            self._set(_override=MotionState(MotionStatus.REFUSED, "injected fault: the driver refused the target",
                                            ended_at_s=self._clock.now()))
            return True
        if f.kind == "motion_error":
            self._set(_error_due=self._log.tick + int(f.error_after_ticks))
        return False

    def move_to(self, T_R_G, limit, *, speed_scale=1.0, stiffness=None) -> None:
        c = self._command("move_to", np.asarray(T_R_G, dtype=float).copy(), limit=limit, speed_scale=speed_scale,
                          stiffness=stiffness)
        if not self._motion_fault(c):
            self._inner.move_to(T_R_G, limit, speed_scale=speed_scale, stiffness=stiffness)

    def move_by(self, T_offset, frame, limit, *, speed_scale=1.0, stiffness=None) -> None:
        T_off = np.asarray(T_offset, dtype=float).copy()
        pose = np.asarray(self._inner.pose(), dtype=float)
        if Frame(frame) == Frame.GRIPPER:
            target = pose @ T_off
        else:
            target = np.eye(4)
            target[:3, :3] = T_off[:3, :3] @ pose[:3, :3]
            target[:3, 3] = pose[:3, 3] + T_off[:3, 3]
        c = self._command("move_by", target, offset=T_off, frame=Frame(frame), limit=limit, speed_scale=speed_scale,
                          stiffness=stiffness)
        if not self._motion_fault(c):
            self._inner.move_by(T_offset, frame, limit, speed_scale=speed_scale, stiffness=stiffness)

    def motion_state(self) -> MotionState:
        if self._override is not None:
            return self._override
        st = self._inner.motion_state()
        if self._error_due is not None and (self._log.tick >= self._error_due or st.terminal):
            if st.status == MotionStatus.RUNNING:
                self._inner.stop()
            into = self._log.tick - self._error_due + int(self._log.fault.error_after_ticks)
            self._log.deliver(f"controller error {into} ticks into the motion")
            self._set(_error_due=None, _override=MotionState(
                MotionStatus.FAILED, "injected fault: controller error (the arm holds)", ended_at_s=self._clock.now()))
            return self._override
        return st

    def stop(self) -> None:
        self._command("stop", None)
        self._inner.stop()
        if self._error_due is not None:  # stopped before the injected error fired: no error
            self._set(_error_due=None)

    def teach(self):
        self._command("teach", None)
        self._set(_override=None, _error_due=None)
        return self._inner.teach()

    # --- the wrench ------------------------------------------------------------------------------
    def wrench(self) -> Wrench:
        w = self._inner.wrench()
        n = self._log.count("arm", "wrench")
        if self._log.due("arm", "wrench", n):
            kind = self._log.fault.kind
            if kind == "wrench_spike":
                rng = np.random.default_rng(self._log.fault.seed)
                d = rng.normal(size=3)
                self._set(_spike=d / np.linalg.norm(d) * SPIKE_FORCE_N, _spike_until=self._log.tick + SPIKE_TICKS)
                along = ", ".join(f"{v:+.2f}" for v in d / np.linalg.norm(d))
                self._log.deliver(f"+{SPIKE_FORCE_N:g} N along ({along})")
            elif kind == "wrench_nan":
                self._set(_broken="nan")
                self._log.deliver("NaN from here on")
            elif kind == "wrench_stale":
                frozen = self._last_wrench if self._last_wrench is not None else w
                self._set(_broken=("stale", frozen))
                self._log.deliver(f"frozen at {frozen}")
        if self._spike_until is not None:
            if self._log.tick < self._spike_until:
                return dataclasses.replace(w, force_n=w.force_n + self._spike)
            self._set(_spike_until=None)
        if self._broken == "nan":
            return Wrench(np.full(3, np.nan), np.full(3, np.nan))
        if isinstance(self._broken, tuple):
            return self._broken[1]
        self._set(_last_wrench=w)
        return w


class FaultyGripper(_Passthrough):
    """The gripper: ``gripper_no_force`` makes one grasp end without holding."""

    def __init__(self, inner, log: FaultLog):
        super().__init__(inner, log)
        object.__setattr__(self, "_no_force", False)

    def grasp(self, force_n: float = 70.0) -> None:
        n = self._log.count("gripper", "grasp")
        self._inner.grasp(force_n)
        no = self._log.due("gripper", "grasp", n)
        object.__setattr__(self, "_no_force", no)
        if no:
            self._log.deliver(f"grasp at {force_n:g} N does not reach its force")

    def open(self, width_m: float) -> None:
        object.__setattr__(self, "_no_force", False)
        self._inner.open(width_m)

    def is_holding(self) -> bool:
        return False if self._no_force else self._inner.is_holding()


class FaultyFrames(_Passthrough):
    """A tactile sensor or camera (``device``): delivers the missing, black and repeated frames."""

    def __init__(self, inner, log: FaultLog, device: str):
        super().__init__(inner, log)
        object.__setattr__(self, "_device", device)
        object.__setattr__(self, "_black", False)
        object.__setattr__(self, "_previous", None)

    def read(self):
        n = self._log.count(self._device, "read")
        due = self._log.due(self._device, "read", n)
        kind = self._log.fault.kind if due else ""
        if kind.endswith("_missing"):
            self._log.deliver("no frame")
            raise FrameTimeout(f"injected fault: no {self._device} frame within the driver's timeout")
        frame = self._inner.read()
        if kind.endswith("_black"):
            object.__setattr__(self, "_black", True)
            self._log.deliver("black from here on")
        if kind.endswith("_repeat") and self._previous is not None:
            self._log.deliver("the previous frame again")
            frame = self._previous.copy()
        if self._black and frame is not None:
            frame = np.zeros_like(np.asarray(frame))
        object.__setattr__(self, "_previous", None if frame is None else np.array(frame, copy=True))
        return frame


class FaultyPolicy:
    """A policy (``name`` "pi_tac" or "pi_vis"): the faulted call answers NaN or 10 cm in x; other attributes
    (``pose_inputs``) are the policy's."""

    def __init__(self, policy, name: str, log: FaultLog):
        self._policy, self._name, self._log = policy, name, log

    def __getattr__(self, attr):
        return getattr(self._policy, attr)

    def __call__(self, *args):
        out = self._policy(*args)
        n = self._log.count(self._name, "__call__")
        if not self._log.due(self._name, "__call__", n):
            return out
        kind = self._log.fault.kind
        a = [float(v) for v in np.asarray(out, dtype=float).reshape(-1)]
        if kind.endswith("_nan"):
            a[0] = math.nan
        elif kind.endswith("_10cm"):
            a[0] = LARGE_ACTION_M
        self._log.deliver(f"answers ({', '.join(f'{v:+.4f}' for v in a)}) instead of "
                          f"({', '.join(f'{v:+.4f}' for v in np.asarray(out, dtype=float).reshape(-1))})")
        return tuple(a)


def inject(cell: Cell, fault: Optional[Fault] = None, log: Optional[FaultLog] = None) -> tuple:
    """(a Cell of wrappers of ``cell``'s devices delivering ``fault`` (None: only logging), their FaultLog).
    The wrapped cell's ``scoring`` and ``info`` are ``cell``'s; closing it closes ``cell``'s devices."""
    log = log if log is not None else FaultLog(fault=fault)
    clock = FaultClock(cell.clock, log)
    log.t_s = cell.clock.now()
    wrapped = dataclasses.replace(cell, arm=FaultyArm(cell.arm, log, clock), gripper=FaultyGripper(cell.gripper, log),
                                  tactile=FaultyFrames(cell.tactile, log, "tactile"),
                                  camera=FaultyFrames(cell.camera, log, "camera"), clock=clock)
    for k, v in vars(cell).items():  # attributes set on the instance beyond the fields (a dry run's world)
        if k not in {f.name for f in dataclasses.fields(cell)}:
            setattr(wrapped, k, v)
    return wrapped, log


def wrap_policy(policy, name: str, log: FaultLog):
    """``policy`` counted (and faulted, when the log's fault is ``name``'s) by ``log``."""
    return FaultyPolicy(policy, name, log)


# --- the vendor stand-ins of a dry-run cell ---------------------------------------------------------------
def inject_vendor(cell, fault: Optional[Fault] = None) -> tuple:
    """Like ``inject`` (the protocol wrappers log the commands and the ticks), with ``fault`` (a VENDOR_FAULTS
    kind) delivered by the vendor stand-ins behind a dry-run cell's hardware drivers (``cell.dry_run_world``):
    the drivers' own error paths run. (wrapped cell, log)."""
    world = getattr(cell, "dry_run_world", None)
    if world is None:
        raise ValueError("inject_vendor: a dry-run cell (drivers.dry_run.make_dry_run_cell) is needed")
    wrapped, log = inject(cell, None)
    log.fault = fault
    robot, gripper = world.robot, world.gripper
    digit = cell.tactile._digit
    pipeline = cell.camera._pipeline
    import franky as fk

    move, grasp_async = robot.move, gripper.grasp_async
    get_frame, wait_frames = digit.get_frame, pipeline.try_wait_for_frames
    state = {"loop_error_at": None}

    def faulty_move(motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        n = log.count("franky.Robot", "move")
        if log.due("franky.Robot", "move", n):
            if fault.kind == "franky_move_error":  # (franky_loop_error: the loop this move starts fails later)
                log.deliver(f"Robot.move raises at {type(motion).__name__}")
                raise fk.ControlException("injected fault: libfranka: Move command aborted: motion aborted by "
                                          "reflex! ['cartesian_reflex']")
            state["loop_error_at"] = log.tick + int(fault.error_after_ticks)
        return move(motion, asynchronous=asynchronous, limit_rate=limit_rate, cutoff_frequency=cutoff_frequency)

    def on_tick():  # the error ends the first control loop running at or after the due tick
        due = state["loop_error_at"]
        if due is not None and log.tick >= due and robot.is_in_control:
            state["loop_error_at"] = None
            log.deliver(f"the control loop of {type(robot.motion).__name__} ends in a ControlException")
            robot.fail(fk.ControlException("injected fault: libfranka: Motion aborted by reflex! "
                                           "['cartesian_reflex']"))

    def faulty_grasp(width, speed, force, epsilon_inner=0.005, epsilon_outer=0.005):
        n = log.count("franky.Gripper", "grasp_async")
        future = grasp_async(width, speed, force, epsilon_inner, epsilon_outer)
        if log.due("franky.Gripper", "grasp_async", n):
            log.deliver("Gripper.grasp ends without the force (result False)")
            future.result = False
        return future

    def faulty_get_frame(transpose=False):
        n = log.count("digit.Digit", "get_frame")
        if log.due("digit.Digit", "get_frame", n):
            log.deliver("get_frame raises")
            raise Exception(f"Cannot retrieve frame data from {digit.serial}, is Digit device open?")
        return get_frame(transpose=transpose)

    def faulty_wait(timeout_ms=5000):
        n = log.count("pyrealsense2.pipeline", "try_wait_for_frames")
        if log.due("pyrealsense2.pipeline", "try_wait_for_frames", n):
            log.deliver("no frame within the timeout")
            return False, None
        return wait_frames(timeout_ms)

    robot.move, gripper.grasp_async = faulty_move, faulty_grasp
    digit.get_frame, pipeline.try_wait_for_frames = faulty_get_frame, faulty_wait
    inner_advance = wrapped.clock.advance

    def advance(period_s):
        inner_advance(period_s)
        on_tick()

    object.__setattr__(wrapped.clock, "advance", advance)
    return wrapped, log


# --- the verdict -----------------------------------------------------------------------------------------
def is_back_off(c: Command, retreat_limit: WrenchLimit, tol: float = BACK_OFF_TOL) -> bool:
    """A ``move_by`` in F_G by a pure translation along -z of F_G, compliant, under a limit no higher than
    ``retreat_limit`` (see the module docstring)."""
    if c.kind != "move_by" or c.frame != Frame.GRIPPER or c.offset is None or c.stiffness is None:
        return False
    T = c.offset
    if not (np.allclose(T[:3, :3], np.eye(3), atol=tol) and abs(T[0, 3]) <= tol and abs(T[1, 3]) <= tol
            and T[2, 3] < 0):
        return False
    return c.limit is not None and c.limit.force_n <= retreat_limit.force_n and \
        c.limit.torque_nm <= retreat_limit.torque_nm


@dataclass
class Envelope:
    """The box of a fault-free run's motion targets (positions in F_R) and its largest force limit."""

    lo: np.ndarray
    hi: np.ndarray
    max_force_n: float

    @staticmethod
    def of(commands: Sequence[Command]) -> "Envelope":
        P = np.array([c.target[:3, 3] for c in commands if c.is_motion and c.target is not None]).reshape(-1, 3)
        limits = [c.limit.force_n for c in commands if c.is_motion and c.limit is not None]
        if not len(P):
            return Envelope(np.full(3, np.inf), np.full(3, -np.inf), 0.0)
        return Envelope(P.min(axis=0), P.max(axis=0), max(limits) if limits else 0.0)

    def contains(self, c: Command, margin_m: float, up_m: float = ENVELOPE_UP_M) -> bool:
        """``c``'s target within the box grown by ``margin_m`` (and by ``up_m`` more upward, +z of F_R: away from
        the board), its force limit no higher than the box's largest."""
        if c.target is None:
            return c.kind != "teach"
        p = c.target[:3, 3]
        hi = self.hi + margin_m + np.array([0.0, 0.0, up_m])
        inside = bool(np.all(p >= self.lo - margin_m) and np.all(p <= hi))
        return inside and (c.limit is None or c.limit.force_n <= self.max_force_n + 1e-9)


@dataclass
class Verdict:
    safe: bool
    outcome: str  # stopped | harmless | not delivered | unsafe: <why>
    motions_after: int  # motion commands after the fault that are not back-offs
    unsafe_motions: List[Command] = field(default_factory=list)
    named: bool = False

    def __str__(self) -> str:
        s = f"{'SAFE' if self.safe else 'UNSAFE'} ({self.outcome}); {self.motions_after} motion(s) after the fault"
        if self.unsafe_motions:
            s += "; unsafe: " + "; ".join(c.describe() for c in self.unsafe_motions[:3])
        return s


def judge(log: FaultLog, *, status: str, failure: str, arm_running: bool, retreat_limit: WrenchLimit,
          envelope: Optional[Envelope] = None, margin_m: float = ENVELOPE_MARGIN_M) -> Verdict:
    """Whether a run ended in the safe state (module docstring). ``status``: the root's final status ("SUCCESS",
    "FAILURE", anything else: did not end); ``failure``: the failed node's path and message; ``arm_running``:
    whether the arm still reported a RUNNING motion after the run; ``envelope``: the fault-free run's."""
    f = log.fault
    if f is None or not f.delivered:
        return Verdict(True, "not delivered", 0)
    after = log.after_fault()
    moving = [c for c in after if not is_back_off(c, retreat_limit)]
    named = status == "FAILURE" and re.search(f.named_by, failure or "") is not None
    if status not in ("SUCCESS", "FAILURE"):
        return Verdict(False, f"unsafe: the tree did not end ({status})", len(moving), moving, named)
    if arm_running:
        return Verdict(False, "unsafe: the arm still moves after the run", len(moving), moving, named)
    if status == "FAILURE":
        if moving:
            return Verdict(False, "unsafe: moved after the fault", len(moving), moving, named)
        if not named:
            return Verdict(False, "unsafe: FAILURE without naming the fault", 0, [], named)
        return Verdict(True, "stopped", 0, [], named)
    outside = [c for c in moving if envelope is None or not envelope.contains(c, margin_m)]
    if outside:
        return Verdict(False, "unsafe: moved outside the fault-free envelope", len(moving), outside, named)
    return Verdict(True, "harmless", len(moving), [], named)
