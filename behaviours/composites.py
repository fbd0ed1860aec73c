"""Loops as composites: ``While`` (test, then body), ``DoUntil`` (body, then exit test), ``RepeatUntilDone``.

py_trees has no loop with an exit test; these are the three the procedures need (Algorithm 1's
outer and servo loops, the collections' per-sample and per-grasp loops). Each ends at most one
iteration per tick, so a loop that never exits still yields to the runner, the guards and the budget.
"""
from __future__ import annotations

from typing import Callable, Iterator

import py_trees
from py_trees.common import Status

from behaviours.introspect import deepest_failure


class _TwoChildLoop(py_trees.composites.Composite):
    """What While and DoUntil share: two children ticked in turn (at most one iteration per tick), an
    iteration count and its safety net. A subclass says what each child's status means."""

    def __init__(self, name: str, first: py_trees.behaviour.Behaviour, second: py_trees.behaviour.Behaviour,
                 max_iterations: int):
        super().__init__(name, children=[first, second])
        self.max_iterations = int(max_iterations)
        self.iterations = 0
        self._at_second = False

    def initialise(self) -> None:
        self.iterations = 0
        self._at_second = False
        self.feedback_message = ""

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self.status != Status.RUNNING:  # ticked anew: iteration 0, both children reset
            for c in self.children:
                if c.status != Status.INVALID:
                    c.stop(Status.INVALID)
            self.initialise()
        first, second = self.children
        if not self._at_second:
            self.current_child = first
            yield from first.tick()
            if not self._after_first(first.status):
                yield self
                return
            self._at_second = True
        self.current_child = second
        yield from second.tick()
        self._after_second(second.status)
        yield self

    def _after_first(self, status: Status) -> bool:
        """Set this loop's status after the first child ticked; True: tick the second in this tick."""
        raise NotImplementedError

    def _after_second(self, status: Status) -> None:
        """Set this loop's status after the second child ticked."""
        raise NotImplementedError

    def _running(self) -> bool:
        self.status = Status.RUNNING
        return False

    def _finish(self, status: Status, msg: str) -> bool:
        self.feedback_message = msg
        self.stop(status)
        return False

    def _safety_net(self) -> bool:
        return self._finish(Status.FAILURE, f"safety net: more than {self.max_iterations} iterations")


class While(_TwoChildLoop):
    """``while condition: body``. Children: [condition, body].

    Each iteration ticks the condition: FAILURE ends the loop with SUCCESS; SUCCESS ticks the body.
    The body's FAILURE is the loop's FAILURE (a fault, never a normal exit); its SUCCESS ends the
    iteration, and the next one starts on the next tick (one iteration per tick at most, so a loop
    that never exits still yields to the runner, the guards and the budget). ``max_iterations`` is a
    safety net: FAILURE when exceeded.
    """

    def __init__(self, name: str, condition: py_trees.behaviour.Behaviour, body: py_trees.behaviour.Behaviour,
                 max_iterations: int = 10_000):
        super().__init__(name, condition, body, max_iterations)

    condition = property(lambda self: self.children[0], doc="the loop's test, ticked first")
    body = property(lambda self: self.children[1], doc="the loop's body, ticked while the test succeeds")

    def _after_first(self, status: Status) -> bool:
        if status == Status.RUNNING:
            return self._running()
        if status == Status.FAILURE:
            found = deepest_failure(self.condition)
            return self._finish(Status.SUCCESS, f"exit after {self.iterations} iterations: "
                                                f"{found[1] if found else self.condition.feedback_message}")
        if self.iterations >= self.max_iterations:
            return self._safety_net()
        return True

    def _after_second(self, status: Status) -> None:
        if status == Status.FAILURE:
            self._finish(Status.FAILURE, f"body failed in iteration {self.iterations + 1}")
            return
        if status == Status.SUCCESS:
            self.iterations += 1
            self._at_second = False
            self.feedback_message = f"{self.iterations} iterations"
        self.status = Status.RUNNING


class DoUntil(_TwoChildLoop):
    """``while True: body; if until: terminate``. Children: [body, until].

    After each successful body the exit test ``until`` is ticked: SUCCESS ends the loop with SUCCESS,
    FAILURE starts the next iteration on the next tick. The body's FAILURE is the loop's FAILURE.
    ``max_iterations`` is a safety net (FAILURE when exceeded).
    """

    def __init__(self, name: str, body: py_trees.behaviour.Behaviour, until: py_trees.behaviour.Behaviour,
                 max_iterations: int = 10_000):
        super().__init__(name, body, until, max_iterations)

    body = property(lambda self: self.children[0], doc="the loop's body, ticked first")
    until = property(lambda self: self.children[1], doc="the exit test, ticked after each successful body")

    def _after_first(self, status: Status) -> bool:
        if status == Status.FAILURE:
            return self._finish(Status.FAILURE, f"body failed in iteration {self.iterations + 1}")
        if status == Status.RUNNING:
            return self._running()
        return True

    def _after_second(self, status: Status) -> None:
        if status == Status.SUCCESS:
            self.iterations += 1
            self._finish(Status.SUCCESS, f"terminated after {self.iterations} iterations: {self.until.feedback_message}")
        elif status == Status.FAILURE:
            self.iterations += 1
            self._at_second = False
            # "go on" is the exit test's normal answer, not a fault: clear it, so a later failure of the
            # body is the one failure-cause reports find (behaviours.introspect.deepest_failure)
            self.until.stop(Status.INVALID)
            if self.iterations >= self.max_iterations:
                self._safety_net()
            else:
                self.feedback_message = f"{self.iterations} iterations; {self.until.feedback_message}"
                self.status = Status.RUNNING
        else:  # the exit test is still running: the iteration is not over
            self.status = Status.RUNNING


class RepeatUntilDone(py_trees.decorators.Decorator):
    """Tick the child again after each SUCCESS until ``done()``; FAILURE when it fails.

    ``done()`` is asked before the first tick too, so a resumed collection that is already complete
    ends at once with SUCCESS and ``idle_message``.
    """

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, done: Callable[[], bool],
                 idle_message: str = "nothing left to do"):
        super().__init__(name=name, child=child)
        self.done = done
        self.idle_message = idle_message

    def tick(self):
        if self.status != Status.RUNNING:
            self.initialise()
            if self.done():
                self.feedback_message = self.idle_message
                self.status = Status.SUCCESS
                yield self
                return
        yield from self.decorated.tick()
        s = self.decorated.status
        new = Status.RUNNING if s == Status.SUCCESS and not self.done() else s
        self.feedback_message = self.decorated.feedback_message
        if new != Status.RUNNING:
            self.stop(new)
        self.status = new
        yield self

    def update(self) -> Status:  # not used by tick()
        return self.decorated.status
