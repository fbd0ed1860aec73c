"""How much the wrist image changes when the gripper moves: a probe of the sim's camera models, for benchmarks and
tests only (benchmarks/bench_camera_observability.py, tests/test_sim_camera.py).

The probe seats the part with the simulated operator, then places the arm, with the part held as it is, at
``translation(dx, dy, height) @ T_seated`` in F_R and renders the camera again; no physics step runs between the
renders, so two images differ by the motion alone. It reads the sim's ground truth (the seated pose, the
receptacle's face) to set the scene up: no behaviour or policy may use it.
"""
from __future__ import annotations

import cv2
import numpy as np

from drivers import frames


class CameraProbe:
    """The gripper of ``cell`` (a sim cell, noise and randomisation as its config says) moved above its seated
    pose, and the wrist image at each place."""

    def __init__(self, cell):
        self.cell = cell
        self.world = cell.info["world"]
        cell.arm.teach()  # the operator seats the held part: the gripper is at its true seated pose
        self.T_R_G_seated = self.world.T_R_G()
        self.T_G_p = frames.inv(self.T_R_G_seated) @ self.world.T_R_p()
        self._fingers = float(np.mean(self.world.joint_positions(self.world.finger_joints)))

    def place(self, dx_m: float, dy_m: float, height_m: float) -> None:
        T = frames.translation(dx_m, dy_m, height_m) @ self.T_R_G_seated
        self.world.set_arm_to(T, self._fingers)
        self.world.set_part_pose(T @ self.T_G_p)

    def image(self, dx_m: float, dy_m: float, height_m: float) -> np.ndarray:
        self.place(dx_m, dy_m, height_m)
        return self.cell.camera.read()

    def px_per_mm(self, height_m: float) -> float:
        """Pixels per mm on the board at the receptacle's face centre with the gripper ``height_m`` above its seated
        pose: the focal length over the face's depth in the camera (pinhole scale, mean of fx and fy)."""
        self.place(0.0, 0.0, height_m)
        T_R_C = self.world.T_R_G() @ self.cell.camera.T_G_C
        face = self.world.scenario.T_R_rec()[:3, 3]
        depth = float((frames.inv(T_R_C) @ np.r_[face, 1.0])[2])
        k = self.cell.camera.intrinsics
        return 0.5 * (k.fx + k.fy) / depth * 1e-3


def grey(img: np.ndarray) -> np.ndarray:
    """The luma of an RGB image in float (ITU-R BT.601 weights, not rounded to levels)."""
    f = np.asarray(img, dtype=np.float64)
    return f @ np.array([0.299, 0.587, 0.114]) if f.ndim == 3 else f


def image_change(a: np.ndarray, b: np.ndarray) -> dict:
    """How ``b`` differs from ``a`` (uint8 RGB): the mean absolute grey change (levels), the fraction of pixels whose
    grey changed by more than one level, and the shift (du, dv) in px that phase correlation finds (Hann window)."""
    ga, gb = grey(a), grey(b)
    diff = np.abs(gb - ga)
    window = cv2.createHanningWindow(ga.shape[::-1], cv2.CV_64F)
    (du, dv), _ = cv2.phaseCorrelate(ga, gb, window)
    return {"mean_abs_grey": float(diff.mean()), "changed_fraction": float((diff > 1.0).mean()),
            "shift_px": (float(du), float(dv)), "shift_norm_px": float(np.hypot(du, dv))}
