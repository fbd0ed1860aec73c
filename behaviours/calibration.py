"""The sim calibration: teach, refine and find z_min on one simulated cell, the cell state written once.

The procedures that need a calibrated sim cell (trees/execute_insert.py, trees/evaluate.py, trees/pipeline.py)
compute it on first use with the same trees as trees/teach.py, trees/refine_target.py and trees/find_zmin.py
(``teach_tree``, ``refine_target_tree``, ``find_zmin_tree``) and cache it in the cell state file. The target
is taught at ``recordings.cell_state.SIM_TEACH_GRASP`` unless told otherwise, and that grasp is recorded in
the state (``recordings.cell_state.teach_grasp_of`` reads it back).
"""
from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Optional

import py_trees

from recordings import cell_state

from . import keys
from .refine import RefineKeys, RefineParams, refine_target_tree
from .runner import run
from .teach import TeachParams, teach_tree
from .zmin import ZminKeys, ZminParams, find_zmin_tree

#: Who asks for the calibration, recorded with the teach (as the procedure that computed it).
CALIBRATING_PROCEDURE = "trees/execute_insert.py"
#: The shipped checkpoints' folder, whose cell state says how their labels' target was refined.
SHIPPED_CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "models" / "checkpoints"


class CalibrationFailed(RuntimeError):
    """A calibration tree failed on the sim (the message names the step and its cause)."""


def calibrate_sim(path: Path, seed: int, print_fn=print, teach_grasp: Optional[tuple] = None,
                  refine_params: Optional[RefineParams] = None) -> cell_state.CellState:
    """Teach (at ``teach_grasp``, default ``SIM_TEACH_GRASP``), refine (``refine_params``, default
    RefineParams()) and find z_min on one sim cell; write the cell state to ``path``."""
    from drivers.sim import make_sim_cell

    g = tuple(teach_grasp) if teach_grasp is not None else cell_state.SIM_TEACH_GRASP
    bb = py_trees.blackboard.Blackboard
    cell = make_sim_cell(seed=seed, initial_grasp=g)

    def obtained(procedure, parameters):
        return cell_state.obtained_now(procedure, parameters, driver="sim", seed=seed, cell_time_s=cell.clock.now())

    try:
        st = cell_state.CellState(cell=cell.name)

        def run_one(root, what):
            t0 = time.perf_counter()
            r = run(root, cell.clock, arm=cell.arm, max_ticks=500_000, print_fn=print_fn)
            print_fn(f"[insert]   {what}: {r}; wall {time.perf_counter() - t0:.1f} s")
            r.raise_if_interrupted()  # Ctrl-C / SIGTERM: Interrupted, not a failed calibration (nothing saved)
            if not r.succeeded:
                raise CalibrationFailed(f"calibration step {what} at the sim teach grasp {g} failed: {r}")

        bb.clear()
        tp = TeachParams()
        run_one(teach_tree(cell, tp), "teach (trees/teach.py tree)")
        st.set_taught(bb.get(keys.TARGET_T_R_H),
                      obtained(cell_state.TEACH_PROCEDURE,
                               {"params": tp, "sim_initial_grasp": list(g), "by": CALIBRATING_PROCEDURE}))
        rp = refine_params if refine_params is not None else RefineParams()
        run_one(refine_target_tree(cell, rp), "refine (trees/refine_target.py tree)")
        k = RefineKeys.with_prefix()
        T_ref = bb.get(k.result)
        st.set_refined(T_ref, bb.get(k.aligned), bb.get(k.measurements), bb.get(k.best),
                       obtained(cell_state.REFINE_PROCEDURE, rp))
        zk = ZminKeys.with_prefix()
        bb.set(zk.start, T_ref)
        zp = ZminParams()
        run_one(find_zmin_tree(cell, zp, zk), "z_min (trees/find_zmin.py tree)")
        st.set_z_min(float(bb.get(zk.z_min)), bb.get(zk.steps), obtained(cell_state.ZMIN_PROCEDURE, zp))
        cell_state.save_state(st, path)
        return st
    finally:
        cell.close()
        bb.clear()


def calibration_refine_params(checkpoint_dir: Optional[str]) -> Optional[RefineParams]:
    """The refinement settings of the cell state shipped with the checkpoints in ``checkpoint_dir`` (default
    models/checkpoints), so that a first-use sim calibration reproduces the target their labels are relative
    to; None (the defaults) when the folder ships no state. A state from before ``centre_estimate`` existed
    was refined by the argmin of Eq. (1)."""
    from models.ship import CELL_STATE

    shipped = Path(checkpoint_dir or SHIPPED_CHECKPOINT_DIR) / CELL_STATE
    if not shipped.is_file():
        return None
    st = cell_state.load_state(shipped)
    params = st.refined.obtained.parameters if st.refined is not None else {}
    estimate = params.get("centre_estimate", "argmin") if isinstance(params, dict) else "argmin"
    return replace(RefineParams(), centre_estimate=estimate)


def ensure_sim_state(state_dir: Optional[str], print_fn=print, calibration_seed: int = 0,
                     teach_grasp: Optional[tuple] = None, refine_params: Optional[RefineParams] = None):
    """The sim's cell state (T~_R_h, z_min) and its path: loaded when complete, else computed once (refined
    with ``refine_params``, default RefineParams()) and cached."""
    d = Path(state_dir) if state_dir else cell_state.default_state_dir("sim")
    path = cell_state.state_path(d)
    st = cell_state.load_or_new(path, "sim")
    if st.taught is None or st.refined is None or st.z_min is None:
        g = tuple(teach_grasp) if teach_grasp is not None else cell_state.SIM_TEACH_GRASP
        print_fn(f"[insert] phase 0: no complete cell state in {path}: computing it once (teach at the sim grasp "
                 f"{g}, refine, z_min; calibration seed {calibration_seed}); cached for later runs")
        st = calibrate_sim(path, calibration_seed, print_fn, g, refine_params)
    print_fn(f"[insert] phase 0: cell state {path}: T~_R_h refined {st.refined.obtained.utc}, "
             f"z_min {st.z_min.z_min_m * 1e3:.1f} mm, taught at sim grasp {cell_state.teach_grasp_of(st)}")
    return st, path
