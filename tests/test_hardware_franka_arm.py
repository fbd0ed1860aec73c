"""FrankaArm and FrankaGripper against fakes of franky's Robot and Gripper (real franky motion types)."""
import dataclasses

import numpy as np
import pytest

fk = pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")

from drivers import frames  # noqa: E402
from drivers.cell_file import load_cell_file  # noqa: E402
from drivers.fake import FakeClock  # noqa: E402
from drivers.franka import FrankaArm, FrankaGripper  # noqa: E402
from drivers.hw_clock import RealTimeClock  # noqa: E402
from drivers.protocol import Frame, MotionStatus, Stiffness, WrenchLimit  # noqa: E402
from tests.test_hardware_fakes import (EXAMPLE_CELL, T_R_G_HOME, FakeFuture, FakeGripper,  # noqa: E402
                                       FakeRobot, trip_reflex)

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


def test_a_wrench_is_stamped_with_the_cell_time_its_robot_state_was_first_read(robot, cell, monkeypatch):
    clock = FakeClock()
    arm = FrankaArm(robot, cell.robot, cell.workspace, clock, confirm=lambda: None)
    assert arm.wrench().stamp_s == 0.0
    clock.advance(0.01)
    assert arm.wrench().stamp_s == pytest.approx(0.01)  # a new state: read now
    monkeypatch.setattr(robot, "_next_state_time_s", lambda: robot.time_s)  # the state stops streaming
    clock.advance(0.01)
    assert arm.wrench().stamp_s == pytest.approx(0.01)  # the same robot time: the stamp stays, the reading ages
    clock.advance(0.01)
    assert arm.wrench().stamp_s == pytest.approx(0.01)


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
    trip_reflex(arm, robot, [0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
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
    robot.fail(fk.ControlException("cartesian_reflex"))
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


# --- the motion poll against franky's join_motion: True once finished (issue 29, item 1) -------------------
TARGET = frames.translation(0.5, 0.0, 0.12) @ frames.rot_x(np.pi)


@pytest.mark.parametrize("ending, expected, polls_at_end", [
    ("finishes", MotionStatus.DONE, 4),
    ("reflex", MotionStatus.STOPPED_BY_REFLEX, 3),  # the reflex callback is read before franky is polled
    ("raises", MotionStatus.FAILED, 4),
])
def test_each_poll_reports_running_until_the_motion_ends(arm, robot, ending, expected, polls_at_end):
    arm.move_to(TARGET, LIMIT)
    polls_before = robot.polls
    assert [arm.motion_state().status for _ in range(3)] == [MotionStatus.RUNNING] * 3  # three polls, moving
    assert robot.polls - polls_before == 3 and robot.is_in_control
    if ending == "finishes":
        robot.set_tcp_pose(TARGET)
        robot.finish()
    elif ending == "reflex":
        trip_reflex(arm, robot, [0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
        assert isinstance(robot.motion, fk.CartesianStopMotion)  # franky switched to the reaction's motion
    else:
        robot.fail(fk.ControlException("libfranka: Move command aborted: motion aborted by reflex! "
                                       "[cartesian_reflex]"))
    state = arm.motion_state()  # the fourth poll
    assert state.status == expected, state
    assert state.ended_at_s is not None and robot.polls - polls_before == polls_at_end
    if ending == "reflex":
        np.testing.assert_allclose(state.wrench_at_stop.force_n, [0.0, 0.0, 12.0], atol=1e-9)
    if ending == "raises":
        assert "cartesian_reflex" in state.reason
    assert arm.motion_state() == state  # terminal: later polls repeat it and do not ask franky again
    assert robot.polls - polls_before == polls_at_end


def test_the_next_motion_starts_after_a_failed_one(arm, robot):
    arm.move_to(TARGET, LIMIT)
    robot.fail(fk.ControlException("cartesian_reflex"))
    assert arm.motion_state().status == MotionStatus.FAILED  # the poll took the error from franky
    arm.move_to(T_R_G_HOME, LIMIT)
    assert arm.motion_state().status == MotionStatus.RUNNING and len(robot.moves) == 2


def test_reflex_whose_callback_comes_after_the_stop_motion_ended(arm, robot):
    from drivers.vendor_fakes import deliver_later

    arm.move_to(TARGET, LIMIT)
    assert arm.motion_state().status == MotionStatus.RUNNING
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
    robot.react(arm._reaction_motion)
    robot.finish()  # the stop motion ended short of the target; franky's callback thread is late
    deliver_later(arm._on_reflex, robot.state, 0.0, 0.0, delay_s=0.01)
    assert arm.motion_state().status == MotionStatus.STOPPED_BY_REFLEX


def test_a_late_callback_of_a_replaced_motion_is_ignored(arm, robot):
    arm.move_to(TARGET, LIMIT)
    first = arm._generation
    arm.move_to(T_R_G_HOME, LIMIT)  # takes over the first (same control type)
    arm._on_reflex(robot.state, 0.0, 0.0, generation=first)  # the first motion's callback, delivered late
    assert arm.motion_state().status == MotionStatus.RUNNING


# --- compliant motions hold after a stop instead of zero-stiffness damping (item 2) ------------------------
def _is_hold(motion, k_t, k_r) -> bool:
    return (isinstance(motion, fk.CartesianImpedanceMotion)
            and motion.params.target_type == fk.ReferenceType.Relative
            and np.allclose(np.array(motion.target.matrix), np.eye(4))
            and np.allclose(np.diag(np.array(motion.params.stiffness)), [k_t] * 3 + [k_r] * 3))


def test_reflex_in_a_compliant_motion_holds_at_the_stop_pose(arm, robot):
    arm.move_to(TARGET, LIMIT, stiffness=Stiffness(1000.0, 100.0))
    assert arm.motion_state().status == MotionStatus.RUNNING
    assert _is_hold(arm._reaction_motion, 300.0, 30.0)  # HOLD_STIFFNESS, below the motion's own
    trip_reflex(arm, robot, [0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
    state = arm.motion_state()
    assert state.status == MotionStatus.STOPPED_BY_REFLEX and "hold" in state.reason
    assert robot.is_in_control and robot.motion is arm._reaction_motion  # it keeps holding: no damping phase
    assert not any(isinstance(m, fk.TorqueStopMotion) for m in robot.moves)


def test_hold_is_no_stiffer_than_the_compliant_motion(arm):
    arm.move_to(TARGET, LIMIT, stiffness=Stiffness(120.0, 10.0))
    assert _is_hold(arm._reaction_motion, 120.0, 10.0)


def test_stop_of_a_compliant_motion_holds_where_it_is(arm, robot):
    arm.move_to(TARGET, LIMIT, stiffness=Stiffness(800.0, 60.0))
    arm.stop()
    assert _is_hold(robot.moves[-1], 300.0, 30.0) and robot.is_in_control
    assert arm.motion_state().status == MotionStatus.STOPPED


def test_torque_check_in_a_compliant_motion_holds(arm, robot):
    arm.move_to(TARGET, LIMIT, stiffness=Stiffness(800.0, 60.0))
    robot.O_F_ext_hat_K = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    assert arm.motion_state().status == MotionStatus.STOPPED_BY_REFLEX
    assert _is_hold(robot.moves[-1], 300.0, 30.0)


def test_pose_motion_after_a_hold_ends_the_torque_loop_first(arm, robot):
    arm.move_to(TARGET, LIMIT, stiffness=Stiffness(800.0, 60.0))
    trip_reflex(arm, robot, [0.0, 0.0, -12.0, 0.0, 0.0, 0.0])
    arm.move_to(T_R_G_HOME, LIMIT)
    assert [type(m) for m in robot.moves] == [fk.CartesianImpedanceMotion, fk.TorqueStopMotion, fk.CartesianMotion]
    assert arm.motion_state().status == MotionStatus.RUNNING


# --- franky's errors end the motion FAILED instead of escaping (item 3) ------------------------------------
def franky_errors():
    return [ValueError("target must have an orthonormal rotation block"),  # std::invalid_argument
            RuntimeError("Value 1.5 is out of bounds (0, 1] for parameter velocity."),  # std::runtime_error
            fk.MotionReuseException("This motion object has already been started before."),
            fk.ReactionRecursionException("Reaction recursion reached depth limit 8."),
            fk.InvalidMotionTypeException("The type of motion cannot change during runtime."),
            fk.ControlException("communication_constraints_violation")]


@pytest.mark.parametrize("error", franky_errors(), ids=lambda e: type(e).__name__)
def test_an_error_from_move_fails_the_motion(arm, robot, monkeypatch, error):
    def move(motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        raise error

    monkeypatch.setattr(robot, "move", move)
    arm.move_to(TARGET, LIMIT)  # must not raise
    state = arm.motion_state()
    assert state.status == MotionStatus.FAILED and str(error) in state.reason


@pytest.mark.parametrize("error", franky_errors(), ids=lambda e: type(e).__name__)
def test_an_error_the_control_loop_ended_with_fails_the_motion_at_the_poll(arm, robot, error):
    arm.move_to(TARGET, LIMIT)
    robot.fail(error)
    state = arm.motion_state()  # must not raise
    assert state.status == MotionStatus.FAILED and str(error) in state.reason


def test_stop_while_the_loop_dies_does_not_raise(arm, robot, monkeypatch):
    arm.move_to(TARGET, LIMIT)

    def move(motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        raise fk.ControlException("cartesian_reflex")  # franky re-raises the error of a loop that just ended

    monkeypatch.setattr(robot, "move", move)
    arm.stop()
    state = arm.motion_state()
    assert state.status == MotionStatus.FAILED and "cartesian_reflex" in state.reason


def test_teach_survives_a_stop_motion_that_ends_in_an_error(robot, cell, monkeypatch):
    taught = frames.translation(0.49, 0.01, 0.1) @ frames.rot_x(np.pi)
    arm = FrankaArm(robot, cell.robot, cell.workspace, RealTimeClock(), confirm=lambda: robot.set_tcp_pose(taught))
    arm.move_to(TARGET, LIMIT)
    real_move = robot.move

    def move(motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        real_move(motion, asynchronous, limit_rate, cutoff_frequency)
        if isinstance(motion, fk.CartesianStopMotion):
            robot.has_errors = True
            robot.fail(fk.ControlException("joint_velocity_violation"))  # the stop ends in a reflex error

    monkeypatch.setattr(robot, "move", move)
    np.testing.assert_allclose(arm.teach(), taught, atol=1e-12)
    assert robot.guiding == ([True] * 6, True) and robot.recoveries == 1
    state = arm.motion_state()
    assert state.status == MotionStatus.FAILED and "joint_velocity_violation" in state.reason


def test_teach_while_the_loop_dies_does_not_raise(robot, cell, monkeypatch):
    arm = FrankaArm(robot, cell.robot, cell.workspace, RealTimeClock(), confirm=lambda: None)
    arm.move_to(TARGET, LIMIT)

    def move(motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        robot.fail(fk.ControlException("cartesian_reflex"))
        robot.join_motion(0.0)  # raises it, as franky's move does for a loop that has just ended

    monkeypatch.setattr(robot, "move", move)
    arm.teach()
    assert robot.guiding == ([True] * 6, True)


def test_an_unwatched_error_does_not_fail_the_next_motion(arm, robot):
    arm.move_to(TARGET, LIMIT)
    arm.stop()  # preempted; the stop motion then ends in an error nobody polls for
    robot.fail(fk.ControlException("cartesian_reflex"))
    arm.move_to(T_R_G_HOME, LIMIT)
    assert arm.motion_state().status == MotionStatus.RUNNING


# --- the tare is kept in base axes (item 6) ------------------------------------------------------------------
#: A bias of O_F_ext_hat_K that is fixed in the base frame (an unmodelled payload), at K in base axes.
BIAS_R = np.array([0.8, -0.5, -3.0, 0.05, -0.02, 0.01])


def _turned(yaw_rad: float) -> np.ndarray:
    return frames.translation(0.51, 0.01, 0.14) @ frames.rot_z(yaw_rad) @ frames.rot_x(np.pi)


def test_tare_stays_zero_when_the_gripper_turns(arm, robot):
    robot.O_F_ext_hat_K = BIAS_R.copy()
    arm.tare()
    np.testing.assert_allclose(arm.wrench().as_array(), 0.0, atol=1e-12)
    for yaw in (0.5, np.pi / 2, -1.2):
        robot.set_tcp_pose(_turned(yaw))  # the bias stays as it is in base axes
        np.testing.assert_allclose(arm.wrench().as_array(), 0.0, atol=1e-9)
    robot.O_F_ext_hat_K = BIAS_R + np.array([0.0, 0.0, -5.0, 0.0, 0.0, 0.0])  # then a 5 N push down
    np.testing.assert_allclose(arm.wrench().force_n, [0.0, 0.0, 5.0], atol=1e-9)


def test_reaction_offset_is_the_tare_in_base_axes_after_the_gripper_turned(arm, robot, monkeypatch):
    import drivers.franka as franka

    offsets = []
    real = franka.force_limit_condition

    def recording(force_n, offset_R_n):
        offsets.append(np.array(offset_R_n, dtype=float))
        return real(force_n, offset_R_n)

    monkeypatch.setattr(franka, "force_limit_condition", recording)
    robot.O_F_ext_hat_K = BIAS_R.copy()
    arm.tare()
    robot.set_tcp_pose(_turned(np.pi / 2))
    arm.move_to(_turned(np.pi / 2) @ frames.translation(0.0, 0.0, 0.005), LIMIT)
    (offset,) = offsets
    np.testing.assert_allclose(offset, BIAS_R[:3], atol=1e-12)


def test_fake_robot_can_run_motions_on_its_own_for_a_dry_run(cell):
    robot = FakeRobot(T_R_G_HOME, cell.robot.T_flange_tcp, polls_per_motion=2)
    arm = FrankaArm(robot, cell.robot, cell.workspace, RealTimeClock(), confirm=lambda: None)
    arm.move_to(TARGET, LIMIT)
    assert [arm.motion_state().status for _ in range(3)] == [MotionStatus.RUNNING] * 2 + [MotionStatus.DONE]
    np.testing.assert_allclose(arm.pose(), TARGET, atol=1e-9)
    arm.move_to(T_R_G_HOME, LIMIT, stiffness=Stiffness(500.0, 50.0))
    assert [arm.motion_state().status for _ in range(3)] == [MotionStatus.RUNNING] * 2 + [MotionStatus.DONE]
    np.testing.assert_allclose(arm.pose(), T_R_G_HOME, atol=1e-9)
    assert robot.is_in_control  # the impedance motion keeps holding
    arm.move_by(frames.translation(0.0, 0.0, 0.01), Frame.GRIPPER, LIMIT)  # back to pose control
    assert isinstance(robot.moves[-2], fk.TorqueStopMotion)
    while arm.motion_state().status == MotionStatus.RUNNING:
        pass
    np.testing.assert_allclose(arm.pose()[:3, 3], [0.5, 0.0, 0.14], atol=1e-9)
