"""Shared fixtures for the tick-level behaviour tests, over the integrators' helpers in behaviours/testing.py."""
import py_trees
import pytest
from py_trees.common import Access

from behaviours.testing import clean_blackboard as _clean_blackboard, tick_n


@pytest.fixture(autouse=True)
def clean_blackboard():
    with _clean_blackboard():
        yield


@pytest.fixture
def tick():
    """tick(node, clock, n) -> statuses of n ticks, advancing the cell clock one period after each."""
    return tick_n


@pytest.fixture
def put():
    """put(key, value): write a blackboard key as a tree would (a client with write access)."""
    client = py_trees.blackboard.Client(name="test-writer")

    def _put(key, value):
        client.register_key(key=key, access=Access.WRITE)
        client.set(key, value)

    return _put


@pytest.fixture(autouse=True)
def run_records_in_tmp(tmp_path_factory, monkeypatch):
    """Run records that a test leaves by default go to a temporary folder, never into the repository's
    recordings/runs/ (the variable reaches the procedures a test starts as subprocesses too)."""
    from recordings.run_layout import RUNS_ROOT_ENV

    monkeypatch.setenv(RUNS_ROOT_ENV, str(tmp_path_factory.mktemp("runs")))
