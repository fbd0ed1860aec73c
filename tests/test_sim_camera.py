"""The wrist camera of the pybullet cell: sees the receptacle; seeded domain randomisation."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

pytest.importorskip("pybullet")
from drivers.sim import make_sim_cell  # noqa: E402
from drivers.sim.config import DomainRandomization, SimConfig  # noqa: E402

DR = replace(SimConfig(), randomization=DomainRandomization(enabled=True))


def _rim_pixels(img: np.ndarray) -> int:
    """Pixels of the receptacle's light metal rim (grey, bright, unsaturated)."""
    f = img.astype(int)
    grey = (np.abs(f[..., 0] - f[..., 2]) < 25) & (np.abs(f[..., 1] - f[..., 2]) < 25)
    return int((grey & (f.min(axis=2) > 140)).sum())


def test_camera_frame_shape_intrinsics_and_receptacle_in_view():
    cell = make_sim_cell(seed=0)
    img = cell.camera.read()
    k = cell.camera.intrinsics
    assert img.dtype == np.uint8 and img.shape == (k.height, k.width, 3)
    assert k.cx == k.width / 2 and k.fx > 0
    assert _rim_pixels(img) > 20  # the receptacle is in view from the start pose


def test_domain_randomisation_is_seeded():
    a = make_sim_cell(seed=5, config=DR).camera.read().astype(float)
    b = make_sim_cell(seed=5, config=DR).camera.read().astype(float)
    c = make_sim_cell(seed=6, config=DR).camera.read().astype(float)
    plain = make_sim_cell(seed=5).camera.read().astype(float)
    assert np.array_equal(a, b)
    assert np.abs(a - c).mean() > 3.0
    assert np.abs(a - plain).mean() > 3.0


def test_sim_camera_px_renders_that_size_with_the_same_view():
    import argparse

    import cv2

    from trees import cli

    parser = cli.add_common_args(argparse.ArgumentParser())
    args = parser.parse_args(["--sim-camera-px", "256"])
    assert cli.sim_camera_shape(args) == (256, 256, 3) and cli.sim_camera_shape(parser.parse_args([]))[:2] == (128, 128)
    for bad in ("0", "256,x", "1,2,3"):
        with pytest.raises(SystemExit):
            parser.parse_args(["--sim-camera-px", bad])
    fine, coarse = (cli.make_cell(parser.parse_args(a)) for a in (["--sim-camera-px", "256"], []))
    try:
        big, small = fine.camera.read(), coarse.camera.read()
    finally:
        fine.close()
        coarse.close()
    assert big.shape == (256, 256, 3) and fine.camera.intrinsics.width == 256
    # the same scene through the same field of view: the fine image, shrunk, is the coarse one (up to noise and edges)
    assert np.abs(cv2.resize(big, (128, 128), interpolation=cv2.INTER_AREA).astype(float) - small).mean() < 6.0
