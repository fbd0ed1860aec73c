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


# --- the camera models (drivers/sim/config.py CAMERA_MODELS; benchmarks/bench_camera_observability.py) -------------
QUIET = replace(SimConfig(), camera=replace(SimConfig().camera, noise_std=0.0))


def _roi_config(**camera_fields):
    from drivers.sim.config import with_camera_model

    config = with_camera_model(QUIET, "realsense-roi")
    return replace(config, camera=replace(config.camera, **camera_fields))


def test_the_legacy_camera_model_is_the_default_and_unchanged():
    import argparse

    from drivers.sim.config import CAMERA_MODELS, DEFAULT_CAMERA_MODEL, BoardConfig, CameraConfig, with_camera_model
    from trees import cli

    assert DEFAULT_CAMERA_MODEL == "legacy-128" and CAMERA_MODELS["legacy-128"] == (CameraConfig(), BoardConfig())
    assert with_camera_model(SimConfig(), "legacy-128") == SimConfig()
    assert cli.sim_config(cli.add_common_args(argparse.ArgumentParser()).parse_args([])) == SimConfig()
    c = CameraConfig()  # what the shipped pi_vis was trained on
    assert (c.width_px, c.height_px, c.vertical_fov_deg, c.focal_px, c.supersampling) == (128, 128, 58.0, None, 1)
    with pytest.raises(ValueError, match="realsense-roi"):
        with_camera_model(SimConfig(), "no-such-camera")


def test_the_realsense_window_is_the_crop_of_the_full_frame_through_its_intrinsics():
    """The sim renders the window the RealSense driver cuts from the real frame (drivers/camera_window.py): the
    same pixels (to the rasteriser's rounding), the same intrinsics."""
    import pybullet as pb

    from drivers.camera_window import crop_window, window_intrinsics
    from drivers.sim.sensors import SimCamera

    config = _roi_config(supersampling=1)
    cell = make_sim_cell(seed=0, config=config)
    try:
        world, cam = cell.info["world"], cell.camera
        c = config.camera
        full = SimCamera(world, replace(c, width_px=640, height_px=480, roi_origin_px=(0, 0)), config.randomization,
                         np.random.default_rng(0))
        (u0, v0), k = c.roi_origin_px, cam.intrinsics
        assert (k.width, k.height) == (c.width_px, c.height_px) and (k.fx, k.fy) == c.focal_px
        assert (k.cx, k.cy) == pytest.approx((c.principal_px[0] - u0, c.principal_px[1] - v0))
        window = (c.roi_origin_px, (c.width_px, c.height_px))
        # the same pixels, up to the rasteriser's rounding: the two projections put a few edge pixels a level apart
        diff = np.abs(crop_window(full.read(), *window).astype(int) - cam.read().astype(int)).max(axis=2)
        assert diff.max() <= 1 and np.count_nonzero(diff) <= 1e-3 * diff.size
        assert window_intrinsics(full.intrinsics, *window) == k
        # a red dot 0.1 m in front of the camera lands where the intrinsics put it (pixel centres at integers: a
        # half-pixel convention error would be 0.5 px; the dot's shading biases its centroid by up to ~0.15 px)
        p_C = np.array([0.006, -0.004, 0.1])
        dot = pb.createMultiBody(0, -1, pb.createVisualShape(pb.GEOM_SPHERE, radius=8e-4, rgbaColor=[1, 0, 0, 1],
                                                             physicsClientId=world.client),
                                 basePosition=(cam.T_R_C() @ np.r_[p_C, 1.0])[:3].tolist(), physicsClientId=world.client)
        fine = SimCamera(world, replace(c, supersampling=4), config.randomization, np.random.default_rng(0))
        img = fine.read().astype(float)
        pb.removeBody(dot, physicsClientId=world.client)
        redness = img[..., 0] - img[..., 1:].max(axis=2)
        weight = np.where(redness > 40, redness, 0.0)
        v, u = np.mgrid[0:k.height, 0:k.width]
        assert (redness > 120).sum() > 30
        assert (weight * u).sum() / weight.sum() == pytest.approx(k.fx * p_C[0] / p_C[2] + k.cx, abs=0.25)
        assert (weight * v).sum() / weight.sum() == pytest.approx(k.fy * p_C[1] / p_C[2] + k.cy, abs=0.25)
    finally:
        cell.close()


def test_the_realsense_window_holds_the_receptacle_end_over_the_servo_and_collection_poses():
    """Kinematics only: the +x end of the receptacle (rim and opening corners; the plug hides the -x half) projects
    into the fixed window at Algorithm 1's servo heights and at the insertion set's poses (the default heights 0 to
    5 mm above T_unplug, and 0 to 11 mm: up to the servo's first height), over the training grasps."""
    import itertools
    import math

    from drivers import frames
    from drivers.sim.scenario import Scenario
    from drivers.sim.world import RIM_WIDTH_M

    config = _roi_config()
    c, sc = config.camera, Scenario()
    eye = np.asarray(c.position_in_G_m)
    z = np.asarray(c.look_at_in_G_m) - eye
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    T_G_C = frames.pose(np.column_stack([x, np.cross(z, x), z]), eye)  # SimWorld._camera_mount
    ox = sc.part_type().shell_size_m[0] / 2 + sc.clearance_per_side_m[0]
    oy = sc.part_type().shell_size_m[1] / 2 + sc.clearance_per_side_m[1]
    face = sc.T_R_rec()[:3, 3]
    corners = [face + [hx, s * hy, 0.0] for hx, hy in ((ox, oy), (ox + RIM_WIDTH_M, oy + RIM_WIDTH_M)) for s in (-1, 1)]
    T_h = sc.T_R_G_seated_reference(config.gripper.pad_height_m)
    b = math.pi / 15
    grasps = list(itertools.product((-0.003, 0.003), (-0.008, -0.002), (-b, b)))
    servo = [(g, h, e, 0.0) for g, h, e in itertools.product(grasps, (0.012, 0.024),
                                                                itertools.product((-0.002, 0.002), repeat=2))]
    z_min, margin = 0.012, 0.001  # the sim's z_min and InsertCollectionParams.unplug_margin_m
    collection = [(g, z_min + margin + h, e, r * b * h / top) for top in (0.005, 0.011) for g, h, e, r in
                  itertools.product(grasps, (0.0, top / 2, top), itertools.product((-0.005, 0.005), repeat=2), (-1, 1))]
    (u0, v0), (fx, fy), (cx, cy) = c.roi_origin_px, c.focal_px, c.principal_px
    for (gx, gz, beta), h, (ex, ey), rot in servo + collection:
        T_R_C = frames.translation(ex, ey, h) @ T_h @ frames.grasp_offset(gx, gz, beta + rot) @ T_G_C
        for p in corners:
            q = (frames.inv(T_R_C) @ np.r_[p, 1.0])[:3]
            u, v = fx * q[0] / q[2] + cx, fy * q[1] / q[2] + cy
            assert u0 <= u <= u0 + c.width_px - 1 and v0 <= v <= v0 + c.height_px - 1, (gx, gz, beta, h, ex, ey, rot)


def test_the_realsense_camera_reads_a_tenth_of_a_millimetre_where_the_legacy_one_sees_nothing():
    """Issue 24's target at one servo height (18 mm above the seated pose, noise off): >= 3 px per mm at the
    receptacle, and 0.1 mm of gripper motion along x and along y of F_R changes the image measurably."""
    from drivers.sim.camera_probe import CameraProbe, image_change

    h = 0.018
    for config, readable in ((_roi_config(), True), (QUIET, False)):
        cell = make_sim_cell(seed=0, config=config)
        try:
            probe = CameraProbe(cell)
            base = probe.image(0.0, 0.0, h)
            dx, dy = (image_change(base, probe.image(*d, h)) for d in ((1e-4, 0.0), (0.0, 1e-4)))
            scale = probe.px_per_mm(h)
        finally:
            cell.close()
        if readable:
            assert scale >= 3.0
            for change in (dx, dy):
                assert change["mean_abs_grey"] > 0.5 and change["changed_fraction"] > 0.02
        else:  # the legacy camera: about 1 px per mm, and 0.1 mm along x moves no pixel
            assert scale < 1.5 and dx["changed_fraction"] == 0.0


def test_the_nist_board_is_visual_only_and_randomised_with_the_seed():
    import pybullet as pb

    dr = replace(_roi_config(), randomization=DomainRandomization(enabled=True))
    cells = [make_sim_cell(seed=s, config=dr) for s in (5, 5, 6)]
    try:
        visuals = cells[0].info["world"].board_visuals
        for body in (visuals["overlay"], visuals["parts"]):
            assert pb.getCollisionShapeData(body, -1, physicsClientId=cells[0].info["world"].client) == ()
        a, b, c = (cell.camera.read().astype(float) for cell in cells)
        assert np.array_equal(a, b) and np.abs(a - c).mean() > 3.0
    finally:
        for cell in cells:
            cell.close()


def test_the_sim_camera_follows_the_camera_model_pi_vis_was_trained_on():
    import argparse
    from types import SimpleNamespace

    from trees import _policies, cli

    meta = {"camera": {"class": "SimCamera", "model": "realsense-roi"}}
    pi_vis = SimpleNamespace(policy=SimpleNamespace(image_shape=(160, 256, 3), meta=meta))
    parser = cli.add_sim_camera_arg(argparse.ArgumentParser())
    parser.add_argument("--driver", default="sim")
    args = parser.parse_args([])
    assert _policies.sim_camera_mismatch(args, pi_vis) is None and args.sim_camera == "realsense-roi"
    config = cli.sim_config(args)
    assert config.camera.model == "realsense-roi" and config.board.style == "nist"
    assert cli.sim_camera_shape(args) == (160, 256, 3)
    assert "pass --sim-camera realsense-roi" in _policies.sim_camera_mismatch(
        parser.parse_args(["--sim-camera", "legacy-128"]), pi_vis)
    with pytest.raises(SystemExit):  # the window has its own size
        cli.sim_config(parser.parse_args(["--sim-camera", "realsense-roi", "--sim-camera-px", "128"]))
    old = SimpleNamespace(policy=SimpleNamespace(image_shape=(128, 128, 3), meta={"camera": {"class": "SimCamera"}}))
    args = parser.parse_args([])  # a checkpoint from before the camera models: the legacy camera
    assert _policies.sim_camera_mismatch(args, old) is None and args.sim_camera == "legacy-128"


def test_the_insertion_set_records_the_camera_model_and_old_stores_read_as_legacy():
    from recordings.collection_metadata import camera_record, sim_config_as_current
    from recordings.jsonio import jsonable

    cell = make_sim_cell(seed=0, config=_roi_config())
    try:
        record = camera_record(cell.camera)
    finally:
        cell.close()
    assert record["model"] == "realsense-roi" and record["intrinsics"]["width"] == 256
    assert record["sensor_intrinsics"]["width"] == 640
    now = {"cell": {"config": jsonable(SimConfig())}, "camera": {"class": "SimCamera", "model": "legacy-128",
                                                                 "intrinsics": {"width": 128}, "sensor_intrinsics":
                                                                 {"width": 128}}}
    old_config = jsonable(SimConfig())
    del old_config["board"]
    for k in ("model", "sensor_px", "focal_px", "principal_px", "roi_origin_px", "supersampling", "source"):
        del old_config["camera"][k]
    old = {"cell": {"config": old_config}, "camera": {"class": "SimCamera", "intrinsics": {"width": 128}}}
    assert sim_config_as_current(old) == now and sim_config_as_current(now) == now
