"""pi_tac and pi_vis: a torchvision RegNet backbone (no pretrained weights) with a 3-output linear head."""
from __future__ import annotations

import torch
import torchvision
from torch import nn


def build_backbone(name: str) -> tuple:
    """(RegNet without its classifier, latent size) for a torchvision ``regnet_*`` name."""
    if not name.startswith("regnet_") or not hasattr(torchvision.models, name):
        raise ValueError(f"backbone {name!r}: expected a torchvision RegNet such as regnet_y_400mf")
    net = getattr(torchvision.models, name)(weights=None)
    latent = net.fc.in_features
    net.fc = nn.Identity()
    return net, latent


class PiTac(nn.Module):
    """Tactile image -> normalised grasp offset (x, z, beta)."""

    def __init__(self, backbone: str):
        super().__init__()
        self.backbone, latent = build_backbone(backbone)
        self.head = nn.Linear(latent, 3)

    def forward(self, image: torch.Tensor, pose: torch.Tensor | None = None) -> torch.Tensor:
        return self.head(self.backbone(image))


class PiVis(nn.Module):
    """Wrist image latent concatenated with the gripper's (beta, x, y) in F_h -> normalised action."""

    def __init__(self, backbone: str, pose_dim: int = 3):
        super().__init__()
        self.backbone, latent = build_backbone(backbone)
        self.head = nn.Linear(latent + pose_dim, 3)

    def forward(self, image: torch.Tensor, pose: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([self.backbone(image), pose], dim=1))


def build_network(kind: str, backbone: str) -> nn.Module:
    """The network of policy ``kind`` ('tac' or 'vis') on ``backbone``."""
    if kind == "tac":
        return PiTac(backbone)
    if kind == "vis":
        return PiVis(backbone)
    raise ValueError(f"policy kind {kind!r}: expected 'tac' or 'vis'")
