"""Contact sheet of a dataset store (``python -m recordings.inspect``): a grid of sample images, each tile with its
sample index, grasp and label values printed under it, so that a reader sees at a glance what a collection recorded
(a blank sensor, a part out of view, labels that do not vary).

The image array is the store's RGB one (``tactile_rgb`` of the alignment set, ``camera_rgb`` of the insertion
set); the labels are its scalar float arrays whose spec calls them a label (recordings/specs.py).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional

import cv2
import numpy as np

from recordings.dataset import Dataset

#: project: width of one tile's image, px (its height keeps the image's aspect ratio)
TILE_WIDTH_PX = 200
#: project: height of one line of text under a tile, px, and the text's scale and colour (BGR)
LINE_HEIGHT_PX = 14
FONT_SCALE = 0.4
TEXT_BGR = (255, 255, 255)
TEXT_MARGIN_PX = 4
#: project: the gap between tiles, px
GAP_PX = 4
GRASP_KEY = "grasp_id"


def image_array(ds: Dataset) -> Optional[str]:
    """The name of the store's RGB image array (uint8, shape (h, w, 3)), or None when it has none."""
    for name, spec in ds.specs.items():
        if spec.dtype == "uint8" and len(spec.shape) == 3 and spec.shape[2] == 3:
            return name
    return None


def label_arrays(ds: Dataset) -> List[str]:
    """The store's labels: scalar float arrays whose description calls them one (x_m, dx_m, ...)."""
    return [name for name, spec in ds.specs.items()
            if spec.shape == () and spec.dtype.startswith("float") and "label" in spec.description.lower()]


def spread_indices(n_samples: int, n_tiles: int) -> List[int]:
    """``n_tiles`` sample indices spread evenly over [0, n_samples), first and last included (all, when fewer)."""
    if n_tiles >= n_samples:
        return list(range(n_samples))
    return sorted({int(round(i)) for i in np.linspace(0, n_samples - 1, n_tiles)})


def tile_text(ds: Dataset, index: int, labels: List[str]) -> List[str]:
    """The lines printed under one tile: index and grasp, then one ``name=value`` per label (SI, as stored)."""
    sample = {name: ds.read(name, index, index + 1)[0] for name in [*labels, GRASP_KEY] if name in ds.specs}
    head = f"#{index}" + (f"  grasp {int(sample[GRASP_KEY])}" if GRASP_KEY in sample else "")
    return [head, *(f"{name}={float(sample[name]):+.4g}" for name in labels)]


def render_tile(image_rgb: np.ndarray, lines: List[str]) -> np.ndarray:
    """One tile (BGR): the image scaled to ``TILE_WIDTH_PX`` wide over a black band holding ``lines``."""
    h, w = image_rgb.shape[:2]
    height_px = max(1, round(h * TILE_WIDTH_PX / w))
    image = cv2.resize(cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), (TILE_WIDTH_PX, height_px),
                       interpolation=cv2.INTER_AREA)
    band = np.zeros((LINE_HEIGHT_PX * len(lines) + TEXT_MARGIN_PX, TILE_WIDTH_PX, 3), np.uint8)
    for k, line in enumerate(lines):
        cv2.putText(band, line, (TEXT_MARGIN_PX, LINE_HEIGHT_PX * (k + 1)), cv2.FONT_HERSHEY_SIMPLEX, FONT_SCALE,
                    TEXT_BGR, 1, cv2.LINE_AA)
    return np.vstack([image, band])


def contact_sheet(ds: Dataset, indices: List[int]) -> np.ndarray:
    """The sheet (BGR) of the samples ``indices``: tiles in rows of ceil(sqrt(n)), in index order."""
    name = image_array(ds)
    if name is None:
        raise ValueError(f"{ds.path}: no RGB image array; arrays are {ds.keys()}")
    if not indices:
        raise ValueError(f"{ds.path}: no sample to show")
    labels = label_arrays(ds)
    tiles = [render_tile(ds.read(name, i, i + 1)[0], tile_text(ds, i, labels)) for i in indices]
    columns = math.ceil(math.sqrt(len(tiles)))
    tile_h = tiles[0].shape[0]
    rows = math.ceil(len(tiles) / columns)
    sheet = np.zeros((rows * (tile_h + GAP_PX) + GAP_PX, columns * (TILE_WIDTH_PX + GAP_PX) + GAP_PX, 3), np.uint8)
    for k, tile in enumerate(tiles):
        top = GAP_PX + (k // columns) * (tile_h + GAP_PX)
        left = GAP_PX + (k % columns) * (TILE_WIDTH_PX + GAP_PX)
        sheet[top:top + tile_h, left:left + TILE_WIDTH_PX] = tile
    return sheet


def write_contact_sheet(ds: Dataset, indices: List[int], path) -> Path:
    """Write the contact sheet of ``indices`` to the PNG ``path`` (its folder made when missing)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), contact_sheet(ds, indices)):
        raise OSError(f"{path}: the contact sheet could not be written")
    return path
