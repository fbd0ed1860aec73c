"""The wrist RealSense on pyrealsense2, behind ``drivers.protocol.WristCamera``: colour only, RGB out.

The colour stream is opened as ``bgr8`` (OpenCV's order) and converted to the protocol's RGB. The
intrinsics are the colour sensor's own (``ppx``/``ppy`` become ``cx``/``cy``).

Window: where the cell file's ``camera.window_origin_px`` / ``window_size_px`` set one, ``read()`` delivers that
fixed window of the (undistorted) frame and ``intrinsics`` are the window's (drivers/camera_window.py), as the
sim's ``realsense-roi`` camera does; ``sensor_intrinsics`` are always the whole frame's (recorded with a dataset,
recordings/collection_metadata.py). Without one, the whole frame.

Lens distortion: the protocol's camera is a pinhole. A colour stream whose distortion moves no pixel by
more than ``MAX_IGNORED_DISTORTION_PX`` (D415/D435 colour report zero coefficients) is used as it comes. A
larger Brown-Conrady distortion (``distortion.brown_conrady``, e.g. a D455's colour stream: the model and
coefficient order of OpenCV, k1 k2 p1 p2 k3) is undistorted in every frame onto the same pinhole
intrinsics. Any other model with a distortion that large is refused when the camera opens: the driver
would otherwise hand out images that do not fit their intrinsics.
"""
from __future__ import annotations

from typing import Callable, Optional

import cv2
import numpy as np

from drivers.camera_window import crop_window, window_intrinsics
from drivers.cell_file import CameraSettings
from drivers.protocol import CameraIntrinsics

#: Largest shift, px, that lens distortion may cause anywhere in the image for the pinhole model to be used
#: without undistorting (project value: a fraction of a pixel).
MAX_IGNORED_DISTORTION_PX = 0.5
#: Distortion models given by Brown-Conrady coefficients (k1 k2 p1 p2 k3), whose size the driver can measure.
BROWN_MODELS = ("brown_conrady", "inverse_brown_conrady", "modified_brown_conrady")


class CameraTimeoutError(RuntimeError):
    """No colour frame arrived within the cell file's ``camera.frame_timeout_s``."""


class UnsupportedDistortion(ValueError):
    """The colour stream's lens distortion is too large to ignore and of a model the driver cannot undo."""


def intrinsics_from_rs(rs_intrinsics) -> CameraIntrinsics:
    """The protocol's intrinsics from a ``pyrealsense2.intrinsics``."""
    i = rs_intrinsics
    return CameraIntrinsics(width=int(i.width), height=int(i.height), fx=float(i.fx), fy=float(i.fy),
                            cx=float(i.ppx), cy=float(i.ppy))


def distortion_model(rs_intrinsics) -> str:
    """The name of a ``pyrealsense2.distortion`` ("none", "brown_conrady", ...)."""
    model = rs_intrinsics.model
    return str(getattr(model, "name", model)).split(".")[-1]


def distortion_shift_px(rs_intrinsics) -> float:
    """The largest shift, px, the Brown-Conrady coefficients cause along the image border (where it peaks)."""
    i = rs_intrinsics
    k1, k2, p1, p2, k3 = (float(c) for c in list(i.coeffs)[:5])
    w, h = int(i.width), int(i.height)
    u = np.concatenate([np.linspace(0, w - 1, 33), np.linspace(0, w - 1, 33), np.zeros(25), np.full(25, w - 1.0)])
    v = np.concatenate([np.zeros(33), np.full(33, h - 1.0), np.linspace(0, h - 1, 25), np.linspace(0, h - 1, 25)])
    x, y = (u - i.ppx) / i.fx, (v - i.ppy) / i.fy
    r2 = x * x + y * y
    f = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    dx = x * f + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) - x
    dy = y * f + 2 * p2 * x * y + p1 * (r2 + 2 * y * y) - y
    return float(np.max(np.hypot(dx * i.fx, dy * i.fy)))


def undistorter(rs_intrinsics) -> Optional[Callable[[np.ndarray], np.ndarray]]:
    """None where the distortion is negligible, else a function that undistorts a frame onto the same
    pinhole intrinsics; raises :class:`UnsupportedDistortion` for a large distortion it cannot undo."""
    i = rs_intrinsics
    model = distortion_model(i)
    coeffs = np.asarray(list(i.coeffs), dtype=float)
    if model == "none" or not np.any(coeffs):
        return None
    if model in BROWN_MODELS:
        shift = distortion_shift_px(i)
        if shift <= MAX_IGNORED_DISTORTION_PX:
            return None
    else:
        shift = float("nan")
    if model != "brown_conrady":
        raise UnsupportedDistortion(
            f"colour stream distortion {model} {coeffs.round(5).tolist()} (up to {shift:.2f} px): only "
            f"brown_conrady can be undistorted, other models only below {MAX_IGNORED_DISTORTION_PX} px")
    K = CameraIntrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy)).matrix()
    map_x, map_y = cv2.initUndistortRectifyMap(K, coeffs[:5], None, K, (int(i.width), int(i.height)), cv2.CV_32FC1)

    def undistort(img: np.ndarray) -> np.ndarray:
        return cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)

    return undistort


class RealSenseCamera:
    """``drivers.protocol.WristCamera`` on a started ``pyrealsense2.pipeline`` (injected).

    ``intrinsics``: the colour stream's (the whole frame). ``undistort``: applied to every RGB frame (see
    ``undistorter``); None when the lens needs none. ``window``: (origin_px, size_px) of the frame that ``read()``
    delivers, cropped after undistorting (None: the whole frame); ValueError when it does not fit the frame.
    """

    def __init__(self, pipeline, intrinsics: CameraIntrinsics, T_G_C: np.ndarray, serial: str,
                 frame_timeout_s: float, undistort: Optional[Callable[[np.ndarray], np.ndarray]] = None,
                 window: Optional[tuple] = None):
        self._pipeline = pipeline
        #: The whole frame's intrinsics: the delivered image is that frame, or the window of it.
        self.sensor_intrinsics = intrinsics
        self.intrinsics = intrinsics if window is None else window_intrinsics(intrinsics, *window)
        self.T_G_C = T_G_C
        self._serial = serial
        self._timeout_ms = max(1, int(round(frame_timeout_s * 1000.0)))
        self._undistort = undistort
        self._window = window

    def read(self) -> np.ndarray:
        ok, frames = self._pipeline.try_wait_for_frames(self._timeout_ms)
        color = frames.get_color_frame() if ok else None
        if not color:
            raise CameraTimeoutError(
                f"RealSense camera.serial = {self._serial!r}: no colour frame within "
                f"{self._timeout_ms} ms (camera.frame_timeout_s); is it on a USB 3 port and streaming?")
        bgr = np.asanyarray(color.get_data())
        expected = (self.sensor_intrinsics.height, self.sensor_intrinsics.width, 3)
        if bgr.shape != expected:
            raise RuntimeError(f"RealSense {self._serial!r}: expected a {expected} bgr8 frame, got {bgr.shape}")
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        if self._undistort is not None:
            rgb = np.ascontiguousarray(self._undistort(rgb))
        return rgb if self._window is None else crop_window(rgb, *self._window)

    def close(self) -> None:
        self._pipeline.stop()


def open_realsense(settings: CameraSettings, T_G_C: np.ndarray, rs=None) -> RealSenseCamera:
    """Start the colour stream of the RealSense with the cell's serial, size and rate, delivering the cell's window
    where it sets one (``rs``: the pyrealsense2 module, default the installed one; the dry run hands in its own)."""
    if rs is None:
        import pyrealsense2 as rs

    pipeline = rs.pipeline()
    config = rs.config()
    config.enable_device(settings.serial)
    config.enable_stream(rs.stream.color, settings.width, settings.height, rs.format.bgr8, settings.fps)
    try:
        profile = pipeline.start(config)
    except RuntimeError as e:
        raise ConnectionError(
            f"RealSense camera.serial = {settings.serial!r}: cannot start colour {settings.width}x"
            f"{settings.height} bgr8 at {settings.fps} fps ({e}). Is it connected (rs-enumerate-devices -s) "
            f"and does it offer that mode?") from e
    try:
        rs_intrinsics = profile.get_stream(rs.stream.color).as_video_stream_profile().get_intrinsics()
        undistort = undistorter(rs_intrinsics)
    except Exception as e:  # noqa: BLE001 - UnsupportedDistortion, or pyrealsense2's RuntimeError: wrapped
        pipeline.stop()
        raise ConnectionError(f"RealSense camera.serial = {settings.serial!r}: {e}") from e
    window = None if settings.window_size_px is None else (settings.window_origin_px, settings.window_size_px)
    return RealSenseCamera(pipeline, intrinsics_from_rs(rs_intrinsics), T_G_C, settings.serial,
                           settings.frame_timeout_s, undistort, window)
