"""Guards and the safe retreat on the pybullet cell: a guarded descent onto the board, and one on a frozen wrench."""
from __future__ import annotations

import numpy as np
import py_trees
import pytest

from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy
from behaviours.params import MAX_GUARD_LIMIT, RetreatParams
from behaviours.retreat import guarded
from behaviours.runner import run
from drivers import faults, frames
from drivers.protocol import Frame, MotionStatus, WrenchLimit

pytest.importorskip("pybullet")
from drivers.sim import make_sim_cell  # noqa: E402

#: 3 mm off the opening: the plug's tip lands on the receptacle's rim.
OFF_OPENING_GRASP = (0.003, -0.005, 0.0)


def _descent_tree(cell, limit: WrenchLimit):
    descend = MoveBy("DescendOntoBoard", cell.arm, limit, offset=frames.translation(z_m=0.06),
                     frame=Frame.GRIPPER, speed_scale=0.2)
    procedure = py_trees.composites.Sequence("Descent", memory=True,
                                             children=[WrenchGuard("DescentGuard", descend, cell.arm, limit)])
    return checked(guarded(procedure, cell.arm, cell.clock, RetreatParams()), MAX_GUARD_LIMIT)


def test_guarded_descent_stops_in_the_crossing_cycle_and_ends_safe_above_the_board():
    cell = make_sim_cell(seed=21, initial_grasp=OFF_OPENING_GRASP)
    world = cell.info["world"]
    limit = WrenchLimit(10.0, 1.0)
    cycles = []  # (reading, arm motion status) after each 1 kHz step
    world.add_monitor(lambda: cycles.append((cell.arm.wrench(), cell.arm.motion_state().status)))
    root = _descent_tree(cell, limit)
    result = run(root, cell.clock, period_s=0.01, max_ticks=3000, arm=cell.arm, print_fn=lambda s: None)

    crossing = next(i for i, (w, _) in enumerate(cycles) if limit.exceeded_by(w))
    stopped = next(i for i, (_, s) in enumerate(cycles) if s is MotionStatus.STOPPED_BY_REFLEX)
    assert stopped == crossing  # the arm stopped in the control cycle where the limit was crossed
    assert result.status == py_trees.common.Status.FAILURE  # the procedure failed ...
    assert "DescentGuard" in (result.failed_node or "") or "DescendOntoBoard" in (result.failed_node or "")
    # ... and ended in the safe state: retreated up, not moving, not touching anything.
    assert cell.arm.motion_state().status is not MotionStatus.RUNNING
    T_end = cell.arm.pose()
    cell.clock.advance(0.2)
    assert np.linalg.norm(cell.arm.pose()[:3, 3] - T_end[:3, 3]) < 1e-4  # holding still
    assert cell.scoring.insertion_depth_m() < -RetreatParams().distance_m + 0.005  # tip well above the face
    assert cell.arm.wrench().force_norm_n < 1.0


def test_a_frozen_wrench_stops_the_guarded_descent_in_the_air():
    """The sim's readings carry the physics step that measured them: a stream frozen mid-descent (the fault
    repeats one reading, its stamp included) trips the guard on its age, long before the board."""
    cell = make_sim_cell(seed=21, initial_grasp=OFF_OPENING_GRASP)
    w, log = faults.inject(cell, faults.Fault("wrench_stale", 5))
    result = run(_descent_tree(w, WrenchLimit(10.0, 1.0)), w.clock, period_s=0.01, max_ticks=3000, arm=w.arm,
                 print_fn=lambda s: None)
    assert result.status == py_trees.common.Status.FAILURE and log.fault.delivered
    assert result.failed_node.endswith("Descent/DescentGuard") and "wrench not updated" in result.message
    assert cell.arm.motion_state().status is MotionStatus.STOPPED  # the guard stopped the descent
    assert cell.scoring.peak_contact_force_n() == 0.0  # nothing was touched
