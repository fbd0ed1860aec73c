"""The refinement's wrench fits (behaviours/refine_fit.py): the wall fit recovers the centre between two
walls from noisy dead-zone forces on the paper's grid and declines when a wall lies outside the grid or
the forces say nothing; the yaw fit finds where the mean torque about z changes sign."""
import numpy as np
import pytest

from behaviours.refine_fit import fit_walls, fit_walls_xy, fit_yaw

GRID_M = np.linspace(-1e-3, 1e-3, 5)


def forces(u, centre, half, k=6000.0, noise=0.0, seed=0):
    d = u - centre
    f = k * np.sign(d) * np.maximum(np.abs(d) - half, 0.0)
    return f + np.random.default_rng(seed).normal(0.0, noise, u.shape)


@pytest.mark.parametrize("centre", [-0.4e-3, 0.0, 0.27e-3, 0.55e-3])
def test_recovers_the_centre_between_the_walls(centre):
    u = np.tile(GRID_M, 20)  # 5 values, each measured 20 times (as x over the 5 x 5 x 4 grid)
    fit = fit_walls(u, forces(u, centre, 0.25e-3, noise=0.3))
    assert fit.used, fit.why
    assert fit.centre_m == pytest.approx(centre, abs=0.05e-3)
    assert fit.r2 > 0.9 and fit.stiffness_n_per_m == pytest.approx(6000.0, rel=0.2)


def test_a_wall_outside_the_grid_keeps_the_argmin():
    u = np.tile(GRID_M, 20)
    fit = fit_walls(u, forces(u, 1.0e-3, 0.25e-3, noise=0.1))  # the far wall at +1.25 mm
    assert not fit.used and "outside the grid" in fit.why


def test_forces_without_walls_are_not_used():
    u = np.tile(GRID_M, 20)
    fit = fit_walls(u, np.random.default_rng(1).normal(0.0, 1.0, u.shape))
    assert not fit.used


def test_bad_input_names_what_was_expected():
    with pytest.raises(ValueError, match="finite"):
        fit_walls([0.0, 1e-3, np.nan, 2e-3], [0.0, 1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="equal length"):
        fit_walls([0.0, 1e-3, 2e-3, 3e-3], [0.0, 1.0])


def test_the_xy_fit_ignores_the_friction_of_the_other_axis_walls():
    """Pressed against an x wall, the part's friction (mu = 0.8 of the normal force, one sign) adds to the y
    force: fitting y on every pose shifts its centre; the poses with a small x force keep it."""
    dx, dy = (a.ravel() for a in np.meshgrid(GRID_M, GRID_M, indexing="ij"))
    dx, dy = np.tile(dx, 4), np.tile(dy, 4)  # the 5 x 5 x-y grid at each of 4 gamma values
    cx, cy = 0.27e-3, -0.15e-3
    fx = forces(dx, cx, 0.25e-3, noise=0.1, seed=1)
    fy = forces(dy, cy, 0.31e-3, noise=0.1, seed=2) + 0.8 * np.abs(fx)
    naive = fit_walls(dy, fy)
    fit_x, fit_y = fit_walls_xy(dx, dy, fx, fy, other_axis_max_n=2.0)
    assert fit_x.used and fit_y.used, (fit_x.why, fit_y.why)
    assert abs(naive.centre_m - cy) > 0.1e-3  # the coupling this fit removes is there
    assert fit_y.centre_m == pytest.approx(cy, abs=0.05e-3)
    assert fit_x.centre_m == pytest.approx(cx, abs=0.05e-3)


def test_the_xy_fit_falls_back_to_every_pose_when_too_few_are_free():
    u = np.tile(GRID_M, 20)
    f = forces(u, 0.1e-3, 0.25e-3, noise=0.1)
    pressed = np.full(u.shape, 10.0)  # every pose presses the other axis' wall
    fit_x, _ = fit_walls_xy(u, u, f, pressed, other_axis_max_n=2.0)
    assert fit_x.used and fit_x.centre_m == pytest.approx(fit_walls(u, f).centre_m)
    with pytest.raises(ValueError, match="equal lengths"):
        fit_walls_xy(u, u[:3], f, f, other_axis_max_n=2.0)


GAMMAS_RAD = np.radians(np.linspace(-1.0, 1.0, 4))


def torques(gamma_true_rad, level_nm=0.03, width_rad=np.radians(0.2), noise=0.002, seed=0):
    g = np.repeat(GAMMAS_RAD, 25)  # 25 x-y poses per gamma
    t = level_nm * np.tanh((g - gamma_true_rad) / width_rad)
    return g, t + np.random.default_rng(seed).normal(0.0, noise, g.shape)


@pytest.mark.parametrize("deg", [-0.6, 0.0, 0.3, 0.77])
def test_yaw_is_where_the_mean_torque_changes_sign(deg):
    fit = fit_yaw(*torques(np.radians(deg)))
    assert fit.used, fit.why
    assert np.degrees(fit.gamma_rad) == pytest.approx(deg, abs=0.3)  # between two grid values 2/3 deg apart


def test_yaw_without_a_sign_change_is_not_used():
    fit = fit_yaw(*torques(np.radians(1.5)))  # the seated yaw beyond the grid: every mean torque negative
    assert not fit.used and "no sign change" in fit.why
    with pytest.raises(ValueError, match="equal length"):
        fit_yaw([0.0, 0.1], [0.0])
