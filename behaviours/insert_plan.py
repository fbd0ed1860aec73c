"""The plan of the insertion collection (trees/collect_insert.py, paper Sec. IV-B-3): which grasps, which poses
in which order, and the label of a sample; functions of (seed, parameters) only, so a resumed run and a
test recompute any of it.

Grasps: the paper's 5 x 5 x 5 grid of offsets (x, z, beta) in F_G over x in [-3, 3] mm, z in [-8, -2] mm,
beta in [-pi/15, pi/15], visited in a seeded shuffle; ``grasp_id`` is the grasp's index in the grid (x
slowest, beta fastest), ``grasp_order`` its place in the run.

Poses: 5 x 5 x 5 translations in F_R relative to T_unplug(g), x, y in [-5, 5] mm, and the paper's z in
[-5, 0] mm, which this code reads as **0 to 5 mm above T_unplug(g)**: the paper counts z toward the board
as positive (like z of F_G, which points down), and a pose below T_unplug would push the part back into
the receptacle's face. At each translation one sample without rotation and two with a rotation about the
gripper's y axis (about the TCP) drawn from (h/5 mm) U[-pi/15, 0] and (h/5 mm) U[0, pi/15], h the height
above T_unplug (the paper's |z|): 375 poses per grasp. With fewer poses per grasp, ceil(N/3)
translations, the first of a seeded shuffle, and the first N of their poses. Visiting order: layer by
layer from the highest to the lowest, a serpentine in each layer, the three samples of a translation in
a row; each move goes across at the higher of its two heights and then straight down (``via_at_height``),
so no path runs below its end points; a rotated pose is only ever reached from a pose at least as high,
and the rotation allowed shrinks as the arm comes down (0 on the lowest layer): the arm never sweeps low
across the receptacle while rotated.

``p`` below is the collection's parameters (``InsertCollectionParams``): the grid and range fields it names.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers import frames

from .base import check_pose


def levels(r: tuple, n: int) -> np.ndarray:
    """``n`` evenly spaced values over the range ``r`` (both ends; one value: the middle)."""
    lo, hi = r
    return np.array([(lo + hi) / 2]) if int(n) == 1 else np.linspace(lo, hi, int(n))


def grasp_grid(p) -> list:
    """The grid of grasps (x_m, z_m, beta_rad) in F_G; index = grasp_id (x slowest, beta fastest)."""
    xs = levels(p.grasp_x_range_m, p.grasp_levels[0])
    zs = levels(p.grasp_z_range_m, p.grasp_levels[1])
    bs = levels(p.grasp_beta_range_rad, p.grasp_levels[2])
    return [(float(x), float(z), float(b)) for x in xs for z in zs for b in bs]


def grasp_order(seed: int, p) -> list:
    """grasp_id of every grasp in the order of the run: a seeded shuffle of the grid (first ``grasps`` used)."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x6A5])
    return [int(i) for i in rng.permutation(p.n_grid_grasps)]


@dataclass(frozen=True)
class PlannedPose:
    """One sample pose relative to T_unplug(g): translation in F_R, height above it, rotation about y of F_G."""

    index: int  # j, place in the grasp's visiting order
    translation: int  # index of the translation in the grid
    x_m: float
    y_m: float
    height_m: float
    rotation_rad: float

    def T_R_G(self, T_unplug: np.ndarray) -> np.ndarray:
        """Trans_R(x, y, h) @ T_unplug @ Rot_y(rotation): translated in F_R, rotated about the TCP's y axis."""
        return frames.translation(self.x_m, self.y_m, self.height_m) @ T_unplug @ frames.rot_y(self.rotation_rad)

    def offset(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.height_m, self.rotation_rad])


def pose_plan(seed: int, grasp_id: int, p) -> list:
    """The ``poses_per_grasp`` poses of grasp ``grasp_id`` in visiting order (see the module docstring).

    Translations: the grid of ``translation_levels`` over x, y (F_R) and the height; with fewer than all
    poses, the first ceil(N / 3) of a seeded shuffle. Ordered from the highest layer to the lowest, a
    serpentine in each layer; per translation: no rotation, then (h / h_max) U[lo, 0], then (h / h_max) U[0, hi].
    """
    xs = levels(p.x_range_m, p.translation_levels[0])
    ys = levels(p.y_range_m, p.translation_levels[1])
    hs = levels(p.height_range_m, p.translation_levels[2])
    grid = [(ix, iy, ih) for ix in range(len(xs)) for iy in range(len(ys)) for ih in range(len(hs))]
    n_tr = int(math.ceil(int(p.poses_per_grasp) / 3))
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x705E, int(grasp_id)])
    chosen = sorted(rng.permutation(len(grid))[:n_tr]) if n_tr < len(grid) else list(range(len(grid)))

    def key(t):
        ix, iy, ih = grid[t]
        return (-ih, ix, iy if ix % 2 == 0 else -iy)  # high to low; serpentine in y
    chosen = sorted(chosen, key=key)
    h_max = float(max(abs(h) for h in hs)) or 1.0
    lo, hi = p.rotation_range_rad
    out = []
    for t in chosen:
        ix, iy, ih = grid[t]
        h = float(hs[ih])
        u = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x207, int(grasp_id), int(t)]).random(2)
        scale = abs(h) / h_max
        for rot in (0.0, scale * lo * u[0], scale * hi * u[1]):
            out.append(PlannedPose(len(out), int(t), float(xs[ix]), float(ys[iy]), h, float(rot)))
    return out[: int(p.poses_per_grasp)]


def rotation_about_y_in(T_ref: np.ndarray, T: np.ndarray) -> float:
    """beta of ``T`` relative to ``T_ref``: the y rotation of ``gripper_in_h`` (``frames.grasp_params``)."""
    return float(frames.grasp_params(frames.inv(T_ref) @ T)[2])


def label_action(T_R_h: np.ndarray, T_R_G: np.ndarray, T_unplug: np.ndarray) -> tuple:
    """The label (dx_m, dy_m, dbeta_rad): from the measured ``T_R_G`` back to ``T_unplug`` in F_R.

    dx, dy: target minus current translation in F_R; dbeta: target minus current rotation about the
    gripper's y axis, each measured as the beta of ``gripper_in_h(T_R_h, .)`` (F_h = T~_R_h).
    """
    d = T_unplug[:3, 3] - T_R_G[:3, 3]
    dbeta = rotation_about_y_in(T_R_h, T_unplug) - rotation_about_y_in(T_R_h, T_R_G)
    return float(d[0]), float(d[1]), float(dbeta)


def via_at_height(T_goal: np.ndarray, T_now: np.ndarray) -> np.ndarray:
    """``T_goal`` raised (+z of F_R) to the height of ``T_now`` when that is higher: the lateral leg of a
    move that goes across first and then straight down, so it never runs lower than its end points."""
    T = np.array(T_goal, dtype=float)
    T[2, 3] = max(T[2, 3], float(T_now[2, 3]))
    return T


def unplug_pose(T_now: np.ndarray, T_unplug: np.ndarray, top_m: float) -> np.ndarray:
    """Straight up (+z of F_R) from where the part sits to ``top_m`` above T_unplug's height."""
    T_now = check_pose(T_now, "arm pose")
    return frames.translation(z_m=float(T_unplug[2, 3] + top_m - T_now[2, 3])) @ T_now
