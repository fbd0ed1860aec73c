"""Sub-grid estimate of the seated pose from the refinement grid's wrenches (project, not the paper's):
the estimation behind behaviours/refine.py's FitSeatedPose.

x and y from the lateral forces (``fit_walls``), gamma from the torque about the insertion axis (``fit_yaw``).

With the part seated, the arm's lateral force along x is about zero while the part is inside the
clearance and grows with the arm's stiffness once a wall is touched: f_x = k sign(u) max(|u| - c, 0),
u = dx - x0, over the commanded offsets dx of the grid. Fitting x0 (the centre between the two walls),
c (half the free play) and k by least squares over all grid poses uses every measurement, where the
argmin of Eq. (1) picks one grid node (0.5 mm apart). Same for y. The fit is used only when both walls
were touched inside the grid and it explains the forces; otherwise the axis keeps the argmin.

A pose that presses the part against a wall of the other axis also carries that wall's friction (up to
mu times the normal force, and its sign set by the direction the grid last moved) into this axis' force,
which the dead-zone model does not know: ``fit_walls_xy`` fits each axis on the poses whose other-axis
force is small (``other_axis_max_n``, RefineParams.wall_fit_other_axis_max_n).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Fewer grid poses than this (a small grid, or many blocked) are not fitted: the argmin is kept.
MIN_FIT_POINTS = 4
#: Search of the centre x0 (m): range and step.
CENTRE_RANGE_M = 1.6e-3
CENTRE_STEP_M = 5e-6
#: Search of the half free play c (m): range and step.
HALF_PLAY_MAX_M = 0.8e-3
HALF_PLAY_STEP_M = 1e-5
#: The fit is used when it explains at least this fraction of the force's variance ...
MIN_R2 = 0.5
#: ... and both walls lie inside the grid by at least this (m): a wall outside is not seen.
MIN_WALL_INSIDE_M = 0.1e-3


@dataclass(frozen=True)
class WallFit:
    """The fit of one axis: centre (m), half free play (m), stiffness (N/m), R^2, and whether it is used."""

    centre_m: float
    half_play_m: float
    stiffness_n_per_m: float
    r2: float
    used: bool
    why: str

    def to_json(self) -> dict:
        return {"centre_m": self.centre_m, "half_play_m": self.half_play_m,
                "stiffness_n_per_m": self.stiffness_n_per_m, "r2": self.r2, "used": self.used, "why": self.why}


def fit_walls(offsets_m, forces_n) -> WallFit:
    """Least-squares dead-zone fit f = k sign(u) max(|u| - c, 0), u = offset - centre (see the module)."""
    u = np.asarray(offsets_m, dtype=float).reshape(-1)
    f = np.asarray(forces_n, dtype=float).reshape(-1)
    if u.shape != f.shape or u.size < MIN_FIT_POINTS or not (np.all(np.isfinite(u)) and np.all(np.isfinite(f))):
        raise ValueError(f"fit_walls: expected >= 4 finite (offset, force) pairs of equal length, got "
                         f"{u.size} offsets and {f.size} forces")
    centres = np.arange(-CENTRE_RANGE_M, CENTRE_RANGE_M + 1e-12, CENTRE_STEP_M)[:, None, None]
    halves = np.arange(0.0, HALF_PLAY_MAX_M + 1e-12, HALF_PLAY_STEP_M)[None, :, None]
    d = u[None, None, :] - centres
    g = np.sign(d) * np.maximum(np.abs(d) - halves, 0.0)
    gg = np.einsum("ijk,ijk->ij", g, g)
    k = np.where(gg > 0, np.einsum("ijk,k->ij", g, f) / np.where(gg > 0, gg, 1.0), 0.0)
    sse = np.einsum("ijk,ijk->ij", f - k[..., None] * g, f - k[..., None] * g)
    i, j = np.unravel_index(int(np.argmin(sse)), sse.shape)
    x0, c, kk = float(centres[i, 0, 0]), float(halves[0, j, 0]), float(k[i, j])
    var = float(np.sum((f - f.mean()) ** 2))
    r2 = 1.0 - float(sse[i, j]) / var if var > 0 else 0.0
    lo, hi = x0 - c, x0 + c
    if r2 < MIN_R2:
        return WallFit(x0, c, kk, r2, False, f"R^2 {r2:.2f} < {MIN_R2:g}")
    if lo < u.min() + MIN_WALL_INSIDE_M or hi > u.max() - MIN_WALL_INSIDE_M:
        return WallFit(x0, c, kk, r2, False, f"a wall outside the grid (free play {lo * 1e3:+.2f}..{hi * 1e3:+.2f} mm)")
    return WallFit(x0, c, kk, r2, True, f"walls at {lo * 1e3:+.3f} and {hi * 1e3:+.3f} mm, R^2 {r2:.2f}")


def fit_walls_xy(dx_m, dy_m, fx_n, fy_n, *, other_axis_max_n: float) -> tuple[WallFit, WallFit]:
    """(x fit, y fit): each axis' ``fit_walls`` on the poses whose force along the other axis is under
    ``other_axis_max_n`` (N; they do not press that axis' walls, see the module); an axis with fewer than
    MIN_FIT_POINTS such poses is fitted on all of them."""
    dx, dy, fx, fy = (np.asarray(a, dtype=float).reshape(-1) for a in (dx_m, dy_m, fx_n, fy_n))
    if not (dx.shape == dy.shape == fx.shape == fy.shape):
        raise ValueError(f"fit_walls_xy: expected equal lengths of dx, dy, fx, fy, got "
                         f"{dx.size}, {dy.size}, {fx.size}, {fy.size}")

    def axis(u, f, f_other):
        free = np.abs(f_other) < other_axis_max_n
        return fit_walls(u[free], f[free]) if free.sum() >= MIN_FIT_POINTS else fit_walls(u, f)

    return axis(dx, fx, fy), axis(dy, fy, fx)


#: The yaw estimate needs at least this step (N·m) between the mean torques of two adjacent gamma values.
MIN_YAW_TORQUE_STEP_NM = 5e-3


@dataclass(frozen=True)
class YawFit:
    """gamma (rad) where the mean torque about the insertion axis changes sign, and whether it is used."""

    gamma_rad: float
    used: bool
    why: str

    def to_json(self) -> dict:
        return {"gamma_rad": self.gamma_rad, "used": self.used, "why": self.why}


def fit_yaw(gammas_rad, torques_z_nm) -> YawFit:
    """The seated yaw from the grid's torques about z: pressed against a wall, a part turned off the opening's
    yaw touches it with one corner and the torque about z takes the sign of the turn, whatever the wall. The
    mean torque over each gamma's x-y grid therefore changes sign at the seated yaw; it is taken by linear
    interpolation between the two adjacent gamma values with the largest opposite-sign step. No sign change
    (or too small a step): not used."""
    g = np.asarray(gammas_rad, dtype=float).reshape(-1)
    t = np.asarray(torques_z_nm, dtype=float).reshape(-1)
    if g.shape != t.shape or g.size < 2 or not (np.all(np.isfinite(g)) and np.all(np.isfinite(t))):
        raise ValueError(f"fit_yaw: expected >= 2 finite (gamma, torque) pairs of equal length, got {g.size} "
                         f"gammas and {t.size} torques")
    levels = np.unique(np.round(g, 9))
    means = np.array([t[np.isclose(np.round(g, 9), v)].mean() for v in levels])
    best = None
    for i in range(len(levels) - 1):
        a, b = means[i], means[i + 1]
        if a * b < 0 and abs(b - a) >= MIN_YAW_TORQUE_STEP_NM and (best is None or abs(b - a) > best[1]):
            best = (i, abs(b - a))
    table = ", ".join(f"{np.degrees(v):+.2f} deg: {m * 1e3:+.1f} mN·m" for v, m in zip(levels, means))
    if best is None:
        return YawFit(float("nan"), False, f"no sign change of the mean torque about z ({table})")
    i = best[0]
    gamma = levels[i] + (levels[i + 1] - levels[i]) * means[i] / (means[i] - means[i + 1])
    return YawFit(float(gamma), True, f"mean torque about z changes sign at {np.degrees(gamma):+.3f} deg ({table})")
