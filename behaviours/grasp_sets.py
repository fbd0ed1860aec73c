"""The grasps Algorithm 1 is evaluated on (paper Sec. V-A) and where they are set up on the sim.

A grasp is (x_m, z_m, beta_rad) in F_G relative to the grasp at which the target was taught (the labels of
the alignment set are offsets from T~_R_h). The sim sets a grasp up relative to its own reference grasp:
:func:`sim_grasp` composes the two, :func:`grasp_in_h` undoes it.

    paper45()             the paper's test set: 5 beta x 3 x x 3 z on a grid, beta outermost
    random_grasps(n, ..)  n grasps uniform over the alignment set's training ranges (``random:N``)
    draw_test_grasp(seed) one grasp uniform over the test ranges
"""
from __future__ import annotations

import math
from typing import List, Optional

import numpy as np

from drivers import frames

from .sampling import draw_uniform

#: paper: beta in [-pi/20, pi/20] rad (5 values on the grid).
TEST_BETA_RANGE_RAD = (-math.pi / 20, math.pi / 20)
#: paper: x in [-3, 3] mm in F_h (3 values).
TEST_X_RANGE_M = (-0.003, 0.003)
#: paper: z in [-6, -2] mm in F_h (3 values).
TEST_Z_RANGE_M = (-0.006, -0.002)
#: paper: the grid of the test set (Sec. V-A).
PAPER45_BETAS = tuple(np.linspace(*TEST_BETA_RANGE_RAD, 5))
PAPER45_XS = tuple(np.linspace(*TEST_X_RANGE_M, 3))
PAPER45_ZS = tuple(np.linspace(*TEST_Z_RANGE_M, 3))

#: paper (Sec. IV-B-2): the alignment set's ranges of x and z in F_G (m) and of beta (rad): trees/collect_align.py
#: collects over them, random:N evaluates over them.
TRAINING_X_RANGE_M = (-0.003, 0.003)
TRAINING_Z_RANGE_M = (-0.008, -0.002)
TRAINING_BETA_RANGE_RAD = (-math.pi / 15, math.pi / 15)
#: The sim scenario's holdable grasps (drivers/sim/scenario.py validate): z from the reference grasp >= this.
SIM_MIN_Z_FROM_REFERENCE_M = -0.012


def paper45() -> List[tuple]:
    """The 45 test grasps (x_m, z_m, beta_rad), beta outermost, then x, then z."""
    return [(float(x), float(z), float(b)) for b in PAPER45_BETAS for x in PAPER45_XS for z in PAPER45_ZS]


def training_ranges() -> tuple:
    """((x_lo, x_hi), (z_lo, z_hi), (beta_lo, beta_hi)) of the alignment set, m and rad."""
    return tuple(tuple(float(v) for v in r) for r in (TRAINING_X_RANGE_M, TRAINING_Z_RANGE_M, TRAINING_BETA_RANGE_RAD))


def outside_training_ranges(grasp) -> List[str]:
    """What of ``grasp`` (x_m, z_m, beta_rad, relative to the taught grasp) lies outside the alignment set's
    training ranges, where pi_tac was trained (and pi_vis's insertion set was collected), one text per value."""
    out = []
    for v, (lo, hi), name, scale, unit in zip(grasp, training_ranges(), ("x", "z", "beta"), (1e3, 1e3, 1.0),
                                              ("mm", "mm", "rad")):
        if not lo - 1e-12 <= v <= hi + 1e-12:
            out.append(f"{name} {v * scale:+.4g} {unit} not in [{lo * scale:.4g}, {hi * scale:.4g}] {unit}")
    return out


def random_grasps(n: int, seed: int, teach_grasp: Optional[tuple] = None) -> tuple:
    """(grasps, note): n grasps uniform over the training ranges, draw i of ``seed``; with the sim's
    ``teach_grasp``, z is cut to what the sim's fingers can hold from it, and the note says so."""
    (xr, zr, br) = training_ranges()
    note = ""
    if teach_grasp is not None:
        lo = SIM_MIN_Z_FROM_REFERENCE_M - float(teach_grasp[1])
        if zr[0] < lo:
            note = (f"z range cut from [{zr[0] * 1e3:g}, {zr[1] * 1e3:g}] mm to [{lo * 1e3:g}, {zr[1] * 1e3:g}] mm: "
                    f"the sim's fingers hold z >= {SIM_MIN_Z_FROM_REFERENCE_M * 1e3:g} mm from the reference grasp "
                    f"and the target was taught at z = {teach_grasp[1] * 1e3:g} mm")
            zr = (lo, zr[1])
    return [tuple(draw_uniform(seed, i, [xr, zr, br])) for i in range(n)], note


def parse_grasps(spec: str) -> tuple:
    """'paper45' or 'random:N' -> (kind, n)."""
    if spec == "paper45":
        return "paper45", 45
    if spec.startswith("random:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            n = 0
        if n >= 1:
            return "random", n
    raise ValueError(f"--grasps: expected 'paper45' or 'random:N' with N >= 1, got {spec!r}")


def parse_grasp(text: str, option: str = "--grasp") -> tuple:
    """'X_MM,Z_MM,BETA_RAD' -> (x_m, z_m, beta_rad); ValueError naming ``option``."""
    parts = [s.strip() for s in str(text).split(",")]
    if len(parts) != 3:
        raise ValueError(f"{option}: expected X_MM,Z_MM,BETA_RAD (three numbers), got {text!r}")
    try:
        x, z, b = (float(s) for s in parts)
    except ValueError:
        raise ValueError(f"{option}: expected three numbers X_MM,Z_MM,BETA_RAD, got {text!r}") from None
    if not all(math.isfinite(v) for v in (x, z, b)):
        raise ValueError(f"{option}: expected finite numbers, got {text!r}")
    return x * 1e-3, z * 1e-3, b


def draw_test_grasp(seed: int) -> tuple:
    """A grasp uniform over the paper's test ranges (x, z, beta), draw 0 of ``seed``."""
    x, z, b = draw_uniform(seed, 0, [TEST_X_RANGE_M, TEST_Z_RANGE_M, TEST_BETA_RANGE_RAD])
    return x, z, b


def _teach_or_default(teach: Optional[tuple]) -> tuple:
    from recordings.cell_state import scenario_default_grasp

    return scenario_default_grasp() if teach is None else teach


def sim_grasp(grasp_h, teach: Optional[tuple] = None) -> tuple:
    """A grasp relative to the taught grasp ``teach`` (default: the sim scenario's) -> the sim's initial_grasp."""
    t = _teach_or_default(teach)
    return frames.grasp_params(frames.grasp_offset(*t) @ frames.grasp_offset(*grasp_h))


def grasp_in_h(sim_g, teach: Optional[tuple] = None) -> tuple:
    """Inverse of :func:`sim_grasp`: a sim grasp -> relative to the taught grasp."""
    t = _teach_or_default(teach)
    return frames.grasp_params(frames.inv(frames.grasp_offset(*t)) @ frames.grasp_offset(*sim_g))
