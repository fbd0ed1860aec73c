"""Tests of the DIGIT-like tactile sensor model (drivers.sim.tactile): geometry, image model, noise, input checks."""
from __future__ import annotations

import numpy as np
import pytest

from drivers import frames as F
from drivers.sim.tactile import HALF_RESOLUTION, TactileConfig, TactileRenderer

CFG = TactileConfig()
#: USB plug housing (14 x 7 x 13 mm along pad x, y, z), half extents in m.
HOUSING = np.array([0.007, 0.0035, 0.0065])


@pytest.fixture(scope="module")
def renderer() -> TactileRenderer:
    return TactileRenderer(CFG, background_seed=0)


def pressed(half: np.ndarray, depth_m: float, x_m: float = 0.0, z_m: float = 0.0, beta_deg: float = 0.0):
    """A box whose far face (+y) reaches depth_m into the gel, offset in x/z and turned by beta about y."""
    T = F.rot_y(np.deg2rad(beta_deg))
    T[:3, 3] = (x_m, -half[1] + depth_m, z_m)
    return (half, T)


def pixel_xz(cfg: TactileConfig = CFG) -> tuple[np.ndarray, np.ndarray]:
    """Pad-frame (x, z) of every pixel centre, (H, W) each, from the documented pixel mapping."""
    c = (np.arange(cfg.width_px) + 0.5 - cfg.width_px / 2) * cfg.pad_width_m / cfg.width_px
    r = (np.arange(cfg.height_px) + 0.5 - cfg.height_px / 2) * cfg.pad_height_m / cfg.height_px
    return np.meshgrid(c, r)


def mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    """Mean absolute difference in uint8 levels over all pixels and channels."""
    return float(np.mean(np.abs(a.astype(float) - b.astype(float))))


def test_config_defaults_and_half_resolution():
    assert CFG.pad_width_m == pytest.approx(CFG.pad_height_m * 320 / 240)
    assert CFG.pixel_x_m == pytest.approx(CFG.pixel_z_m)  # square pixels
    assert HALF_RESOLUTION.pad_width_m == pytest.approx(CFG.pad_width_m)
    small = TactileRenderer(HALF_RESOLUTION)
    img = small.frame([pressed(HOUSING, 0.0004)], None)
    assert img.shape == (120, 160, 3) and img.dtype == np.uint8
    # Same pad, same footprint fraction at either resolution.
    full = TactileRenderer(CFG).indentation([pressed(HOUSING, 0.0004)])
    assert np.mean(small.indentation([pressed(HOUSING, 0.0004)]) > 0) == pytest.approx(np.mean(full > 0), abs=0.01)


def test_no_contact_is_background(renderer):
    away = pressed(HOUSING, -0.001)  # 1 mm short of the gel
    assert not np.any(renderer.indentation([away]))
    np.testing.assert_array_equal(renderer.frame([away], None), renderer.background)
    np.testing.assert_array_equal(renderer.frame([], None), renderer.background)


def test_background_is_static_per_seed():
    a, b, c = TactileRenderer(CFG, 3), TactileRenderer(CFG, 3), TactileRenderer(CFG, 4)
    np.testing.assert_array_equal(a.background, b.background)
    assert mean_abs(a.background, c.background) > 1.0


def test_pressed_box_footprint(renderer):
    half = np.array([0.003, 0.002, 0.004])
    d = renderer.indentation([pressed(half, 0.0005, x_m=0.001)])
    x, z = pixel_xz()
    inside = (np.abs(x - 0.001) < half[0]) & (np.abs(z) < half[2])
    np.testing.assert_allclose(d[inside], 0.0005, atol=1e-8)
    assert not np.any(d[~inside])


def test_pixel_mapping_rows_along_z_columns_along_x(renderer):
    half = np.array([0.0002, 0.001, 0.0002])
    d = renderer.indentation([pressed(half, 0.0003, x_m=0.005, z_m=-0.003)])
    rows, cols = np.nonzero(d)
    assert cols.mean() == pytest.approx(0.005 / CFG.pixel_x_m + CFG.width_px / 2 - 0.5, abs=0.5)
    assert rows.mean() == pytest.approx(-0.003 / CFG.pixel_z_m + CFG.height_px / 2 - 0.5, abs=0.5)


def test_rotated_box_footprint_rotates(renderer):
    half = np.array([0.006, 0.002, 0.002])
    box = pressed(half, 0.0005, beta_deg=30.0)
    d = renderer.indentation([box])
    x, z = pixel_xz()
    R = box[1][:3, :3]
    u = R[0, 0] * x + R[2, 0] * z  # box-frame coordinates of each pixel (box centred at x = z = 0)
    w = R[0, 2] * x + R[2, 2] * z
    margin = np.minimum(half[0] - np.abs(u), half[2] - np.abs(w))  # > 0 inside, m
    sure_in, sure_out = margin > 1.5 * CFG.pixel_x_m, margin < -1.5 * CFG.pixel_x_m
    np.testing.assert_allclose(d[sure_in], 0.0005, atol=1e-8)
    assert not np.any(d[sure_out])
    # The unrotated footprint differs from the rotated one.
    assert np.mean((renderer.indentation([pressed(half, 0.0005)]) > 0) != (d > 0)) > 0.02


def test_tilted_box_gives_sloped_depth(renderer):
    alpha, half = np.deg2rad(3.0), np.array([0.004, 0.002, 0.004])
    T = F.rot_x(alpha)
    T[:3, 3] = (0.0, 0.0005 - half[1] / np.cos(alpha), 0.0)  # far face 0.5 mm deep at z = 0
    d = renderer.indentation([(half, T)])
    x, z = pixel_xz()
    core = (np.abs(x) < 0.0035) & (np.abs(z) < 0.003)
    # Far face: cos(a) y + sin(a) z = h_y + cos(a) y_c  ->  y = y_c + (h_y - sin(a) z) / cos(a).
    expected = T[1, 3] + (half[1] - np.sin(alpha) * z) / np.cos(alpha)
    np.testing.assert_allclose(d[core], expected[core], atol=1e-8)


def test_depth_clipped_to_gel_thickness(renderer):
    d = renderer.indentation([pressed(HOUSING, 0.003)])  # 3 mm into a 1.5 mm gel
    assert d.max() == pytest.approx(CFG.gel_thickness_m)
    x, z = pixel_xz()
    np.testing.assert_allclose(d[(np.abs(x) < 0.0069) & (np.abs(z) < 0.0064)], CFG.gel_thickness_m)


def test_multiple_boxes_take_the_deepest(renderer):
    a = pressed(np.array([0.003, 0.002, 0.003]), 0.0003)
    b = pressed(np.array([0.001, 0.002, 0.001]), 0.0008)
    d = renderer.indentation([a, b])
    np.testing.assert_allclose(d, np.maximum(renderer.indentation([a]), renderer.indentation([b])))
    assert d.max() == pytest.approx(0.0008)


def test_signal_at_edges_grows_with_depth(renderer):
    bg = renderer.background
    signals = [mean_abs(renderer.frame([pressed(HOUSING, depth)], None), bg) for depth in (0.0001, 0.0003, 0.0008)]
    assert signals[0] > 0.2 and signals[0] < signals[1] < signals[2]
    # The imprint's flat interior is background-coloured; the sloped rim carries the signal.
    img = renderer.frame([pressed(HOUSING, 0.0004)], None).astype(float)
    x, z = pixel_xz()
    interior = (np.abs(x) < 0.005) & (np.abs(z) < 0.0045)
    rim = (np.abs(np.abs(x) - 0.007) < 0.0003) & (np.abs(z) < 0.005)
    deviation = np.abs(img - bg).sum(axis=2)
    assert deviation[interior].mean() < 2.0 < 20.0 < deviation[rim].mean()


def test_colour_depends_on_slope_direction(renderer):
    x, z = pixel_xz()
    centre = (slice(60, 180), slice(80, 240))
    colours = []
    for gx, gz in ((0.1, 0.0), (-0.1, 0.0), (0.0, 0.1), (0.0, -0.1)):
        ramp = 0.0011 + gx * x + gz * z  # a uniformly sloped gel surface, all >= 0
        img = renderer.render(ramp, None).astype(float)
        colours.append((img[centre] - renderer.background[centre]).mean(axis=(0, 1)))
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.linalg.norm(colours[i] - colours[j]) > 10.0, (i, j, colours)


@pytest.mark.parametrize("move", [{"x_m": 0.001}, {"beta_deg": 2.0}], ids=["1mm_x", "2deg_y"])
def test_nearby_poses_differ_beyond_noise(renderer, move):
    # Measure: mean abs difference (uint8 levels, all pixels and channels) between single noisy frames.
    # Noise floor: the same measure between two noisy frames of the same pose.
    rng = np.random.default_rng(7)
    base = [pressed(HOUSING, 0.0004, z_m=-0.001)]
    moved = [pressed(HOUSING, 0.0004, z_m=-0.001, **move)]
    a1, a2, b = renderer.frame(base, rng), renderer.frame(base, rng), renderer.frame(moved, rng)
    floor = mean_abs(a1, a2)
    assert floor > 1.0  # the noise is really on
    assert mean_abs(a1, b) > 1.5 * floor


def test_median_of_five_beats_a_single_frame(renderer):
    boxes = [pressed(HOUSING, 0.0004, x_m=0.002, beta_deg=5.0)]
    clean = renderer.frame(boxes, None)
    rng = np.random.default_rng(11)
    noisy = np.stack([renderer.frame(boxes, rng) for _ in range(5)])
    median = np.median(noisy, axis=0)
    single = mean_abs(noisy[0], clean)
    assert single > 1.0
    assert mean_abs(median, clean) < 0.75 * single


def test_same_seed_same_frame(renderer):
    boxes = [pressed(HOUSING, 0.0004)]
    a = renderer.frame(boxes, np.random.default_rng(5))
    np.testing.assert_array_equal(a, renderer.frame(boxes, np.random.default_rng(5)))
    assert not np.array_equal(a, renderer.frame(boxes, np.random.default_rng(6)))


def test_noise_off_by_config():
    r = TactileRenderer(TactileConfig(noise_std=0.0))
    boxes = [pressed(HOUSING, 0.0004)]
    np.testing.assert_array_equal(r.frame(boxes, np.random.default_rng(0)), r.frame(boxes, None))


@pytest.mark.parametrize(
    "boxes, name",
    [
        ([(np.ones(2) * 1e-3, np.eye(4))], "half_extents_m"),
        ([(np.array([1e-3, 1e-3, -1e-3]), np.eye(4))], "half_extents_m"),
        ([(np.ones(3) * 1e-3, np.eye(3))], "T_pad_box"),
        ([(np.ones(3) * 1e-3, np.full((4, 4), np.nan))], "T_pad_box"),
        ([(np.ones(3) * 1e-3, np.diag([2.0, 1.0, 1.0, 1.0]))], "T_pad_box"),
        ([(np.ones(3) * 1e-3,)], "boxes[0]"),
        (None, "boxes"),
    ],
)
def test_bad_boxes_raise(renderer, boxes, name):
    with pytest.raises(ValueError, match=name.replace("[", r"\[").replace("]", r"\]")):
        renderer.indentation(boxes)


def test_bad_render_input_raises(renderer):
    with pytest.raises(ValueError, match="indentation_m"):
        renderer.render(np.zeros((10, 10)), None)
    bad = np.zeros((CFG.height_px, CFG.width_px))
    bad[3, 4] = np.nan
    with pytest.raises(ValueError, match="indentation_m"):
        renderer.render(bad, None)
    with pytest.raises(ValueError, match="rng"):
        renderer.render(np.zeros((CFG.height_px, CFG.width_px)), 42)


def test_bad_config_raises():
    with pytest.raises(ValueError, match="gel_thickness_m"):
        TactileConfig(gel_thickness_m=0.0)
    with pytest.raises(ValueError, match="light_colors_rgb"):
        TactileConfig(light_colors_rgb=((1.0, 0.0, 0.0),))
