"""Tick-level tests of behaviours/refine.py on the fake cell: the paper's grid, the z-axis alignment, the
argmin and the wrench fit, and a grid move stopped on a force (recorded blocked, backed off, or relieved by a
re-grasp; a fault when neither works)."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import py_trees
import pytest

from behaviours import keys
from behaviours.params import OPEN_WIDTH_M
from behaviours.refine import (FitSeatedPose, PickArgmin, RefineKeys, RefineParams, grid_offsets, offset_pose,
                               refine_target_tree, refinement_subtree, z_axis_aligned)
from behaviours.runner import run
from drivers import frames


def _blocked_grid_run(backoff_stiffness):
    """A 2-pose grid (x = -1, +1 mm) on the fake cell with a wall at x = +0.2 mm that pushes back (100 N/mm)
    only on a move toward it: the second move is stopped by its guard, then backs off to the first pose."""
    from behaviours.params import TICK_PERIOD_S
    from drivers.fake import make_fake_cell
    from drivers.protocol import MotionStatus, Wrench

    py_trees.blackboard.Blackboard.clear()
    cell = make_fake_cell(arm=dict(motion_ticks=1, max_step_m=0.1e-3))
    x0 = cell.arm.pose()[0, 3]

    def wall(arm):
        moving_in = arm.motion_state().status is MotionStatus.RUNNING and arm.calls[-1][1][0, 3] > arm.pose()[0, 3]
        pen = arm.pose()[0, 3] - (x0 + 0.2e-3)
        return Wrench([-1e5 * pen if moving_in and pen > 0 else 0.0, 0.0, 0.0], np.zeros(3))

    cell.arm.wrench_fn = wall
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, cell.arm.pose())
    p = RefineParams(n_x=2, n_y=1, n_gamma=1, centre_estimate="argmin",
                                   backoff_stiffness=backoff_stiffness)
    k = RefineKeys.with_prefix()
    r = run(refinement_subtree(cell, p, rkeys=k), cell.clock, arm=cell.arm, period_s=TICK_PERIOD_S,
            require_checked=False)
    return r, cell, py_trees.blackboard.Blackboard.get(k.measurements), x0


@pytest.mark.parametrize("stiffness", [RefineParams().backoff_stiffness, None])
def test_a_blocked_grid_move_backs_off_at_the_backoff_stiffness_and_the_grid_goes_on(stiffness):
    r, cell, grid, x0 = _blocked_grid_run(stiffness)
    assert r.succeeded, str(r)
    assert [m["blocked"] for m in grid] == [False, True]
    assert grid[1]["value"] > RefineParams().move_limit.force_n  # the stop wrench is recorded
    moves = [c for c in cell.arm.calls if c[0] == "move_to"]
    back = moves[2]  # grid pose 1, grid pose 2 (blocked), the back-off, the final move to T~_R_h
    assert back[1][0, 3] == pytest.approx(x0 - 1e-3) and back[4] == stiffness
    assert [m[4] for m in (moves[0], moves[1], moves[3])] == [None] * 3  # the grid moves stay stiff
    assert cell.arm.pose()[0, 3] == pytest.approx(x0 - 1e-3)  # the argmin: the unblocked pose


def test_grid_is_the_papers():
    g = grid_offsets(RefineParams())
    assert len(g) == 100 and len(set(g)) == 100
    xs, ys, gs = (sorted({p[i] for p in g}) for i in range(3))
    assert xs == pytest.approx([-1e-3, -0.5e-3, 0, 0.5e-3, 1e-3]) and ys == pytest.approx(xs)
    assert gs == pytest.approx(np.radians([-1, -1 / 3, 1 / 3, 1]))
    steps = [np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(g, g[1:]) if a[2] == b[2]]
    assert max(steps) == pytest.approx(0.5e-3)  # serpentine: neighbours are one grid step apart


def test_z_axis_alignment_of_a_tilted_pose():
    T = frames.translation(0.4, 0.1, 0.2) @ frames.rot_x(math.pi) @ frames.rot_z(0.3) @ frames.rot_x(0.02) \
        @ frames.rot_y(-0.015)
    A = z_axis_aligned(T)
    expected = frames.translation(0.4, 0.1, 0.2) @ frames.rot_x(math.pi) @ frames.rot_z(0.3)
    d, a = frames.distance(A, expected)
    assert d < 1e-12 and a < 4e-4  # the tilt removed, the yaw kept up to second order (0.02 * 0.015 rad)
    assert np.allclose(A[:3, 2], [0, 0, -1])


def _pick(measurements, **kw):
    k = RefineKeys.with_prefix()
    leaf = PickArgmin("Pick", k, **kw)
    bb = py_trees.blackboard.Blackboard
    bb.set(k.aligned, np.eye(4))
    bb.set(k.measurements, measurements)
    leaf.tick_once()
    assert leaf.status == py_trees.common.Status.SUCCESS, leaf.feedback_message
    return bb.get(k.result), bb.get(k.best)


def test_pick_argmin_and_least_contact_centre():
    m = [{"dx_m": x * 1e-3, "dy_m": 0.0, "dgamma_rad": 0.01, "value": v, "stage": "fine grid"}
         for x, v in [(-0.5, 2.0), (-0.25, 0.31), (0.0, 0.30), (0.25, 0.28), (0.5, 1.5)]]
    m.insert(0, {"dx_m": 0.0, "dy_m": 0.0, "dgamma_rad": 0.02, "value": 0.9, "stage": "paper grid"})
    T, best = _pick(m)
    assert best == 4 and T[0, 3] == pytest.approx(0.25e-3)
    T, best = _pick(m, centre_tolerance=0.1, stage="fine grid")
    assert best == 4 and T[0, 3] == pytest.approx(0.0) and T[1, 3] == pytest.approx(0.0)
    assert math.atan2(T[1, 0], T[0, 0]) == pytest.approx(0.01)  # gamma of the argmin


def _synthetic_grid(cx_m, cy_m, gamma_rad, k=6000.0):
    """The paper grid's measurements of a part seated at (cx, cy, gamma) in F_h: dead-zone lateral forces,
    friction of the x walls in the y force, and a torque about z only where a long (y) wall is pressed
    (the other poses carry a misleading constant -20 mN·m)."""
    m = []
    for dg in np.radians(np.linspace(-1.0, 1.0, 4)):
        for dx in np.linspace(-1e-3, 1e-3, 5):
            for dy in np.linspace(-1e-3, 1e-3, 5):
                ux, uy = dx - cx_m, dy - cy_m
                fx = k * np.sign(ux) * max(abs(ux) - 0.25e-3, 0.0)
                fy = k * np.sign(uy) * max(abs(uy) - 0.31e-3, 0.0) + 0.8 * abs(fx)
                tz = 0.03 * np.tanh((dg - gamma_rad) / np.radians(0.2)) if abs(fy) > 2.0 else -0.02
                m.append({"dx_m": dx, "dy_m": dy, "dgamma_rad": dg, "value": abs(fx) + abs(fy),
                          "force_n": [fx, fy, 0.0], "torque_nm": [0.0, 0.0, tz], "stage": "paper grid"})
    return m


def test_fit_seated_pose_takes_x_y_from_the_walls_and_gamma_from_the_long_wall_presses():
    k = RefineKeys.with_prefix()
    p = RefineParams()
    leaf = FitSeatedPose("Fit", k, yaw_wall_axis=p.yaw_wall_axis,
                                       yaw_wall_force_min_n=p.yaw_wall_force_min_n,
                                       other_axis_max_n=p.wall_fit_other_axis_max_n)
    m = _synthetic_grid(0.27e-3, -0.15e-3, np.radians(0.4))
    bb = py_trees.blackboard.Blackboard
    bb.set(k.aligned, np.eye(4))
    bb.set(k.measurements, m)
    bb.set(k.best, int(np.argmin([e["value"] for e in m])))
    leaf.tick_once()
    assert leaf.status == py_trees.common.Status.SUCCESS, leaf.feedback_message
    T = bb.get(k.result)
    assert T[0, 3] == pytest.approx(0.27e-3, abs=0.05e-3) and T[1, 3] == pytest.approx(-0.15e-3, abs=0.05e-3)
    assert math.degrees(math.atan2(T[1, 0], T[0, 0])) == pytest.approx(0.4, abs=0.15)
    assert all(bb.get(k.wall_fit)[a]["used"] for a in ("x", "y", "gamma"))


def _refine_on_fake(wrench_fn, p: RefineParams):
    """refine_target_tree on the fake cell from DEFAULT_START_POSE with ``wrench_fn`` as its wrench: (result, cell,
    the grid's measurements, the argmin's index)."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell

    cell = make_fake_cell(arm=dict(start_pose=DEFAULT_START_POSE, motion_ticks=2, wrench_fn=wrench_fn))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, DEFAULT_START_POSE)
    r = run(refine_target_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    k = RefineKeys.with_prefix()
    return r, cell, py_trees.blackboard.Blackboard.get(k.measurements), py_trees.blackboard.Blackboard.get(k.best)


def test_a_grid_move_stopped_on_a_force_is_recorded_blocked_and_the_arm_backs_off():
    """Tick level, fake cell: the seated part wedges at one grid pose (x = +1 mm, y = -1 mm, first gamma);
    the reflex stops that move, the stop wrench is its measurement (marked blocked), the arm moves back to
    the last pose measured, and the grid goes on to the argmin; the argmin is never the blocked pose."""
    from drivers.fake import DEFAULT_START_POSE
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()
    limit = p.move_limit.force_n

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        dx, dy = float(e[0, 3]), float(e[1, 3])
        f = [4000.0 * (dx - 0.5e-3), 3000.0 * dy, 0.0]  # a bowl around x = +0.5 mm
        if dx > 0.9e-3 and dy < -0.9e-3 and arm.motion_state().status.value == "running":
            f[0] = 2 * limit  # wedged on the way there
        return Wrench(f, [0.0, 0.0, 0.0])

    r, cell, m, best = _refine_on_fake(wrench, p)
    assert r.succeeded, str(r)
    assert len(m) == p.n_grid
    blocked = [i for i, e in enumerate(m) if e["blocked"]]
    assert blocked and all(m[i]["dx_m"] > 0.9e-3 and m[i]["dy_m"] < -0.9e-3 for i in blocked)
    assert all(m[i]["value"] > limit and not m[i]["settled"] for i in blocked)
    # after each blocked pose the next motion is the move back to the pose measured before it
    moves = [c for c in cell.arm.calls if c[0] == "move_to"]
    i = blocked[0]
    prev = T0 @ offset_pose(m[i - 1]["dx_m"], m[i - 1]["dy_m"], m[i - 1]["dgamma_rad"])
    back = [c[1] for c in moves if np.allclose(c[1], prev, atol=1e-12)]
    assert len(back) >= 2  # reached once when measured, once on the way back
    assert best not in blocked and m[best]["dx_m"] == pytest.approx(0.5e-3)


def test_a_force_spike_while_the_arm_holds_a_grid_pose_is_caught_and_the_pose_recorded_blocked():
    """Tick level, fake cell: the move to one grid pose (x = +1 mm, y = -1 mm, first gamma) ends normally, then,
    while the arm holds it to settle, the wrench jumps beyond the guard's limit for a few readings (a seated part
    that pops): the guard over move and settle stops the arm, the spike is that pose's measurement (blocked, not
    settled), the arm backs off to the last pose measured and the grid goes on; the argmin is never that pose."""
    from drivers.fake import DEFAULT_START_POSE
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()
    limit = p.move_limit.force_n
    spike = {"held": 0, "readings": 0}  # readings at that pose while held; of them, the spike's

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        dx, dy = float(e[0, 3]), float(e[1, 3])
        f = [4000.0 * (dx - 0.5e-3), 3000.0 * dy, 0.0]  # a bowl around x = +0.5 mm
        held = arm.motion_state().status.value != "running"
        if dx > 0.9e-3 and dy < -0.9e-3 and held:
            spike["held"] += 1
            if spike["held"] > 10 and spike["readings"] < 3:  # well into the settle, after the move ended
                spike["readings"] += 1
                f[2] = 2 * limit
        return Wrench(f, [0.0, 0.0, 0.0])

    r, _, m, best = _refine_on_fake(wrench, p)
    assert r.succeeded, str(r)
    assert spike["readings"] > 0  # the spike came while the pose was held
    assert len(m) == p.n_grid
    blocked = [i for i, e in enumerate(m) if e["blocked"]]
    assert len(blocked) == 1 and m[blocked[0]]["dx_m"] > 0.9e-3 and m[blocked[0]]["dy_m"] < -0.9e-3
    assert m[blocked[0]]["force_n"][2] == pytest.approx(2 * limit) and not m[blocked[0]]["settled"]
    assert best != blocked[0] and m[best]["dx_m"] == pytest.approx(0.5e-3)


def test_a_blocked_grid_pose_that_cannot_back_off_is_a_fault():
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()

    def wrench(arm):  # wedged for good past x = +0.9 mm, y = -0.9 mm
        e = frames.inv(T0) @ arm.pose()
        stuck = e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3
        return Wrench([2 * p.move_limit.force_n if stuck else 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2, wrench_fn=wrench))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    assert not r.succeeded
    assert "WaitWrenchWithinLimit" in (r.failed_node or "") + r.message, str(r)
    assert cell.arm.motion_state().status.value != "running"


def test_a_wedge_the_grasp_holds_is_relieved_by_releasing_and_regrasping_at_the_grid_centre():
    """Tick level, fake cell: at one grid pose the part wedges and stays pressed beyond the limit while the
    fingers hold it (the squeeze is between the walls and the pads), and lets go once they open: the tree
    releases the part, moves the open fingers to the grid's centre, closes at 70 N there, and the grid
    completes; that pose is recorded blocked and regrasped. With release_on_wedge off it is a fault."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()
    limit = p.move_limit.force_n
    wedged = {"on": False}

    def cell_and_wrench():
        cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2))

        def wrench(arm):
            e = frames.inv(T0) @ arm.pose()
            if e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3 and cell.gripper.is_holding():
                wedged["on"] = True
            if wedged["on"] and not cell.gripper.is_holding():
                wedged["on"] = False
            return Wrench([2 * limit if wedged["on"] else 4000.0 * (e[0, 3] - 0.5e-3), 0.0, 0.0], [0.0, 0.0, 0.0])

        cell.arm.wrench_fn = wrench
        cell.gripper.grasp(p.grasp_force_n)  # the part seated and held
        for _ in range(cell.gripper.action_ticks):
            cell.clock.advance(1e-3)
        wedged["on"] = False
        return cell

    bb = py_trees.blackboard.Blackboard
    cell = cell_and_wrench()
    bb.clear()
    bb.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=400_000)
    assert r.succeeded, str(r)
    m = bb.get(RefineKeys.with_prefix().measurements)
    assert len(m) == p.n_grid
    regrasped = [i for i, e in enumerate(m) if e["regrasped"]]
    assert regrasped and all(m[i]["blocked"] and m[i]["dx_m"] > 0.9e-3 for i in regrasped)
    g = cell.gripper.calls
    assert g.count(("open", OPEN_WIDTH_M)) == len(regrasped)
    assert g[-1] == ("grasp", p.grasp_force_n) and cell.gripper.is_holding()
    # each release is followed by a move to the grid's centre (no grid pose is there: gamma is never 0)
    centre = bb.get(RefineKeys.with_prefix().aligned)
    moves = [c[1] for c in cell.arm.calls if c[0] == "move_to"]
    assert sum(np.allclose(T, centre, atol=1e-12) for T in moves) == len(regrasped)

    cell = cell_and_wrench()
    bb.clear()
    bb.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target_tree(cell, dataclasses.replace(p, release_on_wedge=False)), cell.clock, arm=cell.arm,
            max_ticks=400_000)
    assert not r.succeeded and "WaitWrenchWithinLimit" in (r.failed_node or "") + r.message, str(r)
    assert ("open", OPEN_WIDTH_M) not in cell.gripper.calls


def test_a_blocked_grid_pose_backs_off_once_the_stop_wrench_has_decayed():
    """The move is stopped on a wedge force that lingers 50 ms after the stop (a guard under the same limit
    would trip on it at once): the back-off waits for the wrench to come within the limit, then moves back,
    and the grid completes."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()
    limit = p.move_limit.force_n
    wedge = {"t": None}

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        now = arm.clock.now()
        if e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3 and wedge["t"] is None:
            wedge["t"] = now
        if wedge["t"] is not None and now - wedge["t"] < 0.05:
            return Wrench([2 * limit, 0.0, 0.0], [0.0, 0.0, 0.0])
        return Wrench([4000.0 * (e[0, 3] - 0.5e-3), 0.0, 0.0], [0.0, 0.0, 0.0])

    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=4, wrench_fn=wrench))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    assert r.succeeded, str(r)
    m = py_trees.blackboard.Blackboard.get(RefineKeys.with_prefix().measurements)
    assert sum(e["blocked"] for e in m) == 1 and len(m) == p.n_grid


def test_a_wedge_again_right_after_a_regrasp_ends_the_refinement_as_a_fault():
    """Tick level, fake cell: the part wedges at one grid pose, and the pose after it wedges too however it is
    held (the re-grasp did not restore the grasp): one release and re-grasp, then the refinement fails at
    RegraspAllowed? before it opens the gripper again or moves on to another grid pose."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = RefineParams()
    limit = p.move_limit.force_n
    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2))
    state = {"wedged_at": None}

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        if e[0, 3] > 0.9e-3 and cell.gripper.is_holding() and state["wedged_at"] is None:
            state["wedged_at"] = cell.clock.now()
        wedged = state["wedged_at"] is not None and cell.gripper.is_holding()
        return Wrench([2 * limit if wedged else 4000.0 * (e[0, 3] - 0.5e-3), 0.0, 0.0], [0.0, 0.0, 0.0])

    cell.arm.wrench_fn = wrench
    cell.gripper.grasp(p.grasp_force_n)
    for _ in range(cell.gripper.action_ticks):
        cell.clock.advance(1e-3)
    bb = py_trees.blackboard.Blackboard
    bb.clear()
    bb.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=400_000)
    assert not r.succeeded and "RegraspAllowed?" in (r.failed_node or "") + r.message, str(r)
    m = bb.get(RefineKeys.with_prefix().measurements)
    assert [e["regrasped"] for e in m][-1:] == [True] and sum(e["regrasped"] for e in m) == 1
    assert cell.gripper.calls.count(("open", OPEN_WIDTH_M)) == 1
    with pytest.raises(ValueError, match="max_consecutive_regrasps"):
        RefineParams(max_consecutive_regrasps=0)
