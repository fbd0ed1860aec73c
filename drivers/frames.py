"""Homogeneous transforms (4x4 numpy arrays) and the few operations the project needs on them.

Naming: ``T_a_b`` maps coordinates in frame b to frame a (the pose of b in a). Frames follow the
paper: F_R robot base, F_G gripper (TCP between the fingertips, z along the approach/insertion
direction, y the finger closing axis), F_p part, F_h human-provided target. Units: m and rad.
Rotations go through scipy so that no hand-written Euler code exists in the project; the exceptions are the
two axis-angle helpers of the 1 kHz control loop (``rotvec_fast``, ``rotate_about``), tested against scipy.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def check_pose(T: np.ndarray, name: str = "pose") -> np.ndarray:
    """Return ``T`` as a float 4x4 array, or raise ValueError naming ``name`` and what was wrong."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected a 4x4 homogeneous transform, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name}: contains NaN or inf")
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {T[3]}")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name}: upper-left 3x3 block is not a rotation matrix")
    return T


def pose(R: np.ndarray | Rotation | None = None, p_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Build T from a rotation (matrix or scipy Rotation; identity if None) and a translation in m."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R.as_matrix() if isinstance(R, Rotation) else np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(p_m, dtype=float)
    return T


def translation(x_m: float = 0.0, y_m: float = 0.0, z_m: float = 0.0) -> np.ndarray:
    """A pure translation."""
    return pose(None, (x_m, y_m, z_m))


def rot_x(angle_rad: float) -> np.ndarray:
    return pose(Rotation.from_rotvec([angle_rad, 0.0, 0.0]))


def rot_y(angle_rad: float) -> np.ndarray:
    return pose(Rotation.from_rotvec([0.0, angle_rad, 0.0]))


def rot_z(angle_rad: float) -> np.ndarray:
    return pose(Rotation.from_rotvec([0.0, 0.0, angle_rad]))


def inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform."""
    Ti = np.eye(4)
    R = T[:3, :3]
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -R.T @ T[:3, 3]
    return Ti


def from_pos_quat(p_m, quat_xyzw) -> np.ndarray:
    """From a position and a quaternion in (x, y, z, w) order (pybullet's and scipy's)."""
    return pose(Rotation.from_quat(quat_xyzw), p_m)


def to_pos_quat(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position (m) and quaternion (x, y, z, w)."""
    return T[:3, 3].copy(), Rotation.from_matrix(T[:3, :3]).as_quat()


def rotvec(T: np.ndarray) -> np.ndarray:
    """Rotation part as a rotation vector (axis * angle, rad)."""
    return Rotation.from_matrix(T[:3, :3]).as_rotvec()


def rotvec_fast(R: np.ndarray) -> np.ndarray:
    """:func:`rotvec` of a 3x3 rotation matrix, for the 1 kHz loops: the axis-angle formula in numpy
    (about 5 us against scipy's 90 us) for angles up to pi/2, scipy's beyond, where the formula loses
    precision. Agrees with scipy to about 1e-12 rad."""
    s_vec = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # axis * sin(angle)
    cos_a = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    if cos_a < 0.0:
        return Rotation.from_matrix(R).as_rotvec()
    sin_a = float(np.sqrt(s_vec @ s_vec))
    if sin_a < 1e-12:
        return s_vec  # angle ~ sin: the first-order term is exact to rounding
    return s_vec * (np.arctan2(sin_a, cos_a) / sin_a)


def rotate_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about the unit vector ``axis`` (Rodrigues), for the 1 kHz loops."""
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def grasp_offset(x_m: float, z_m: float, beta_rad: float) -> np.ndarray:
    """The paper's 3-DoF grasp offset in F_G: translate by (x, 0, z), then rotate by beta about y."""
    return translation(x_m, 0.0, z_m) @ rot_y(beta_rad)


def grasp_params(T: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`grasp_offset`: (x_m, z_m, beta_rad), ignoring any out-of-plane part."""
    beta = float(Rotation.from_matrix(T[:3, :3]).as_euler("YXZ")[0])
    return float(T[0, 3]), float(T[2, 3]), beta


def distance(T_a: np.ndarray, T_b: np.ndarray) -> tuple[float, float]:
    """(translation distance in m, rotation angle in rad) between two poses."""
    R_ab = T_a[:3, :3].T @ T_b[:3, :3]
    return float(np.linalg.norm(T_b[:3, 3] - T_a[:3, 3])), float(np.linalg.norm(rotvec_fast(R_ab)))
