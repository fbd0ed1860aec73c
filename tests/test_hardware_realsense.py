"""The RealSense driver: RGB frames, intrinsics conversion, lens distortion, and a clear error when no frame comes."""
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from drivers.camera_window import window_intrinsics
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


# --- lens distortion: ignored only where negligible, else undistorted or refused (issue 29, item 7) ---------
D455_LIKE = [-0.0553, 0.0658, -0.00071, 0.00052, -0.0212]  # brown_conrady colour coefficients of the size a D455 has
K = np.array([[615.0, 0.0, 321.0], [0.0, 615.5, 238.5], [0.0, 0.0, 1.0]])


def open_with(monkeypatch, model, coeffs, frame=None, cell=None):
    """open_realsense against the fakes (pyrealsense2 replaced, installed or not) with the cell file ``cell``
    (default the example); (camera, pipeline)."""
    import types

    from drivers.cell_file import load_cell_file
    from drivers.realsense import open_realsense
    from tests.test_hardware_fakes import EXAMPLE_CELL, FakeConfig, FakeIntrinsics

    built = []

    class Pipeline(FakePipeline):
        INTRINSICS = FakeIntrinsics(640, 480, 615.0, 615.5, 321.0, 238.5, model, coeffs)
        FRAME = frame

        def __init__(self):
            super().__init__()
            built.append(self)

    rs = types.SimpleNamespace(pipeline=Pipeline, config=FakeConfig, stream=types.SimpleNamespace(color="color"),
                               format=types.SimpleNamespace(bgr8="bgr8"))
    monkeypatch.setitem(sys.modules, "pyrealsense2", rs)
    s = load_cell_file(EXAMPLE_CELL if cell is None else cell)
    camera = open_realsense(s.camera, s.T_G_C)
    return camera, built[0]


def dots(points_C, coeffs) -> tuple:
    """A bgr8 frame with a bright dot where each camera-frame point images through the distorted lens, and
    where the pinhole puts them (px)."""
    import cv2

    distorted, _ = cv2.projectPoints(points_C, np.zeros(3), np.zeros(3), K, np.array(coeffs))
    img = np.zeros((480, 640, 3), np.uint8)
    for u, v in distorted.reshape(-1, 2):
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), 3 * 16, (255, 255, 255), -1,
                   lineType=cv2.LINE_AA, shift=4)  # sub-pixel centre
    pinhole = (K @ (points_C / points_C[:, 2:3]).T).T[:, :2]
    return img, distorted.reshape(-1, 2), pinhole


def centroid(rgb, near, radius=12):
    u0, v0 = (int(round(c)) for c in near)
    patch = rgb[v0 - radius:v0 + radius + 1, u0 - radius:u0 + radius + 1, 0].astype(float)
    vv, uu = np.mgrid[v0 - radius:v0 + radius + 1, u0 - radius:u0 + radius + 1]
    return np.array([(uu * patch).sum(), (vv * patch).sum()]) / patch.sum()


@pytest.mark.parametrize("model, coeffs", [("none", [0.0] * 5), ("inverse_brown_conrady", [0.0] * 5),
                                           ("brown_conrady", [1e-5, 0.0, 0.0, 0.0, 0.0])])
def test_negligible_distortion_is_used_as_the_pinhole(monkeypatch, model, coeffs):
    bgr = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    camera, _ = open_with(monkeypatch, model, coeffs, bgr)
    np.testing.assert_array_equal(camera.read(), bgr[..., ::-1])  # untouched
    assert camera.intrinsics == INTRINSICS == camera.sensor_intrinsics


def test_brown_conrady_frames_are_undistorted_onto_the_pinhole(monkeypatch):
    pixels = np.array([[590.0, 440.0], [50.0, 430.0], [321.0, 238.5], [60.0, 45.0], [600.0, 40.0]])
    points = 0.3 * (np.linalg.inv(K) @ np.c_[pixels, np.ones(len(pixels))].T).T  # 0.3 m in front of the lens
    img, distorted, pinhole = dots(points, D455_LIKE)
    assert np.max(np.linalg.norm(distorted - pinhole, axis=1)) > 4.0  # the lens moves the corner dots by pixels
    camera, _ = open_with(monkeypatch, "brown_conrady", D455_LIKE, img)
    rgb = camera.read()
    assert camera.intrinsics == INTRINSICS and rgb.shape == (480, 640, 3)
    for expected in pinhole:
        np.testing.assert_allclose(centroid(rgb, expected), expected, atol=0.3)


@pytest.mark.parametrize("model", ["inverse_brown_conrady", "modified_brown_conrady", "kannala_brandt4"])
def test_a_large_distortion_the_driver_cannot_undo_is_refused(monkeypatch, model):
    with pytest.raises(ConnectionError, match=rf"123456789012.*{model}"):
        open_with(monkeypatch, model, D455_LIKE)


def test_a_refused_camera_is_stopped(monkeypatch):
    import drivers.realsense as realsense

    stopped = []
    monkeypatch.setattr(FakePipeline, "stop", lambda self: stopped.append(self))
    with pytest.raises(ConnectionError):
        open_with(monkeypatch, "inverse_brown_conrady", D455_LIKE)
    assert len(stopped) == 1
    assert realsense.MAX_IGNORED_DISTORTION_PX == 0.5


def test_distortion_model_names_of_pyrealsense2():
    rs = pytest.importorskip("pyrealsense2", reason="pyrealsense2 (or its libusb-1.0) is not available",
                             exc_type=ImportError)
    from drivers.realsense import distortion_model, undistorter

    i = _rs_intrinsics()
    i.model, i.coeffs = rs.distortion.brown_conrady, D455_LIKE
    assert distortion_model(i) == "brown_conrady" and undistorter(i) is not None
    i.model, i.coeffs = rs.distortion.inverse_brown_conrady, [0.0] * 5
    assert distortion_model(i) == "inverse_brown_conrady" and undistorter(i) is None


# --- a fixed window of the frame (the cell file's camera.window_*, drivers/camera_window.py) ------------------
ORIGIN_PX, SIZE_PX = (200, 160), (256, 160)


def windowed_cell(tmp_path, origin_px):
    """The example cell file with its commented window set: 256 x 160 at ``origin_px``."""
    from tests.test_hardware_fakes import EXAMPLE_CELL

    text = EXAMPLE_CELL.read_text()
    for key, value in (("window_origin_px", origin_px), ("window_size_px", SIZE_PX)):
        assert f"# {key} = " in text, f"the example no longer documents {key}"
        text = text.replace(f"# {key} = ", f"{key} = [{value[0]}, {value[1]}]  # ", 1)
    path = tmp_path / "cell.toml"
    path.write_text(text)
    return path


def test_a_window_delivers_that_crop_of_the_frame_with_the_window_intrinsics():
    bgr = np.random.default_rng(1).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    cam = RealSenseCamera(FakePipeline(bgr), INTRINSICS, np.eye(4), "123456789012", 0.25,
                          window=(ORIGIN_PX, SIZE_PX))
    (u0, v0), (w, h) = ORIGIN_PX, SIZE_PX
    rgb = cam.read()
    np.testing.assert_array_equal(rgb, bgr[v0:v0 + h, u0:u0 + w, ::-1])
    assert rgb.flags.c_contiguous and rgb.shape == (h, w, 3)
    assert cam.intrinsics == CameraIntrinsics(w, h, INTRINSICS.fx, INTRINSICS.fy, INTRINSICS.cx - u0,
                                              INTRINSICS.cy - v0)
    assert cam.sensor_intrinsics == INTRINSICS


def test_the_window_is_cut_from_the_undistorted_frame(monkeypatch, tmp_path):
    corner = (384, 320)  # the bottom-right window, where the lens moves the dots by pixels
    pixels = np.array([[590.0, 440.0], [420.0, 350.0], [500.0, 400.0]])
    points = 0.3 * (np.linalg.inv(K) @ np.c_[pixels, np.ones(len(pixels))].T).T
    img, distorted, pinhole = dots(points, D455_LIKE)
    assert np.max(np.linalg.norm(distorted - pinhole, axis=1)) > 3.0
    camera, _ = open_with(monkeypatch, "brown_conrady", D455_LIKE, img, cell=windowed_cell(tmp_path, corner))
    rgb = camera.read()
    k = camera.intrinsics
    assert rgb.shape == (SIZE_PX[1], SIZE_PX[0], 3) and (k.width, k.height) == SIZE_PX
    for expected in pinhole:  # where the window's pinhole intrinsics put each point
        in_window = expected - np.array([INTRINSICS.cx - k.cx, INTRINSICS.cy - k.cy])
        np.testing.assert_allclose(centroid(rgb, in_window), in_window, atol=0.3)


def test_a_window_outside_the_frame_is_refused():
    with pytest.raises(ValueError, match=r"256x160 at \(400, 160\) does not fit the 640x480 frame"):
        window_intrinsics(INTRINSICS, (400, 160), SIZE_PX)
    with pytest.raises(ValueError, match="does not fit"):
        RealSenseCamera(FakePipeline(None), INTRINSICS, np.eye(4), "123456789012", 0.25, window=((0, 0), (0, 160)))
