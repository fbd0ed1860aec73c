"""Tick-level tests of CloseGripper and OpenGripper on the fake gripper."""
import pytest
from py_trees.common import Status

from behaviours.gripper import CloseGripper, OpenGripper
from drivers.fake import make_fake_cell
from drivers.protocol import PAPER_GRASP_FORCE_N

R, S, F = Status.RUNNING, Status.SUCCESS, Status.FAILURE


def test_close_defaults_to_paper_force_and_waits_while_busy(tick):
    cell = make_fake_cell(gripper=dict(action_ticks=2))
    leaf = CloseGripper("Close", cell.gripper)
    assert tick(leaf, cell.clock, 3) == [R, R, S]
    assert cell.gripper.calls == [("grasp", PAPER_GRASP_FORCE_N)]
    assert PAPER_GRASP_FORCE_N == 70.0


def test_close_on_nothing_fails_with_width():
    cell = make_fake_cell(gripper=dict(action_ticks=0, holds_object=False))
    leaf = CloseGripper("Close", cell.gripper, force_n=40.0)
    leaf.tick_once()
    assert leaf.status == F and "closed on nothing" in leaf.feedback_message
    assert cell.gripper.calls == [("grasp", 40.0)]
    leaf2 = CloseGripper("Close2", cell.gripper, require_object=False)
    leaf2.tick_once()
    assert leaf2.status == S


def test_open_to_width(tick):
    cell = make_fake_cell(gripper=dict(action_ticks=1))
    leaf = OpenGripper("Open", cell.gripper, width_m=0.03)
    assert tick(leaf, cell.clock, 2) == [R, S]
    assert cell.gripper.calls == [("open", 0.03)] and cell.gripper.width() == pytest.approx(0.03)


def test_gripper_driver_error_is_failure():
    cell = make_fake_cell()

    def broken(force_n):
        raise OSError("gripper offline")

    cell.gripper.grasp = broken
    leaf = CloseGripper("Close", cell.gripper)
    leaf.tick_once()
    assert leaf.status == F and "gripper offline" in leaf.feedback_message


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_bad_force_rejected_at_build(bad):
    with pytest.raises(ValueError, match="force_n"):
        CloseGripper("Close", make_fake_cell().gripper, force_n=bad)
