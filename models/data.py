"""From a dataset store to tensors: image resizing and normalisation, the split by grasp, standardisers."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from models.kinds import PolicyKind

#: Samples read from the store and resized at a time (bounds memory for large camera images).
LOAD_CHUNK_SAMPLES = 256


def crop_nhwc(images_nhwc: np.ndarray, crop: tuple) -> np.ndarray:
    """The (top, left, height, width) region of every image, each a fraction of the image's height or
    width (rounded to whole pixels); ``()`` keeps the whole image."""
    if not crop:
        return images_nhwc
    height, width = images_nhwc.shape[1:3]
    top, left, h, w = (int(round(f * n)) for f, n in zip(crop, (height, width, height, width)))
    if h < 1 or w < 1 or top + h > height or left + w > width:
        raise ValueError(f"image crop {tuple(crop)} (top, left, height, width as fractions): gives rows "
                         f"{top}:{top + h}, cols {left}:{left + w}, which do not fit the {height}x{width} px images")
    return images_nhwc[:, top:top + h, left:left + w]


def resize_uint8(images_nhwc: np.ndarray, input_hw: tuple, crop: tuple = ()) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> uint8 (N, 3, h, w): the ``crop`` region (``crop_nhwc``) resized to ``input_hw``
    (bilinear, antialiased)."""
    x = torch.from_numpy(np.ascontiguousarray(crop_nhwc(images_nhwc, crop))).permute(0, 3, 1, 2).float()
    if tuple(x.shape[-2:]) != tuple(input_hw):
        x = F.interpolate(x, size=tuple(input_hw), mode="bilinear", antialias=True, align_corners=False)
    return x.round().clamp(0, 255).to(torch.uint8)


def to_unit(images_u8: torch.Tensor) -> torch.Tensor:
    """uint8 images -> float in [0, 1]."""
    return images_u8.float() / 255.0


def normalise_images(images01: torch.Tensor, mean: tuple, std: tuple) -> torch.Tensor:
    """(x - mean) / std per RGB channel."""
    m = torch.tensor(mean, dtype=images01.dtype).view(1, 3, 1, 1)
    s = torch.tensor(std, dtype=images01.dtype).view(1, 3, 1, 1)
    return (images01 - m) / s


@dataclass
class Standardiser:
    """Per-column affine normalisation (x - mean) / std; identity when disabled."""

    mean: np.ndarray
    std: np.ndarray

    @staticmethod
    def fit(values: np.ndarray, enabled: bool = True) -> "Standardiser":
        """Fit to (N, D) values; constant columns keep std 1."""
        d = values.shape[1]
        if not enabled or d == 0:
            return Standardiser(np.zeros(d), np.ones(d))
        std = values.std(axis=0)
        return Standardiser(values.mean(axis=0), np.where(std > 0, std, 1.0))

    def forward(self, values: np.ndarray) -> np.ndarray:
        return (values - self.mean) / self.std

    def inverse(self, values: np.ndarray) -> np.ndarray:
        return values * self.std + self.mean

    def to_json(self) -> dict:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @staticmethod
    def from_json(d: dict) -> "Standardiser":
        return Standardiser(np.asarray(d["mean"], dtype=float), np.asarray(d["std"], dtype=float))


@dataclass
class LoadedSet:
    """A dataset in memory: resized uint8 images, pose inputs and targets in SI units, grasp ids."""

    images: torch.Tensor  # uint8 (N, 3, h, w)
    poses: np.ndarray  # (N, len(pose_keys))
    targets: np.ndarray  # (N, 3)
    grasp_ids: np.ndarray  # (N,)
    distance_m: np.ndarray  # (N,) gripper-to-target distance, NaN when the kind has none

    def __len__(self) -> int:
        return len(self.grasp_ids)


def _columns(ds, keys: tuple) -> np.ndarray:
    return np.stack([ds.read(k).astype(float) for k in keys], axis=1) if keys else np.zeros((len(ds), 0))


def check_dataset(ds, kind: PolicyKind):
    """ValueError when ``ds`` is not of ``kind``'s dataset kind, lacks its arrays or is empty."""
    if ds.kind != kind.dataset_kind:
        raise ValueError(f"{ds.path}: a {ds.kind!r} dataset, pi_{kind.name} trains on {kind.dataset_kind!r}")
    needed = (kind.image_key, *kind.target_keys, *kind.pose_keys, *kind.distance_keys, "grasp_id")
    missing = [k for k in needed if k not in ds.specs]
    if missing:
        raise ValueError(f"{ds.path}: arrays {missing} missing for pi_{kind.name}")
    if len(ds) == 0:
        raise ValueError(f"{ds.path}: no committed samples")


def load_set(ds, kind: PolicyKind, input_hw: tuple, crop: tuple = ()) -> LoadedSet:
    """Read every committed sample of ``ds`` that ``kind`` needs, cropping and resizing images chunk by chunk."""
    check_dataset(ds, kind)
    n = len(ds)
    images = torch.cat([resize_uint8(ds.read(kind.image_key, i, i + LOAD_CHUNK_SAMPLES), input_hw, crop)
                        for i in range(0, n, LOAD_CHUNK_SAMPLES)])
    distance = (np.linalg.norm(_columns(ds, kind.distance_keys), axis=1) if kind.distance_keys
                else np.full(n, np.nan))
    return LoadedSet(images, kind.pose_sign * _columns(ds, kind.pose_keys), _columns(ds, kind.target_keys),
                     ds.read("grasp_id").astype(np.int64), distance)


def subset(data: LoadedSet, index: np.ndarray) -> LoadedSet:
    """The samples at ``index``."""
    return LoadedSet(data.images[torch.from_numpy(index)], data.poses[index], data.targets[index],
                     data.grasp_ids[index], data.distance_m[index])


def split_by_grasp(grasp_ids: np.ndarray, val_fraction: float, seed: int) -> tuple:
    """(train indices, validation indices) with whole grasps held out; no grasp is in both. ``val_fraction`` of
    the grasps (rounded) are held out, but at least one and at most all but one: a set of two grasps trains on
    one and validates on the other; a set of one grasp cannot be split (ValueError)."""
    grasps = np.unique(grasp_ids)
    if len(grasps) < 2:
        raise ValueError(f"split: {len(grasps)} grasps: at least 2 are needed, one to train on and one to hold out")
    n_val = min(max(int(round(val_fraction * len(grasps))), 1), len(grasps) - 1)
    val_grasps = np.random.default_rng(seed).permutation(grasps)[:n_val]
    is_val = np.isin(grasp_ids, val_grasps)
    return np.flatnonzero(~is_val), np.flatnonzero(is_val)


def unrotated_index(ds) -> np.ndarray:
    """Indices of the insertion set's samples without extra gripper rotation: commanded rotation
    (``offset_cmd``'s 4th value) exactly 0 (one per translation, and every pose of the lowest layer, where the
    rotation allowed is 0; the paper's Vision Only (No Rot) set, Sec. V-E). ValueError when the store has no
    ``offset_cmd`` or none of its samples is unrotated."""
    if "offset_cmd" not in ds.specs:
        raise ValueError(f"{ds.path}: no offset_cmd array (the commanded offset of each sample): cannot tell the "
                         "samples without extra rotation (vis_unrotated_only)")
    index = np.flatnonzero(np.asarray(ds.read("offset_cmd"), dtype=float)[:, 3] == 0.0)
    if len(index) == 0:
        raise ValueError(f"{ds.path}: none of its {len(ds)} samples is without extra rotation (vis_unrotated_only)")
    return index
