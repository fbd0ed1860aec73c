"""pi_tac and pi_vis: a torchvision RegNet backbone (no pretrained weights) with a 3-output linear head."""
from __future__ import annotations

import torch
import torchvision
from torch import nn

from models.config import POOLINGS, ModelConfig
from models.kinds import DEFAULT_VIS_POSE_INPUTS


class SpatialSoftmax(nn.Module):
    """Feature map (B, C, H, W) -> the expected image coordinates (x, y in [-1, 1]) of K learned keypoints,
    (B, 2K): a 1x1 convolution makes K heat maps, a softmax with a learned temperature makes each a
    distribution over the pixels. A global average discards where a feature is; this keeps it."""

    def __init__(self, channels: int, keypoints: int, height: int, width: int):
        super().__init__()
        self.heat = nn.Conv2d(channels, keypoints, kernel_size=1)
        self.log_temperature = nn.Parameter(torch.zeros(()))
        ys, xs = torch.meshgrid(torch.linspace(-1, 1, height), torch.linspace(-1, 1, width), indexing="ij")
        self.register_buffer("grid", torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=1), persistent=False)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        heat = self.heat(features).flatten(2) / self.log_temperature.exp()
        return (torch.softmax(heat, dim=2) @ self.grid).flatten(1)


def build_backbone(name: str, pooling: str = "avg", keypoints: int = ModelConfig.vis_keypoints,
                   stages: int = ModelConfig.vis_keypoint_stages, input_hw: tuple = ModelConfig.input_hw) -> tuple:
    """(RegNet without its classifier, latent size) for a torchvision ``regnet_*`` name. ``pooling``
    'avg' keeps the RegNet's global average; 'keypoints' (Levine et al. 2016, which keep where a feature
    fires) replaces it by ``keypoints`` spatial-softmax keypoints on the output of the first ``stages`` of
    the trunk's four (0: all), whose map size follows from ``input_hw``."""
    if not name.startswith("regnet_") or not hasattr(torchvision.models, name):
        raise ValueError(f"backbone {name!r}: expected a torchvision RegNet such as regnet_y_400mf")
    if pooling not in POOLINGS:
        raise ValueError(f"pooling {pooling!r}: expected one of {POOLINGS}")
    net = getattr(torchvision.models, name)(weights=None)
    latent = net.fc.in_features
    net.fc = nn.Identity()
    if pooling == "avg":
        return net, latent
    if stages:
        if not 1 <= stages <= len(net.trunk_output):
            raise ValueError(f"stages {stages}: expected 0 (all) or 1..{len(net.trunk_output)}")
        net.trunk_output = net.trunk_output[:stages]
    if keypoints < 1:
        raise ValueError(f"keypoints {keypoints}: expected a positive number")
    with torch.no_grad():
        _, c, h, w = net.trunk_output(net.stem(torch.zeros(1, 3, *input_hw))).shape
    net.avgpool = SpatialSoftmax(c, keypoints, h, w)
    return net, 2 * keypoints


class PiTac(nn.Module):
    """Tactile image -> normalised grasp offset (x, z, beta)."""

    def __init__(self, backbone: str):
        super().__init__()
        self.backbone, latent = build_backbone(backbone)
        self.head = nn.Linear(latent, 3)

    def forward(self, image: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.backbone(image))


class PiVis(nn.Module):
    """Wrist image latent concatenated with the gripper's pose inputs (``pose_dim`` of them: (beta, x, y) relative
    to its goal, or beta only, ModelConfig.vis_pose_inputs) -> normalised action."""

    def __init__(self, backbone: str, pose_dim: int = 3, **pooling):
        super().__init__()
        self.backbone, latent = build_backbone(backbone, **pooling)
        self.head = nn.Linear(latent + pose_dim, 3)

    def forward(self, image: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.backbone(image), pose], dim=1))


def build_network(kind: str, backbone: str, config: dict | None = None) -> nn.Module:
    """The network of policy ``kind`` ('tac' or 'vis') on ``backbone``; pi_vis pools as ``config`` (a
    ModelConfig as a dict: ``vis_pooling``, ``vis_keypoints``, ``vis_keypoint_stages``, ``input_hw``) says,
    by global average when it does not (checkpoints made before the option), with one pose input per name of
    ``vis_pose_inputs`` (all three, beta, x, y, when it has none)."""
    if kind == "tac":
        return PiTac(backbone)
    if kind == "vis":
        c = config or {}
        pose_dim = len(c.get("vis_pose_inputs", DEFAULT_VIS_POSE_INPUTS))
        if c.get("vis_pooling", "avg") == "avg":
            return PiVis(backbone, pose_dim)
        return PiVis(backbone, pose_dim, pooling=c["vis_pooling"], keypoints=c["vis_keypoints"],
                     stages=c["vis_keypoint_stages"], input_hw=tuple(c["input_hw"]))
    raise ValueError(f"policy kind {kind!r}: expected 'tac' or 'vis'")
