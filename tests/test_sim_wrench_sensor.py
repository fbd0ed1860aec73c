"""The simulated wrench sensor's bandwidth (a one-step contact impulse is attenuated, a held force passes) and its
readings' stamps."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from drivers.sim.config import WrenchSensorConfig  # noqa: E402
from drivers.sim.wrench_sensor import ContactWrenchSensor  # noqa: E402

DT_S = 1e-3


def sensor(bandwidth_hz, script):
    """A sensor on a stub world whose contact force along z of F_R follows ``script`` (one value a step)."""
    world = SimpleNamespace(config=SimpleNamespace(physics=SimpleNamespace(time_step_s=DT_S)),
                            T_R_G=lambda: np.eye(4), time_s=0.0)
    cfg = WrenchSensorConfig(force_noise_std_n=0.0, torque_noise_std_nm=0.0, force_drift_std_n=0.0,
                             torque_drift_std_nm=0.0, bandwidth_hz=bandwidth_hz)
    s = ContactWrenchSensor(world, cfg, np.random.default_rng(0))
    values = iter(script)
    # The environment pushes up (+z of F_R) on the tool: the tool reads -f_z in F_G = F_R here.
    s._contact_wrench_on_tool_R = lambda p: (np.array([0.0, 0.0, next(values)]), np.zeros(3), 0.0)
    return s


def readings(s, n):
    out = []
    for _ in range(n):
        s.world.time_s += DT_S  # the physics step the sensor measures after
        s.update()
        out.append(-s.reading().force_n[2])
    return np.array(out)


def test_a_one_step_impulse_is_attenuated_by_the_bandwidth():
    s = sensor(20.0, [100.0] + [0.0] * 50)
    r = readings(s, 51)
    expected_peak = 100.0 * (1 - math.exp(-2 * math.pi * 20.0 * DT_S))
    assert r[0] == pytest.approx(expected_peak) and r.max() < 15.0
    assert abs(r[-1]) < 0.1  # decays back to zero


def test_a_held_force_reaches_its_value_within_a_few_time_constants():
    s = sensor(20.0, [10.0] * 100)
    r = readings(s, 100)
    tau_steps = 1 / (2 * math.pi * 20.0 * DT_S)  # ~8 steps
    assert r[int(5 * tau_steps)] == pytest.approx(10.0, abs=0.1)


def test_no_bandwidth_is_unfiltered_and_a_bad_bandwidth_is_refused():
    s = sensor(None, [100.0, 0.0])
    assert list(readings(s, 2)) == pytest.approx([100.0, 0.0])
    with pytest.raises(ValueError, match="bandwidth_hz"):
        sensor(-1.0, [])


def test_a_reading_is_stamped_with_the_physics_step_that_measured_it():
    s = sensor(None, [1.0] * 3)
    assert s.reading().stamp_s == 0.0
    readings(s, 3)
    assert s.reading().stamp_s == pytest.approx(3 * DT_S)
    s.world.time_s += 5 * DT_S  # time passes without a measurement: the reading keeps its stamp
    assert s.reading().stamp_s == pytest.approx(3 * DT_S)
