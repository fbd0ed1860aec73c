"""Pose and wrench conversions between the project's frames and franky's Affine / libfranka's conventions."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

fk = pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")

from drivers import frames  # noqa: E402
from drivers.franka import (affine_from_matrix, force_limit_condition, matrix_from_affine,  # noqa: E402
                            tcp_pose, wrench_at_tcp)


def random_pose(rng) -> np.ndarray:
    return frames.pose(Rotation.random(random_state=rng), rng.uniform(-0.5, 0.5, 3))


def test_affine_round_trip_and_quaternion_order():
    rng = np.random.default_rng(1)
    for _ in range(20):
        T = random_pose(rng)
        a = affine_from_matrix(T)
        np.testing.assert_allclose(matrix_from_affine(a), T, atol=1e-12)
        # franky's quaternion is (x, y, z, w), like scipy's and drivers.frames'
        p, q = frames.to_pos_quat(T)
        np.testing.assert_allclose(matrix_from_affine(fk.Affine(p, q)), T, atol=1e-9)
        np.testing.assert_allclose(np.abs(np.dot(np.asarray(a.quaternion).ravel(), q)), 1.0, atol=1e-9)


def test_affine_product_and_inverse_match_numpy():
    rng = np.random.default_rng(2)
    A, B = random_pose(rng), random_pose(rng)
    np.testing.assert_allclose(matrix_from_affine(affine_from_matrix(A) * affine_from_matrix(B)), A @ B, atol=1e-12)
    np.testing.assert_allclose(matrix_from_affine(affine_from_matrix(A).inverse), frames.inv(A), atol=1e-12)


def test_tcp_pose_composes_flange_ee_and_tcp():
    rng = np.random.default_rng(3)
    O_T_EE, F_T_EE, T_F_G = random_pose(rng), random_pose(rng), random_pose(rng)
    expected = (fk.Affine(O_T_EE) * fk.Affine(F_T_EE).inverse * fk.Affine(T_F_G)).matrix
    np.testing.assert_allclose(tcp_pose(O_T_EE, F_T_EE, T_F_G), expected, atol=1e-12)
    # when the Desk EE is the TCP, the TCP pose is O_T_EE itself
    np.testing.assert_allclose(tcp_pose(O_T_EE, F_T_EE, F_T_EE), O_T_EE, atol=1e-12)


def test_pressing_down_reads_negative_z_in_base_and_positive_z_in_gripper():
    # TCP pointing straight down (z of F_G = -z of F_R); the robot presses the part down with 10 N:
    # libfranka reports forces the robot applies to the environment as positive, so O_F_ext_hat_K
    # has f_z = -10 N in base axes, and the protocol's f_z in F_G is +10 N.
    T_R_G = frames.translation(0.5, 0.0, 0.2) @ frames.rot_x(np.pi)
    O_F = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0])
    w = wrench_at_tcp(O_F, T_R_G, T_R_G)
    np.testing.assert_allclose(w.force_n, [0.0, 0.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(w.torque_nm, 0.0, atol=1e-9)


def test_lateral_push_sign_in_gripper_axes():
    # TCP down, yawed so that x of F_G = +y of F_R: pushing along +y of the base reads +x in F_G.
    T_R_G = frames.rot_z(np.pi / 2) @ frames.rot_x(np.pi)
    np.testing.assert_allclose(T_R_G[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
    w = wrench_at_tcp(np.array([0.0, 3.5, 0.0, 0.0, 0.0, 0.0]), T_R_G, T_R_G)
    np.testing.assert_allclose(w.force_n, [3.5, 0.0, 0.0], atol=1e-9)


def test_torque_moves_from_stiffness_frame_to_tcp():
    # K 0.1 m above the TCP (both axis-aligned with the base); a pure force along +x through K has a
    # moment about the TCP of (p_K - p_G) x f = (0, 0, 0.1) x (1, 0, 0) = (0, 0.1, 0) N·m.
    T_R_G = frames.translation(0.4, 0.1, 0.2)
    T_R_K = frames.translation(0.4, 0.1, 0.3)
    w = wrench_at_tcp(np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0]), T_R_K, T_R_G)
    np.testing.assert_allclose(w.force_n, [1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(w.torque_nm, [0.0, 0.1, 0.0], atol=1e-12)


def test_wrench_round_trip_back_to_base_at_k():
    rng = np.random.default_rng(4)
    T_R_G, T_R_K = random_pose(rng), random_pose(rng)
    O_F = rng.normal(size=6)
    w = wrench_at_tcp(O_F, T_R_K, T_R_G)
    R = T_R_G[:3, :3]
    f_R, tau_G_R = R @ w.force_n, R @ w.torque_nm
    tau_K_R = tau_G_R + np.cross(T_R_G[:3, 3] - T_R_K[:3, 3], f_R)
    np.testing.assert_allclose(np.concatenate([f_R, tau_K_R]), O_F, atol=1e-12)
    assert np.isclose(w.force_norm_n, np.linalg.norm(O_F[:3]))


def test_force_limit_condition_is_a_franky_condition_on_the_tared_norm():
    c = force_limit_condition(25.0, np.array([1.0, -2.0, 0.5]))
    assert isinstance(c, fk.Condition)
    text = repr(c)
    for piece in ("F_x", "F_y", "F_z", "625.0", "1.0", "2.0", "0.5"):
        assert piece in text, (piece, text)
