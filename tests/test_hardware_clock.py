"""The hardware clock: real time on a fixed period grid, overruns counted, never made up."""
import pytest

from drivers.hw_clock import RealTimeClock
from drivers.protocol import Clock


class FakeTime:
    def __init__(self, t0=100.0):
        self.t = t0
        self.sleeps = []

    def monotonic(self):
        return self.t

    def sleep(self, s):
        self.sleeps.append(s)
        self.t += s


def test_advance_sleeps_to_the_next_period_boundary():
    ft = FakeTime()
    clock = RealTimeClock(ft.monotonic, ft.sleep)
    assert isinstance(clock, Clock) and clock.now() == 0.0
    ft.t += 0.004  # a tick that took 4 ms
    clock.advance(0.01)
    assert ft.sleeps == [pytest.approx(0.006)] and clock.now() == pytest.approx(0.01)
    ft.t += 0.002
    clock.advance(0.01)
    assert ft.sleeps[-1] == pytest.approx(0.008) and clock.now() == pytest.approx(0.02)


def test_an_overrun_is_counted_and_the_grid_restarts():
    ft = FakeTime()
    clock = RealTimeClock(ft.monotonic, ft.sleep)
    ft.t += 0.025  # a tick that took 2.5 periods
    clock.advance(0.01)
    assert clock.overruns == 1 and ft.sleeps == []
    clock.advance(0.01)
    assert ft.sleeps == [pytest.approx(0.01)] and clock.now() == pytest.approx(0.035)


def test_bad_period_is_an_error():
    with pytest.raises(ValueError, match="period_s"):
        RealTimeClock().advance(0.0)


def test_real_time_passes():
    clock = RealTimeClock()
    clock.advance(0.002)
    assert clock.now() >= 0.002
