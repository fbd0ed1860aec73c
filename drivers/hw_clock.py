"""The hardware cell's clock: real time from ``time.monotonic`` (the project's one wall-clock reader)."""
from __future__ import annotations

import time
from typing import Callable


class RealTimeClock:
    """``drivers.protocol.Clock`` in real time: ``advance`` sleeps to the next period boundary.

    Boundaries are kept on a fixed grid (start + k * period) so that tick rates do not drift; a tick that
    overran its boundary is not made up: the grid restarts at the late time and ``overruns`` counts it.
    """

    def __init__(self, monotonic: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep):
        self._monotonic = monotonic
        self._sleep = sleep
        self._start_s = monotonic()
        self._deadline_s = self._start_s
        self.overruns = 0

    def now(self) -> float:
        return self._monotonic() - self._start_s

    def advance(self, period_s: float) -> None:
        if not period_s > 0.0:
            raise ValueError(f"advance period_s: expected a positive number of seconds, got {period_s!r}")
        deadline = self._deadline_s + period_s
        now = self._monotonic()
        if now > deadline:
            self.overruns += 1
            deadline = now
        else:
            self._sleep(deadline - now)
        self._deadline_s = deadline
