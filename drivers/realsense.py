"""The wrist RealSense on pyrealsense2, behind ``drivers.protocol.WristCamera``: colour only, RGB out.

The colour stream is opened as ``bgr8`` (OpenCV's order) and converted to the protocol's RGB. The
intrinsics are the colour sensor's own (``ppx``/``ppy`` become ``cx``/``cy``); D4xx colour streams come
with near-zero distortion, which the protocol's pinhole model leaves out.
"""
from __future__ import annotations

import numpy as np

from drivers.cell_file import CameraSettings
from drivers.protocol import CameraIntrinsics


class CameraTimeoutError(RuntimeError):
    """No colour frame arrived within the cell file's ``camera.frame_timeout_s``."""


def intrinsics_from_rs(rs_intrinsics) -> CameraIntrinsics:
    """The protocol's intrinsics from a ``pyrealsense2.intrinsics``."""
    i = rs_intrinsics
    return CameraIntrinsics(width=int(i.width), height=int(i.height), fx=float(i.fx), fy=float(i.fy),
                            cx=float(i.ppx), cy=float(i.ppy))


class RealSenseCamera:
    """``drivers.protocol.WristCamera`` on a started ``pyrealsense2.pipeline`` (injected)."""

    def __init__(self, pipeline, intrinsics: CameraIntrinsics, T_G_C: np.ndarray, serial: str,
                 frame_timeout_s: float):
        self._pipeline = pipeline
        self.intrinsics = intrinsics
        self.T_G_C = T_G_C
        self._serial = serial
        self._timeout_ms = max(1, int(round(frame_timeout_s * 1000.0)))

    def read(self) -> np.ndarray:
        ok, frames = self._pipeline.try_wait_for_frames(self._timeout_ms)
        color = frames.get_color_frame() if ok else None
        if not color:
            raise CameraTimeoutError(
                f"RealSense camera.serial = {self._serial!r}: no colour frame within "
                f"{self._timeout_ms} ms (camera.frame_timeout_s); is it on a USB 3 port and streaming?")
        bgr = np.asanyarray(color.get_data())
        expected = (self.intrinsics.height, self.intrinsics.width, 3)
        if bgr.shape != expected:
            raise RuntimeError(f"RealSense {self._serial!r}: expected a {expected} bgr8 frame, got {bgr.shape}")
        return np.ascontiguousarray(bgr[..., ::-1])

    def close(self) -> None:
        self._pipeline.stop()


def open_realsense(settings: CameraSettings, T_G_C: np.ndarray) -> RealSenseCamera:
    """Start the colour stream of the RealSense with the cell's serial, size and rate."""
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
    stream = profile.get_stream(rs.stream.color).as_video_stream_profile()
    return RealSenseCamera(pipeline, intrinsics_from_rs(stream.get_intrinsics()), T_G_C, settings.serial,
                           settings.frame_timeout_s)
