"""The insertion collection's plan: the grasp grid and its order, the poses of a grasp, the label, the via points."""
import dataclasses
import math

import numpy as np
import pytest

from behaviours.base import BadInput
from behaviours.insert_plan import (PlannedPose, grasp_grid, grasp_order, label_action, levels, pose_plan,
                                    unplug_pose, via_at_height)
from behaviours.policies import gripper_in_h
from drivers import frames
from trees.collect_insert import InsertCollectionParams


def test_grasp_grid_and_order_are_the_papers_and_seeded():
    p = InsertCollectionParams()
    grid = grasp_grid(p)
    assert len(grid) == 125
    xs, zs, bs = (sorted({g[i] for g in grid}) for i in range(3))
    assert np.allclose(xs, np.linspace(-0.003, 0.003, 5)) and np.allclose(zs, np.linspace(-0.008, -0.002, 5))
    assert np.allclose(bs, np.linspace(-math.pi / 15, math.pi / 15, 5))
    assert grid[0] == (xs[0], zs[0], bs[0]) and grid[1] == (xs[0], zs[0], bs[1])  # x slowest, beta fastest
    order = grasp_order(3, p)
    assert sorted(order) == list(range(125)) and order == grasp_order(3, p) and order != grasp_order(4, p)


def test_one_level_is_the_middle_of_the_range():
    assert list(levels((0.0, 0.004), 1)) == [0.002] and list(levels((0.0, 0.004), 3)) == [0.0, 0.002, 0.004]


def test_pose_plan_is_high_to_low_with_rotations_bounded_by_height():
    p = InsertCollectionParams()
    plan = pose_plan(1, 17, p)
    assert len(plan) == 375 and [q.index for q in plan] == list(range(375))
    assert plan == pose_plan(1, 17, p) and plan != pose_plan(1, 18, p)
    assert len({q.translation for q in plan}) == 125
    hs = [q.height_m for q in plan]
    assert hs == sorted(hs, reverse=True) and max(hs) == pytest.approx(0.005) and min(hs) == 0.0
    assert all(-0.005 - 1e-12 <= q.x_m <= 0.005 + 1e-12 and -0.005 - 1e-12 <= q.y_m <= 0.005 + 1e-12 for q in plan)
    for i in range(0, 375, 3):
        a, b, c = plan[i:i + 3]
        assert a.translation == b.translation == c.translation and a.rotation_rad == 0.0
        bound = (a.height_m / 0.005) * math.pi / 15 + 1e-12
        assert -bound <= b.rotation_rad <= 0.0 <= c.rotation_rad <= bound
    assert max(abs(q.rotation_rad) for q in plan if q.height_m == 0.0) == 0.0  # none rotated on the lowest layer
    assert max(abs(q.rotation_rad) for q in plan) > 0.8 * math.pi / 15  # the top layer spans the range
    few = pose_plan(1, 17, dataclasses.replace(p, poses_per_grasp=9))
    assert len(few) == 9 and len({q.translation for q in few}) == 3
    assert [q.height_m for q in few] == sorted([q.height_m for q in few], reverse=True)


def test_label_is_the_action_back_to_t_unplug():
    T_h = frames.translation(0.5, 0.0, 0.05) @ frames.rot_x(math.pi)
    T_unplug = frames.translation(z_m=0.012) @ T_h @ frames.grasp_offset(0.001, -0.004, 0.1)
    q = PlannedPose(0, 0, 0.003, -0.002, 0.004, -0.05)
    T = q.T_R_G(T_unplug)
    dx, dy, db = label_action(T_h, T, T_unplug)
    assert (dx, dy) == pytest.approx((-0.003, 0.002), abs=1e-12) and db == pytest.approx(0.05, abs=1e-9)
    beta, x, y = gripper_in_h(T_h, T)
    assert beta == pytest.approx(0.1 - 0.05, abs=1e-9)
    assert np.allclose(q.offset(), [0.003, -0.002, 0.004, -0.05])


def test_a_move_goes_across_at_the_higher_height_and_never_below_its_ends():
    low = frames.translation(0.5, 0.0, 0.10) @ frames.rot_x(math.pi)
    high = frames.translation(0.52, 0.01, 0.11) @ frames.rot_x(math.pi)
    via_down = via_at_height(low, high)  # going down: across at the start's height first
    assert via_down[2, 3] == pytest.approx(0.11) and np.allclose(via_down[:2, 3], low[:2, 3])
    assert np.allclose(via_at_height(high, low), high)  # going up: straight to the goal


def test_unplug_pose_is_straight_up_from_where_the_part_sits():
    T_unplug = frames.translation(0.5, 0.0, 0.112) @ frames.rot_x(math.pi)
    T_now = frames.translation(0.5003, -0.0002, 0.1) @ frames.rot_x(math.pi) @ frames.rot_y(0.1)
    T = unplug_pose(T_now, T_unplug, 0.005)
    assert T[2, 3] == pytest.approx(0.117) and np.allclose(T[:2, 3], T_now[:2, 3])
    assert np.allclose(T[:3, :3], T_now[:3, :3])
    with pytest.raises(BadInput, match="arm pose"):
        unplug_pose(np.eye(3), T_unplug, 0.005)
