"""Refine the taught target (Sec. IV-B1, Eq. 1): z-axis alignment, then the min-wrench grid search.

With the part seated and held, first align the z axis of T_R_h with the insertion direction (-z of
F_R: straight down, assumption 1: a top-down pose), keeping its yaw. Then lay the grid of Eq. (1)
around the aligned pose in F_h: 5 values of x and 5 of y in [-1, 1] mm and 4 of gamma (about the
insertion axis) in [-1, 1] deg. At each grid pose, move there holding the seated part (guarded),
wait for the wrench to settle and record |f| + |tau|; the argmin is T~_R_h. The arm ends at T~_R_h.
The whole grid of measurements goes into the cell state file, not only the winner.

Tree (every motion under a WrenchGuard; checked when built):

    RefineTarget (Selector: guarded())
      RefineTargetProcedure (Sequence)
        ZAxisAlign                      T_R_h -> T_R_h aligned (z straight down, same yaw, same TCP)
        PaperGrid (Sequence)
          LayOutGrid                    the 5 x 5 x 4 offsets T_delta = Trans(x, y, 0) Rot_z(gamma), in F_h
          ForEachGridPose (Repeat x 100)
            GridPose (Sequence)
              NextGridPose              goal = T_R_h_aligned @ T_delta[i]
              MeasureOrBlocked (Selector)
                GridPoseGuard -> MoveAndSettle (Sequence)   the part is in contact while held at the pose too
                  MoveToGridPose
                  WaitWrenchSettled     (at the timeout the window mean is taken, marked unsettled)
                Blocked (Sequence)      (project) the move or the settle was stopped on a force (a wedge):
                  GridMoveStoppedByForce?   the stop wrench is this pose's measurement, marked blocked
                  Relieve (Selector)
                    BackOff (Sequence)
                      WaitWrenchWithinLimit   the wrench back within the guard's limit
                      BackOffGuard -> MoveBackToLastGridPose   back to the last pose measured (guarded,
                                                               compliant: RefineParams.backoff_stiffness)
                    ReleaseAndRegrasp (Sequence)   (RefineParams.release_on_wedge) the wrench stays beyond
                                                   the limit: the part is squeezed between the walls and
                                                   the pads; it stays seated when let go
                      RegraspAllowed?             not right after max_consecutive_regrasps re-grasps in a
                                                  row (a wedge again: the grasp was not restored; a fault)
                      ReleaseSeatedPart           open the gripper
                      WaitWrenchWithinLimitReleased   (else a fault)
                      RegraspMoveGuard -> MoveOpenToGridCentre   fingers open, to the grid's centre
                      RegraspAtGridCentre         close at the paper's 70 N: the grasp as it was seated
                      NoteRegrasp                 this pose marked regrasped; backs off to the centre next
              RecordObjective           |f| + |tau| of the settled (or stop) wrench
          PickArgmin                    T~_R_h = the grid pose of least |f| + |tau|
        FitSeatedPose                   (project, default; --centre-estimate argmin: off) x and y of
                                        T~_R_h from the walls fitted to the grid poses' lateral forces,
                                        gamma where the mean torque about z of the poses pressing the
                                        long walls changes sign (behaviours/refine_fit.py)
        [FineGrid (Sequence)]           project, off by default (--fine-pass true): the same
                                        LayOutGrid / ForEachGridPose / PickArgmin over 5 x 5 poses
                                        around the paper grid's argmin at half its spacing; the
                                        argmin (or least-contact centre) over both grids
        FinalMoveGuard -> MoveToRefinedPose
        WaitWrenchSettledAtRefined
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

The leaves and the subtree are behaviours/refine.py's (``refinement_subtree``, shared with the per-grasp
refinement of trees/collect_insert.py); this file runs it on the cell state file.

Run: python trees/refine_target.py [--driver sim|hardware|fake] [--state DIR] [--params FILE.toml]
[--print-params] [--n-x N ...]; reads T_R_h from the state file (trees/teach.py), writes T~_R_h and the
whole grid there. Exit 0 done, 1 failed, 2 bad usage or input.
"""
from __future__ import annotations

import math
import sys
from typing import Optional

import numpy as np
import py_trees

from behaviours import keys
from behaviours.refine import RefineKeys, RefineParams, refine_target_tree
from drivers import frames
from recordings import cell_state
from trees import _calibration_cli

PROCEDURE = cell_state.REFINE_PROCEDURE


def build_tree(cell, params: Optional[RefineParams] = None,
               rkeys: Optional[RefineKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded refinement for ``cell`` (reads T_R_h from /vt/target/T_R_h), statically checked."""
    return refine_target_tree(cell, params, rkeys)


def report_grid(measurements: list, best: int, log) -> None:
    """The paper grid as one |f|+|tau| table per gamma (rows x, columns y), then the fine grid's extremes."""
    paper = [m for m in measurements if m.get("stage", "paper grid") == "paper grid"]
    for g in sorted({round(m["dgamma_rad"], 9) for m in paper}):
        sel = [m for m in paper if round(m["dgamma_rad"], 9) == g]
        xs, ys = sorted({round(m["dx_m"], 9) for m in sel}), sorted({round(m["dy_m"], 9) for m in sel})
        table = {(round(m["dx_m"], 9), round(m["dy_m"], 9)): m["value"] for m in sel}
        rows = "; ".join(" ".join(f"{table.get((x, y), math.nan):5.2f}" for y in ys) for x in xs)
        log.info(f"[refine]   paper grid, gamma {math.degrees(g):+.3f} deg, rows x {xs[0] * 1e3:+.1f}..{xs[-1] * 1e3:+.1f}"
                 f" mm, columns y: {rows}")
    for stage in sorted({m.get("stage", "paper grid") for m in measurements}):
        vals = np.array([m["value"] for m in measurements if m.get("stage", "paper grid") == stage])
        sel = [m for m in measurements if m.get("stage", "paper grid") == stage]
        blocked = sum(1 for m in sel if m.get("blocked", False))
        unsettled = sum(1 for m in sel if not m["settled"] and not m.get("blocked", False))
        log.info(f"[refine]   {stage}: {len(vals)} poses, |f|+|tau| min {vals.min():.3f}, median "
                 f"{np.median(vals):.3f}, max {vals.max():.3f}; {unsettled} not settled within the timeout (window "
                 f"mean taken); {blocked} blocked (the move stopped on a force: stop wrench recorded, backed off)")
    e = measurements[best]
    log.info(f"[refine]   argmin ({e.get('stage')}): x {e['dx_m'] * 1e3:+.3f} mm, y {e['dy_m'] * 1e3:+.3f} mm, gamma "
             f"{math.degrees(e['dgamma_rad']):+.3f} deg in F_h of the aligned T_R_h: {e['value']:.3f}")


def main(argv=None) -> int:
    return _calibration_cli.main(argv, description=__doc__.splitlines()[0], name="refine_target", tag="refine",
                                 params_cls=RefineParams, needs="taught", pose="T_R_h", made_by="trees/teach.py",
                                 step=_refine)


def _refine(cell, args, p: RefineParams, state, path, log) -> int:
    """The refinement on the ready cell: run it, report the grid, write T~_R_h to the state file."""
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, state.taught.T_R_h)
    root = build_tree(cell, p)
    log.info(f"[refine] phase 1: z-axis alignment; phase 2: grid of {p.n_x} x {p.n_y} x {p.n_gamma} = "
             f"{p.n_grid} poses in F_h (x, y in +-{p.xy_half_range_m * 1e3:g} mm, gamma in "
             f"+-{math.degrees(p.gamma_half_range_rad):g} deg)"
             + (f"; phase 3: fine grid of {p.fine_n_x} x {p.fine_n_y} x {p.fine_n_gamma} around its argmin"
                if p.fine_pass else "") + "; then move to the argmin of all")
    t0 = cell.clock.now()
    result, wall = _calibration_cli.run_procedure(root, cell, args, log)
    if not result.succeeded:
        log.info(f"[refine] FAILED: {result.failed_node}: {result.message}")
        return 1
    k = RefineKeys.with_prefix()
    bb = py_trees.blackboard.Blackboard
    T_ref, T_al, m, best = bb.get(k.result), bb.get(k.aligned), bb.get(k.measurements), bb.get(k.best)
    report_grid(m, best, log)
    state.set_refined(T_ref, T_al, m, best, _calibration_cli.obtained(PROCEDURE, p, args, cell.clock.now()))
    cell_state.save_state(state, path)
    d, a = frames.distance(state.taught.T_R_h, T_ref)
    log.info(f"[refine] wrench at T~_R_h: {bb.get(k.wrench)}")
    log.info(f"[refine] result: T~_R_h {_calibration_cli.fmt_pose(T_ref)} ({d * 1e3:.3f} mm, {math.degrees(a):.3f} "
             f"deg from T_R_h); cell time {cell.clock.now() - t0:.1f} s, wall {wall:.1f} s; written to {path}")
    return 0


if __name__ == "__main__":
    from trees import cli

    sys.exit(cli.main_entry(main, "refine_target"))
