"""FrankaArm and FrankaGripper against fakes of franky's Robot and Gripper (real franky motion types)."""
import dataclasses

import numpy as np
import pytest

fk = pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")

from drivers import frames  # noqa: E402
from drivers.cell_file import load_cell_file  # noqa: E402
from drivers.franka import FrankaArm, FrankaGripper  # noqa: E402
from drivers.hw_clock import RealTimeClock  # noqa: E402
from drivers.protocol import Frame, MotionStatus, Stiffness, WrenchLimit  # noqa: E402
from tests.test_hardware_fakes import (EXAMPLE_CELL, T_R_G_HOME, FakeFuture, FakeGripper,  # noqa: E402
                                       FakeRobot)

LIMIT = WrenchLimit(force_n=10.0, torque_nm=1.0)


@pytest.fixture
def cell():
    s = load_cell_file(EXAMPLE_CELL)
    # fingertips 2 cm longer than the Franka Hand's, so that the TCP differs from Desk's EE frame
    T_flange_tcp = frames.translation(0.0, 0.0, 0.1234) @ frames.rot_z(-np.pi / 4)
    return dataclasses.replace(s, robot=dataclasses.replace(s.robot, T_flange_tcp=T_flange_tcp))


@pytest.fixture
def robot(cell):
    return FakeRobot(T_R_G_HOME, cell.robot.T_flange_tcp)


@pytest.fixture
def arm(robot, cell):
    return FrankaArm(robot, cell.robot, cell.workspace, RealTimeClock(), confirm=lambda: None)


def sent_target(motion) -> np.ndarray:
    return np.array(motion.target.pose.end_effector_pose.matrix)


def test_pose_is_the_tcp_not_desks_ee(arm):
    np.testing.assert_allclose(arm.pose(), T_R_G_HOME, atol=1e-12)


def test_wrench_in_gripper_frame_and_tare(arm, robot):
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, -8.0, 0.0, 0.0, 0.0])  # pressing down on the environment
    np.testing.assert_allclose(arm.wrench().force_n, [0.0, 0.0, 8.0], atol=1e-9)
    arm.tare()
    np.testing.assert_allclose(arm.wrench().as_array(), 0.0, atol=1e-12)
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(arm.wrench().force_n, [0.0, 0.0, 2.0], atol=1e-9)


@pytest.mark.parametrize("T_target, word", [
    (frames.translation(0.5, 0.0, 0.30) @ frames.rot_x(np.pi), "z"),   # above the box
    (frames.translation(0.5, 0.08, 0.15) @ frames.rot_x(np.pi), "y"),  # beside it
    (frames.translation(0.5, 0.0, 0.15) @ frames.rot_x(np.pi - 0.5), "tilted"),  # too steep
])
def test_target_outside_the_workspace_box_is_refused_before_anything_moves(arm, robot, T_target, word):
    arm.move_to(T_target, LIMIT)
    state = arm.motion_state()
    assert state.status == MotionStatus.REFUSED
    assert word in state.reason and "workspace" in state.reason
    assert robot.moves == [] and robot.recoveries == 0
    np.testing.assert_allclose(arm.pose(), T_R_G_HOME, atol=1e-12)


def test_relative_motion_leaving_the_box_is_refused(arm, robot):
    arm.move_by(frames.translation(0.0, 0.0, -0.2), Frame.GRIPPER, LIMIT)  # 20 cm up: out of the box
    assert arm.motion_state().status == MotionStatus.REFUSED
    assert robot.moves == []


def test_motion_in_the_box_carries_a_force_reaction_and_targets_the_tcp(arm, robot, cell):
    target = frames.translation(0.51, 0.01, 0.12) @ frames.rot_x(np.pi)
    arm.move_to(target, LIMIT, speed_scale=0.5)
    (motion,) = robot.moves
    assert isinstance(motion, fk.CartesianMotion)
    assert motion.reference_type == fk.ReferenceType.Absolute
    np.testing.assert_allclose(sent_target(motion), target, atol=1e-9)
    T_EE_G = frames.inv(robot.F_T_EE) @ cell.robot.T_flange_tcp
    np.testing.assert_allclose(np.array(motion.ee_frame.matrix), T_EE_G, atol=1e-12)
    assert motion.relative_dynamics_factor.velocity == pytest.approx(0.5)
    (reaction,) = motion.reactions
    assert type(reaction).__name__ == "CartesianPoseReaction"  # franky returns its pybind base type
    assert arm.motion_state().status == MotionStatus.RUNNING
    robot.set_tcp_pose(target)
    robot.finish()
    state = arm.motion_state()
    assert state.status == MotionStatus.DONE and state.ended_at_s is not None


def test_reflex_reports_the_wrench_at_the_moment_it_fired(arm, robot):
    arm.move_by(frames.translation(0.0, 0.0, 0.01), Frame.GRIPPER, LIMIT)
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
    arm._on_reflex(robot.state, 0.0, 0.0)  # what franky's reaction callback does when the condition fires
    robot.O_F_ext_hat_K = np.zeros(6)
    robot.finish()
    state = arm.motion_state()
    assert state.status == MotionStatus.STOPPED_BY_REFLEX
    np.testing.assert_allclose(state.wrench_at_stop.force_n, [0.0, 0.0, 12.0], atol=1e-9)
    assert "10 N" in state.reason


def test_move_by_in_gripper_and_robot_frames(arm, robot):
    arm.move_by(frames.translation(0.0, 0.0, 0.01), Frame.GRIPPER, LIMIT)  # 1 cm along the approach: down
    np.testing.assert_allclose(sent_target(robot.moves[-1])[:3, 3], [0.5, 0.0, 0.14], atol=1e-9)
    arm.move_by(frames.translation(0.002, 0.0, 0.01) @ frames.rot_z(0.1), Frame.ROBOT, LIMIT)
    T = sent_target(robot.moves[-1])
    np.testing.assert_allclose(T[:3, 3], [0.502, 0.0, 0.16], atol=1e-9)
    np.testing.assert_allclose(T[:3, :3], frames.rot_z(0.1)[:3, :3] @ T_R_G_HOME[:3, :3], atol=1e-9)


def test_force_limit_is_capped_by_the_cell_file(arm, robot, cell):
    arm.move_by(frames.translation(0.0, 0.0, 0.001), Frame.GRIPPER, WrenchLimit(force_n=500.0))
    arm._on_reflex(robot.state, 0.0, 0.0)
    assert f"{cell.robot.max_force_limit_n:g} N" in arm.motion_state().reason


def test_speed_scale_out_of_range_is_an_error(arm):
    with pytest.raises(ValueError, match="speed_scale"):
        arm.move_to(T_R_G_HOME, LIMIT, speed_scale=1.5)


def test_compliant_motion_is_an_impedance_motion_with_a_torque_reaction(arm, robot, cell):
    target = frames.translation(0.5, 0.0, 0.16) @ frames.rot_x(np.pi)
    arm.move_to(target, LIMIT, stiffness=Stiffness(5000.0, 30.0))
    (motion,) = robot.moves
    assert isinstance(motion, fk.CartesianImpedanceMotion)
    assert type(motion.reactions[0]).__name__ == "TorqueReaction"
    T_EE = target @ frames.inv(frames.inv(robot.F_T_EE) @ cell.robot.T_flange_tcp)  # target of Desk's EE
    np.testing.assert_allclose(np.array(motion.target.matrix), T_EE, atol=1e-9)
    stiffness = np.array(motion.params.stiffness)
    assert stiffness[0, 0] == pytest.approx(cell.robot.max_translational_stiffness_n_per_m)  # capped
    assert stiffness[3, 3] == pytest.approx(30.0)
    assert arm.motion_state().status == MotionStatus.RUNNING
    robot.set_tcp_pose(target)  # reached; the impedance motion keeps holding
    assert arm.motion_state().status == MotionStatus.DONE


def test_switching_from_impedance_to_pose_control_stops_the_torque_loop_first(arm, robot):
    arm.move_to(T_R_G_HOME, LIMIT, stiffness=Stiffness(500.0, 50.0))
    arm.move_to(T_R_G_HOME, LIMIT)
    assert [type(m) for m in robot.moves] == [fk.CartesianImpedanceMotion, fk.TorqueStopMotion,
                                              fk.CartesianMotion]


def test_controller_error_fails_the_motion(arm, robot):
    arm.move_to(T_R_G_HOME, LIMIT)
    robot.poll_error = fk.ControlException("cartesian_reflex")
    state = arm.motion_state()
    assert state.status == MotionStatus.FAILED and "cartesian_reflex" in state.reason


def test_errors_are_recovered_before_a_motion(arm, robot):
    robot.has_errors = True
    arm.move_to(T_R_G_HOME, LIMIT)
    assert robot.recoveries == 1 and len(robot.moves) == 1


def test_torque_above_limit_stops_the_motion_at_poll(arm, robot):
    arm.move_to(T_R_G_HOME, LIMIT)
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    state = arm.motion_state()
    assert state.status == MotionStatus.STOPPED_BY_REFLEX and "host-side" in state.reason
    assert isinstance(robot.moves[-1], fk.CartesianStopMotion)


def test_stop_preempts_with_a_stop_motion(arm, robot):
    arm.move_to(T_R_G_HOME, LIMIT)
    arm.stop()
    assert isinstance(robot.moves[-1], fk.CartesianStopMotion)
    assert arm.motion_state().status == MotionStatus.STOPPED


def test_teach_unlocks_guiding_and_returns_the_confirmed_pose(robot, cell):
    taught = frames.translation(0.49, 0.01, 0.1) @ frames.rot_x(np.pi)
    arm = FrankaArm(robot, cell.robot, cell.workspace, RealTimeClock(), confirm=lambda: robot.set_tcp_pose(taught))
    np.testing.assert_allclose(arm.teach(), taught, atol=1e-12)
    assert robot.guiding == ([True] * 6, True)


def test_gripper_grasp_and_open(cell):
    fake = FakeGripper()
    g = FrankaGripper(fake, cell.gripper)
    g.grasp()
    s = cell.gripper
    assert fake.calls[-1] == ("grasp", s.grasp_width_m, s.speed_m_per_s, 70.0, s.epsilon_inner_m, s.epsilon_outer_m)
    assert g.is_busy()
    fake.future.done = True
    fake.is_grasped = True
    assert not g.is_busy() and g.is_holding()
    fake.future = FakeFuture()
    g.open(0.03)
    assert fake.calls[-1] == ("move", 0.03, s.speed_m_per_s)
    with pytest.raises(ValueError, match="width_m"):
        g.open(0.2)
    with pytest.raises(ValueError, match="force_n"):
        g.grasp(200.0)
