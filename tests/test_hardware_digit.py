"""The DIGIT driver's frame: RGB, 240 x 320, in the protocol's (and the sim's) orientation."""
import numpy as np
import pytest

from drivers import frames
from drivers.digit import FRAME_SHAPE, DigitTactile, protocol_frame
from drivers.protocol import TactileSensor
from tests.test_hardware_fakes import FakeDigit, raw_digit_frame


def test_raw_sensor_frame_becomes_rgb_without_turning():
    raw = raw_digit_frame()
    out = DigitTactile(FakeDigit(raw)).read()
    assert out.shape == FRAME_SHAPE and out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out, raw[..., ::-1])
    assert tuple(out[10, 300]) == (0, 0, 255)  # the blue marker stays at row 10, column 300


@pytest.mark.parametrize("flip_rows, flip_cols, where", [
    (False, False, (10, 300)), (True, False, (229, 300)), (False, True, (10, 19)), (True, True, (229, 19))])
def test_mount_flips_mirror_the_raw_frame(flip_rows, flip_cols, where):
    out = protocol_frame(raw_digit_frame(), flip_rows, flip_cols)
    assert tuple(out[where]) == (0, 0, 255)


def test_wrong_stream_size_is_a_clear_error():
    with pytest.raises(RuntimeError, match="D00000.*QVGA"):
        DigitTactile(FakeDigit(np.zeros((480, 640, 3), np.uint8))).read()


def test_close_disconnects():
    digit = FakeDigit(raw_digit_frame())
    DigitTactile(digit).close()
    assert digit.disconnected


def test_is_a_protocol_tactile_sensor_at_60_hz():
    sensor = DigitTactile(FakeDigit(raw_digit_frame()))
    assert isinstance(sensor, TactileSensor)
    assert sensor.frame_shape == (240, 320, 3) and sensor.rate_hz == 60.0


class _FakeCapture:
    """Stands in for the cv2.VideoCapture inside digit_interface.Digit."""

    def __init__(self, raw):
        self.raw = raw

    def read(self):
        return True, self.raw.copy()


def test_library_default_is_a_quarter_turn_that_the_driver_does_not_apply():
    di = pytest.importorskip("digit_interface", reason="digit-interface is not installed")
    raw = raw_digit_frame()
    digit = di.Digit()  # no serial: nothing is looked up
    digit._Digit__dev = _FakeCapture(raw)  # the library's private capture handle
    default = digit.get_frame()
    assert default.shape == (320, 240, 3)
    np.testing.assert_array_equal(default, np.rot90(raw))  # transposed + flipped = a CCW quarter turn
    np.testing.assert_array_equal(digit.get_frame(transpose=True), raw)
    np.testing.assert_array_equal(DigitTactile(digit).read(), raw[..., ::-1])


def _sim_press_near_fingertip_and_plus_x():
    tactile = pytest.importorskip("drivers.sim.tactile", reason="the sim's tactile model is not available")
    renderer = tactile.TactileRenderer(tactile.TactileConfig())
    half = np.array([0.0015, 0.002, 0.0015])
    T_pad_box = frames.translation(0.005, -half[1] + 0.0005, 0.004)  # +x, toward the fingertip, 0.5 mm in
    return renderer.frame([(half, T_pad_box)], None), renderer.background


def test_driver_frame_matches_the_sims_orientation():
    sim_rgb, background = _sim_press_near_fingertip_and_plus_x()
    assert sim_rgb.shape == FRAME_SHAPE
    # the imprint of a press toward the fingertip (+z) and +x sits in the bottom-right of the sim's frame
    rows, cols = np.nonzero(np.abs(sim_rgb.astype(float) - background).sum(axis=2) > 30)
    assert rows.mean() > FRAME_SHAPE[0] / 2 and cols.mean() > FRAME_SHAPE[1] / 2
    # a DIGIT whose raw image has that orientation is delivered unchanged (BGR -> RGB only) ...
    np.testing.assert_array_equal(DigitTactile(FakeDigit(sim_rgb[..., ::-1].copy())).read(), sim_rgb)
    # ... and one mounted the other way up is put right by the cell file's flips
    mirrored = np.ascontiguousarray(sim_rgb[::-1, ::-1, ::-1])
    np.testing.assert_array_equal(DigitTactile(FakeDigit(mirrored), True, True).read(), sim_rgb)
