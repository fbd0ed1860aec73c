"""The z_min search (Sec. IV-B1) as a subtree: from the refined seated pose T~_R_h, step up by dz along -z
of F_G and probe sideways by dx along x of F_G until |f_x| <= eta; z_min is the height climbed.

``zmin_subtree`` builds the search (not guarded, not checked) for any tree that needs z_min, e.g.
trees/find_zmin.py and the per-grasp calibration of trees/collect_insert.py; ``find_zmin_tree`` is the
guarded, statically checked tree that trees/find_zmin.py runs (and the sim calibration,
behaviours/calibration.py). The test is on |f_x|: the sign of f_x depends on which wall the pushed part meets.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import py_trees
from py_trees.common import Status

from drivers import frames
from drivers.protocol import Frame, WrenchLimit

from . import params as bp
from .base import BadInput, Leaf, check_wrench
from .guard_check import checked
from .guards import WrenchGuard
from .motion import MoveBy, MoveTo
from .retreat import guarded
from .sensing import SettleOrTimeout

# --- the paper's numbers (Sec. IV-B1) -----------------------------------------------------------------
#: paper: upward step along -z of F_G, m.
DELTA_Z_M = 0.001
#: paper: sideways probe along x of F_G, m.
DELTA_X_M = 0.001
#: paper: the part is free when f_x <= eta, N.
ETA_N = 3.5

KEY_PREFIX = "/vt/zmin"

#: project: settling after the sideways probe (in contact the wrench chatters: the refinement's settling,
#: behaviours/refine.REFINE_SETTLE).
ZMIN_SETTLE = bp.SettleParams(window_s=0.3, force_tol_n=1.5, torque_tol_nm=0.05, timeout_s=1.0)


@dataclass(frozen=True)
class ZminParams:
    """Parameters of the z_min search: the paper's (cited) and the project's."""

    #: paper: upward step dz along -z of F_G (m).
    delta_z_m: float = DELTA_Z_M
    #: paper: sideways probe dx along x of F_G (m).
    delta_x_m: float = DELTA_X_M
    #: paper: threshold eta on |f_x| (N).
    eta_n: float = ETA_N
    #: project: probe both sides (+dx, then -dx) and call the part free when |f_x| <= eta on both; False: the
    #: paper's single push along +x. With one push, a refined pose off-centre by e toward -x presses the wall
    #: by only dx - clearance - e, and a seated part can read under eta.
    probe_both_sides: bool = True
    #: project: give up above this height (m); above the unplug heights of the NIST-board parts.
    max_height_m: float = 0.025
    #: project: descend back to T~_R_h after the search so the part is left seated.
    reseat: bool = True
    #: project: guard (and reflex) of every motion of the search; well above what a seated part pushed by dx
    #: reads.
    move_limit: WrenchLimit = WrenchLimit(force_n=25.0, torque_nm=2.5)
    #: project: speed scale of the steps and probes.
    speed_scale: float = 0.5
    #: project: speed scale of the re-seating descent.
    reseat_speed_scale: float = 0.2
    #: project: when the wrench after a probe counts as settled (window, tolerances, timeout).
    settle: bp.SettleParams = ZMIN_SETTLE
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def __post_init__(self):
        for k in ("delta_z_m", "delta_x_m", "eta_n", "max_height_m"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"ZminParams.{k}: expected a positive number, got {v!r}")
        if self.max_height_m < self.delta_z_m:
            raise ValueError(f"ZminParams.max_height_m ({self.max_height_m}) is below one step ({self.delta_z_m})")

    @property
    def max_steps(self) -> int:
        return int(math.ceil(self.max_height_m / self.delta_z_m - 1e-9))


@dataclass(frozen=True)
class ZminKeys:
    """The blackboard keys of one z_min search subtree."""

    start: str  # T~_R_h (read)
    height: str  # height climbed so far (m)
    found: str  # bool
    z_min: str  # m (written when found)
    steps: str  # list of {height_m, side, f_x_n, settled}
    wrench: str
    settled: str

    @staticmethod
    def with_prefix(prefix: str = KEY_PREFIX, start: str = "/vt/refine/T_R_h_refined") -> "ZminKeys":
        return ZminKeys(start=start, height=f"{prefix}/height_m", found=f"{prefix}/found", z_min=f"{prefix}/z_min_m",
                        steps=f"{prefix}/steps", wrench=f"{prefix}/wrench", settled=f"{prefix}/settled")


# --- leaves -------------------------------------------------------------------------------------------
class ResetSearch(Leaf):
    """Start the search: height 0, not found, no step recorded."""

    def __init__(self, name: str, k: ZminKeys):
        super().__init__(name)
        self.k = k
        self.writes(k.height, k.found, k.steps)

    def step(self) -> Status:
        self.write(self.k.height, 0.0)
        self.write(self.k.found, False)
        self.write(self.k.steps, [])
        self.feedback_message = "height 0, searching"
        return Status.SUCCESS


class Found(Leaf):
    """SUCCESS when z_min has been found, else FAILURE (a condition)."""

    def __init__(self, name: str, k: ZminKeys):
        super().__init__(name)
        self.k = k
        self.reads(k.found)

    def step(self) -> Status:
        found = bool(self.read(self.k.found))
        self.feedback_message = "found" if found else "not yet"
        return Status.SUCCESS if found else Status.FAILURE


class AddHeight(Leaf):
    """height += dz (after the step up succeeded)."""

    def __init__(self, name: str, k: ZminKeys, delta_z_m: float):
        super().__init__(name)
        self.k, self.delta_z_m = k, delta_z_m
        self.writes(k.height)

    def step(self) -> Status:
        h = (round(float(self.read(self.k.height)) / self.delta_z_m) + 1) * self.delta_z_m  # n steps, no drift
        self.write(self.k.height, h)
        self.feedback_message = f"height {h * 1e3:.2f} mm"
        return Status.SUCCESS


class RecordFx(Leaf):
    """Record (height, side, f_x) of the settled wrench after the push to ``side``."""

    def __init__(self, name: str, k: ZminKeys, side: str):
        super().__init__(name)
        self.k, self.side = k, side
        self.reads(k.wrench, k.height, k.settled)
        self.writes(k.steps)

    def step(self) -> Status:
        w = check_wrench(self.read(self.k.wrench), f"blackboard key {self.k.wrench}")
        h, fx = float(self.read(self.k.height)), float(w.force_n[0])
        steps = list(self.read(self.k.steps))
        steps.append({"height_m": h, "side": self.side, "f_x_n": fx, "settled": bool(self.read(self.k.settled))})
        self.write(self.k.steps, steps)
        self.feedback_message = f"f_x = {fx:+.2f} N after the push to {self.side} at {h * 1e3:.1f} mm"
        return Status.SUCCESS


class JudgeFree(Leaf):
    """|f_x| <= eta on every probe of this height: the part is free, z_min = height."""

    def __init__(self, name: str, k: ZminKeys, eta_n: float):
        super().__init__(name)
        self.k, self.eta_n = k, eta_n
        self.reads(k.height, k.steps)
        self.writes(k.found, k.z_min)

    def step(self) -> Status:
        h = float(self.read(self.k.height))
        here = [abs(s["f_x_n"]) for s in self.read(self.k.steps) if abs(s["height_m"] - h) < 1e-9]
        if not here:
            raise BadInput(f"no f_x recorded at {h * 1e3:.1f} mm")
        if max(here) <= self.eta_n:
            self.write(self.k.found, True)
            self.write(self.k.z_min, h)
            self.feedback_message = f"max |f_x| = {max(here):.2f} N <= {self.eta_n:g} N at {h * 1e3:.1f} mm: z_min"
        else:
            self.feedback_message = f"max |f_x| = {max(here):.2f} N > {self.eta_n:g} N at {h * 1e3:.1f} mm: still held"
        return Status.SUCCESS


class ZminFound(Leaf):
    """SUCCESS with z_min found; FAILURE naming the last f_x when the search reached its ceiling."""

    def __init__(self, name: str, k: ZminKeys, max_height_m: float):
        super().__init__(name)
        self.k, self.max_height_m = k, max_height_m
        self.reads(k.found, k.steps, k.z_min)

    def step(self) -> Status:
        if self.read(self.k.found):
            self.feedback_message = f"z_min = {float(self.read(self.k.z_min)) * 1e3:.1f} mm"
            return Status.SUCCESS
        steps = self.read(self.k.steps)
        last = f"; last |f_x| {abs(steps[-1]['f_x_n']):.2f} N" if steps else ""
        self.feedback_message = f"the part was not free up to {self.max_height_m * 1e3:.1f} mm{last}"
        return Status.FAILURE


def zmin_subtree(cell, params: Optional[ZminParams] = None, *, zkeys: Optional[ZminKeys] = None,
                 name: str = "FindZminProcedure") -> py_trees.behaviour.Behaviour:
    """The z_min search as a Sequence (the caller wraps it in guarded() and checked())."""
    p = params or ZminParams()
    k = zkeys or ZminKeys.with_prefix()
    arm, clock, lim, s = cell.arm, cell.clock, p.move_limit, p.speed_scale
    def guard(gname, leaf):
        return WrenchGuard(gname, leaf, arm, lim)

    def push(gname, lname, dx):
        return guard(gname, MoveBy(lname, arm, lim, offset=frames.translation(x_m=dx), frame=Frame.GRIPPER,
                                   speed_scale=s))

    def settle():
        return SettleOrTimeout("WaitWrenchSettled", arm, clock, settle=p.settle, key=k.wrench, flag_key=k.settled)

    probes = [push("PushGuard", "PushSideways", p.delta_x_m), settle(), RecordFx("RecordFx", k, "+x")]
    if p.probe_both_sides:
        probes += [push("PushOtherSideGuard", "PushOtherSide", -2 * p.delta_x_m), settle(),
                   RecordFx("RecordFxOtherSide", k, "-x"), push("BackGuard", "MoveBack", p.delta_x_m)]
    else:
        probes += [push("BackGuard", "MoveBack", -p.delta_x_m)]
    step = py_trees.composites.Sequence("Step", memory=True, children=[
        guard("StepUpGuard", MoveBy("StepUp", arm, lim, offset=frames.translation(z_m=-p.delta_z_m),
                                    frame=Frame.GRIPPER, speed_scale=s)),
        AddHeight("AddHeight", k, p.delta_z_m),
        *probes,
        JudgeFree("JudgeFree", k, p.eta_n),
    ])
    children = [
        guard("StartGuard", MoveTo("MoveToRefinedPose", arm, lim, target_key=k.start, speed_scale=s)),
        SettleOrTimeout("WaitWrenchSettledAtStart", arm, clock, settle=p.settle, key=k.wrench, flag_key=k.settled),
        ResetSearch("ResetSearch", k),
        py_trees.decorators.Repeat("UpToMaxHeight", num_success=p.max_steps, child=py_trees.composites.Selector(
            "StepOrDone", memory=True, children=[Found("Found?", k), step])),
        ZminFound("ZminFound", k, p.max_height_m),
    ]
    if p.reseat:
        children.append(guard("ReseatGuard", MoveTo("ReseatAtRefinedPose", arm, lim, target_key=k.start,
                                                     speed_scale=p.reseat_speed_scale)))
    return py_trees.composites.Sequence(name, memory=True, children=children)


def find_zmin_tree(cell, params: Optional[ZminParams] = None,
                   zkeys: Optional[ZminKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded z_min search (reads T~_R_h from ``zkeys.start``, default /vt/refine/T_R_h_refined),
    statically checked: FindZmin (Selector: guarded()) over FindZminProcedure."""
    p = params or ZminParams()
    root = guarded(zmin_subtree(cell, p, zkeys=zkeys), cell.arm, cell.clock, p.safety.retreat, name="FindZmin")
    return checked(root, p.safety.max_guard_limit)
