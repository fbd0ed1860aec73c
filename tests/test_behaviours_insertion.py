"""Tick-level tests of Algorithm 1's leaves (behaviours/insertion.py) on the fake cell."""
from types import SimpleNamespace

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys, params
from behaviours.algorithm1 import Algorithm1Params
from behaviours.insertion import (KEY_DESCENTS, KEY_FINAL_POSE, KEY_OUTCOME, KEY_SEATED_GOAL, KEY_STOP_WRENCH,
                                  KEY_Z_MIN, AlignmentGoal, AtSeatedHeight, CountDescent, InsertionDescent, MeasureFz,
                                  PartAboveReceptacle, SeatingForceReached, SeatingForceStop, StoppedBySeatingForce,
                                  Terminate, insertion_step)
from drivers import frames
from drivers.fake import DEFAULT_START_POSE, make_fake_cell
from drivers.protocol import Frame, MotionState, MotionStatus, Wrench, WrenchLimit

S, F = Status.SUCCESS, Status.FAILURE
T_R_H = frames.translation(z_m=-0.05) @ DEFAULT_START_POSE  # target 5 cm below the start, top-down
Z_MIN = 0.003
GRASP = (0.001, -0.004, 0.05)
SEATED = T_R_H @ frames.grasp_offset(*GRASP)
LIMIT = WrenchLimit(force_n=20.0, torque_nm=2.0)
bb = py_trees.blackboard.Blackboard


def once(leaf):
    leaf.stop(Status.INVALID)
    leaf.tick_once()
    return leaf.status


def push(fz):
    return Wrench([0.0, 0.0, fz], np.zeros(3))


def put_target(seated=True):
    bb.set(keys.TARGET_T_R_H, T_R_H)
    bb.set(KEY_Z_MIN, Z_MIN)
    if seated:
        bb.set(KEY_SEATED_GOAL, SEATED)


def test_alignment_goal_raises_the_seated_goal_by_the_factor_of_z_min_along_z_of_f_r():
    put_target(seated=False)
    bb.set(keys.PI_TAC_GRASP, GRASP)
    leaf = AlignmentGoal("goal", factor=2.0)
    assert once(leaf) == S
    np.testing.assert_allclose(bb.get(KEY_SEATED_GOAL), SEATED)
    np.testing.assert_allclose(bb.get(keys.GOAL_T_R_G), frames.translation(z_m=2 * Z_MIN) @ SEATED, atol=1e-12)
    assert "raised by 2 z_min = 6.00 mm" in leaf.feedback_message
    bb.set(KEY_Z_MIN, -0.001)
    assert once(leaf) == F and "positive z_min" in leaf.feedback_message
    bb.set(KEY_Z_MIN, Z_MIN)
    bb.set(keys.PI_TAC_GRASP, (float("nan"), 0.0, 0.0))
    assert once(leaf) == F and "NaN" in leaf.feedback_message


def test_part_above_receptacle_reads_the_measured_height():
    cell = make_fake_cell()
    put_target()
    # z_min is 3 mm: a margin of 1 mm servoes above 2 mm, one of -1 mm only above 4 mm
    for margin_m, floor_m in [(0.001, 0.002), (-0.001, 0.004)]:
        leaf = PartAboveReceptacle("above?", cell.arm, margin_m=margin_m)
        for height_m, status in [(floor_m + 1e-4, S), (floor_m - 1e-4, F)]:
            cell.arm._pose = frames.translation(z_m=height_m) @ SEATED
            assert once(leaf) == status, (margin_m, height_m, leaf.feedback_message)
        assert "inside the receptacle" in leaf.feedback_message
    with pytest.raises(ValueError, match="margin_m"):
        PartAboveReceptacle("bad", cell.arm, margin_m=float("nan"))


def test_the_descent_follows_the_insertion_axis_not_the_tilted_gripper():
    T = frames.rot_z(0.3) @ T_R_H  # any top-down target: its z axis is the insertion axis
    np.testing.assert_allclose(insertion_step(T, 0.0015)[:3, 3], [0.0, 0.0, -0.0015], atol=1e-15)
    tilted = T_R_H @ frames.rot_x(0.1)
    np.testing.assert_allclose(insertion_step(tilted, 0.002)[:3, 3], tilted[:3, 2] * 0.002)


def descent(cell, d_z_m=params.INSERTION_STEP_D_Z_M):
    return InsertionDescent("descend", cell.arm, LIMIT, d_z_m=d_z_m, speed_scale=1.0, receptacle_speed_scale=0.25,
                            face_margin_m=0.001, contact_force_n=1.0, bottom_margin_m=0.0005,
                            contact_speed_scale=0.1)


def test_the_descent_is_the_papers_d_z_along_z_of_f_h_in_f_r(tick):
    assert Algorithm1Params().d_z_m == params.INSERTION_STEP_D_Z_M == pytest.approx(0.0015)
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    put_target()
    cell.arm._pose = frames.translation(z_m=0.02) @ SEATED  # far above: free air
    leaf = descent(cell)
    assert tick(leaf, cell.clock, 3) == [Status.RUNNING, Status.RUNNING, S]
    name, offset, frame, limit, speed, _ = cell.arm.calls[0]
    assert name == "move_by" and frame == Frame.ROBOT and limit is LIMIT and speed == 1.0
    np.testing.assert_allclose(offset[:3, 3], T_R_H[:3, 2] * 0.0015)
    np.testing.assert_allclose(cell.arm.pose()[:3, 3], (frames.translation(z_m=0.0185) @ SEATED)[:3, 3], atol=1e-12)


@pytest.mark.parametrize("height_m, fz, speed", [
    (0.006, 0.0, 1.0),      # ends 4.5 mm above the seated goal: above z_min + 1 mm, free air
    (0.0054, 0.0, 0.25),    # ends 3.9 mm above: within z_min + the face margin, the receptacle's speed
    (0.0019, 0.0, 0.1),     # ends 0.4 mm above: within the bottom margin, slowest though nothing presses
    (0.006, 1.0, 0.1),      # starts pressing (F_z at the contact force): slowest, however high
    (0.006, 0.99, 1.0),     # just under the contact force: free
])
def test_the_descent_picks_its_speed_from_the_force_and_where_it_would_end(height_m, fz, speed):
    cell = make_fake_cell(arm=dict(wrench_fn=lambda a: push(fz)))
    put_target()
    cell.arm._pose = frames.translation(z_m=height_m) @ SEATED
    leaf = descent(cell)
    leaf.tick_once()
    assert cell.arm.calls[-1][4] == speed


def test_the_descent_refuses_bad_speeds_and_margins():
    cell = make_fake_cell()
    with pytest.raises(ValueError, match="receptacle_speed_scale"):
        InsertionDescent("d", cell.arm, LIMIT, d_z_m=0.0015, speed_scale=1.0, receptacle_speed_scale=0.0,
                         face_margin_m=0.0, contact_force_n=1.0, bottom_margin_m=0.0, contact_speed_scale=0.1)
    with pytest.raises(ValueError, match="bottom_margin_m"):
        InsertionDescent("d", cell.arm, LIMIT, d_z_m=0.0015, speed_scale=1.0, receptacle_speed_scale=0.5,
                         face_margin_m=0.0, contact_force_n=1.0, bottom_margin_m=-1.0, contact_speed_scale=0.1)


def test_count_descent_resets_then_counts():
    reset, count = CountDescent("zero", reset=True), CountDescent("count")
    assert once(count) == F and "missing" in count.feedback_message
    assert once(reset) == S and bb.get(KEY_DESCENTS) == 0
    for _ in range(3):
        assert once(count) == S
    assert bb.get(KEY_DESCENTS) == 3 and count.feedback_message == "descents = 3"


def test_terminate_on_the_seating_force_or_the_horizon_else_go_on():
    cell = make_fake_cell()
    leaf = Terminate("L13", cell.arm, seat_force_n=15.0, horizon=4)
    bb.set(keys.ATTEMPTS, 1)
    bb.set(keys.WRENCH, push(15.0))  # not above 15 N: go on
    assert once(leaf) == F and "go on" in leaf.feedback_message and not bb.exists(KEY_OUTCOME)
    bb.set(keys.WRENCH, push(15.1))
    assert once(leaf) == S and bb.get(KEY_OUTCOME) == "seating_force"
    np.testing.assert_allclose(bb.get(KEY_FINAL_POSE), cell.arm.pose())
    bb.set(keys.WRENCH, push(3.0))
    bb.set(keys.ATTEMPTS, 4)
    assert once(leaf) == S and bb.get(KEY_OUTCOME) == "horizon"
    bb.set(keys.WRENCH, (0.0, 0.0, 1.0))
    assert once(leaf) == F and "Wrench" in leaf.feedback_message


def stopped_guard(tripped):
    return SimpleNamespace(tripped_wrench=tripped, feedback_message="guard tripped", status=F)


def test_a_step_stopped_by_the_force_over_the_seating_force_met_the_criterion():
    cell = make_fake_cell()
    leaf = StoppedBySeatingForce("stopped?", cell.arm, stopped_guard(push(17.0)), seat_force_n=15.0)
    assert once(leaf) == S and bb.get(KEY_STOP_WRENCH).force_n[2] == 17.0
    # the reflex's stop wrench counts before the guard's
    cell.arm._state = MotionState(MotionStatus.STOPPED_BY_REFLEX, "limit", wrench_at_stop=push(19.0))
    assert once(leaf) == S and bb.get(KEY_STOP_WRENCH).force_n[2] == 19.0


def test_any_other_stop_of_a_step_is_a_fault():
    cell = make_fake_cell()
    sideways = Wrench([22.0, 0.0, 1.0], np.zeros(3))
    leaf = StoppedBySeatingForce("stopped?", cell.arm, stopped_guard(sideways), seat_force_n=15.0)
    assert once(leaf) == F and "not the seating force" in leaf.feedback_message
    leaf = StoppedBySeatingForce("stopped?", cell.arm, stopped_guard(None), seat_force_n=15.0)
    assert once(leaf) == F and "not on a force" in leaf.feedback_message
    assert not bb.exists(KEY_STOP_WRENCH)


def test_measure_fz_reads_now_after_a_whole_step_else_the_stop_wrench():
    cell = make_fake_cell(arm=dict(wrench_fn=lambda a: push(4.0)))
    guard = SimpleNamespace(status=S)
    leaf = MeasureFz("L12", cell.arm, guard)
    assert once(leaf) == S and bb.get(keys.WRENCH).force_n[2] == 4.0 and "read after the step" in leaf.feedback_message
    guard.status = F
    bb.set(KEY_STOP_WRENCH, push(18.0))
    assert once(leaf) == S and bb.get(keys.WRENCH).force_n[2] == 18.0 and "at the stop" in leaf.feedback_message


def pressing_cell(plane_below_m, stiffness_n_per_m=20000.0):
    """A fake arm 10 ticks per motion, above a plane ``plane_below_m`` under its start; the seated goal there."""
    cell = make_fake_cell(arm=dict(motion_ticks=10))
    cell.arm._pose = frames.translation(z_m=plane_below_m) @ SEATED
    cell.arm.contact_height_m = float(SEATED[2, 3])
    cell.arm.contact_stiffness_n_per_m = stiffness_n_per_m
    return cell


def test_the_seating_force_stop_ends_the_step_at_the_first_tick_over_the_seating_force(tick):
    # the plane 0.5 mm below: the 1.5 mm step would end 1 mm into it at 40 N; 0.15 mm per tick, 6 N per tick
    cell = pressing_cell(0.0005, stiffness_n_per_m=40000.0)
    put_target()
    stop = SeatingForceStop("stop", descent(cell), cell.arm, seat_force_n=15.0)
    statuses = tick(stop, cell.clock, 10)
    assert statuses.index(S) < 9 and set(statuses[statuses.index(S):]) == {S}, statuses
    fz = float(stop.seat_wrench.force_n[2])
    assert 15.0 < fz < 15.0 + 6.0 + 1e-9 and "stopped the step on F_z" in stop.feedback_message
    assert cell.arm.call_names()[-1] == "stop"  # the motion in flight was stopped, not run to its end
    # L12 reads the stop's wrench (the same tick), not a later one
    leaf = MeasureFz("L12", cell.arm, SimpleNamespace(status=S), seat_stop=stop)
    assert once(leaf) == S and bb.get(keys.WRENCH).force_n[2] == fz and "seating-force stop" in leaf.feedback_message


def test_a_step_under_the_seating_force_runs_to_its_end_through_the_stop(tick):
    cell = pressing_cell(0.0012)  # ends 0.3 mm into the plane: 6 N
    put_target()
    stop = SeatingForceStop("stop", descent(cell), cell.arm, seat_force_n=15.0)
    assert tick(stop, cell.clock, 11)[-1] == S and stop.seat_wrench is None
    assert "stop" not in cell.arm.call_names() and cell.arm.wrench().force_n[2] == pytest.approx(6.0)
    with pytest.raises(ValueError, match="seat_force_n"):
        SeatingForceStop("bad", descent(cell), cell.arm, seat_force_n=0.0)


def test_at_seated_height_passes_within_the_tolerance_of_the_seated_goal_else_fails():
    cell = make_fake_cell()
    put_target()
    leaf = AtSeatedHeight("L14 at?", cell.arm, tolerance_m=0.002)
    for height_m, status in [(0.0, S), (0.0019, S), (-0.0019, S), (0.0021, F), (-0.0021, F), (0.012, F)]:
        cell.arm._pose = frames.translation(z_m=height_m) @ SEATED
        assert once(leaf) == status, (height_m, leaf.feedback_message)
    assert "does not seat" in leaf.feedback_message
    with pytest.raises(ValueError, match="tolerance_m"):
        AtSeatedHeight("bad", cell.arm, tolerance_m=-1.0)


def test_seating_force_reached_is_the_outcome():
    leaf = SeatingForceReached("L14", horizon=200)
    bb.set(KEY_OUTCOME, "seating_force")
    assert once(leaf) == S
    bb.set(KEY_OUTCOME, "horizon")
    assert once(leaf) == F and "H=200" in leaf.feedback_message


def test_at_seated_height_takes_a_range_where_the_grasp_is_unknown():
    cell = make_fake_cell()
    put_target()
    leaf = AtSeatedHeight("L14 at?", cell.arm, tolerance_m=0.002, seated_heights_m=(0.002, 0.008))
    for height_m, status in [(0.0, S), (0.005, S), (0.0099, S), (-0.0005, F), (0.0105, F), (0.017, F)]:
        cell.arm._pose = frames.translation(z_m=height_m) @ SEATED
        assert once(leaf) == status, (height_m, leaf.feedback_message)
    assert "+2.0 to +8.0 mm where it seats" in leaf.feedback_message
    with pytest.raises(ValueError, match="seated_heights_m"):
        AtSeatedHeight("bad", cell.arm, tolerance_m=0.002, seated_heights_m=(0.008, 0.002))


def test_the_seating_force_stop_fails_safe_on_an_unreadable_wrench_and_forgets_a_stop_on_the_next_step(tick):
    cell = pressing_cell(0.0005, stiffness_n_per_m=40000.0)
    put_target()
    stop = SeatingForceStop("stop", descent(cell), cell.arm, seat_force_n=15.0)
    statuses = tick(stop, cell.clock, 10)
    assert S in statuses and stop.seat_wrench is not None
    cell.arm._pose = frames.translation(z_m=0.02) @ SEATED  # a new step in free air
    stop.stop(Status.INVALID)
    assert tick(stop, cell.clock, 1) == [Status.RUNNING] and stop.seat_wrench is None

    def broken(arm):
        raise ConnectionError("FCI connection lost")

    cell.arm.wrench_fn = broken
    assert tick(stop, cell.clock, 1) == [F] and "could not read the wrench" in stop.feedback_message
    assert cell.arm.call_names()[-1] == "stop"  # the step in flight was stopped
