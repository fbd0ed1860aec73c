"""Tick-level tests of the loops in behaviours/composites.py."""
import py_trees
from py_trees.common import Status

from behaviours.composites import DoUntil, RepeatUntilDone, While


class Count(py_trees.behaviour.Behaviour):
    """SUCCESS on every tick, counting them."""

    def __init__(self, name="count"):
        super().__init__(name)
        self.n = 0

    def update(self):
        self.n += 1
        return Status.SUCCESS


def ticks(node, n):
    out = []
    for _ in range(n):
        node.tick_once()
        out.append(node.status)
    return out


def test_while_runs_one_body_per_tick_and_stops_at_the_safety_net():
    c = Count()
    loop = While("w", condition=py_trees.behaviours.Success("yes"), body=c, max_iterations=3)
    assert ticks(loop, 4) == [Status.RUNNING] * 3 + [Status.FAILURE]
    assert c.n == 3 and "safety net" in loop.feedback_message


def test_while_exits_with_success_when_its_condition_fails():
    c = Count()
    loop = While("w", condition=py_trees.behaviours.Failure("no"), body=c)
    assert ticks(loop, 1) == [Status.SUCCESS]
    assert c.n == 0 and "exit after 0 iterations" in loop.feedback_message


def test_while_fails_when_its_body_fails():
    loop = While("w", condition=py_trees.behaviours.Success("yes"), body=py_trees.behaviours.Failure("body"))
    assert ticks(loop, 1) == [Status.FAILURE]
    assert "body failed in iteration 1" in loop.feedback_message


def test_do_until_tests_after_each_body_and_stops_at_the_safety_net():
    d = DoUntil("d", body=Count(), until=py_trees.behaviours.Failure("never"), max_iterations=2)
    assert ticks(d, 2) == [Status.RUNNING, Status.FAILURE]
    assert d.body.n == 2


def test_do_until_ends_with_success_when_its_exit_test_succeeds():
    d = DoUntil("d", body=Count(), until=py_trees.behaviours.Success("done"))
    assert ticks(d, 1) == [Status.SUCCESS]
    assert d.body.n == 1 and "terminated after 1 iterations" in d.feedback_message


def test_repeat_until_done_repeats_its_child_until_done():
    c = Count()
    loop = RepeatUntilDone("r", c, done=lambda: c.n >= 3)
    assert ticks(loop, 3) == [Status.RUNNING, Status.RUNNING, Status.SUCCESS]
    assert c.n == 3


def test_repeat_until_done_already_done_never_ticks_its_child():
    c = Count()
    loop = RepeatUntilDone("r", c, done=lambda: True, idle_message="nothing left to collect")
    assert ticks(loop, 1) == [Status.SUCCESS]
    assert c.n == 0 and loop.feedback_message == "nothing left to collect"


def test_repeat_until_done_fails_when_its_child_fails():
    loop = RepeatUntilDone("r", py_trees.behaviours.Failure("f"), done=lambda: False)
    assert ticks(loop, 1) == [Status.FAILURE]


class RunningOnce(py_trees.behaviour.Behaviour):
    """RUNNING on its first tick of each run, then ``then``."""

    def __init__(self, then=Status.SUCCESS):
        super().__init__("running-once")
        self.then, self.ticks = then, 0

    def initialise(self):
        self.ticks = 0

    def update(self):
        self.ticks += 1
        return Status.RUNNING if self.ticks == 1 else self.then


def test_do_until_counts_no_iteration_while_its_exit_test_runs():
    d = DoUntil("d", body=Count(), until=RunningOnce(then=Status.SUCCESS))
    assert ticks(d, 1) == [Status.RUNNING] and d.iterations == 0 and d.body.n == 1
    assert ticks(d, 1) == [Status.SUCCESS] and d.iterations == 1 and d.body.n == 1  # the body is not ticked again


def test_while_ticks_its_body_in_the_tick_its_condition_succeeds():
    c = Count()
    loop = While("w", condition=RunningOnce(then=Status.SUCCESS), body=c, max_iterations=1)
    assert ticks(loop, 1) == [Status.RUNNING] and c.n == 0
    assert ticks(loop, 1) == [Status.RUNNING] and c.n == 1 and loop.iterations == 1
