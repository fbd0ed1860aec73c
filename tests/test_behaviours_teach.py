"""Tick-level tests of Teach."""
import numpy as np
import py_trees
from py_trees.common import Status

from behaviours import keys
from behaviours.teach import Teach
from drivers import frames
from drivers.fake import make_fake_cell

S, F = Status.SUCCESS, Status.FAILURE


def test_teach_stores_target():
    goal = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(np.pi)
    cell = make_fake_cell(arm=dict(teach_pose=goal))
    leaf = Teach("Teach", cell.arm)
    leaf.tick_once()
    assert leaf.status == S and cell.arm.count("teach") == 1
    np.testing.assert_allclose(py_trees.blackboard.Blackboard.get(keys.TARGET_T_R_H), goal)


def test_teach_bad_pose_is_failure():
    cell = make_fake_cell(arm=dict(teach_pose=np.full((4, 4), np.nan)))
    leaf = Teach("Teach", cell.arm)
    leaf.tick_once()
    assert leaf.status == F and "taught pose" in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.TARGET_T_R_H)
