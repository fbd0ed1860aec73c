"""Tick-level tests of behaviours/zmin.py on the fake cell: the search steps up until the sideways probes
read |f_x| <= eta on both sides (or the paper's one side), records every probe, reseats, and fails naming the
last f_x when no height frees the part."""
from __future__ import annotations

import dataclasses

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours.runner import run
from behaviours.zmin import AddHeight, JudgeFree, ZminKeys, ZminParams, find_zmin_tree
from drivers import frames
from drivers.fake import DEFAULT_START_POSE, make_fake_cell
from drivers.protocol import Wrench

T0 = DEFAULT_START_POSE
#: The fake part is held by the receptacle's walls below this height above T0 (m).
FREE_ABOVE_M = 2.5e-3
WALL_N_PER_M = 8000.0


def _cell(free_above_m: float = FREE_ABOVE_M, offset_m: float = 0.0):
    """A fake cell whose part, while below ``free_above_m``, meets a wall on each side of the seated pose
    (pushed by dx it reads f_x = -k (dx - offset)); above it, nothing."""
    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        height, dx = -float(e[2, 3]), float(e[0, 3])
        held = height < free_above_m - 1e-9
        return Wrench([-WALL_N_PER_M * (dx - offset_m) if held else 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    return make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2, wrench_fn=wrench))


def _search(cell, p: ZminParams):
    k = ZminKeys.with_prefix()
    py_trees.blackboard.Blackboard.set(k.start, T0)
    r = run(find_zmin_tree(cell, p, k), cell.clock, arm=cell.arm, max_ticks=100_000)
    bb = py_trees.blackboard.Blackboard
    return r, k, bb.get(k.steps), (bb.get(k.z_min) if bb.exists(k.z_min) else None)


def test_zmin_is_the_first_height_free_on_both_sides_and_the_part_is_reseated():
    cell = _cell()
    r, k, steps, z = _search(cell, ZminParams())
    assert r.succeeded, str(r)
    assert z == pytest.approx(0.003)
    assert [s["side"] for s in steps] == ["+x", "-x"] * 3
    assert [s["height_m"] for s in steps] == pytest.approx([0.001, 0.001, 0.002, 0.002, 0.003, 0.003])
    assert all(abs(s["f_x_n"]) > ZminParams().eta_n for s in steps[:4])
    assert all(abs(s["f_x_n"]) <= ZminParams().eta_n for s in steps[4:])
    assert np.allclose(cell.arm.pose(), T0, atol=1e-9)  # reseated at T~_R_h


def test_one_push_misreads_an_off_centre_pose_as_free_where_both_sides_do_not():
    """The refined pose 0.6 mm off toward -x: a push to +x presses the wall by only 0.4 mm (3.2 N < eta)."""
    r, _, steps, z = _search(_cell(offset_m=0.6e-3), dataclasses.replace(ZminParams(), probe_both_sides=False))
    assert r.succeeded and z == pytest.approx(0.001) and [s["side"] for s in steps] == ["+x"]
    r, _, steps, z = _search(_cell(offset_m=0.6e-3), ZminParams())
    assert r.succeeded and z == pytest.approx(0.003)


def test_without_reseat_the_arm_stays_at_z_min():
    cell = _cell()
    r, _, _, z = _search(cell, dataclasses.replace(ZminParams(), reseat=False))
    assert r.succeeded
    assert np.allclose(cell.arm.pose(), T0 @ frames.translation(z_m=-z), atol=1e-9)


def test_a_part_not_free_up_to_the_ceiling_fails_naming_the_last_f_x():
    r, _, steps, z = _search(_cell(free_above_m=1.0), dataclasses.replace(ZminParams(), max_height_m=0.004))
    assert not r.succeeded and z is None
    assert "not free up to 4.0 mm" in (r.failed_node or "") + r.message, str(r)
    assert len(steps) == 8


def test_add_height_counts_steps_without_drift(tick):
    k = ZminKeys.with_prefix()
    cell = make_fake_cell()
    py_trees.blackboard.Blackboard.set(k.height, 0.0)
    leaf = AddHeight("AddHeight", k, 0.001)
    tick(leaf, cell.clock, 25)
    assert py_trees.blackboard.Blackboard.get(k.height) == 25 * 0.001


def test_judge_free_without_a_probe_at_this_height_fails_naming_it(tick):
    k = ZminKeys.with_prefix()
    cell = make_fake_cell()
    py_trees.blackboard.Blackboard.set(k.height, 0.002)
    py_trees.blackboard.Blackboard.set(k.steps, [{"height_m": 0.001, "side": "+x", "f_x_n": 0.1, "settled": True}])
    leaf = JudgeFree("JudgeFree", k, 3.5)
    assert tick(leaf, cell.clock, 1) == [Status.FAILURE]
    assert "no f_x recorded at 2.0 mm" in leaf.feedback_message


def test_params_refuse_a_ceiling_below_one_step():
    with pytest.raises(ValueError, match="max_height_m"):
        ZminParams(max_height_m=0.0005)
