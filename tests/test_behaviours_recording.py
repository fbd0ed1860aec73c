"""Tick-level tests of RecordSample (with the in-memory writer) and Teach."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

from behaviours import keys
from behaviours.recording import DatasetWriter, InMemoryWriter, RecordSample
from behaviours.teach import Teach
from drivers import frames
from drivers.fake import make_fake_cell

S, F = Status.SUCCESS, Status.FAILURE


@pytest.fixture
def put():
    client = py_trees.blackboard.Client(name="test-writer")

    def _put(key, value):
        client.register_key(key=key, access=Access.WRITE)
        client.set(key, value)

    return _put


def test_record_sample_copies_fields(put):
    w = InMemoryWriter()
    assert isinstance(w, DatasetWriter)
    leaf = RecordSample("Rec", w, {"tactile": keys.TACTILE_IMAGE, "label": keys.RECORD_LABEL})
    img = np.full((2, 2, 3), 7, np.uint8)
    put(keys.TACTILE_IMAGE, img)
    put(keys.RECORD_LABEL, {"x_m": 0.001})
    leaf.tick_once()
    assert leaf.status == S and len(w) == 1
    img[:] = 0  # the writer must have copied
    assert w.samples[0]["tactile"][0, 0, 0] == 7 and w.samples[0]["label"] == {"x_m": 0.001}


def test_record_sample_missing_and_optional(put):
    w = InMemoryWriter()
    leaf = RecordSample("Rec", w, {"tactile": keys.TACTILE_IMAGE, "wrench": keys.WRENCH}, optional=("wrench",))
    leaf.tick_once()
    assert leaf.status == F and keys.TACTILE_IMAGE in leaf.feedback_message and len(w) == 0
    put(keys.TACTILE_IMAGE, np.zeros((2, 2, 3), np.uint8))
    leaf.tick_once()
    assert leaf.status == S and w.samples[0]["wrench"] is None


def test_record_sample_writer_error_is_failure(put):
    class Broken:
        def append(self, sample):
            raise IOError("disk full")

    put(keys.RECORD_LABEL, {})
    leaf = RecordSample("Rec", Broken(), {"label": keys.RECORD_LABEL})
    leaf.tick_once()
    assert leaf.status == F and "disk full" in leaf.feedback_message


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
