"""Shared fixtures for the tick-level behaviour tests: a clean blackboard and a tick helper."""
import py_trees
import pytest

TEST_PERIOD_S = 0.01


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


@pytest.fixture
def tick():
    """tick(node, clock, n) -> statuses of n ticks, advancing the cell clock one period after each."""

    def _tick(node, clock, n=1):
        out = []
        for _ in range(n):
            node.tick_once()
            out.append(node.status)
            clock.advance(TEST_PERIOD_S)
        return out

    return _tick
