"""Tick-level tests of QueryPiTac and QueryPiVis with stand-in policies."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys
from behaviours.policies import (ConstantTactilePolicy, ProportionalVisualPolicy, QueryPiTac, QueryPiVis,
                                 TactilePolicy, VisualPolicy, gripper_from_goal, gripper_in_h, pose_inputs_of,
                                 reads_goal_xy)
from drivers import frames
from drivers.fake import make_fake_cell

S, F = Status.SUCCESS, Status.FAILURE
IMG = np.zeros((4, 4, 3), np.uint8)


def once(leaf):
    leaf.tick_once()
    return leaf.status


def test_stand_ins_satisfy_protocols():
    assert isinstance(ConstantTactilePolicy(), TactilePolicy)
    assert isinstance(ProportionalVisualPolicy(), VisualPolicy)


def test_query_pi_tac_writes_grasp(put):
    pol = ConstantTactilePolicy(0.001, -0.004, 0.05)
    leaf = QueryPiTac("PiTac", pol)
    assert once(leaf) == F and keys.TACTILE_IMAGE in leaf.feedback_message and pol.calls == 0
    put(keys.TACTILE_IMAGE, IMG)
    assert once(leaf) == S and pol.calls == 1
    assert py_trees.blackboard.Blackboard.get(keys.PI_TAC_GRASP) == (0.001, -0.004, 0.05)


@pytest.mark.parametrize("policy, words", [
    (lambda img: (np.nan, 0.0, 0.0), "NaN"),
    (lambda img: (0.0, 0.0), "3 numbers"),
    (lambda img: 1 / 0, "ZeroDivisionError"),
])
def test_query_pi_tac_bad_policy_output(put, policy, words):
    put(keys.TACTILE_IMAGE, IMG)
    leaf = QueryPiTac("PiTac", policy)
    assert once(leaf) == F and words in leaf.feedback_message and "pi_tac" in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.PI_TAC_GRASP)


def test_query_pi_tac_empty_image(put):
    put(keys.TACTILE_IMAGE, np.zeros((0, 4, 3), np.uint8))
    leaf = QueryPiTac("PiTac", ConstantTactilePolicy())
    assert once(leaf) == F and "empty" in leaf.feedback_message


def test_gripper_in_h():
    T_R_h = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(np.pi)
    T_h_G = frames.translation(0.002, -0.003, 0.0) @ frames.rot_y(0.1)
    beta, x, y = gripper_in_h(T_R_h, T_R_h @ T_h_G)
    assert (beta, x, y) == pytest.approx((0.1, 0.002, -0.003))


def test_gripper_from_goal_is_the_offset_in_f_r_and_the_beta_difference():
    T_R_h = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(np.pi) @ frames.rot_z(0.3)
    goal = T_R_h @ frames.rot_y(0.05) @ frames.translation(z_m=-0.02)  # tilted and raised, as Algorithm 1's
    T_R_G = frames.translation(0.002, -0.001, 0.0) @ goal @ frames.rot_y(0.02)
    beta, x, y = gripper_from_goal(T_R_h, goal, T_R_G)
    assert (beta, x, y) == pytest.approx((0.02, 0.002, -0.001))


def test_query_pi_vis_feeds_the_pose_relative_to_the_goal_and_writes_action(put):
    cell = make_fake_cell()
    T_R_G = cell.arm.pose()
    goal = frames.translation(-0.002, -0.001, 0.0) @ T_R_G  # gripper at (2, 1) mm from its goal in F_R
    seen = []

    def policy(img, g):
        seen.append(g)
        return (-0.001, 0.0005, 0.0)

    put(keys.CAMERA_IMAGE, IMG)
    leaf = QueryPiVis("PiVis", policy, cell.arm)
    assert once(leaf) == F and keys.TARGET_T_R_H in leaf.feedback_message
    put(keys.TARGET_T_R_H, T_R_G)
    assert once(leaf) == F and keys.GOAL_T_R_G in leaf.feedback_message
    put(keys.GOAL_T_R_G, goal)
    assert once(leaf) == S
    assert seen[0] == pytest.approx((0.0, 0.002, 0.001))
    assert py_trees.blackboard.Blackboard.get(keys.PI_VIS_ACTION) == (-0.001, 0.0005, 0.0)


def test_query_pi_vis_passes_a_policy_the_pose_inputs_it_names(put):
    """A pi_vis that reads the image and beta only (the paper's Vision Only model: ``pose_inputs`` ("beta",)) gets
    beta alone; one without the attribute all three (beta, x, y), as Algorithm 1's."""
    cell = make_fake_cell()
    T_R_G = cell.arm.pose()
    goal = T_R_G @ frames.rot_y(-0.03) @ frames.translation(0.002, 0.001, 0.0)
    put(keys.CAMERA_IMAGE, IMG)
    put(keys.TARGET_T_R_H, T_R_G)
    put(keys.GOAL_T_R_G, goal)
    full = gripper_from_goal(T_R_G, goal, T_R_G)
    for names, expected in ((("beta",), full[:1]), (("y", "beta"), (full[2], full[0])), ((), ())):
        seen = []

        def policy(img, g):
            seen.append(tuple(g))
            return (0.0, 0.0, 0.0)

        policy.pose_inputs = names
        assert pose_inputs_of(policy) == names and reads_goal_xy(policy) == bool({"x", "y"} & set(names))
        assert once(QueryPiVis("PiVis", policy, cell.arm)) == S
        assert seen == [pytest.approx(expected)]
    assert pose_inputs_of(lambda img, g: (0, 0, 0)) == ("beta", "x", "y")
    bad = ProportionalVisualPolicy()
    bad.pose_inputs = ("z",)
    with pytest.raises(ValueError, match="pose_inputs"):
        QueryPiVis("PiVis", bad, cell.arm)
    with pytest.raises(ValueError, match="pose_inputs"):
        ProportionalVisualPolicy(pose_inputs=("beta", "beta"))


def test_the_pose_free_stand_in_has_no_x_y_to_servo():
    blind = ProportionalVisualPolicy(0.5, pose_inputs=("beta",))
    assert blind(IMG, (0.1,)) == pytest.approx((0.0, 0.0, -0.05)) and not reads_goal_xy(blind)
    assert ProportionalVisualPolicy(0.5)(IMG, (0.1, 0.002, -0.004)) == pytest.approx((-0.001, 0.002, -0.05))


def test_query_pi_vis_bad_target_pose(put):
    cell = make_fake_cell()
    put(keys.CAMERA_IMAGE, IMG)
    put(keys.TARGET_T_R_H, np.full((4, 4), np.inf))
    leaf = QueryPiVis("PiVis", ProportionalVisualPolicy(), cell.arm)
    assert once(leaf) == F and keys.TARGET_T_R_H in leaf.feedback_message and "NaN or inf" in leaf.feedback_message
