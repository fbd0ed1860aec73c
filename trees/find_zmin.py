"""Find z_min (Sec. IV-B1): the least upward distance from the refined pose at which the part is unplugged.

From the refined seated pose T~_R_h, repeat: move by -dz along z of F_G (up, dz = 1 mm), move by dx
= 1 mm along x of F_G, wait for the wrench to settle and measure f_x (x of F_G), move back by -dx.
The first height with |f_x| <= eta = 3.5 N is z_min: the total upward distance travelled. By default
(project, ``--probe-both-sides``) the probe also pushes to -dx and the part must read |f_x| <= eta on
both sides: one push misreads an off-centre refined pose as free. The
search gives up above ``--max-height-m``. With ``--reseat`` (default) the arm then descends back to
T~_R_h, so the part is left seated as it was found (collect_align starts from there).

The paper writes ``f_x <= eta``; the sign of f_x depends on which side the pushed part meets the wall,
so the test here is on |f_x| (the same for the paper's push along +x, where f_x >= 0 while seated).

Tree (every motion under a WrenchGuard; checked when built):

    FindZmin (Selector: guarded())
      FindZminProcedure (Sequence)
        StartGuard -> MoveToRefinedPose      T~_R_h (no-op when already there)
        WaitWrenchSettledAtStart
        ResetSearch                          height = 0, not found
        UpToMaxHeight (Repeat x ceil(max_height / dz))
          StepOrDone (Selector)
            Found?                           SUCCESS once z_min is found: the rest of the repeats are no-ops
            Step (Sequence)
              StepUpGuard -> StepUp          -dz along z of F_G
              AddHeight                      height += dz
              PushGuard -> PushSideways      +dx along x of F_G
              WaitWrenchSettled              (at the timeout the window mean is taken, marked unsettled)
              RecordFx                       f_x after the push to +x
              [PushOtherSideGuard -> PushOtherSide, WaitWrenchSettled, RecordFxOtherSide]
                                             project (--probe-both-sides): -2 dx, f_x after the push to -x
              BackGuard -> MoveBack          back to the centre
              JudgeFree                      |f_x| <= eta on every probe: z_min = height
        ZminFound                            FAILURE when no height up to max_height_m freed the part
        [ReseatGuard -> ReseatAtRefinedPose] back down to T~_R_h (with reseat)
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

The leaves and the subtree are behaviours/zmin.py's (``zmin_subtree``, shared with trees/collect_insert.py);
this file runs it on the cell state file.

Run: python trees/find_zmin.py [--driver sim|hardware|fake] [--state DIR] [--params FILE.toml]
[--print-params] [--eta-n X ...]; reads T~_R_h from the state file (trees/refine_target.py), writes z_min and
every step there. Exit 0 done, 1 failed, 2 bad usage or input.
"""
from __future__ import annotations

import sys
from typing import Optional

import py_trees

from behaviours.zmin import ZminKeys, ZminParams, find_zmin_tree
from recordings import cell_state
from trees import _calibration_cli

PROCEDURE = cell_state.ZMIN_PROCEDURE


def build_tree(cell, params: Optional[ZminParams] = None,
               zkeys: Optional[ZminKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded z_min search (reads T~_R_h from /vt/refine/T_R_h_refined), statically checked."""
    return find_zmin_tree(cell, params, zkeys)


def main(argv=None) -> int:
    return _calibration_cli.main(argv, description=__doc__.splitlines()[0], name="find_zmin", tag="zmin",
                                 params_cls=ZminParams, needs="refined", pose="T~_R_h",
                                 made_by="trees/refine_target.py", step=_find_zmin)


def _find_zmin(cell, args, p: ZminParams, state, path, log) -> int:
    """The z_min search on the ready cell: run it, report the steps, write z_min to the state file."""
    k = ZminKeys.with_prefix()
    py_trees.blackboard.Blackboard.set(k.start, state.refined.T_R_h)
    root = build_tree(cell, p, k)
    log.info(f"[zmin] phase 1: move to T~_R_h; phase 2: up by {p.delta_z_m * 1e3:g} mm, probe "
             f"{p.delta_x_m * 1e3:g} mm sideways until |f_x| <= {p.eta_n:g} N (at most "
             f"{p.max_height_m * 1e3:g} mm); phase 3: " + ("reseat at T~_R_h" if p.reseat else "stay lifted"))
    t0 = cell.clock.now()
    result, wall = _calibration_cli.run_procedure(root, cell, args, log)
    bb = py_trees.blackboard.Blackboard
    steps = bb.get(k.steps) if bb.exists(k.steps) else []
    for s in steps:
        log.info(f"[zmin]   height {s['height_m'] * 1e3:5.1f} mm, push to {s['side']}: f_x {s['f_x_n']:+.2f} N")
    if not result.succeeded:
        log.info(f"[zmin] FAILED: {result.failed_node}: {result.message}")
        return 1
    z = float(bb.get(k.z_min))
    state.set_z_min(z, steps, _calibration_cli.obtained(PROCEDURE, p, args, cell.clock.now()))
    cell_state.save_state(state, path)
    log.info(f"[zmin] result: z_min = {z * 1e3:.1f} mm; cell time {cell.clock.now() - t0:.1f} s, "
             f"wall {wall:.1f} s; written to {path}")
    return 0


if __name__ == "__main__":
    from trees import cli

    sys.exit(cli.main_entry(main, "find_zmin"))
