"""Shared fixtures for the tick-level behaviour tests, over the integrators' helpers in behaviours/testing.py."""
import pytest

from behaviours.testing import clean_blackboard as _clean_blackboard, tick_n


@pytest.fixture(autouse=True)
def clean_blackboard():
    with _clean_blackboard():
        yield


@pytest.fixture
def tick():
    """tick(node, clock, n) -> statuses of n ticks, advancing the cell clock one period after each."""
    return tick_n
