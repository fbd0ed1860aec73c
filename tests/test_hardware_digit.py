"""The DIGIT driver's frame: RGB, 240 x 320, in the protocol's (and the sim's) orientation; its LED intensity."""
import sys

import numpy as np
import pytest

from drivers import frames
from drivers.digit import FRAME_SHAPE, DigitTactile, protocol_frame
from drivers.protocol import TactileSensor
from tests.test_hardware_fakes import FakeDigit, raw_digit_frame


def test_raw_sensor_frame_becomes_rgb_without_turning():
    raw = raw_digit_frame()
    out = DigitTactile(FakeDigit(raw_bgr=raw)).read()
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
        DigitTactile(FakeDigit(raw_bgr=np.zeros((480, 640, 3), np.uint8))).read()


def test_close_disconnects():
    digit = FakeDigit(raw_bgr=raw_digit_frame())
    DigitTactile(digit).close()
    assert digit.disconnected


def test_is_a_protocol_tactile_sensor_at_60_hz():
    sensor = DigitTactile(FakeDigit(raw_bgr=raw_digit_frame()))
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
    np.testing.assert_array_equal(DigitTactile(FakeDigit(raw_bgr=sim_rgb[..., ::-1].copy())).read(), sim_rgb)
    # ... and one mounted the other way up is put right by the cell file's flips
    mirrored = np.ascontiguousarray(sim_rgb[::-1, ::-1, ::-1])
    np.testing.assert_array_equal(DigitTactile(FakeDigit(raw_bgr=mirrored), True, True).read(), sim_rgb)


# --- LED intensity on every firmware revision (issue 29, item 5) ---------------------------------------------
def open_with(monkeypatch, revision: int, intensity: int = 15, digit_class=None):
    """open_digit on a FakeDigit of that firmware revision (digit_interface replaced, installed or not)."""
    import dataclasses
    import types

    from drivers.cell_file import load_cell_file
    from drivers.digit import open_digit
    from tests.test_hardware_fakes import EXAMPLE_CELL

    cls = type("Digit", (digit_class or FakeDigit,), {"REVISION": revision, "RAW_BGR": raw_digit_frame()})
    built = []

    class Recording(cls):
        def __init__(self, serial=None, name=None):
            super().__init__(serial, name)
            built.append(self)

    monkeypatch.setitem(sys.modules, "digit_interface", types.SimpleNamespace(Digit=Recording))
    s = load_cell_file(EXAMPLE_CELL)
    sensor = open_digit(dataclasses.replace(s.digit, intensity=intensity))
    return sensor, built[0]


@pytest.mark.parametrize("revision", [101, 199, 200, 300])
@pytest.mark.parametrize("intensity", [15, 7, 1])
def test_leds_light_at_the_cell_files_intensity_on_any_firmware(monkeypatch, revision, intensity):
    sensor, digit = open_with(monkeypatch, revision, intensity)
    level = intensity
    assert digit.intensity == (level << 8) | (level << 4) | level  # R, G and B at the intensity, never 0
    assert digit.serial == "D20001" and digit.fps == 60 and digit.resolution == {"width": 320, "height": 240}
    assert sensor.read().shape == FRAME_SHAPE


def test_an_intensity_the_library_does_not_set_is_a_connection_error(monkeypatch):
    class Stuck(FakeDigit):
        def set_intensity(self, intensity):
            self.intensity = 0
            return 0

    with pytest.raises(ConnectionError, match=r"D20001.*LED intensity 15 on firmware revision 200"):
        open_with(monkeypatch, 200, 15, digit_class=Stuck)


def test_fake_scales_like_the_library_on_old_firmware():
    di = pytest.importorskip("digit_interface", reason="digit-interface is not installed")

    class Capture:
        def set(self, prop, value):
            self.value = value

    for revision, values in ((101, (0, 7, 15, 7 * 17, 15 * 17)), (200, (0, 7, 15))):
        real, fake = di.Digit(), FakeDigit()  # no serial: nothing is looked up
        real.revision = fake.revision = revision
        real._Digit__dev = Capture()  # the library's private capture handle
        for value in values:
            assert real.set_intensity(value) == fake.set_intensity(value) == real._Digit__dev.value, (revision, value)
        with pytest.raises(ValueError):
            real.set_intensity(16 if revision >= 200 else 16 * 17)
        with pytest.raises(ValueError):
            fake.set_intensity(16 if revision >= 200 else 16 * 17)
