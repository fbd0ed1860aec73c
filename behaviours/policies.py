"""Policy interfaces (pi_tac, pi_vis), tiny stand-in policies, and the leaves that query them.

The policies are injected objects: any callable of the right signature satisfies the Protocol, so a
trained network from ``models/`` and the stand-ins below are interchangeable in a tree.
"""
from __future__ import annotations

from typing import Protocol, Tuple, runtime_checkable

import numpy as np
from py_trees.common import Status

from drivers import frames

from . import keys
from .base import BadInput, Leaf, check_finite_vector, check_image, check_pose


@runtime_checkable
class TactilePolicy(Protocol):
    """pi_tac: tactile image uint8 (H, W, 3) -> grasp pose (x_m, z_m, beta_rad) of the part in F_G."""

    def __call__(self, tactile_image: np.ndarray) -> Tuple[float, float, float]: ...


@runtime_checkable
class VisualPolicy(Protocol):
    """pi_vis: camera image + gripper (beta_rad, x_m, y_m) in F_h -> action (dx_m, dy_m, dbeta_rad) in F_R."""

    def __call__(self, camera_image: np.ndarray,
                 gripper_in_h: Tuple[float, float, float]) -> Tuple[float, float, float]: ...


class ConstantTactilePolicy:
    """Stand-in pi_tac that always predicts the same grasp (tests, dry runs)."""

    def __init__(self, x_m: float = 0.0, z_m: float = 0.0, beta_rad: float = 0.0):
        self.grasp = (float(x_m), float(z_m), float(beta_rad))
        self.calls = 0

    def __call__(self, tactile_image):
        self.calls += 1
        return self.grasp


class ProportionalVisualPolicy:
    """Stand-in pi_vis that ignores the image and servoes (x, y) in F_h toward 0 with a gain.

    Assumes F_h's x/y axes are parallel to F_R's (true for a top-down target); enough for tests.
    """

    def __init__(self, gain: float = 0.5):
        self.gain = float(gain)
        self.calls = 0

    def __call__(self, camera_image, gripper_in_h):
        self.calls += 1
        beta, x, y = gripper_in_h
        return (-self.gain * x, -self.gain * y, -self.gain * beta)


class QueryPiTac(Leaf):
    """Run pi_tac on the blackboard tactile image and write (x_m, z_m, beta_rad) (Algorithm 1 line 2)."""

    def __init__(self, name: str, policy: TactilePolicy, *, image_key: str = keys.TACTILE_IMAGE,
                 out_key: str = keys.PI_TAC_GRASP):
        super().__init__(name)
        if not callable(policy):
            raise TypeError(f"{name}: policy must be callable (TactilePolicy)")
        self.policy, self.image_key, self.out_key = policy, image_key, out_key
        self.reads(image_key)
        self.writes(out_key)

    def step(self) -> Status:
        img = check_image(self.read(self.image_key), f"blackboard key {self.image_key}")
        try:
            out = self.policy(img)
        except Exception as e:  # noqa: BLE001
            raise BadInput(f"pi_tac raised {type(e).__name__}: {e}") from None
        x, z, beta = check_finite_vector(out, 3, "pi_tac output (x_m, z_m, beta_rad)")
        self.write(self.out_key, (float(x), float(z), float(beta)))
        self.feedback_message = f"grasp x={x * 1e3:+.2f} mm z={z * 1e3:+.2f} mm beta={beta:+.4f} rad"
        return Status.SUCCESS


def gripper_in_h(T_R_h: np.ndarray, T_R_G: np.ndarray) -> Tuple[float, float, float]:
    """The gripper's (beta_rad, x_m, y_m) in F_h: pi_vis's proprioceptive input (Sec. IV-C2)."""
    T_h_G = frames.inv(T_R_h) @ T_R_G
    _, _, beta = frames.grasp_params(T_h_G)
    return float(beta), float(T_h_G[0, 3]), float(T_h_G[1, 3])


class QueryPiVis(Leaf):
    """Run pi_vis on the camera image and the gripper pose in F_h; write (dx_m, dy_m, dbeta_rad) in F_R."""

    def __init__(self, name: str, policy: VisualPolicy, arm, *, image_key: str = keys.CAMERA_IMAGE,
                 target_key: str = keys.TARGET_T_R_H, out_key: str = keys.PI_VIS_ACTION):
        super().__init__(name)
        if not callable(policy):
            raise TypeError(f"{name}: policy must be callable (VisualPolicy)")
        self.policy, self.arm = policy, arm
        self.image_key, self.target_key, self.out_key = image_key, target_key, out_key
        self.reads(image_key, target_key)
        self.writes(out_key)

    def step(self) -> Status:
        img = check_image(self.read(self.image_key), f"blackboard key {self.image_key}")
        T_R_h = self.read_pose(self.target_key)
        T_R_G = check_pose(self.arm.pose(), "arm pose")
        g = gripper_in_h(T_R_h, T_R_G)
        try:
            out = self.policy(img, g)
        except Exception as e:  # noqa: BLE001
            raise BadInput(f"pi_vis raised {type(e).__name__}: {e}") from None
        dx, dy, db = check_finite_vector(out, 3, "pi_vis output (dx_m, dy_m, dbeta_rad)")
        self.write(self.out_key, (float(dx), float(dy), float(db)))
        self.feedback_message = f"action dx={dx * 1e3:+.3f} mm dy={dy * 1e3:+.3f} mm dbeta={db:+.4f} rad"
        return Status.SUCCESS


__all__ = ["TactilePolicy", "VisualPolicy", "ConstantTactilePolicy", "ProportionalVisualPolicy",
           "QueryPiTac", "QueryPiVis", "gripper_in_h"]
