"""Training augmentation: brightness and contrast jitter with per-image factors drawn from U[low, high]
(paper Sec. IV-C); project, see ModelConfig: uniform noise on pi_vis's target-relative pose inputs, and
in-plane shifts of pi_tac's tactile image with the grasp label changed to match."""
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


def shift_grasp(images01: torch.Tensor, targets_si: np.ndarray, half_range_m: float, pad_hw_m: tuple,
                generator: torch.Generator) -> tuple:
    """Translate each tactile image (N, 3, h, w) in [0, 1] by a part displacement d drawn from U[-r, r]^2 in the
    pad plane, and change its grasp label (x, z, beta) (N, 3) by what that displacement means.

    The image rows and columns run along +z and +x of F_G (the sensor's recorded orientation), so the part's
    displacement d_G = (d_x, d_z) in F_G moves its imprint by (d_x / pitch_x, d_z / pitch_z) pixels. For the
    label ``grasp_offset(x, z, beta)`` (translate, then rotate about y), d_G = R_y(-beta) (-dx, 0, -dz), hence
    (dx, 0, dz) = -R_y(beta) d_G; beta is unchanged. Checked on the sim's alignment set by phase correlation of
    sample pairs: column shift / label dx = -0.99 px per pixel pitch, and the beta cross-term fits R_y(-beta)
    (2.1 px mean residual) rather than R_y(+beta) (4.6 px). Uncovered pixels repeat the border (the
    imprint's edges that leave the pad continue)."""
    if half_range_m < 0:
        raise ValueError(f"grasp shift half range {half_range_m!r}: expected >= 0")
    n = images01.shape[0]
    if half_range_m == 0 or n == 0:
        return images01, np.array(targets_si, dtype=float, copy=True)
    d = ((2 * torch.rand((n, 2), generator=generator, dtype=torch.float64) - 1) * half_range_m).numpy()
    return shift_grasp_by(images01, targets_si, d, pad_hw_m)


def shift_grasp_by(images01: torch.Tensor, targets_si: np.ndarray, d_G_m: np.ndarray, pad_hw_m: tuple) -> tuple:
    """:func:`shift_grasp` for given part displacements ``d_G_m`` (N, 2): (d_x, d_z) in F_G, m."""
    out_targets = np.array(targets_si, dtype=float, copy=True)
    n, _, h, w = images01.shape
    d = np.asarray(d_G_m, dtype=float).reshape(n, 2)
    beta = out_targets[:, 2]
    c, s = np.cos(beta), np.sin(beta)
    out_targets[:, 0] += -(c * d[:, 0] + s * d[:, 1])
    out_targets[:, 1] += -(-s * d[:, 0] + c * d[:, 1])
    shift_px = np.stack([d[:, 0] / (pad_hw_m[1] / w), d[:, 1] / (pad_hw_m[0] / h)], axis=1)
    theta = torch.zeros((n, 2, 3), dtype=images01.dtype)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0
    # output(u) = input(u - shift): normalised coordinates span 2 over the width (align_corners=False)
    theta[:, 0, 2] = torch.from_numpy(-2.0 * shift_px[:, 0] / w).to(images01.dtype)
    theta[:, 1, 2] = torch.from_numpy(-2.0 * shift_px[:, 1] / h).to(images01.dtype)
    grid = torch.nn.functional.affine_grid(theta, list(images01.shape), align_corners=False)
    shifted = torch.nn.functional.grid_sample(images01, grid, mode="bilinear", padding_mode="border",
                                              align_corners=False)
    return shifted, out_targets
