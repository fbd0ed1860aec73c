"""Teach: the one human input (Sec. IV-B1) -- the operator's approximate inserted grasp pose T_R_h.

The operator free-drives the arm with the pre-grasped part and inserts it top-down (hardware), or the
simulated operator seats the held part and reports its pose with an error (sim: uniform +-1 mm in
x/y, +-1 deg tilt and yaw). The pose goes into the cell state file (``recordings/<cell>/cell_state.json``,
or ``--state DIR``); teaching again clears the refinement and z_min derived from an older teach.

Tree (every motion under a WrenchGuard; checked when built; behaviours/teach.py):

    Teach (Selector: guarded())
      TeachProcedure (Sequence)
        TareInFreeAir          tare the wrench with the part in hand, clear of contact
        Teach                  arm.teach() -> /vt/target/T_R_h
        HoldGuard -> HoldTaughtPose   resume control at the pose the operator left (zero move, guarded)
        WaitWrenchSettled      the residual wrench at the taught pose (reported)
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

Run: python trees/teach.py [--driver sim|hardware|fake] [--state DIR]; exit 0 done, 1 failed, 2 bad input.
"""
from __future__ import annotations

import argparse
import sys
from typing import Optional

import py_trees

from behaviours import keys
from behaviours.teach import TeachParams, teach_tree
from recordings import cell_state
from trees import _calibration_cli, cli, params_cli

PROCEDURE = cell_state.TEACH_PROCEDURE


def build_tree(cell, params: Optional[TeachParams] = None) -> py_trees.behaviour.Behaviour:
    """The guarded teach procedure for ``cell``, statically checked."""
    return teach_tree(cell, params)


def _fake_cell():
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell

    return make_fake_cell(arm=dict(teach_pose=DEFAULT_START_POSE))


def main(argv=None) -> int:
    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    _calibration_cli.add_state_args(parser)
    args = parser.parse_args(argv)
    params = TeachParams()
    if args.state:  # before the operator teaches: a file there would fail the save afterwards
        cli.check_output(args.state, "--state", folder=True)
    cell = cli.make_cell(args, fake_factory=_fake_cell)
    try:
        path = _calibration_cli.state_file(args, cell)
        try:
            state = cell_state.load_or_new(path, cell.name)
        except cell_state.CellStateError as e:
            print(f"teach: {e}", file=sys.stderr)
            return 2
        log = params_cli.setup_logging("teach", path.parent)
        log.info(f"[teach] cell {cell.name!r} ({args.driver}); state file {path}")
        log.info("[teach] phase 1: tare in free air, take the operator's inserted pose, hold it (guarded)")
        root = build_tree(cell, params)
        result, _ = _calibration_cli.run_procedure(root, cell, args, log)
        if not result.succeeded:
            log.info(f"[teach] FAILED: {result.failed_node}: {result.message}")
            return 1
        T = py_trees.blackboard.Blackboard.get(keys.TARGET_T_R_H)
        w = py_trees.blackboard.Blackboard.get(keys.WRENCH)
        state.set_taught(T, _calibration_cli.obtained(PROCEDURE, params, args, cell.clock.now()))
        cell_state.save_state(state, path)
        log.info(f"[teach] wrench at the taught pose: {w}")
        log.info(f"[teach] result: T_R_h {_calibration_cli.fmt_pose(T)}; written to {path}")
        return 0
    finally:
        cell.close()


if __name__ == "__main__":
    sys.exit(cli.main_entry(main, "teach"))
