"""Inference wrappers for the behaviours: one query in, a prediction in SI units and named frames out."""
from __future__ import annotations

import math
import os

import numpy as np
import torch
from torch.fx.experimental import optimization as fx_optimization

from models.checkpoint import load_checkpoint
from models.data import resize_uint8
from models.kinds import DEFAULT_VIS_POSE_INPUTS
from models.normalisation import Normalisation

#: Intra-op threads for batch-of-one inference: all cores up to 4 (more only adds overhead).
DEFAULT_THREADS = min(4, os.cpu_count() or 1)


def inference_network(model: torch.nn.Module) -> torch.nn.Module:
    """The eval-mode network with each BatchNorm folded into the convolution before it (torch.fx): the same
    outputs to ~1e-5, about 6 % less CPU time per batch-of-one query (pi_vis, 2 threads, measured). A network
    that torch.fx cannot trace is returned as it is."""
    try:
        return fx_optimization.fuse(model)
    except Exception:  # noqa: BLE001  (tracing failures have no common type; the eager network is correct)
        return model


class _Policy:
    """A loaded checkpoint of one kind with its normalisation and expected image shape."""

    kind = ""

    def __init__(self, checkpoint, threads: int = DEFAULT_THREADS):
        torch.set_num_threads(threads)
        model, self.meta = load_checkpoint(checkpoint, self.kind)
        self.model = inference_network(model)
        self.norm = Normalisation.from_json(self.meta["normalisation"])
        self.image_shape = tuple(self.meta["image_shape"])

    def _check_image(self, image: np.ndarray, name: str) -> np.ndarray:
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8 or image.shape != self.image_shape:
            got = f"{image.dtype} {image.shape}" if isinstance(image, np.ndarray) else type(image).__name__
            raise ValueError(f"{name}: expected a uint8 array of shape {self.image_shape} (the training "
                             f"images' shape), got {got}")
        return image

    def _query(self, image: np.ndarray, pose_si: tuple) -> tuple:
        for name, value in zip(self.meta["pose_keys"], pose_si):
            if not math.isfinite(value):
                raise ValueError(f"{name}: expected a finite number, got {value!r}")
        poses = np.asarray([pose_si], dtype=float).reshape(1, -1)
        with torch.inference_mode():
            x = self.norm.images(resize_uint8(image[None], self.norm.input_hw, self.norm.crop))
            y = self.model(x, self.norm.poses(poses))
        return tuple(float(v) for v in self.norm.outputs_si(y, poses)[0])


class TacPolicy(_Policy):
    """pi_tac: tactile image -> grasp offset (x_m, z_m, beta_rad) of the part in F_G."""

    kind = "tac"

    def predict(self, tactile_rgb_uint8: np.ndarray) -> tuple:
        """(x_m, z_m, beta_rad) in F_G from one tactile frame uint8 (H, W, 3)."""
        return self._query(self._check_image(tactile_rgb_uint8, "tactile_rgb_uint8"), ())


class VisPolicy(_Policy):
    """pi_vis: wrist image and the gripper's pose relative to its goal (behaviours.policies.gripper_from_goal) ->
    action (dx_m, dy_m, dbeta_rad) in F_R. ``pose_inputs`` names the pose values the checkpoint reads, in order:
    ("beta", "x", "y") (Algorithm 1's pi_vis, and any checkpoint made before the option) or ("beta",) (the
    paper's Vision Only (No Rot) model, ModelConfig.vis_pose_inputs)."""

    kind = "vis"

    def __init__(self, checkpoint, threads: int = DEFAULT_THREADS):
        super().__init__(checkpoint, threads)
        self.pose_inputs = tuple(self.meta["config"].get("vis_pose_inputs", DEFAULT_VIS_POSE_INPUTS))

    def predict(self, camera_rgb_uint8: np.ndarray, beta_rad: float, x_m: float | None = None,
                y_m: float | None = None) -> tuple:
        """(dx_m, dy_m, dbeta_rad) in F_R from one camera frame uint8 (H, W, 3) and the goal-relative pose: each
        value the checkpoint reads (``pose_inputs``) must be given, and one it does not read must not be (a
        pose-free policy handed x, y is a caller that thinks they count: ValueError)."""
        image = self._check_image(camera_rgb_uint8, "camera_rgb_uint8")
        given = {"beta": beta_rad, "x": x_m, "y": y_m}
        missing = [n for n in self.pose_inputs if given[n] is None]
        extra = [n for n, v in given.items() if v is not None and n not in self.pose_inputs]
        if missing or extra:
            raise ValueError(f"pi_vis reads the pose inputs {self.pose_inputs}: "
                             + "; ".join(([f"missing {missing}"] if missing else [])
                                         + ([f"not read: {extra}"] if extra else [])))
        return self._query(image, tuple(float(given[n]) for n in self.pose_inputs))

    def predict_inputs(self, camera_rgb_uint8: np.ndarray, pose: tuple) -> tuple:
        """``predict`` with the pose values given in ``pose_inputs``' order (what behaviours.policies.QueryPiVis
        hands a policy)."""
        if len(pose) != len(self.pose_inputs):
            raise ValueError(f"pi_vis reads the pose inputs {self.pose_inputs}, got {len(pose)} values")
        return self.predict(camera_rgb_uint8, **{POSE_ARGUMENTS[n]: v for n, v in zip(self.pose_inputs, pose)})


#: The argument of ``VisPolicy.predict`` that carries each pose input.
POSE_ARGUMENTS = {"beta": "beta_rad", "x": "x_m", "y": "y_m"}
