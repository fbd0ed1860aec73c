"""What the task board shows around the receptacle when ``BoardConfig.style`` is ``nist``: visual only.

A real NIST task board is not a plain plane: around a connector the wrist camera sees the plate the part is
mounted on (its edges, its screws), the board's grid of tapped holes, printed labels and outlines, and
neighbouring parts. Here they are a printed overlay just above the plate's top face (one texture, 0.1 mm per
texel by default, mapped through the overlay's own UVs so a texel has a known size on the board) and a few
low visual boxes. None of it has a collision shape, so the physics of a ``nist`` board is that of a ``plain``
one; the overlay leaves the receptacle's rim and opening uncovered.

Frames: the face frame of ``SimWorld._build_board`` (origin at the receptacle's top-face centre, z up, x along
the opening's wide side). The texture's row 0 lies at +y, its column 0 at -x (pybullet's TinyRenderer maps
texture row 0 to v = 1).
"""
from __future__ import annotations

import os
import tempfile

import cv2
import numpy as np
import pybullet as pb

from drivers import frames
from drivers.sim.config import BoardConfig

#: The overlay floats this far above the plate's top face (m): above it in the depth test, and far below what a
#: camera 0.1 m away can tell from the face itself.
OVERLAY_LIFT_M = 5e-5
#: The anodised surface's faint grain: its seed (one board, one print), its std in levels and its scale (m); a
#: slow shading of the same std over the whole overlay.
GRAIN_SEED = 0
GRAIN_STD = 2.0
GRAIN_SCALE_M = 3e-4

BOARD_RGB = (46, 82, 140)           # the plate (drivers/sim/world.py BOARD_RGBA)
MOUNT_RGB = (92, 96, 102)           # the anodised mounting plate of the receptacle
MOUNT_SIZE_M = (0.040, 0.026)       # its x, y extent, centred on the receptacle
SCREW_RGB = (176, 176, 182)
SCREW_X_M = 0.0155                  # the two mounting screws at (+-x, 0)
SCREW_HEAD_R_M = 0.002
HOLE_RGB = (14, 14, 18)
HOLE_CHAMFER_RGB = (105, 108, 118)
HOLE_R_M = 0.0025                   # the board's tapped holes (M5 with a chamfer) ...
HOLE_PITCH_M = 0.025                # ... on a 25 mm grid ...
HOLE_GRID_ORIGIN_M = (0.028, 0.010)  # ... through this point
PRINT_RGB = (232, 232, 226)         # the silkscreen print
#: Visual boxes of the neighbouring parts: (x range, y range, height) in m, colour.
NEIGHBOUR_PARTS = (
    ((0.005, 0.0152), (0.0150, 0.0175), 0.0025, (0.08, 0.08, 0.09)),   # a 4-pin header beside the receptacle
    ((0.030, 0.042), (-0.008, 0.008), 0.006, (0.55, 0.55, 0.58)),      # the next connector's housing, +x
)
PIN_RGBA = (0.85, 0.7, 0.3, 1.0)
PIN_SIZE_M = (0.00064, 0.00064, 0.0035)


def nist_texture(config: BoardConfig, rim_half_m: tuple) -> np.ndarray:
    """The print of the board around a receptacle whose rim's outer half extents are ``rim_half_m``: (N, N, 3)
    uint8 RGB over ``config.extent_m`` squared, row 0 at +y, column 0 at -x."""
    e, t = config.extent_m, config.texel_m
    n = int(round(e / t))

    def px(x_m, y_m):  # texel (column, row) of a board point, as cv2 wants it (x, y), in 1/16 texel
        return (int(round((x_m + e / 2) / t * 16)), int(round((e / 2 - y_m) / t * 16)))

    def r_px(r_m):  # a radius in 1/16 texel
        return int(round(r_m / t * 16))

    def texels(w_m):  # a line width in texels
        return max(1, int(round(w_m / t)))

    rng = np.random.default_rng(GRAIN_SEED)
    grain = cv2.GaussianBlur(rng.normal(0.0, 1.0, (n, n)).astype(np.float32), (0, 0), GRAIN_SCALE_M / t)
    grain = grain / (grain.std() + 1e-9) * GRAIN_STD + cv2.resize(
        rng.normal(0.0, GRAIN_STD, (8, 8)).astype(np.float32), (n, n), interpolation=cv2.INTER_CUBIC)
    img = np.empty((n, n, 3), np.uint8)
    img[:] = BOARD_RGB
    aa = dict(lineType=cv2.LINE_AA, shift=4)
    # the board's tapped holes, outside the mounting plate
    mx, my = MOUNT_SIZE_M[0] / 2, MOUNT_SIZE_M[1] / 2
    gx, gy = HOLE_GRID_ORIGIN_M
    k = int(e / HOLE_PITCH_M) + 1
    for i in range(-k, k + 1):
        for j in range(-k, k + 1):
            x, y = gx + i * HOLE_PITCH_M, gy + j * HOLE_PITCH_M
            if abs(x) > e / 2 or abs(y) > e / 2 or (abs(x) < mx + HOLE_R_M + 1e-3 and abs(y) < my + HOLE_R_M + 1e-3):
                continue
            cv2.circle(img, px(x, y), r_px(HOLE_R_M + 4e-4), HOLE_CHAMFER_RGB, -1, **aa)
            cv2.circle(img, px(x, y), r_px(HOLE_R_M), HOLE_RGB, -1, **aa)
    # the mounting plate: its face, a shadowed edge on -y and +x, a lit one on +y and -x
    cv2.rectangle(img, px(-mx, my), px(mx, -my), MOUNT_RGB, -1, **aa)
    edge = texels(3e-4)
    cv2.line(img, px(-mx, -my), px(mx, -my), (40, 42, 46), edge, **aa)
    cv2.line(img, px(mx, -my), px(mx, my), (40, 42, 46), edge, **aa)
    cv2.line(img, px(-mx, my), px(mx, my), (150, 154, 160), edge, **aa)
    cv2.line(img, px(-mx, -my), px(-mx, my), (150, 154, 160), edge, **aa)
    # its two screws: a head with a hex socket
    for sx in (-1, 1):
        c = (sx * SCREW_X_M, 0.0)
        cv2.circle(img, px(*c), r_px(SCREW_HEAD_R_M), SCREW_RGB, -1, **aa)
        hexagon = np.array([px(c[0] + 8e-4 * np.cos(a), c[1] + 8e-4 * np.sin(a))
                            for a in np.arange(6) * np.pi / 3 + np.pi / 6], np.int32)
        cv2.fillPoly(img, [hexagon], (30, 30, 32), **aa)
    # the silkscreen: an outline 1 mm around the rim, labels, a pin-1 mark
    ax, ay = rim_half_m[0] + 1e-3, rim_half_m[1] + 1e-3
    cv2.rectangle(img, px(-ax, ay), px(ax, -ay), PRINT_RGB, texels(2.5e-4), **aa)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for text, (x, y), h_m in (("USB 2.0", (-0.0085, 0.0085), 0.0018), ("J3", (0.0105, -0.0105), 0.0016),
                              ("5V", (0.0105, 0.0068), 0.0012), ("ATB-1", (0.024, -0.018), 0.002)):
        scale = h_m / t / 22.0  # FONT_HERSHEY_SIMPLEX capitals are ~22 px high at scale 1
        org = px(x, y)
        cv2.putText(img, text, (org[0] // 16, org[1] // 16), font, scale, PRINT_RGB, texels(2e-4), cv2.LINE_AA)
    tri = np.array([px(ax + 1e-3, ay - 1e-3), px(ax + 2.2e-3, ay - 0.4e-3), px(ax + 2.2e-3, ay - 1.6e-3)], np.int32)
    cv2.fillPoly(img, [tri], PRINT_RGB, **aa)
    return np.clip(img + grain[..., None], 0, 255).astype(np.uint8)


def _overlay_mesh(extent_m: float, hole_half_m: tuple):
    """Vertices, indices, UVs and normals of the overlay: the square of side ``extent_m`` less the rectangle
    ``hole_half_m`` (the rim and the opening), as four quads at OVERLAY_LIFT_M, UVs from the board position."""
    e, (a, b) = extent_m / 2, hole_half_m
    quads = ((a, e, -e, e), (-e, -a, -e, e), (-a, a, b, e), (-a, a, -e, -b))
    verts, uvs, idx = [], [], []
    for x0, x1, y0, y1 in quads:
        k = len(verts)
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            verts.append([x, y, OVERLAY_LIFT_M])
            uvs.append([(x + e) / (2 * e), (y + e) / (2 * e)])
        idx += [k, k + 1, k + 2, k, k + 2, k + 3]
    return verts, idx, uvs, [[0.0, 0.0, 1.0]] * len(verts)


def add_board_visuals(client: int, T_R_face_up: np.ndarray, config: BoardConfig, rim_half_m: tuple) -> dict:
    """Build the ``nist`` board's overlay and neighbouring parts (visual-only bodies) around the receptacle whose
    rim's outer half extents are ``rim_half_m``; returns their body ids ("overlay", "parts") and the texture id."""
    verts, idx, uvs, normals = _overlay_mesh(config.extent_m, rim_half_m)
    vis = pb.createVisualShape(pb.GEOM_MESH, vertices=verts, indices=idx, uvs=uvs, normals=normals,
                               physicsClientId=client)
    p, q = frames.to_pos_quat(T_R_face_up)
    overlay = pb.createMultiBody(0.0, -1, vis, basePosition=p, baseOrientation=q, physicsClientId=client)
    fd, path = tempfile.mkstemp(suffix=".png", prefix="vtinsert_board_")
    os.close(fd)
    try:
        cv2.imwrite(path, cv2.cvtColor(nist_texture(config, rim_half_m), cv2.COLOR_RGB2BGR))
        tex = pb.loadTexture(path, physicsClientId=client)
    finally:
        os.unlink(path)
    pb.changeVisualShape(overlay, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=client)
    halves, centres, colours = [], [], []
    for (x0, x1), (y0, y1), h, rgb in NEIGHBOUR_PARTS:
        halves.append(((x1 - x0) / 2, (y1 - y0) / 2, h / 2))
        centres.append(((x1 + x0) / 2, (y1 + y0) / 2, h / 2))
        colours.append((*rgb, 1.0))
    (x0, x1), (y0, y1), _, _ = NEIGHBOUR_PARTS[0]
    for i in range(4):  # the header's pins
        halves.append(tuple(s / 2 for s in PIN_SIZE_M))
        centres.append((x0 + (i + 0.5) * (x1 - x0) / 4, (y0 + y1) / 2, PIN_SIZE_M[2] / 2))
        colours.append(PIN_RGBA)
    vis = pb.createVisualShapeArray([pb.GEOM_BOX] * len(halves), halfExtents=halves, visualFramePositions=centres,
                                    rgbaColors=colours, physicsClientId=client)
    parts = pb.createMultiBody(0.0, -1, vis, basePosition=p, baseOrientation=q, physicsClientId=client)
    return {"overlay": overlay, "parts": parts, "texture": tex}
