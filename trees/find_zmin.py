"""Find z_min (Sec. IV-B1): the least upward distance from the refined pose at which the part is unplugged.

From the refined seated pose T~_R_h, repeat: move by -dz along z of F_G (up, dz = 1 mm), move by dx
= 1 mm along x of F_G, wait for the wrench to settle and measure f_x (x of F_G), move back by -dx.
The first height with |f_x| <= eta = 3.5 N is z_min: the total upward distance travelled. By default
(project, ``probe_both_sides``) the probe also pushes to -dx and the part must read |f_x| <= eta on
both sides: one push misreads an off-centre refined pose as free. The
search gives up above ``max_height_m``. With ``reseat`` (default) the arm then descends back to
T~_R_h, so the part is left seated as it was found (collect_align starts from there).

The paper writes ``f_x <= eta``; the sign of f_x depends on which side the pushed part meets the wall,
so the test here is on |f_x| (the same for the paper's push along +x, where f_x >= 0 while seated).

Tree (every motion under a WrenchGuard; checked when built):

    FindZmin (Selector: guarded())
      FindZminProcedure (Sequence)
        StartGuard -> MoveToRefinedPose      T~_R_h (no-op when already there)
        WaitWrenchSettled
        ResetSearch                          height = 0, not found
        UpToMaxHeight (Repeat x ceil(max_height / dz))
          StepOrDone (Selector)
            Found?                           SUCCESS once z_min is found: the rest of the repeats are no-ops
            Step (Sequence)
              StepUpGuard -> StepUp          -dz along z of F_G; height += dz
              PushGuard -> PushSideways      +dx along x of F_G
              WaitWrenchSettled              (at the timeout the window mean is taken, marked unsettled)
              RecordFx                       f_x after the push to +x
              [PushOtherSideGuard -> PushOtherSide, WaitWrenchSettled, RecordFxOtherSide]
                                             project (probe_both_sides): -2 dx, f_x after the push to -x
              BackGuard -> MoveBack          back to the centre
              JudgeFree                      |f_x| <= eta on every probe: z_min = height
        ZminFound                            FAILURE when no height up to max_height_m freed the part
        [ReseatGuard -> ReseatAtRefinedPose] back down to T~_R_h (with reseat)
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Optional

import py_trees
from py_trees.common import Status

from behaviours import params as bp
from behaviours.base import BadInput, Leaf, check_wrench
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy, MoveTo
from behaviours.retreat import guarded
from drivers import frames
from drivers.protocol import Frame, WrenchLimit
from trees.refine_target import SettleOrTimeout

PROCEDURE = "trees/find_zmin.py"

# --- the paper's numbers (Sec. IV-B1) -----------------------------------------------------------------
#: paper: upward step along -z of F_G, m.
DELTA_Z_M = 0.001
#: paper: sideways probe along x of F_G, m.
DELTA_X_M = 0.001
#: paper: the part is free when f_x <= eta, N.
ETA_N = 3.5

KEY_PREFIX = "/vt/zmin"

#: project: settling after the sideways probe (the sim's contact wrench chatters ~1 N peak to peak at a
#: few N of load; see trees/refine_target.py).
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
    #: project (not in the paper): probe both sides (+dx, then -dx) and call the part free when |f_x| <= eta
    #: on both. With one push, a refined pose off-centre by e toward -x presses the wall by only
    #: dx - clearance - e: at e = 0.26 mm (the refinement's error, seed 0) the seated part read 2.9 N
    #: < eta at 1 mm height. False: the paper's single push along +x.
    probe_both_sides: bool = True
    #: project: give up above this height (m); the NIST-board parts unplug within ~12 mm.
    max_height_m: float = 0.025
    #: project: descend back to T~_R_h after the search so the part is left seated.
    reseat: bool = True
    #: project: guard (and reflex) of every motion of the search; a seated part pushed 1 mm reads ~4-9 N.
    move_limit: WrenchLimit = WrenchLimit(force_n=25.0, torque_nm=2.5)
    #: project: speed scale of the steps and probes.
    speed_scale: float = 0.5
    #: project: speed scale of the re-seating descent.
    reseat_speed_scale: float = 0.2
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


# --- leaves (small, specific to this procedure) ---------------------------------------------------------
class ResetSearch(Leaf):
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


def build_tree(cell, params: Optional[ZminParams] = None,
               zkeys: Optional[ZminKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded z_min search (reads T~_R_h from /vt/refine/T_R_h_refined), statically checked."""
    p = params or ZminParams()
    root = guarded(zmin_subtree(cell, p, zkeys=zkeys), cell.arm, cell.clock, p.safety.retreat, name="FindZmin")
    return checked(root, p.safety.max_guard_limit)


def add_params_args(parser: argparse.ArgumentParser) -> None:
    d = ZminParams()
    g = parser.add_argument_group("z_min search (defaults are the paper's, max height the project's)")
    g.add_argument("--delta-z-m", type=float, default=d.delta_z_m, help=f"upward step, m (paper {d.delta_z_m})")
    g.add_argument("--delta-x-m", type=float, default=d.delta_x_m, help=f"sideways probe, m (paper {d.delta_x_m})")
    g.add_argument("--eta-n", type=float, default=d.eta_n, help=f"threshold on |f_x|, N (paper {d.eta_n})")
    g.add_argument("--max-height-m", type=float, default=d.max_height_m,
                   help=f"give up above this height, m (default {d.max_height_m})")
    g.add_argument("--no-reseat", action="store_true", help="leave the part lifted at z_min (default: reseat)")
    g.add_argument("--one-side", action="store_true", help="the paper's single push to +x (default: both sides)")


def params_from_args(args: argparse.Namespace) -> ZminParams:
    return replace(ZminParams(), delta_z_m=args.delta_z_m, delta_x_m=args.delta_x_m, eta_n=args.eta_n,
                   max_height_m=args.max_height_m, reseat=not args.no_reseat,
                   probe_both_sides=not args.one_side)


def main(argv=None) -> int:
    from trees._calibration_cli import main as calibration_main

    return calibration_main(argv, description=__doc__.splitlines()[0], name="find_zmin", tag="zmin",
                            add_params_args=add_params_args, params_from_args=params_from_args,
                            needs="refined", pose="T~_R_h", made_by="trees/refine_target.py", step=_find_zmin)


def _find_zmin(cell, args, p: ZminParams, state, path) -> int:
    """The z_min search on the ready cell: run it, report the steps, write z_min to the state file."""
    from recordings import cell_state as cs
    from trees.teach import obtained, run_procedure

    k = ZminKeys.with_prefix()
    py_trees.blackboard.Blackboard.set(k.start, state.refined.T_R_h)
    root = build_tree(cell, p, k)
    print(f"[zmin] phase 1: move to T~_R_h; phase 2: up by {p.delta_z_m * 1e3:g} mm, probe "
          f"{p.delta_x_m * 1e3:g} mm sideways until |f_x| <= {p.eta_n:g} N (at most "
          f"{p.max_height_m * 1e3:g} mm); phase 3: " + ("reseat at T~_R_h" if p.reseat else "stay lifted"))
    t0 = cell.clock.now()
    result, wall = run_procedure(root, cell, args)
    bb = py_trees.blackboard.Blackboard
    steps = bb.get(k.steps) if bb.exists(k.steps) else []
    for s in steps:
        print(f"[zmin]   height {s['height_m'] * 1e3:5.1f} mm, push to {s['side']}: f_x {s['f_x_n']:+.2f} N")
    if not result.succeeded:
        print(f"[zmin] FAILED: {result.failed_node}: {result.message}")
        return 1
    z = float(bb.get(k.z_min))
    state.set_z_min(z, steps, obtained(PROCEDURE, p, args, cell.clock.now()))
    cs.save_state(state, path)
    print(f"[zmin] result: z_min = {z * 1e3:.1f} mm; cell time {cell.clock.now() - t0:.1f} s, "
          f"wall {wall:.1f} s; written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
