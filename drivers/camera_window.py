"""A fixed window of a camera's frame: where it fits, its intrinsics, and the crop that delivers it.

A policy may read only a fixed rectangle of the camera's frame (the receptacle locator reads the board beside the
receptacle, models/locator.py). The window is a constant of the camera and its mount, placed from the mount and
the intrinsics, never from the target. The sim's ``realsense-roi`` camera renders exactly such a window
(drivers/sim/sensors.py) and the RealSense driver crops it from the real frame (drivers/realsense.py, the cell
file's ``camera.window_*``), both through this module, so that a policy fitted on one window's pixels reads the
same pixels on either cell.

A window is ``origin_px`` (u0, v0), its top-left pixel in the frame, and ``size_px`` (W, H); pixel (u, v) of the
window is pixel (u0 + u, v0 + v) of the frame.
"""
from __future__ import annotations

import numpy as np

from drivers.protocol import CameraIntrinsics


def window_problem(origin_px: tuple, size_px: tuple, width: int, height: int) -> str:
    """Why the window of ``size_px`` (W, H) at ``origin_px`` (u0, v0) does not fit a ``width`` x ``height`` frame
    ("" when it does: a non-empty size, and every pixel inside the frame)."""
    (u0, v0), (w, h) = origin_px, size_px
    if w > 0 and h > 0 and 0 <= u0 and 0 <= v0 and u0 + w <= width and v0 + h <= height:
        return ""
    return f"camera window {w}x{h} at ({u0}, {v0}) does not fit the {width}x{height} frame"


def window_intrinsics(sensor: CameraIntrinsics, origin_px: tuple, size_px: tuple) -> CameraIntrinsics:
    """The intrinsics of the window of ``size_px`` (W, H) at ``origin_px`` (u0, v0) of the ``sensor``'s frame: the
    same focal lengths, the principal point moved by the origin. A window outside the frame is a ValueError."""
    problem = window_problem(origin_px, size_px, sensor.width, sensor.height)
    if problem:
        raise ValueError(problem)
    (u0, v0), (w, h) = origin_px, size_px
    return CameraIntrinsics(int(w), int(h), sensor.fx, sensor.fy, sensor.cx - u0, sensor.cy - v0)


def crop_window(image: np.ndarray, origin_px: tuple, size_px: tuple) -> np.ndarray:
    """The window's pixels of an (H, W, ...) frame, as a contiguous copy (the frame's buffer may be reused)."""
    (u0, v0), (w, h) = origin_px, size_px
    return np.ascontiguousarray(image[v0:v0 + h, u0:u0 + w])
