"""Tick-level tests of WrenchGuard, CellTimeout, the safe retreat and guarded()."""
import time

import numpy as np
import py_trees
import pytest

from behaviours.introspect import deepest_failure
from py_trees.common import Status

from behaviours import params
from behaviours.guard_check import check_guards, checked
from behaviours.guards import CellTimeout, WrenchGuard
from behaviours.motion import MoveBy
from behaviours.retreat import guarded, safe_retreat
from behaviours.runner import run
from behaviours.sensing import WaitWrenchSettled
from drivers import frames
from drivers.fake import make_fake_cell
from drivers.protocol import Frame, MotionStatus, Wrench, WrenchLimit

R, S, F, I = Status.RUNNING, Status.SUCCESS, Status.FAILURE, Status.INVALID
REFLEX = WrenchLimit(force_n=25.0, torque_nm=2.0)
GUARD = WrenchLimit(force_n=10.0, torque_nm=1.0)


def push(fz, tz=0.0):
    return Wrench([0.0, 0.0, fz], [0.0, 0.0, tz])


def guarded_move(cell, ticks=10, limit=GUARD):
    move = MoveBy("Move", cell.arm, REFLEX, offset=frames.translation(z_m=0.01))
    return WrenchGuard("Guard", move, cell.arm, limit), move


def test_guard_passes_child_through(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    guard, move = guarded_move(cell)
    assert tick(guard, cell.clock, 3) == [R, R, S]
    assert move.status == S and cell.arm.count("stop") == 0
    assert guard.limit is GUARD


def test_a_guard_over_a_sequence_says_what_the_child_it_ended_on_said(tick):
    """A guard over several leaves (a move and the settle after it) passes on the message of the leaf that ended
    the sequence: a fault inside it is named, not just 'ok'."""
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    move = MoveBy("Move", cell.arm, REFLEX, offset=frames.translation(z_m=0.01))

    class Refused(py_trees.behaviour.Behaviour):
        def update(self):
            self.feedback_message = "motion refused by the driver"
            return F

    failing = Refused("Refused")
    guard = WrenchGuard("Guard", py_trees.composites.Sequence("MoveAndMore", memory=True, children=[move, failing]),
                        cell.arm, GUARD)
    statuses = tick(guard, cell.clock, 3)
    assert statuses[-1] == F and guard.feedback_message == "ok: motion refused by the driver"


def test_guard_trip_mid_motion_stops_arm_in_same_tick():
    # the wrench crosses the guard (not the reflex) at tick index 3
    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_sequence=[push(0)] * 3 + [push(12.0)]))
    guard, move = guarded_move(cell)
    statuses = []
    for _ in range(3):
        guard.tick_once()
        statuses.append(guard.status)
        cell.clock.advance(0.01)
    assert statuses == [R, R, R] and cell.arm.motion_state().status == MotionStatus.RUNNING
    guard.tick_once()  # the tick that sees 12 N
    assert guard.status == F
    assert cell.arm.count("stop") == 1  # stopped in this tick, before any clock advance
    assert cell.arm.motion_state().status == MotionStatus.STOPPED
    assert move.status == I
    assert "guard tripped" in guard.feedback_message and "+12.00" in guard.feedback_message
    assert guard.tripped_wrench.force_n[2] == 12.0
    assert cell.arm.count("move_by") == 1


def test_guard_reads_wrench_before_ticking_child():
    cell = make_fake_cell(arm=dict(wrench_sequence=[push(50.0)]))
    guard, move = guarded_move(cell)
    guard.tick_once()
    assert guard.status == F and cell.arm.count("move_by") == 0 and move.status == I
    assert cell.arm.count("stop") == 0  # nothing was moving


def test_guard_torque_and_nan_trip():
    cell = make_fake_cell(arm=dict(wrench_sequence=[push(0.0, tz=1.5)]))
    guard, _ = guarded_move(cell)
    guard.tick_once()
    assert guard.status == F and "|tau|=1.500" in guard.feedback_message
    cell2 = make_fake_cell(arm=dict(wrench_sequence=[push(np.nan)]))
    guard2, _ = guarded_move(cell2)
    guard2.tick_once()
    assert guard2.status == F and "non-finite" in guard2.feedback_message


def test_guard_unreadable_wrench_trips_and_stops():
    cell = make_fake_cell(arm=dict(motion_ticks=5))
    guard, _ = guarded_move(cell)
    guard.tick_once()
    cell.clock.advance(0.01)

    def broken():
        raise TimeoutError("no FT data")

    cell.arm.wrench = broken
    guard.tick_once()
    assert guard.status == F and "no FT data" in guard.feedback_message and cell.arm.count("stop") == 1


def frozen(stamp_s=0.0, fz=0.0):
    """A wrench script of a sensor that stopped updating at ``stamp_s``: every reading keeps that stamp."""
    return lambda arm: Wrench([0.0, 0.0, fz], np.zeros(3), stamp_s=stamp_s)


def test_guard_trips_on_a_wrench_that_stopped_updating_and_stops_the_arm(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=20, wrench_fn=frozen(stamp_s=0.0)))
    guard, move = guarded_move(cell)
    guard.setup(clock=cell.clock)
    assert params.WRENCH_MAX_AGE_S < params.TICK_PERIOD_S  # a reading left over from the tick before is stale
    assert tick(guard, cell.clock, 2) == [R, F]
    assert "wrench not updated for 0.010 s" in guard.feedback_message and "stale" in guard.feedback_message
    assert cell.arm.count("stop") == 1 and move.status == I
    assert guard.tripped_wrench is None  # not a force: no stop wrench


def test_guard_passes_a_live_wrench_over_a_long_motion(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=20))  # the fake stamps every reading with the clock's time
    guard, _ = guarded_move(cell)
    guard.setup(clock=cell.clock)
    assert tick(guard, cell.clock, 21) == [R] * 20 + [S]


def test_guard_without_a_clock_or_a_stamp_does_not_judge_the_age(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_fn=frozen(stamp_s=0.0)))
    guard, _ = guarded_move(cell)  # never set up: no clock
    assert tick(guard, cell.clock, 11)[-1] == S

    class Unstamped:
        """An arm whose readings carry no stamp (a driver that cannot tell their age)."""

        def __init__(self, arm):
            self._arm = arm

        def __getattr__(self, name):
            return getattr(self._arm, name)

        def wrench(self):
            w = self._arm.wrench()
            return Wrench(w.force_n, w.torque_nm)

    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_fn=frozen(stamp_s=0.0)))
    arm = Unstamped(cell.arm)
    guard = WrenchGuard("Guard", MoveBy("Move", arm, REFLEX, offset=frames.translation(z_m=0.01)), arm, GUARD)
    guard.setup(clock=cell.clock)
    assert tick(guard, cell.clock, 11)[-1] == S


def test_the_runner_hands_its_clock_to_every_guard():
    cell = make_fake_cell(arm=dict(motion_ticks=20, wrench_fn=frozen(stamp_s=0.0)))
    root = checked(guarded(procedure_with_guard(cell), cell.arm, cell.clock), params.MAX_GUARD_LIMIT)
    r = run(root, cell.clock, arm=cell.arm, print_fn=lambda *_: None)
    assert r.status == F and r.failed_node.endswith("Proc/Guard") and "wrench not updated" in r.message
    assert cell.arm.call_names() == ["move_by", "stop", "stop"]  # the retreat's guard is blind too: no back-off


def test_guard_preempted_from_above_stops_arm_once(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=10))
    guard, _ = guarded_move(cell)
    assert tick(guard, cell.clock, 2) == [R, R]
    guard.stop(I)
    guard.stop(I)
    assert cell.arm.count("stop") == 1


def test_guard_over_subtree_stops_the_running_leaf():
    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_sequence=[push(0)] * 2 + [push(11.0)]))
    move = MoveBy("Move", cell.arm, REFLEX, offset=frames.translation(z_m=0.01))
    seq = py_trees.composites.Sequence("Seq", memory=True, children=[py_trees.behaviours.Success("Ok"), move])
    guard = WrenchGuard("Guard", seq, cell.arm, GUARD)
    for _ in range(2):
        guard.tick_once()
        cell.clock.advance(0.01)
    guard.tick_once()
    assert guard.status == F and cell.arm.count("stop") == 1 and seq.status == I


def test_cell_timeout_uses_cell_clock_not_wall_clock(tick, monkeypatch):
    cell = make_fake_cell(arm=dict(motion_ticks=1000))
    move = MoveBy("Move", cell.arm, REFLEX, offset=frames.translation(z_m=0.01))
    timeout = CellTimeout("Timeout", move, cell.clock, duration_s=0.05)
    monkeypatch.setattr(time, "monotonic", lambda: (_ for _ in ()).throw(AssertionError("wall clock read")))
    assert tick(timeout, cell.clock, 6) == [R] * 5 + [F]
    assert "0.05 s of cell time" in timeout.feedback_message
    assert cell.arm.count("stop") == 1 and move.status == I


def test_cell_timeout_passes_result_through(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=1))
    move = MoveBy("Move", cell.arm, REFLEX, offset=frames.translation(z_m=0.01))
    timeout = CellTimeout("Timeout", move, cell.clock, duration_s=1.0)
    assert tick(timeout, cell.clock, 2) == [R, S]
    with pytest.raises(ValueError):
        CellTimeout("Bad", move, cell.clock, duration_s=0.0)


def test_safe_retreat_stops_then_backs_off_compliantly(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=3))
    z0 = cell.arm.pose()[2, 3]
    retreat = safe_retreat(cell.arm, cell.clock)
    check_guards(retreat, params.MAX_GUARD_LIMIT)  # itself guarded
    assert tick(retreat, cell.clock, 4) == [R, R, R, S]
    assert cell.arm.call_names() == ["stop", "move_by"]
    _, offset, frame, limit, speed, stiffness = cell.arm.calls[1]
    np.testing.assert_allclose(offset[:3, 3], [0, 0, -params.RETREAT_DISTANCE_M])
    assert frame == Frame.GRIPPER and stiffness == params.RETREAT_STIFFNESS and limit == params.RETREAT_LIMIT
    assert speed == params.RETREAT_SPEED_SCALE
    assert cell.arm.pose()[2, 3] == pytest.approx(z0 + params.RETREAT_DISTANCE_M)  # -z_G is up


def procedure_with_guard(cell, wrench_trip_tick=None, reflex=REFLEX):
    move = MoveBy("Move", cell.arm, reflex, offset=frames.translation(z_m=0.01))
    return py_trees.composites.Sequence("Proc", memory=True, children=[WrenchGuard("Guard", move, cell.arm, GUARD)])


def test_guarded_success_passes_through(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    root = guarded(procedure_with_guard(cell), cell.arm, cell.clock)
    assert tick(root, cell.clock, 3) == [R, R, S]
    assert cell.arm.count("stop") == 0 and cell.arm.count("move_by") == 1


def test_guarded_guard_trip_retreats_then_reports_failure(tick):
    seq = [push(0)] * 2 + [push(12.0)] * 1 + [push(3.0)]
    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_sequence=seq))
    root = guarded(procedure_with_guard(cell), cell.arm, cell.clock)
    statuses = tick(root, cell.clock, 13)
    # ticks 1-2 move; tick 3 the guard trips and the retreat starts in the same tick; 10 ticks of back-off
    assert statuses == [R] * 12 + [F]
    assert cell.arm.call_names() == ["move_by", "stop", "stop", "move_by"]  # leaf terminate, StopArm, BackOff
    failed = root.children[1].children[-1]
    assert failed.name == "ProcedureFailed"
    assert "Proc/Guard" in failed.cause_path and "guard tripped" in failed.cause_message
    assert "retreated" in failed.feedback_message
    # the retreat really moved back along -z of F_G
    offsets = [c[1] for c in cell.arm.calls if c[0] == "move_by"]
    assert offsets[-1][2, 3] == pytest.approx(-params.RETREAT_DISTANCE_M)


def test_guarded_retreat_failure_is_failure_too(tick):
    # the wrench stays above the retreat guard: the retreat waits relief_wait_s, cannot run, root still FAILURE
    cell = make_fake_cell(arm=dict(motion_ticks=10, wrench_sequence=[push(0), push(40.0)]))
    root = guarded(procedure_with_guard(cell), cell.arm, cell.clock)
    wait_ticks = round(params.RETREAT_RELIEF_WAIT_S / params.TICK_PERIOD_S)
    statuses = tick(root, cell.clock, 1 + wait_ticks + 1)
    assert statuses == [R] * (1 + wait_ticks) + [F]
    retreat = root.children[1].children[1].children[0]
    assert retreat.name == "SafeRetreat" and retreat.status == F
    assert retreat.children[1].name == "WaitWrenchWithinRetreatLimit" and retreat.children[1].status == F
    assert cell.arm.count("stop") >= 1 and cell.arm.count("move_by") == 1  # the procedure's move only
    # the report names the first fault (the procedure's guard) and the second (the retreat's wait)
    node, message = deepest_failure(root)
    assert node.name == "RetreatFailed" and "Proc/Guard" in node.cause_path
    assert "guard tripped" in message and "safe retreat failed too" in message
    assert "WaitWrenchWithinRetreatLimit" in message and "still beyond" in message


def test_the_retreat_waits_for_the_trip_wrench_to_relax_before_backing_off(tick):
    # the trip reading (40 N, over the retreat's 25 N) decays once the arm holds: the retreat then backs off
    seq = [push(0), push(40.0), push(40.0), push(30.0), push(10.0)]
    cell = make_fake_cell(arm=dict(motion_ticks=3, wrench_sequence=seq))
    root = guarded(procedure_with_guard(cell), cell.arm, cell.clock)
    statuses = tick(root, cell.clock, 8)
    assert statuses[-1] == F and F not in statuses[:-1]
    retreat = root.children[1].children[1].children[0]
    assert retreat.children[1].status == S and retreat.children[2].status == S  # waited, then backed off
    offsets = [c[1] for c in cell.arm.calls if c[0] == "move_by"]
    assert len(offsets) == 2 and offsets[-1][2, 3] == pytest.approx(-params.RETREAT_DISTANCE_M)
    assert "retreated" in root.children[1].children[-1].feedback_message


def test_guard_over_non_motion_leaf(tick):
    cell = make_fake_cell(arm=dict(wrench_sequence=[push(0), push(30.0)]))
    wait = WaitWrenchSettled("Settle", cell.arm, cell.clock)
    guard = WrenchGuard("Guard", wait, cell.arm, GUARD)
    assert tick(guard, cell.clock, 2) == [R, F]
    assert wait.status == I


def test_safe_retreat_climbs_to_a_safe_height(tick):
    cell = make_fake_cell(arm=dict(motion_ticks=2))
    z0 = cell.arm.pose()[2, 3]  # 0.3 m, z_G pointing down
    retreat = safe_retreat(cell.arm, cell.clock, params.RetreatParams(distance_m=0.01, safe_height_m=z0 + 0.05))
    assert tick(retreat, cell.clock, 3) == [R, R, S]
    assert cell.arm.pose()[2, 3] == pytest.approx(z0 + 0.05)
    # already higher than the safe height: the minimum distance still applies
    retreat2 = safe_retreat(cell.arm, cell.clock, params.RetreatParams(distance_m=0.01, safe_height_m=0.0))
    assert tick(retreat2, cell.clock, 3)[-1] == S
    assert cell.arm.pose()[2, 3] == pytest.approx(z0 + 0.06)
