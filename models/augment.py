"""Training augmentation: brightness and contrast jitter with per-image factors drawn from U[low, high]
(paper Sec. IV-C), and uniform noise on pi_vis's target-relative pose inputs (project, see ModelConfig)."""
from __future__ import annotations

import numpy as np
import torch

#: ITU-R 601 luma weights, as torchvision's contrast adjustment uses.
_LUMA_RGB = (0.299, 0.587, 0.114)


def sample_factors(n: int, low_high: tuple, generator: torch.Generator) -> torch.Tensor:
    """``n`` factors drawn uniformly from [low, high]."""
    low, high = low_high
    if not 0 < low <= high:
        raise ValueError(f"jitter range {low_high}: expected 0 < low <= high")
    return low + (high - low) * torch.rand(n, generator=generator)


def apply_jitter(images01: torch.Tensor, brightness: torch.Tensor, contrast: torch.Tensor) -> torch.Tensor:
    """Scale each (3, H, W) image in [0, 1] by its brightness, then blend with its grey mean by contrast."""
    x = (images01 * brightness.view(-1, 1, 1, 1)).clamp(0.0, 1.0)
    luma = torch.tensor(_LUMA_RGB, dtype=x.dtype).view(1, 3, 1, 1)
    grey_mean = (x * luma).sum(dim=1, keepdim=True).mean(dim=(2, 3), keepdim=True)
    return ((x - grey_mean) * contrast.view(-1, 1, 1, 1) + grey_mean).clamp(0.0, 1.0)


def jitter(images01: torch.Tensor, brightness_range: tuple, contrast_range: tuple,
           generator: torch.Generator) -> tuple:
    """(jittered images, brightness factors, contrast factors) for a batch (N, 3, H, W) in [0, 1]."""
    n = images01.shape[0]
    b = sample_factors(n, brightness_range, generator)
    c = sample_factors(n, contrast_range, generator)
    return apply_jitter(images01, b, c), b, c


#: The pose inputs that ``ModelConfig.pose_xy_noise_m`` perturbs (pi_vis's goal-relative x and y).
NOISY_POSE_KEYS = ("dx_m", "dy_m")


def noisy_pose_columns(pose_keys: tuple) -> tuple:
    """Indices of the pose inputs among ``pose_keys`` that the training's pose noise perturbs."""
    return tuple(i for i, k in enumerate(pose_keys) if k in NOISY_POSE_KEYS)


def pose_noise(poses: np.ndarray, columns: tuple, half_range: float, generator: torch.Generator) -> np.ndarray:
    """A copy of ``poses`` (N, K) with U[-half_range, half_range] added to each of ``columns``."""
    if half_range < 0:
        raise ValueError(f"pose noise half range {half_range!r}: expected >= 0")
    out = np.array(poses, dtype=float, copy=True)
    if half_range == 0 or not columns or len(out) == 0:
        return out
    u = (2 * torch.rand((len(out), len(columns)), generator=generator, dtype=torch.float64) - 1) * half_range
    out[:, list(columns)] += u.numpy()
    return out
