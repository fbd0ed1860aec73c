"""DIGIT-like tactile image model: box primitives posed in the pad frame -> gel indentation -> RGB image.

Pad frame: origin at the centre of the gel's contact surface, x along the pad width (image columns),
z along its height toward the fingertip (image rows), +y the inward normal into the gel; the object
lies at y < 0 and presses toward +y. Pixel (r, c) centre is at
x = (c + 0.5 - W/2) * pad_width_m / W, z = (r + 0.5 - H/2) * pad_height_m / H.

Image model (paper Sec. IV-A: one DIGIT on one jaw; Sec. IV-B: median of 5 frames against its noise):
1. indentation d(x, z): how far the object's material reaches into the gel along +y (box slabs),
   clipped to the gel thickness;
2. the elastomer spreads it: Gaussian of d (``gel_sigma_m``);
3. the gel surface, displaced by d toward the camera, has normal n ~ (-dd/dx, 1, -dd/dz); three
   coloured directional LEDs (Lambertian) shade it, so a flat gel shows the background and the
   sloped rim of an imprint shows a colour that depends on the slope's direction; the response is
   ``gain`` uint8 levels per unit slope facing a light (exact Lambertian, so it saturates smoothly);
4. the shading is added to a static background (base colour, per-LED fall-off across the pad and a
   low-frequency texture drawn once from ``background_seed``);
5. optical blur (``blur_sigma_m``), then per-frame Gaussian noise (``noise_std`` levels) from the rng.

Every length is in m and converted to pixels from the config, so a smaller image
(:data:`HALF_RESOLUTION`, 160 x 120) renders the same pad at half the cost.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from drivers.frames import check_pose

#: Lines whose direction component along a box axis is below this are treated as parallel to that slab.
_PARALLEL_EPS = 1e-9


@dataclass(frozen=True)
class TactileConfig:
    """Geometry, optics and noise of the simulated DIGIT; SI units, uint8 levels for image quantities."""

    #: Image rows, along +z of the pad frame (toward the fingertip).
    height_px: int = 240
    #: Image columns, along +x of the pad frame.
    width_px: int = 320
    #: Sensing-area extent along z, m.
    pad_height_m: float = 0.016
    #: Sensing-area extent along x, m; None derives pad_height_m * width_px / height_px (square pixels).
    pad_width_m: float | None = None
    #: Depth of the gel volume, m; material reaching deeper is clipped (the gel bottoms out).
    gel_thickness_m: float = 0.0015
    #: Gaussian sigma with which the elastomer spreads an indentation, m (0 disables).
    gel_sigma_m: float = 0.00025
    #: In-plane directions the three LEDs shine from, degrees from +x toward +z (DIGIT: 120 deg apart).
    light_azimuths_deg: tuple[float, float, float] = (90.0, 210.0, 330.0)
    #: Elevation of every LED above the gel plane, degrees (grazing light: strong slope contrast).
    light_elevation_deg: float = 30.0
    #: RGB colour of each LED (rows match light_azimuths_deg), relative weights in [0, 1].
    light_colors_rgb: tuple[tuple[float, float, float], ...] = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    #: Image response per unit surface slope facing a light, uint8 levels.
    gain: float = 150.0
    #: Background base colour of the flat gel, RGB uint8 levels.
    background_rgb: tuple[float, float, float] = (120.0, 128.0, 136.0)
    #: Brightening of each LED's colour from the pad centre to the pad edge on its side, uint8 levels.
    background_falloff: float = 12.0
    #: Standard deviation of the static background texture, uint8 levels.
    background_texture_std: float = 3.0
    #: Spatial scale (Gaussian sigma) of the static background texture, m.
    background_texture_sigma_m: float = 0.0008
    #: Optical blur (Gaussian sigma) of the camera behind the gel, m (0 disables).
    blur_sigma_m: float = 0.00005
    #: Per-frame sensor noise, standard deviation in uint8 levels (0 disables).
    noise_std: float = 2.0

    def __post_init__(self) -> None:
        """Derive pad_width_m and reject configs that cannot render (ValueError naming the field)."""
        if self.pad_width_m is None:
            object.__setattr__(self, "pad_width_m", self.pad_height_m * self.width_px / self.height_px)
        for name in ("height_px", "width_px"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 4:
                raise ValueError(f"TactileConfig.{name} must be an int >= 4, got {value!r}")
        for name in ("pad_height_m", "pad_width_m", "gel_thickness_m", "background_texture_sigma_m"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise ValueError(f"TactileConfig.{name} must be finite and > 0, got {getattr(self, name)!r}")
        for name in ("gel_sigma_m", "blur_sigma_m", "noise_std", "gain", "background_falloff",
                     "background_texture_std"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"TactileConfig.{name} must be finite and >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.light_elevation_deg < 90.0:
            raise ValueError(f"TactileConfig.light_elevation_deg must be in (0, 90), got {self.light_elevation_deg}")
        if np.shape(self.light_colors_rgb) != (len(self.light_azimuths_deg), 3):
            raise ValueError("TactileConfig.light_colors_rgb must hold one RGB triple per light azimuth, "
                             f"got shape {np.shape(self.light_colors_rgb)}")
        if np.shape(self.background_rgb) != (3,):
            raise ValueError(f"TactileConfig.background_rgb must be an RGB triple, got {self.background_rgb!r}")

    @property
    def pixel_x_m(self) -> float:
        """Pixel pitch along x (columns), m."""
        return self.pad_width_m / self.width_px

    @property
    def pixel_z_m(self) -> float:
        """Pixel pitch along z (rows), m."""
        return self.pad_height_m / self.height_px


#: Half-resolution option (160 x 120 px over the same 21.3 x 16 mm pad), about 4x cheaper per frame.
HALF_RESOLUTION = TactileConfig(height_px=120, width_px=160)


def _to_uint8(img: np.ndarray) -> np.ndarray:
    """Round a float image to uint8 with saturation (the one quantiser, so background and frames agree)."""
    np.clip(img, 0.0, 255.0, out=img)
    img += 0.5
    return img.astype(np.uint8)


def _gaussian(img: np.ndarray, sigma_x_px: float, sigma_y_px: float) -> np.ndarray:
    """Gaussian filter with edge replication (the gel and the image continue past the sensing area)."""
    return cv2.GaussianBlur(img, (0, 0), sigmaX=sigma_x_px, sigmaY=sigma_y_px, borderType=cv2.BORDER_REPLICATE)


class TactileRenderer:
    """Renders DIGIT-like RGB tactile frames from box primitives in contact with the gel."""

    def __init__(self, config: TactileConfig = TactileConfig(), background_seed: int = 0):
        """Precompute pixel coordinates, the light mixing matrix and the static (blurred) background."""
        if not isinstance(config, TactileConfig):
            raise ValueError(f"config must be a TactileConfig, got {type(config).__name__}")
        self.config = config
        c = config
        H, W = c.height_px, c.width_px
        self._x_m = ((np.arange(W) + 0.5 - W / 2) * c.pixel_x_m).astype(np.float32)[None, :]
        self._z_m = ((np.arange(H) + 0.5 - H / 2) * c.pixel_z_m).astype(np.float32)[:, None]

        # Lambertian response of light k, normalised by cos(elevation) so that it is the slope facing it:
        # r_k = (n . L_k - sin e) / cos e = [gx*i, gz*i, i - 1] . [-lx_k, -lz_k, tan e], i = 1/|(-gx, 1, -gz)|.
        az = np.deg2rad(np.asarray(c.light_azimuths_deg, dtype=float))
        P = np.stack([-np.cos(az), -np.sin(az), np.full_like(az, np.tan(np.deg2rad(c.light_elevation_deg)))])
        self._mix = (P @ (c.gain * np.asarray(c.light_colors_rgb, dtype=float))).T.astype(np.float32)  # rgb x feat

        self._gel_sigma_px = (c.gel_sigma_m / c.pixel_x_m, c.gel_sigma_m / c.pixel_z_m)
        self._blur_sigma_px = (c.blur_sigma_m / c.pixel_x_m, c.blur_sigma_m / c.pixel_z_m)

        rng = np.random.default_rng(background_seed)
        u = self._x_m / (c.pad_width_m / 2)  # -1 .. 1 across the pad
        v = self._z_m / (c.pad_height_m / 2)
        bg = np.broadcast_to(np.asarray(c.background_rgb, dtype=np.float32), (H, W, 3)).copy()
        for a, colour in zip(az, c.light_colors_rgb):  # each LED lights its own side of the pad more
            side = (u * np.cos(a) + v * np.sin(a)).astype(np.float32)
            bg += c.background_falloff * side[..., None] * np.asarray(colour, dtype=np.float32)
        texture = _gaussian(rng.standard_normal((H, W, 3)).astype(np.float32),
                            c.background_texture_sigma_m / c.pixel_x_m, c.background_texture_sigma_m / c.pixel_z_m)
        bg += texture * (c.background_texture_std / max(float(texture.std()), 1e-12))
        # Blur is linear: blur(bg + shading) = blur(bg) + blur(shading), so the background is blurred once here.
        self._background = _gaussian(bg, *self._blur_sigma_px) if c.blur_sigma_m > 0 else bg

    @property
    def background(self) -> np.ndarray:
        """The noise-free image of the untouched gel, uint8 RGB (H, W, 3)."""
        return _to_uint8(self._background.copy())

    def indentation(self, boxes: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """Indentation depth map (H, W) in m: max over boxes of clip(y_far(x, z), 0, gel_thickness).

        Each box is (half_extents_m (3,), T_pad_box (4x4)), a box primitive of the object in contact
        posed in the pad frame; y_far is the largest y of the box on the line through (x, ., z)
        parallel to y (0 where the line misses every box). Vectorised slab intersection per box.
        """
        c = self.config
        depth = np.zeros((c.height_px, c.width_px), dtype=np.float32)
        for half, T in self._check_boxes(boxes):
            R, p = T[:3, :3], T[:3, 3]
            q_off = R.T @ p
            t_enter = np.full_like(depth, -np.inf)
            t_exit = np.full_like(depth, np.inf)
            for i in range(3):  # slabs of the box's three axes; the line is (x, t, z), box coords q0 + t*R[1]
                q0 = self._x_m * np.float32(R[0, i]) + (self._z_m * np.float32(R[2, i]) - np.float32(q_off[i]))
                d = R[1, i]
                if abs(d) > _PARALLEL_EPS:
                    inv_d, h = np.float32(1.0 / d), np.float32(np.copysign(half[i], d))
                    np.maximum(t_enter, (-h - q0) * inv_d, out=t_enter)
                    np.minimum(t_exit, (h - q0) * inv_d, out=t_exit)
                else:  # parallel to this slab: inside it for every t, or never
                    t_exit[np.abs(q0) > half[i]] = -np.inf
            y_far = np.where(t_enter <= t_exit, t_exit, np.float32(0.0))
            np.maximum(depth, np.clip(y_far, 0.0, c.gel_thickness_m), out=depth)
        return depth

    def render(self, indentation_m: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """uint8 RGB (H, W, 3): gel smoothing, normals from the gradient, three-LED shading over the
        background, blur, then per-frame noise from rng (none if rng is None)."""
        c = self.config
        d = np.asarray(indentation_m)
        if d.shape != (c.height_px, c.width_px):
            raise ValueError(f"indentation_m must have shape {(c.height_px, c.width_px)}, got {d.shape}")
        if not np.all(np.isfinite(d)) or np.any(d < 0):
            raise ValueError("indentation_m must be finite and >= 0 (m)")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator or None, got {type(rng).__name__}")
        d = d.astype(np.float32)
        if c.gel_sigma_m > 0:
            d = _gaussian(d, *self._gel_sigma_px)
        gx = cv2.Sobel(d, cv2.CV_32F, 1, 0, ksize=1, scale=0.5 / c.pixel_x_m, borderType=cv2.BORDER_REPLICATE)
        gz = cv2.Sobel(d, cv2.CV_32F, 0, 1, ksize=1, scale=0.5 / c.pixel_z_m, borderType=cv2.BORDER_REPLICATE)
        inv_norm = 1.0 / np.sqrt(1.0 + gx * gx + gz * gz)
        features = cv2.merge([gx * inv_norm, gz * inv_norm, inv_norm - 1.0])
        shading = cv2.transform(features, self._mix)
        if c.blur_sigma_m > 0:
            shading = _gaussian(shading, *self._blur_sigma_px)
        img = shading + self._background
        if rng is not None and c.noise_std > 0:
            img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(c.noise_std)
        return _to_uint8(img)

    def frame(self, boxes: Sequence[tuple[np.ndarray, np.ndarray]], rng: np.random.Generator | None) -> np.ndarray:
        """One tactile frame of the boxes in contact: render(indentation(boxes), rng)."""
        return self.render(self.indentation(boxes), rng)

    @staticmethod
    def _check_boxes(boxes) -> list[tuple[np.ndarray, np.ndarray]]:
        """Validate boxes as (half_extents_m (3,) > 0, rigid 4x4 pose); ValueError names the bad entry."""
        try:
            items = list(boxes)
        except TypeError:
            raise ValueError(f"boxes must be a sequence of (half_extents_m, T_pad_box), got {type(boxes).__name__}")
        checked = []
        for k, box in enumerate(items):
            if not isinstance(box, (tuple, list)) or len(box) != 2:
                raise ValueError(f"boxes[{k}] must be a pair (half_extents_m, T_pad_box)")
            half = np.asarray(box[0], dtype=float)
            if half.shape != (3,):
                raise ValueError(f"boxes[{k}] half_extents_m must have shape (3,), got {half.shape}")
            if not np.all(np.isfinite(half)) or np.any(half <= 0):
                raise ValueError(f"boxes[{k}] half_extents_m must be finite and > 0 (m), got {half}")
            checked.append((half, check_pose(box[1], f"boxes[{k}] T_pad_box")))
        return checked


__all__ = ["TactileConfig", "TactileRenderer", "HALF_RESOLUTION"]
