"""Tick-level tests of the leaves both collections share: OpenStore, SeatByOperator, NotHolding / IsHolding."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

from behaviours.base import BadInput
from behaviours.collection import IsHolding, NotHolding, OpenStore, SeatByOperator, from_source
from drivers.fake import make_fake_cell
from recordings.specs import ALIGN, align_spec
from recordings.store import MemoryStore, ZarrStore

S, F = Status.SUCCESS, Status.FAILURE
KEY = "/test/target"


def put(key, value):
    client = py_trees.blackboard.Client(name="test-put")
    client.register_key(key=key, access=Access.WRITE)
    client.set(key, value)


def test_open_store_opens_once_with_the_metadata_of_the_blackboard_value():
    store, calls = MemoryStore(), []
    leaf = OpenStore("OpenStore", store, lambda v: calls.append(v) or {"target": v}, key=KEY)
    leaf.tick_once()
    assert leaf.status == F and KEY in leaf.feedback_message and store.metadata is None  # nothing to record yet
    put(KEY, 3)
    leaf.tick_once()
    leaf.tick_once()
    assert leaf.status == S and calls == [3] and store.metadata == {"target": 3}
    assert leaf.feedback_message == "store open: 0 samples, 0 rejected"


def test_open_store_that_the_store_refuses_is_failure_naming_why(tmp_path):
    store = ZarrStore(tmp_path / "d", align_spec((4, 6)), ALIGN, resume=False)
    put(KEY, 1)
    leaf = OpenStore("OpenStore", store, lambda v: {"bad": object()}, key=KEY)  # not JSON: the writer refuses it
    leaf.tick_once()
    assert leaf.status == F and "cannot open the store" in leaf.feedback_message and "JSON" in leaf.feedback_message
    assert not leaf.opened


def test_seat_by_operator_asks_for_a_teach_and_ignores_the_pose():
    cell = make_fake_cell()
    leaf = SeatByOperator("SeatByOperator", cell.arm)
    leaf.tick_once()
    assert leaf.status == S and cell.arm.count("teach") == 1
    bad = make_fake_cell(arm=dict(teach_pose=np.full((4, 4), np.nan)))
    leaf = SeatByOperator("SeatByOperator", bad.arm)
    leaf.tick_once()
    assert leaf.status == F and "arm.teach()" in leaf.feedback_message


@pytest.mark.parametrize("holds", [True, False])
def test_not_holding_and_is_holding_are_opposites(holds):
    cell = make_fake_cell(gripper=dict(action_ticks=0, holds_object=holds))
    cell.gripper.grasp()
    not_holding, is_holding = NotHolding("NotHolding", cell.gripper), IsHolding("IsHolding", cell.gripper)
    not_holding.tick_once()
    is_holding.tick_once()
    assert (not_holding.status, is_holding.status) == ((F, S) if holds else (S, F))


def test_from_source_names_what_raised():
    assert from_source(lambda: 4, "target") == 4
    with pytest.raises(BadInput, match="target source raised ZeroDivisionError"):
        from_source(lambda: 1 / 0, "target")
    with pytest.raises(BadInput, match="^own$"):
        from_source(lambda: (_ for _ in ()).throw(BadInput("own")), "target")
