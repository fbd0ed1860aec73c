"""drivers.frames: the fast rotation helpers of the 1 kHz loops agree with scipy, and distance with its definition."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drivers import frames
from drivers.sim.controller import _pinv_of_transpose


@pytest.mark.parametrize("scale", [1e-13, 1e-9, 1e-4, 0.3, 1.5, 2.5, np.pi - 1e-3])
def test_rotvec_fast_and_rotate_about_match_scipy(scale):
    rng = np.random.default_rng(0)
    for _ in range(200):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = scale * rng.uniform(0.5, 1.0)
        R = Rotation.from_rotvec(axis * angle).as_matrix()
        np.testing.assert_allclose(frames.rotvec_fast(R), axis * angle, rtol=1e-6, atol=1e-15)
        np.testing.assert_allclose(frames.rotate_about(axis, angle), R, atol=1e-12)


def test_rotvec_fast_of_identity_is_zero():
    np.testing.assert_array_equal(frames.rotvec_fast(np.eye(3)), np.zeros(3))


def test_distance_is_translation_norm_and_rotation_angle():
    T_a = frames.translation(0.1, -0.2, 0.3) @ frames.rot_x(0.4)
    T_b = T_a @ frames.translation(0.003, 0.004, 0.0) @ frames.rot_z(0.25)
    d, a = frames.distance(T_a, T_b)
    assert d == pytest.approx(0.005, abs=1e-12)
    assert a == pytest.approx(0.25, abs=1e-12)


def test_pinv_of_transpose_matches_svd_and_survives_a_rank_loss():
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 7))
    np.testing.assert_allclose(_pinv_of_transpose(J), np.linalg.pinv(J.T), atol=1e-12)
    J[5] = J[4]  # singular J J^T: falls back to the SVD pseudo-inverse
    np.testing.assert_allclose(_pinv_of_transpose(J), np.linalg.pinv(J.T), atol=1e-9)
