"""The DIGIT tactile sensor on digit-interface, behind ``drivers.protocol.TactileSensor``.

Orientation: ``Digit.get_frame()`` returns BGR and, by default, the sensor image turned a quarter
turn counter-clockwise (the library transposes it and flips it top-bottom: 320 rows x 240 columns at
QVGA). This driver reads ``get_frame(transpose=True)``, the image sensor's own 240 x 320 frame, swaps
BGR to RGB, and mirrors it as the cell file's ``digit.flip_rows`` / ``digit.flip_cols`` say, so that
the frame is the protocol's (and the sim's): 240 rows running along +z of F_G (toward the fingertip),
320 columns along +x of F_G, seen from inside the gel. The flips depend on the mount; check them with
``trees/check_cell.py`` (press near the fingertip: the imprint must appear in the bottom rows).

LED intensity: digit-interface 0.2.1 divides the intensity by 17 on firmware revisions below 200
(digit_interface/digit.py:104-119), so the cell file's 0..15 would become 0 and every frame dark; the
driver scales it up by 17 there, so that every firmware lights at the cell file's intensity, and checks
the value the library reports back.
"""
from __future__ import annotations

import numpy as np

from drivers.cell_file import DigitSettings

#: The protocol's tactile frame (rows, columns, RGB): the DIGIT's QVGA stream.
FRAME_SHAPE = (240, 320, 3)
#: The QVGA frame rate the driver sets, frames/s.
RATE_HZ = 60.0
#: The first DIGIT firmware revision whose LED intensity digit-interface passes on unscaled (digit.py:111) ...
RGB_FIRMWARE_REVISION = 200
#: ... and what it divides the intensity by below it (``Digit.__LIGHTING_SCALER``, digit.py:34).
LEGACY_LIGHTING_SCALER = 17


def protocol_frame(raw_bgr: np.ndarray, flip_rows: bool, flip_cols: bool) -> np.ndarray:
    """The protocol's RGB frame from the sensor's raw BGR frame (``get_frame(transpose=True)``)."""
    rgb = raw_bgr[..., ::-1]
    if flip_rows:
        rgb = rgb[::-1, :]
    if flip_cols:
        rgb = rgb[:, ::-1]
    return np.ascontiguousarray(rgb)


class DigitTactile:
    """``drivers.protocol.TactileSensor`` on a connected ``digit_interface.Digit`` (injected)."""

    frame_shape = FRAME_SHAPE
    rate_hz = RATE_HZ

    def __init__(self, digit, flip_rows: bool = False, flip_cols: bool = False):
        self._digit = digit
        self._flip_rows = flip_rows
        self._flip_cols = flip_cols

    def read(self) -> np.ndarray:
        raw = np.asarray(self._digit.get_frame(transpose=True))
        if raw.shape != FRAME_SHAPE or raw.dtype != np.uint8:
            raise RuntimeError(f"DIGIT {self._digit.serial}: expected a uint8 {FRAME_SHAPE} raw frame "
                               f"(QVGA), got {raw.dtype} {raw.shape}")
        return protocol_frame(raw, self._flip_rows, self._flip_cols)

    def close(self) -> None:
        self._digit.disconnect()


def led_register(intensity: int) -> int:
    """The LED register digit-interface writes for one intensity on all three LEDs (digit.py:136)."""
    return (intensity << 8) | (intensity << 4) | intensity


def set_led_intensity(digit, intensity: int) -> None:
    """Light every LED of a connected Digit at ``intensity`` (0..15), on any firmware revision."""
    revision = int(digit.revision)
    value = intensity * LEGACY_LIGHTING_SCALER if revision < RGB_FIRMWARE_REVISION else intensity
    got = digit.set_intensity(value)
    if got != led_register(intensity):
        raise RuntimeError(f"LED intensity {intensity} on firmware revision {revision}: digit-interface set the "
                           f"register to {got!r}, expected {led_register(intensity)}")


def open_digit(settings: DigitSettings, digit_interface=None) -> DigitTactile:
    """Find the DIGIT by serial, connect, set QVGA at 60 fps and the LED intensity (``digit_interface``: the
    module whose ``Digit`` is used, default the installed one; the dry run hands in its own)."""
    if digit_interface is None:
        import digit_interface
    Digit = digit_interface.Digit

    digit = None
    try:
        digit = Digit(settings.serial)
        digit.connect()
        digit.set_resolution(Digit.STREAMS["QVGA"])
        digit.set_fps(Digit.STREAMS["QVGA"]["fps"]["60fps"])
        set_led_intensity(digit, settings.intensity)
    except Exception as e:  # digit-interface raises bare Exception for a missing or busy device
        if digit is not None:
            try:
                digit.disconnect()
            except Exception:  # noqa: BLE001 - never connected (no capture to release), or gone already
                pass
        raise ConnectionError(
            f"DIGIT digit.serial = {settings.serial!r}: cannot open ({e}). Is it plugged in, is the udev "
            f"rule installed (README.md, 'Running on a real cell'), and does DigitHandler.list_digits() list it?") from e
    return DigitTactile(digit, settings.flip_rows, settings.flip_cols)
