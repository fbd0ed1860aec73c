"""Teach: the one human input (Sec. IV-B1) -- the operator's approximate inserted grasp pose T_R_h.

The operator free-drives the arm with the pre-grasped part and inserts it top-down (hardware), or the
simulated operator seats the held part and reports its pose with an error (sim: uniform +-1 mm in
x/y, +-1 deg tilt and yaw). The pose goes into the cell state file (``recordings/<cell>/cell_state.json``,
or ``--state DIR``); teaching again clears the refinement and z_min derived from an older teach.

Tree (every motion under a WrenchGuard; checked when built):

    Teach (Selector: guarded())
      TeachProcedure (Sequence)
        TareInFreeAir          tare the wrench with the part in hand, clear of contact
        Teach                  arm.teach() -> /vt/target/T_R_h
        HoldGuard -> HoldTaughtPose   resume control at the pose the operator left (zero move, guarded)
        WaitWrenchSettled      the residual wrench at the taught pose (reported)
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

This module also holds the small command-line and state-file helpers that the calibration trees
(teach, refine_target, find_zmin) share: ``--state DIR``, provenance, running and reporting.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

import numpy as np
import py_trees

from behaviours import keys, params as bp
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy
from behaviours.retreat import guarded
from behaviours.runner import RunResult, run
from behaviours.sensing import TareWrench, WaitWrenchSettled
from behaviours.teach import Teach
from drivers import frames
from drivers.protocol import Frame, WrenchLimit
from recordings import cell_state as cs

PROCEDURE = "trees/teach.py"


@dataclass(frozen=True)
class TeachParams:
    """Parameters of the teach procedure (project values: the paper gives none here)."""

    #: project: guard of the zero move that takes over the pose the operator left; the operator's
    #: push may leave a few N in the contact.
    hold_limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    #: project: when the wrench at the taught pose counts as settled.
    settle: bp.SettleParams = field(default_factory=bp.SettleParams)
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)


def build_tree(cell, params: Optional[TeachParams] = None) -> py_trees.behaviour.Behaviour:
    """The guarded teach procedure for ``cell``, statically checked."""
    p = params or TeachParams()
    arm = cell.arm
    hold = MoveBy("HoldTaughtPose", arm, p.hold_limit, offset=np.eye(4), frame=Frame.GRIPPER)
    procedure = py_trees.composites.Sequence("TeachProcedure", memory=True, children=[
        TareWrench("TareInFreeAir", arm),
        Teach("Teach", arm, key=keys.TARGET_T_R_H),
        WrenchGuard("HoldGuard", hold, arm, p.hold_limit),
        WaitWrenchSettled("WaitWrenchSettled", arm, cell.clock, settle=p.settle, key=keys.WRENCH),
    ])
    root = guarded(procedure, arm, cell.clock, p.safety.retreat, name="Teach")
    return checked(root, p.safety.max_guard_limit)


# --- helpers shared by the calibration trees -------------------------------------------------------
def add_state_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("--state", metavar="DIR", default=None,
                        help="folder of the cell state file (default recordings/<cell name>/)")
    return parser


def state_file(args: argparse.Namespace, cell) -> Path:
    d = Path(args.state) if args.state else cs.default_state_dir(cell.name)
    return cs.state_path(d)


def jsonable(v: Any) -> Any:
    """Parameters as JSON: dataclasses to dicts, inf/nan to strings, numpy to lists."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.floating, np.integer)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return repr(v)


def obtained(procedure: str, params_obj: Any, args: argparse.Namespace, cell_time_s: float) -> cs.Obtained:
    from recordings.versions import software_versions

    return cs.Obtained(procedure=procedure, parameters=jsonable(params_obj), driver=args.driver,
                       seed=args.seed if args.driver == "sim" else None, cell_time_s=float(cell_time_s),
                       software=software_versions())


def run_procedure(root, cell, args: argparse.Namespace) -> tuple[RunResult, float]:
    """Run ``root`` on ``cell`` with the common options (the cell stays open); (result, wall s)."""
    t0 = time.perf_counter()
    result = run(root, cell.clock, period_s=args.period, max_ticks=args.max_ticks, arm=cell.arm,
                 show_tree_every=args.show_tree, render_svg=args.render_tree)
    wall = time.perf_counter() - t0
    print(f"{root.name}: {result}; wall time {wall:.1f} s")
    return result, wall


def fmt_pose(T: np.ndarray) -> str:
    p = T[:3, 3] * 1e3
    rv = np.degrees(frames.rotvec(T))
    return (f"p=({p[0]:+.3f}, {p[1]:+.3f}, {p[2]:+.3f}) mm, "
            f"rotvec=({rv[0]:+.3f}, {rv[1]:+.3f}, {rv[2]:+.3f}) deg")


def _fake_cell():
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell

    return make_fake_cell(arm=dict(teach_pose=DEFAULT_START_POSE))


def main(argv=None) -> int:
    from trees import cli

    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    add_state_args(parser)
    args = parser.parse_args(argv)
    params = TeachParams()
    cell = cli.make_cell(args, fake_factory=_fake_cell)
    try:
        path = state_file(args, cell)
        try:
            state = cs.load_or_new(path, cell.name)
        except cs.CellStateError as e:
            print(f"teach: {e}", file=sys.stderr)
            return 2
        print(f"[teach] cell {cell.name!r} ({args.driver}); state file {path}")
        print("[teach] phase 1: tare in free air, take the operator's inserted pose, hold it (guarded)")
        root = build_tree(cell, params)
        result, _ = run_procedure(root, cell, args)
        if not result.succeeded:
            print(f"[teach] FAILED: {result.failed_node}: {result.message}")
            return 1
        T = py_trees.blackboard.Blackboard.get(keys.TARGET_T_R_H)
        w = py_trees.blackboard.Blackboard.get(keys.WRENCH)
        state.set_taught(T, obtained(PROCEDURE, params, args, cell.clock.now()))
        cs.save_state(state, path)
        print(f"[teach] wrench at the taught pose: {w}")
        print(f"[teach] result: T_R_h {fmt_pose(T)}; written to {path}")
        return 0
    finally:
        cell.close()


if __name__ == "__main__":
    sys.exit(main())
