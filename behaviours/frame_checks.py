"""Sensor frames that carry no new image: a blank frame, and a camera frame repeated although the camera moved.

ReadTactile and ReadCamera (behaviours/sensing.py) refuse them, so that nothing of the kind reaches a policy
or a dataset: the reading leaf FAILs naming the sensor and the fault, and the procedure's fault handling
(the safe retreat; a collection keeps its store) takes over.

* **Blank** (both sensors): a frame whose mean is at most ``BLACK_MAX_MEAN`` (black: the lights, the lens or
  the stream failed) or whose spread over every pixel and channel is at most ``FLAT_MAX_STD`` (one grey
  level: no image at all). A lit DIGIT gel shades and colours under its three LEDs, and a wrist camera sees
  the board, the receptacle and the fingertips: both lie far above these.
* **Repeated** (the wrist camera only): a frame identical, byte for byte, to the previous frame read through
  the same watch, although the TCP moved at least ``REPEAT_MIN_MOVE_M`` or turned at least ``REPEAT_MIN_TURN_RAD``
  since that frame was first read: the camera rides on the hand, so a moved camera sees another view, and a real
  sensor's noise alone makes two fresh frames differ. A still camera may legitimately give the same frame
  twice (a noise-free renderer), and so may one moved by less than about a pixel; neither is judged.
  The tactile sensor has no such rule: its image follows the contact between the gel and the part, not
  the arm's pose (a part held still in the grasp, or a gel nothing touches, gives the same image wherever
  the arm goes; a noise-free sensor gives it byte for byte), so an identical tactile frame is no sign of a
  stalled stream; and the stored tactile image is the median of several frames, which one repeated frame
  does not make.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np

from drivers import frames

#: project: a frame whose mean over every pixel and channel is at most this is black (uint8 levels of 255).
BLACK_MAX_MEAN = 8.0
#: project: a frame whose standard deviation over every pixel and channel is at most this is one grey level,
#: no image (uint8 levels); below the sensors' own per-frame noise.
FLAT_MAX_STD = 1.0
#: project: an identical camera frame counts as repeated only after the TCP moved at least this far (m) ...
REPEAT_MIN_MOVE_M = 0.001
#: ... or turned at least this much (rad) since the frame before: about one pixel of the wrist camera's view.
REPEAT_MIN_TURN_RAD = math.radians(1.0)


def blank(img: np.ndarray) -> Optional[str]:
    """Why the uint8 image ``img`` carries no image ("black ...", "one grey level ..."), or None when it does."""
    a = np.asarray(img, dtype=np.float32)
    mean = float(a.mean())
    if mean <= BLACK_MAX_MEAN:
        return f"black (mean {mean:.1f} of 255, at most {BLACK_MAX_MEAN:g}: no light or no stream)"
    spread = float(a.std())
    if spread <= FLAT_MAX_STD:
        return f"one grey level (std {spread:.2f}, at most {FLAT_MAX_STD:g}: no image)"
    return None


class RepeatWatch:
    """Remembers one camera's last frame and the TCP pose at which that frame was first read; ``check`` says
    whether the next frame repeats it although the camera moved since (see the module docstring). The pose is
    kept while the frame stays identical, so that a stalled stream is caught however small each move is, and
    one watch may serve several reading leaves of the same camera."""

    def __init__(self):
        self._last: Optional[tuple] = None  # (frame, T_R_G when it was first read)

    def check(self, img: np.ndarray, T_R_G: np.ndarray) -> Optional[str]:
        """Why ``img``, read at ``T_R_G``, is a repeated frame, or None; a new frame is remembered."""
        if self._last is not None and np.array_equal(img, self._last[0]):
            moved_m, turned_rad = frames.distance(self._last[1], T_R_G)
            if moved_m >= REPEAT_MIN_MOVE_M or turned_rad >= REPEAT_MIN_TURN_RAD:
                return (f"repeated: the same frame as when first read, although the TCP moved {moved_m * 1e3:.2f} mm "
                        f"and turned {math.degrees(turned_rad):.2f} deg since (a stale stream)")
            return None
        self._last = (np.array(img, copy=True), np.array(T_R_G, dtype=float, copy=True))
        return None
