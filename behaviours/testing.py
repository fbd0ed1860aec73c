"""Helpers for integrators' tick-level tests of a behaviour: a clean blackboard and a tick loop on the cell clock.

    from behaviours.testing import clean_blackboard, tick_n
    statuses = tick_n(leaf, cell.clock, 3)     # tick, then advance the clock one period, three times
"""
from __future__ import annotations

import contextlib
from typing import Iterator, List

import py_trees
from py_trees.common import Status

#: the period the tick helpers advance the cell clock by (s).
TEST_PERIOD_S = 0.01


def tick_n(node: py_trees.behaviour.Behaviour, clock, n: int = 1, period_s: float = TEST_PERIOD_S) -> List[Status]:
    """The statuses of ``n`` ticks of ``node``, the cell clock advanced one ``period_s`` after each."""
    out = []
    for _ in range(n):
        node.tick_once()
        out.append(node.status)
        clock.advance(period_s)
    return out


@contextlib.contextmanager
def clean_blackboard() -> Iterator[None]:
    """An empty py_trees blackboard for the block, emptied again after it (keys never leak between tests)."""
    py_trees.blackboard.Blackboard.clear()
    try:
        yield
    finally:
        py_trees.blackboard.Blackboard.clear()
