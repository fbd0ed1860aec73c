"""The RealSense driver: RGB frames, intrinsics conversion, and a clear error when no frame comes."""
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.protocol import CameraIntrinsics, WristCamera
from drivers.realsense import CameraTimeoutError, RealSenseCamera, intrinsics_from_rs
from tests.test_hardware_fakes import FakePipeline

INTRINSICS = CameraIntrinsics(width=640, height=480, fx=615.0, fy=615.5, cx=321.0, cy=238.5)


def camera(frame, timeout_s=0.25):
    return RealSenseCamera(FakePipeline(frame), INTRINSICS, np.eye(4), "123456789012", timeout_s)


def test_bgr8_frame_is_delivered_as_rgb():
    bgr = np.zeros((480, 640, 3), np.uint8)
    bgr[..., 0] = 200  # blue
    cam = camera(bgr)
    rgb = cam.read()
    assert rgb.shape == (480, 640, 3) and rgb.flags.c_contiguous
    assert tuple(rgb[0, 0]) == (0, 0, 200)
    assert cam._pipeline.timeouts_ms == [250]


def test_missing_frame_raises_a_timeout_naming_the_camera():
    with pytest.raises(CameraTimeoutError, match=r"123456789012.*250 ms.*frame_timeout_s"):
        camera(None).read()


def test_frame_of_the_wrong_size_is_an_error():
    with pytest.raises(RuntimeError, match="expected"):
        camera(np.zeros((240, 320, 3), np.uint8)).read()


def test_is_a_protocol_wrist_camera_and_close_stops_the_pipeline():
    cam = camera(None)
    assert isinstance(cam, WristCamera)
    cam.close()
    assert cam._pipeline.stopped


def _rs_intrinsics():
    try:
        import pyrealsense2 as rs
    except ImportError:  # also when libusb is missing: pyrealsense2 raises ImportError then
        return SimpleNamespace(width=640, height=480, fx=615.0, fy=615.5, ppx=321.0, ppy=238.5)
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = 640, 480, 615.0, 615.5, 321.0, 238.5
    return i


def test_intrinsics_from_pyrealsense2():
    assert intrinsics_from_rs(_rs_intrinsics()) == INTRINSICS
