"""The sim's seating criterion, on part poses set directly (no physics): the rectangular opening's clearance
applies per axis, so a shell pressed into a corner is seated and one past a wall is not."""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from drivers import frames
from drivers.sim.scenario import Scenario
from drivers.sim.scoring import SEATED_LATERAL_TOLERANCE_M, SimScoring


def scoring_at(T_rec_p: np.ndarray, scenario: Scenario = None) -> SimScoring:
    sc = scenario or Scenario()
    T_R_p = sc.T_R_rec() @ T_rec_p
    world = SimpleNamespace(scenario=sc, part=sc.part_type(), T_R_p=lambda: T_R_p, T_R_G=lambda: np.eye(4))
    return SimScoring(world, sensor=None)


def seated_at(dx_m: float, dy_m: float, depth_m: float = None, tilt_rad: float = 0.0) -> SimScoring:
    sc = Scenario()
    depth = sc.part_type().shell_size_m[2] if depth_m is None else depth_m
    return scoring_at(frames.translation(dx_m, dy_m, depth) @ frames.rot_y(tilt_rad), sc)


def test_centred_at_full_depth_is_seated():
    s = seated_at(0.0, 0.0)
    assert s.is_seated()
    assert s.lateral_error_m() == pytest.approx(0.0, abs=1e-12)


def test_corner_within_clearance_is_seated_though_its_norm_exceeds_either_clearance():
    cx, cy = Scenario().clearance_per_side_m
    s = seated_at(-(cx + 0.02e-3), -(cy + 0.005e-3))  # as measured at full depth in the sim (issue 6)
    assert s.lateral_error_m() > max(cx, cy) + SEATED_LATERAL_TOLERANCE_M
    assert s.is_seated()
    np.testing.assert_allclose(s.lateral_offset_m(), [-(cx + 0.02e-3), -(cy + 0.005e-3)], atol=1e-12)


@pytest.mark.parametrize("axis", [0, 1])
def test_past_one_wall_is_not_seated(axis):
    c = Scenario().clearance_per_side_m[axis]
    d = [0.0, 0.0]
    d[axis] = c + SEATED_LATERAL_TOLERANCE_M + 0.01e-3
    assert not seated_at(*d).is_seated()
    d[axis] = c + SEATED_LATERAL_TOLERANCE_M - 0.01e-3
    assert seated_at(*d).is_seated()


def test_shallow_or_tilted_is_not_seated():
    full = Scenario().part_type().shell_size_m[2]
    assert not seated_at(0.0, 0.0, depth_m=full - 1e-3).is_seated()
    assert not seated_at(0.0, 0.0, tilt_rad=math.radians(4.0)).is_seated()


def test_lateral_offset_is_taken_where_the_axis_meets_the_face():
    full = Scenario().part_type().shell_size_m[2]
    tilt = math.radians(1.0)
    s = seated_at(0.0, 0.0, tilt_rad=tilt)  # tip centred, axis tilted about y of F_rec
    np.testing.assert_allclose(s.lateral_offset_m(), [-full * math.tan(tilt), 0.0], atol=1e-9)


def test_seated_tcp_pose_puts_the_part_at_the_seated_pose_with_the_current_grasp():
    sc = Scenario()
    T_R_p = sc.T_R_rec() @ frames.translation(0.3e-3, -0.2e-3, 5e-3) @ frames.rot_z(0.01)
    T_R_G = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(math.pi) @ frames.rot_z(0.2)
    world = SimpleNamespace(scenario=sc, part=sc.part_type(), T_R_p=lambda: T_R_p, T_R_G=lambda: T_R_G)
    s = SimScoring(world, sensor=None)
    T_G_p = frames.inv(T_R_G) @ T_R_p
    np.testing.assert_allclose(s.T_R_G_seated() @ T_G_p, sc.T_R_rec() @ sc.T_rec_p_seated(), atol=1e-12)
