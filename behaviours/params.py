"""Named defaults for every number the behaviours use: the paper's (cited) and the project's own (marked).

One place, so that a tree never carries an inline magic number. Paper values cite the section of
``paper/visuotactile-insertion.tex`` they come from; values marked *project* are engineering choices
of this code base (the paper does not give them) and can be tuned per cell.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from drivers.protocol import PAPER_GRASP_FORCE_N, Stiffness, WrenchLimit

# --- the paper's numbers -------------------------------------------------------------------------
#: Sec. IV-B: gripper closes at 70 N (re-exported from the driver protocol).
GRASP_FORCE_N = PAPER_GRASP_FORCE_N
#: Sec. IV-B2: median filter over 5 consecutively captured tactile images.
TACTILE_MEDIAN_FRAMES = 5
#: Sec. IV-D, Algorithm 1: action norm threshold epsilon (m, on [dx, dy]).
ACTION_EPSILON_M = 0.0005
#: Sec. IV-D, Algorithm 1: step along the insertion axis d_z (m).
INSERTION_STEP_D_Z_M = 0.0015
#: Sec. IV-D, Algorithm 1: horizon H (attempts).
HORIZON_H = 200
#: Sec. IV-D, Algorithm 1 line 13: terminate when F_z exceeds 15 N.
INSERTION_FORCE_LIMIT_N = 15.0

# --- the project's numbers (not in the paper) ----------------------------------------------------
#: project: the largest lateral step ||(dx, dy)|| pi_vis may ask for (m). The insertion set's commanded offsets
#: span +-5 mm in x and y (7.1 mm at the corners); a larger answer is a fault that ends the procedure, not a move.
MAX_PI_VIS_STEP_M = 0.010
#: project: the servo may take the gripper at most this far from the alignment goal in x and in y of F_h (m): the
#: insertion set's poses span +-5 mm around the target (trees/collect_insert.py x_range_m, y_range_m; paper [-5, 5]
#: mm), so a pi_vis asking to go further is answering outside what it was trained on.
MAX_SERVO_OFFSET_M = 0.005
#: project: how far pi_tac's grasp may lie outside the alignment set's ranges (m for x and z, rad for beta) before
#: it is a fault that ends the procedure instead of an alignment goal.
PI_TAC_RANGE_MARGIN_M = 0.002
PI_TAC_RANGE_MARGIN_RAD = 0.05
#: project: tolerance when comparing sums of tick periods on the cell clock (s); 0.01 * 10 != 0.1.
TIME_EPS_S = 1e-9
#: project: runner tick period on the cell clock (100 Hz tree over a 1 kHz driver loop).
TICK_PERIOD_S = 0.01
#: project: the oldest wrench reading a WrenchGuard accepts (s of cell time since its ``stamp_s``): five 1 kHz
#: cycles, half a tick period. Every driver stamps a live reading within one cycle of the read (the sim's sensor
#: updates each physics step, the fake stamps the read, the Franka's libfranka state streams at 1 kHz), so an
#: older one is a stream that stopped; and a reading left over from an earlier tick is refused before the tree
#: starts another motion on it.
WRENCH_MAX_AGE_S = 0.005
#: project: largest wrench any guard in a shipped tree may allow (the static check's ceiling).
MAX_GUARD_LIMIT = WrenchLimit(force_n=30.0, torque_nm=3.0)
#: project: opening width for OpenGripper (m).
OPEN_WIDTH_M = 0.04
#: project: low Cartesian impedance for the safe retreat (compliant back-off).
RETREAT_STIFFNESS = Stiffness(translational_n_per_m=300.0, rotational_nm_per_rad=10.0)
#: project: how far the safe retreat backs off along -z of F_G (m).
RETREAT_DISTANCE_M = 0.03
#: project: safe_height_m is only pursued when -z of F_G has at least this upward (F_R z) component.
RETREAT_MIN_UPWARD_COMPONENT = 0.1
#: project: the safe retreat's guard. It starts in contact, after a guard trip of up to MAX_GUARD_LIMIT: it
#: first waits for the wrench to fall within this (RETREAT_RELIEF_WAIT_S).
RETREAT_LIMIT = WrenchLimit(force_n=25.0, torque_nm=2.5)
#: project: speed scale of the retreat motion, in (0, 1].
RETREAT_SPEED_SCALE = 0.2
#: project: cell-clock timeout of the safe retreat (s).
RETREAT_TIMEOUT_S = 10.0
#: project: after its stop, the safe retreat waits up to this (s) for the wrench to fall within its guard's
#: limit before backing off. A retreat that follows a guard trip starts on the trip's own (band-limited)
#: reading: the sim's 20 Hz wrench reading takes ~0.1 s to fall from 53 N to 25 N once the arm holds.
#: Still beyond the limit after the wait, the retreat fails with the arm stopped.
RETREAT_RELIEF_WAIT_S = 0.5
#: project: WaitWrenchSettled window (s), spread tolerances (N, N·m) and timeout (s).
SETTLE_WINDOW_S = 0.2
SETTLE_FORCE_TOL_N = 0.3
SETTLE_TORQUE_TOL_NM = 0.03
SETTLE_TIMEOUT_S = 3.0
#: project: constant-value Kalman filter of ReadWrench: process and measurement variances.
WRENCH_KF_PROCESS_VAR = 0.01
WRENCH_KF_MEASUREMENT_VAR = 0.25


@dataclass(frozen=True)
class RetreatParams:
    """How the safe retreat backs off: distance along -z of F_G, impedance, guard, speed, timeout.

    The back-off is at least ``distance_m``; with ``safe_height_m`` set it goes further along -z of F_G
    until the TCP is at least that high in F_R (when -z of F_G points upward).
    """

    distance_m: float = RETREAT_DISTANCE_M
    safe_height_m: Optional[float] = None
    stiffness: Stiffness = RETREAT_STIFFNESS
    limit: WrenchLimit = RETREAT_LIMIT
    speed_scale: float = RETREAT_SPEED_SCALE
    timeout_s: float = RETREAT_TIMEOUT_S
    relief_wait_s: float = RETREAT_RELIEF_WAIT_S


@dataclass(frozen=True)
class SettleParams:
    """When WaitWrenchSettled calls the wrench settled, and when it gives up."""

    window_s: float = SETTLE_WINDOW_S
    force_tol_n: float = SETTLE_FORCE_TOL_N
    torque_tol_nm: float = SETTLE_TORQUE_TOL_NM
    timeout_s: float = SETTLE_TIMEOUT_S


@dataclass(frozen=True)
class SafetyParams:
    """The tree-level safety configuration: the static check's ceiling and the retreat."""

    max_guard_limit: WrenchLimit = MAX_GUARD_LIMIT
    retreat: RetreatParams = field(default_factory=RetreatParams)
