"""Tick-level tests of the motion leaves (MoveTo, MoveBy, StopArm) on the fake arm; Algorithm 1's descent
along the insertion axis is tested in test_behaviours_insertion.py."""
import numpy as np
import pytest
from py_trees.common import Status

from behaviours import keys
from behaviours.motion import MoveBy, MoveTo, StopArm, action_to_offset
from drivers import frames
from drivers.fake import make_fake_cell
from drivers.protocol import Frame, MotionStatus, Wrench, WrenchLimit

R, S, F, I = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID
LIMIT = WrenchLimit(force_n=10.0, torque_nm=1.0)


def push(fz):
    return Wrench([0.0, 0.0, fz], [0.0, 0.0, 0.0])


def test_move_by_gripper_frame_runs_then_succeeds(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=3))
    z0 = cell.arm.pose()[2, 3]
    leaf = MoveBy("Down", cell.arm, LIMIT, offset=frames.translation(z_m=0.01), frame=Frame.GRIPPER)
    assert tick(leaf, cell.clock, 4) == [R, R, R, S]
    name, offset, frame, limit, speed, stiff = cell.arm.calls[0]
    assert name == "move_by" and frame == Frame.GRIPPER and limit is LIMIT
    np.testing.assert_allclose(offset[:3, 3], [0, 0, 0.01])
    # z_G points down at the fake's start pose: +z in F_G lowers the TCP in F_R
    assert cell.arm.pose()[2, 3] == pytest.approx(z0 - 0.01)
    assert cell.arm.count("move_by") == 1
    assert tick(leaf, cell.clock, 1) == [R]  # re-entered after SUCCESS: a second motion starts
    assert cell.arm.count("move_by") == 2
    assert cell.arm.count("stop") == 0


def test_move_by_robot_frame_adds_base_translation(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=1))
    p0 = cell.arm.pose()[:3, 3]
    leaf = MoveBy("Side", cell.arm, LIMIT, offset=frames.translation(x_m=0.002, y_m=-0.001), frame=Frame.ROBOT)
    assert tick(leaf, cell.clock, 2) == [R, S]
    np.testing.assert_allclose(cell.arm.pose()[:3, 3], p0 + [0.002, -0.001, 0.0])


def test_move_to_from_blackboard_key(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    goal = frames.translation(0.4, 0.1, 0.2) @ frames.rot_x(np.pi)
    leaf = MoveTo("Goal", cell.arm, LIMIT, target_key=keys.GOAL_T_R_G)
    leaf.bb.register_key(key=keys.GOAL_T_R_G, access=__import__("py_trees").common.Access.WRITE)
    leaf.bb.set(keys.GOAL_T_R_G, goal)
    assert tick(leaf, cell.clock, 3) == [R, R, S]
    np.testing.assert_allclose(cell.arm.pose(), goal, atol=1e-12)


def test_move_to_from_callable_and_constant(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=1))
    goal = frames.translation(0.45, 0.0, 0.25) @ frames.rot_x(np.pi)
    assert tick(MoveTo("C", cell.arm, LIMIT, target=lambda: goal), cell.clock, 2) == [R, S]
    np.testing.assert_allclose(cell.arm.pose(), goal, atol=1e-12)
    with pytest.raises(ValueError, match="target"):
        MoveTo("Bad", cell.arm, LIMIT, target=np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match="exactly one"):
        MoveTo("Both", cell.arm, LIMIT, target=goal, target_key=keys.GOAL_T_R_G)


def test_missing_key_fails_without_moving(tick):
    cell = make_fake_cell()
    leaf = MoveTo("Goal", cell.arm, LIMIT, target_key=keys.GOAL_T_R_G)
    assert tick(leaf, cell.clock, 1) == [F]
    assert keys.GOAL_T_R_G in leaf.feedback_message and "missing" in leaf.feedback_message
    assert cell.arm.count("move_to") == 0 and cell.arm.count("stop") == 0


@pytest.mark.parametrize("bad, words", [
    (np.full((4, 4), np.nan), "NaN"),
    (np.eye(3), "4x4"),
    ("not a pose", "4x4"),
])
def test_bad_pose_callable_fails_with_message(tick, bad, words):
    cell = make_fake_cell()
    leaf = MoveTo("Goal", cell.arm, LIMIT, target=lambda: bad)
    assert tick(leaf, cell.clock, 1) == [F]
    assert words in leaf.feedback_message and "target" in leaf.feedback_message
    assert cell.arm.count("move_to") == 0


def test_callable_raising_is_failure_not_exception(tick):
    cell = make_fake_cell()

    def boom():
        raise RuntimeError("no target yet")

    leaf = MoveBy("M", cell.arm, LIMIT, offset=boom)
    assert tick(leaf, cell.clock, 1) == [F]
    assert "no target yet" in leaf.feedback_message


def test_reflex_stop_is_failure_naming_the_wrench(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=5, wrench_sequence=[push(0), push(0), push(12.5)]))
    leaf = MoveBy("Step", cell.arm, LIMIT, offset=frames.translation(z_m=0.01))
    assert tick(leaf, cell.clock, 3) == [R, R, F]
    assert "reflex" in leaf.feedback_message and "+12.50" in leaf.feedback_message
    assert cell.arm.motion_state().status == MotionStatus.STOPPED_BY_REFLEX
    assert cell.arm.count("stop") == 0  # the driver already stopped; nothing in flight


def test_until_contact_inverts_reflex_and_done(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=5, wrench_sequence=[push(0), push(12.0)]))
    leaf = MoveBy("Touch", cell.arm, LIMIT, offset=frames.translation(z_m=0.01), until_contact=True)
    assert tick(leaf, cell.clock, 2) == [R, S]
    assert leaf.feedback_message.startswith("contact")
    cell2 = make_fake_cell(arm=dict(motion_ticks=1))
    leaf2 = MoveBy("Touch2", cell2.arm, LIMIT, offset=frames.translation(z_m=0.01), until_contact=True)
    assert tick(leaf2, cell2.clock, 2) == [R, F]
    assert "without contact" in leaf2.feedback_message


def test_refused_target_is_failure(tick):
    cell = make_fake_cell()
    cell.arm.refuse_next = True
    leaf = MoveBy("M", cell.arm, LIMIT, offset=frames.translation(x_m=1.0))
    assert tick(leaf, cell.clock, 1) == [F]
    assert "refused" in leaf.feedback_message


def test_preemption_stops_arm_once_in_same_tick(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=10))
    leaf = MoveBy("M", cell.arm, LIMIT, offset=frames.translation(z_m=0.01))
    assert tick(leaf, cell.clock, 2) == [R, R]
    leaf.stop(I)
    assert cell.arm.count("stop") == 1
    assert cell.arm.motion_state().status == MotionStatus.STOPPED
    leaf.stop(I)  # a parent may stop an already-stopped child again
    assert cell.arm.count("stop") == 1
    assert "preempted" in leaf.feedback_message


def test_preempting_an_idle_leaf_does_not_stop_arm():
    cell = make_fake_cell()
    leaf = MoveBy("M", cell.arm, LIMIT, offset=frames.translation(z_m=0.01))
    leaf.stop(I)
    assert cell.arm.count("stop") == 0


def test_driver_error_after_start_stops_arm(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=10))
    leaf = MoveBy("M", cell.arm, LIMIT, offset=frames.translation(z_m=0.01))
    assert tick(leaf, cell.clock, 1) == [R]

    def broken():
        raise ConnectionError("robot link lost")

    cell.arm.motion_state = broken
    assert tick(leaf, cell.clock, 1) == [F]
    assert "ConnectionError" in leaf.feedback_message
    assert cell.arm.count("stop") == 1


def test_action_to_offset_drops_rotation_and_z():
    T = action_to_offset((0.001, -0.002, 0.3))
    np.testing.assert_allclose(T, frames.translation(0.001, -0.002, 0.0))
    with pytest.raises(ValueError):
        action_to_offset((1.0, 2.0))


def test_move_by_offset_from_key_with_converter(tick):
    import py_trees

    cell = make_fake_cell(arm=dict(motion_ticks=1))
    p0 = cell.arm.pose()[:3, 3]
    leaf = MoveBy("Servo", cell.arm, LIMIT, offset_key=keys.PI_VIS_ACTION, convert=action_to_offset,
                  frame=Frame.ROBOT)
    w = py_trees.blackboard.Client(name="w")
    w.register_key(key=keys.PI_VIS_ACTION, access=py_trees.common.Access.WRITE)
    w.set(keys.PI_VIS_ACTION, (0.001, 0.002, 0.05))
    assert tick(leaf, cell.clock, 2) == [R, S]
    np.testing.assert_allclose(cell.arm.pose()[:3, 3], p0 + [0.001, 0.002, 0.0])
    w.set(keys.PI_VIS_ACTION, (np.nan, 0.0))
    assert tick(leaf, cell.clock, 1) == [F]
    assert keys.PI_VIS_ACTION in leaf.feedback_message


def test_stop_arm_leaf():
    cell = make_fake_cell()
    leaf = StopArm("Stop", cell.arm)
    leaf.tick_once()
    assert leaf.status == S and cell.arm.count("stop") == 1


def test_speed_scale_is_validated():
    cell = make_fake_cell()
    with pytest.raises(ValueError, match="speed_scale"):
        MoveBy("M", cell.arm, LIMIT, offset=np.eye(4), speed_scale=0.0)
