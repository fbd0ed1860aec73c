"""The input and output transforms a checkpoint carries, applied the same way in training and inference."""
from __future__ import annotations

import numpy as np
import torch

from models.data import Standardiser, normalise_images, to_unit


def pose_baseline(poses_si: np.ndarray, baseline_from_pose) -> np.ndarray | float:
    """``-poses[:, baseline_from_pose[i]]`` per target column i (N, len(baseline_from_pose)), 0 in a column whose
    entry is None; 0 for no baseline (None or empty)."""
    if not baseline_from_pose:
        return 0.0
    poses = np.asarray(poses_si, dtype=float)
    out = np.zeros((poses.shape[0], len(baseline_from_pose)))
    for i, j in enumerate(baseline_from_pose):
        if j is not None:
            out[:, i] = -poses[:, j]
    return out


class Normalisation:
    """Image crop (top, left, height, width as fractions of the image; () for none) and resize size, image
    normalisation, pose-input and target standardisers of one trained policy, and the pose baseline: with
    ``baseline_from_pose`` (one pose column per target, or None for a target without one), target column i is
    ``-pose[:, baseline_from_pose[i]]`` (0 where None) plus what the network predicts (models/kinds.py)."""

    def __init__(self, input_hw: tuple, image_mean: tuple, image_std: tuple, pose: Standardiser,
                 target: Standardiser, baseline_from_pose: tuple | None = None, crop: tuple = ()):
        self.input_hw = tuple(input_hw)
        self.crop = tuple(float(v) for v in crop)
        self.image_mean, self.image_std = tuple(image_mean), tuple(image_std)
        self.pose, self.target = pose, target
        self.baseline_from_pose = (tuple(None if i is None else int(i) for i in baseline_from_pose)
                                   if baseline_from_pose else None)

    def baseline_si(self, poses_si: np.ndarray) -> np.ndarray | float:
        """The targets the pose inputs alone give (N, 3) in SI units; 0 without a baseline."""
        return pose_baseline(poses_si, self.baseline_from_pose)

    def images(self, images_u8: torch.Tensor) -> torch.Tensor:
        """Resized uint8 (N, 3, h, w) -> normalised float network input."""
        return self.normalise(to_unit(images_u8))

    def normalise(self, images01: torch.Tensor) -> torch.Tensor:
        """Images in [0, 1] (N, 3, h, w) -> normalised float network input."""
        return normalise_images(images01, self.image_mean, self.image_std)

    def poses(self, poses_si: np.ndarray) -> torch.Tensor:
        """Pose inputs in SI units (N, P) -> standardised float tensor."""
        return torch.from_numpy(self.pose.forward(poses_si)).float()

    def targets(self, targets_si: np.ndarray, poses_si: np.ndarray) -> torch.Tensor:
        """Targets in SI units (N, 3) of samples with these pose inputs -> the standardised regression target."""
        return torch.from_numpy(self.target.forward(targets_si - self.baseline_si(poses_si))).float()

    def outputs_si(self, outputs: torch.Tensor, poses_si: np.ndarray) -> np.ndarray:
        """Network outputs (N, 3) for these pose inputs -> predictions in SI units."""
        return self.target.inverse(outputs.detach().double().numpy()) + self.baseline_si(poses_si)

    def to_json(self) -> dict:
        return {"input_hw": list(self.input_hw), "image_mean": list(self.image_mean),
                "image_std": list(self.image_std), "pose": self.pose.to_json(), "target": self.target.to_json(),
                "baseline_from_pose": list(self.baseline_from_pose) if self.baseline_from_pose else None,
                "crop": list(self.crop)}

    @staticmethod
    def from_json(d: dict) -> "Normalisation":
        return Normalisation(d["input_hw"], d["image_mean"], d["image_std"], Standardiser.from_json(d["pose"]),
                             Standardiser.from_json(d["target"]), d.get("baseline_from_pose"), d.get("crop", ()))
