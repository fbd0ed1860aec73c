"""Tick-level tests of StoreSample, the collections' recording leaf, with the memory and the zarr store."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Access, Status

from behaviours.base import BadInput
from behaviours.recording import StoreSample
from recordings import open_dataset
from recordings.specs import ALIGN, ArraySpec
from recordings.store import MemoryStore, ZarrStore

S, F = Status.SUCCESS, Status.FAILURE
A, B = "/test/a", "/test/b"
SPEC = {"v": ArraySpec((2,), "float64", "m", "F_R", "a vector"), "i": ArraySpec((), "int64", "1", "-", "an index")}


def put(key, value):
    client = py_trees.blackboard.Client(name="test-put")
    client.register_key(key=key, access=Access.WRITE)
    client.set(key, value)


def compose(a, b):
    if b < 0:
        raise BadInput("b: must be >= 0")
    return {"v": np.array([a, a]), "i": b}


def test_store_sample_appends_the_composed_sample_of_the_blackboard_values():
    store = MemoryStore()
    leaf = StoreSample("StoreSample", store, (A, B), compose)
    put(A, 0.5)
    put(B, 3)
    leaf.tick_once()
    assert leaf.status == S and len(store) == 1 and leaf.feedback_message == "sample 0 stored (1 in the store)"
    assert np.array_equal(store.samples[0]["v"], [0.5, 0.5]) and store.samples[0]["i"] == 3


def test_store_sample_reports_through_stored_once_the_sample_is_in():
    store, seen = MemoryStore(), []

    def stored(index, a, b):
        seen.append((index, len(store), a, b))
        return f"kept {index}"

    leaf = StoreSample("StoreSample", store, (A, B), compose, stored=stored)
    put(A, 1.0)
    put(B, 2)
    leaf.tick_once()
    assert leaf.status == S and leaf.feedback_message == "kept 0" and seen == [(0, 1, 1.0, 2)]


def test_store_sample_missing_or_bad_value_is_failure_and_stores_nothing():
    store = MemoryStore()
    leaf = StoreSample("StoreSample", store, (A, B), compose)
    put(A, 1.0)
    leaf.tick_once()
    assert leaf.status == F and B in leaf.feedback_message and len(store) == 0
    put(B, -1)
    leaf.tick_once()
    assert leaf.status == F and "b: must be >= 0" in leaf.feedback_message and len(store) == 0


def test_store_sample_the_store_refuses_is_failure_naming_why(tmp_path):
    store = ZarrStore(tmp_path / "d", SPEC, ALIGN, resume=False)
    store.open({})
    leaf = StoreSample("StoreSample", store, (A,), lambda a: {"v": np.array([a, a])})  # lacks "i"
    put(A, 1.0)
    leaf.tick_once()
    assert leaf.status == F and "store.append" in leaf.feedback_message and "'i'" in leaf.feedback_message
    good = StoreSample("StoreSample", store, (A, B), compose)
    put(B, 7)
    good.tick_once()
    store.close()
    assert good.status == S and [int(i) for i in open_dataset(tmp_path / "d").read("i")] == [7]
