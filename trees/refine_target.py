"""Refine the taught target (Sec. IV-B1, Eq. 1): z-axis alignment, then the min-wrench grid search.

With the part seated and held, first align the z axis of T_R_h with the insertion direction (-z of
F_R: straight down, assumption 1: a top-down pose), keeping its yaw. Then lay the grid of Eq. (1)
around the aligned pose in F_h: 5 values of x and 5 of y in [-1, 1] mm and 4 of gamma (about the
insertion axis) in [-1, 1] deg. At each grid pose, move there holding the seated part (guarded),
wait for the wrench to settle and record |f| + |tau|; the argmin is T~_R_h. The arm ends at T~_R_h.
The whole grid of measurements goes into the cell state file, not only the winner.

Tree (every motion under a WrenchGuard; checked when built):

    RefineTarget (Selector: guarded())
      RefineTargetProcedure (Sequence)
        ZAxisAlign                      T_R_h -> T_R_h aligned (z straight down, same yaw, same TCP)
        PaperGrid (Sequence)
          LayOutGrid                    the 5 x 5 x 4 offsets T_delta = Trans(x, y, 0) Rot_z(gamma), in F_h
          ForEachGridPose (Repeat x 100)
            GridPose (Sequence)
              NextGridPose              goal = T_R_h_aligned @ T_delta[i]
              MeasureOrBlocked (Selector)
                Measure (Sequence)
                  GridMoveGuard -> MoveToGridPose
                  WaitWrenchSettled     (at the timeout the window mean is taken, marked unsettled)
                Blocked (Sequence)      (project) the move was stopped on a force (the part wedged):
                  GridMoveStoppedByForce?   the stop wrench is this pose's measurement, marked blocked
                  Relieve (Selector)
                    BackOff (Sequence)
                      WaitWrenchWithinLimit   the wrench back within the guard's limit
                      BackOffGuard -> MoveBackToLastGridPose   back to the last pose measured (guarded,
                                                               compliant: RefineParams.backoff_stiffness)
                    ReleaseAndRegrasp (Sequence)   (RefineParams.release_on_wedge) the wrench stays beyond
                                                   the limit: the part is squeezed between the walls and
                                                   the pads; it stays seated when let go
                      ReleaseSeatedPart           open the gripper
                      WaitWrenchWithinLimitReleased   (else a fault)
                      RegraspMoveGuard -> MoveOpenToGridCentre   fingers open, to the grid's centre
                      RegraspAtGridCentre         close at the paper's 70 N: the grasp as it was seated
                      NoteRegrasp                 this pose marked regrasped; backs off to the centre next
              RecordObjective           |f| + |tau| of the settled (or stop) wrench
          PickArgmin                    T~_R_h = the grid pose of least |f| + |tau|
        FitSeatedPose                   (project, default; --argmin: off) x and y of T~_R_h from the
                                        walls fitted to the grid poses' lateral forces, gamma where
                                        the mean torque about z of the poses pressing the long walls
                                        changes sign (trees/_refine_estimate.py)
        [FineGrid (Sequence)]           project, off by default (RefineParams.fine_pass): the same
                                        LayOutGrid / ForEachGridPose / PickArgmin over 5 x 5 poses
                                        around the paper grid's argmin at half its spacing; the
                                        argmin (or least-contact centre) over both grids
        FinalMoveGuard -> MoveToRefinedPose
        WaitWrenchSettled
      OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

``refinement_subtree`` builds the procedure (without guarded()/checked()) for other trees, e.g. the
per-grasp refinement of ``collect_insert.py``; keys are prefixed so several can coexist.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field, replace
from typing import Optional

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours import keys, params as bp
from behaviours.base import BadInput, Leaf, check_pose, check_wrench
from behaviours.gripper import CloseGripper, OpenGripper
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard, stop_wrench
from behaviours.motion import MoveTo
from behaviours.retreat import guarded
from behaviours.sensing import WaitWrenchSettled, WaitWrenchWithin
from drivers import frames
from drivers.protocol import Stiffness, Wrench, WrenchLimit
from trees._refine_estimate import MIN_FIT_POINTS, fit_walls_xy, fit_yaw

PROCEDURE = "trees/refine_target.py"

# --- the paper's numbers (Sec. IV-B1) -----------------------------------------------------------------
#: paper: 5 values of x in F_h.
GRID_N_X = 5
#: paper: 5 values of y in F_h.
GRID_N_Y = 5
#: paper: 4 values of gamma (about the insertion axis z of F_h).
GRID_N_GAMMA = 4
#: paper: x and y range over [-1, 1] mm.
GRID_XY_HALF_RANGE_M = 0.001
#: paper: gamma ranges over [-pi/180, pi/180] rad.
GRID_GAMMA_HALF_RANGE_RAD = math.pi / 180

#: Default key prefix of the refinement's own blackboard entries.
KEY_PREFIX = "/vt/refine"

#: project: settling at a grid pose. In contact the wrench chatters by ~1 N peak to peak at several N of
#: load (sim, measured; a real arm's estimate is noisier), so the library's free-air tolerance (0.3 N) is
#: too tight; the window mean over 0.3 s is what is recorded. After the timeout the window mean is taken
#: anyway and the point is marked unsettled (such points carry large forces, never the argmin).
REFINE_SETTLE = bp.SettleParams(window_s=0.3, force_tol_n=1.5, torque_tol_nm=0.05, timeout_s=1.0)


#: How T~_R_h's x and y are taken from the grid (RefineParams.centre_estimate).
CENTRE_ESTIMATES = ("wrench-fit", "argmin")


@dataclass(frozen=True)
class RefineParams:
    """Parameters of the refinement: the paper's grid (cited) and the project's motion settings."""

    #: paper: number of x values of the grid, in F_h.
    n_x: int = GRID_N_X
    #: paper: number of y values of the grid, in F_h.
    n_y: int = GRID_N_Y
    #: paper: number of gamma values (rotation about the insertion axis z of F_h).
    n_gamma: int = GRID_N_GAMMA
    #: paper: x and y span [-xy_half_range_m, +xy_half_range_m] (1 mm).
    xy_half_range_m: float = GRID_XY_HALF_RANGE_M
    #: paper: gamma spans [-gamma_half_range_rad, +gamma_half_range_rad] (1 deg).
    gamma_half_range_rad: float = GRID_GAMMA_HALF_RANGE_RAD
    #: paper (assumption 1, top-down pose): align the z axis of T_R_h with -z of F_R before the grid.
    z_align: bool = True
    #: project (not in the paper), off by default: after the paper's grid, a finer grid around its
    #: argmin (5 x 5 in +-0.5 mm: half the paper's spacing; gamma kept at the argmin's, since a yaw
    #: within +-1 deg does not bring this part's corners to the walls). Not validated: on the sim the
    #: extra grid poses met more of the contact spikes (see the report of issue 4).
    fine_pass: bool = False
    fine_n_x: int = 5
    fine_n_y: int = 5
    fine_n_gamma: int = 1
    fine_xy_half_range_m: float = GRID_XY_HALF_RANGE_M / 2
    fine_gamma_half_range_rad: float = 0.0
    #: project (not in the paper): "wrench-fit" replaces the argmin's x and y by the centre between the walls
    #: fitted to the lateral forces of the paper-grid poses (each axis on the poses whose force along the other
    #: axis is under wall_fit_other_axis_max_n), and its gamma by where the mean torque about z changes sign
    #: (trees/_refine_estimate.py; what a fit cannot tell keeps the argmin). "argmin": Eq. (1).
    #: With the fine pass on, the fine grid is laid around the fit's pose and its own pick is final.
    centre_estimate: str = "wrench-fit"
    #: project: the wrench fit's gamma uses the torques of the grid poses pressing the opening's long walls:
    #: the axis of F_h across them (USB-A: y, the shell's thin side) and the least force on it (N). A part
    #: turned off the opening's yaw touches a long wall with one corner, up to half the shell's width
    #: from the axis; a short wall gives the torque little lever. On the saved grids of 4 sim seeds the
    #: largest yaw error went from 0.282 to 0.211 deg. Fewer than 4 such poses: every pose is used.
    yaw_wall_axis: str = "y"
    yaw_wall_force_min_n: float = 2.0
    #: project: the x (y) wall fit uses the poses whose force along y (x) is under this (N): a press on the
    #: other axis' walls adds their friction (trees/_refine_estimate.fit_walls_xy).
    wall_fit_other_axis_max_n: float = 2.0
    #: project: with the fine grid, T~_R_h's x and y are the centre of the fine-grid poses whose
    #: |f| + |tau| is within this much (N + N·m) of the least (see PickArgmin); None: the argmin (Eq. 1).
    centre_tolerance: Optional[float] = None
    #: project: guard (and reflex) of every grid move; the part is seated, up to ~2 mm and 2 deg off.
    #: At the static check's ceiling: the sim's contact wrench has one-cycle spikes of 25-30 N.
    move_limit: WrenchLimit = WrenchLimit(force_n=30.0, torque_nm=3.0)
    #: project: after a grid move stopped on a force, wait up to this (s) for the wrench to fall within
    #: ``move_limit`` before backing off under that guard (it would trip on the stop wrench itself); a part
    #: still pressed beyond it is a fault.
    backoff_wait_s: float = 0.5
    #: project: Cartesian impedance of that back-off; compliant (the safe retreat's), so that a part the
    #: blocked move wedged, or turned in the grasp, is not pressed harder on the way back: the back-off
    #: ends where the contact lets it, and the next grid move starts from there. None: the stiff default
    #: (seed 3 of the sim refinement: a stiff back-off pressed the wedged part at 53 N and tripped its guard).
    backoff_stiffness: Optional[Stiffness] = bp.RETREAT_STIFFNESS
    #: project: a blocked grid pose whose wrench stays beyond ``move_limit`` for ``backoff_wait_s`` is relieved by
    #: letting go of the part, which is seated and stays in the receptacle, moving the open fingers to the grid's
    #: centre and closing them there at ``grasp_force_n``: the grasp the part was seated with. False: such a pose
    #: is a fault. Why: in the sim's per-grasp grid (ZAWFG, seed 12, grasp 3) a 1.4 mm grid offset turned the
    #: part about 6 deg in the grasp within 50 ms and left it pressed into the walls at 400-500 N while the arm's
    #: hold error was 0.5 mm (3 N): neither a wait nor a back-off ends a squeeze that the grasp itself holds.
    #: Letting go ends it at the wrist; the part stays as the receptacle holds it, and is re-grasped so.
    release_on_wedge: bool = True
    #: paper: the grasp force (70 N), for the re-grasp.
    grasp_force_n: float = bp.GRASP_FORCE_N
    #: project: speed scale of the grid moves (sub-mm moves, acceleration-limited). Re-checked with the sim
    #: arm's acceleration feed-forward: seed 0 refines to 0.067 mm / 0.145 deg (with the feed-forward and the
    #: sim's earlier contact slop, 0.5 struck the walls at 49 N in the ZAWFG test scenario).
    speed_scale: float = 0.5
    #: project (not in the paper): measure each grid pose this far above the seated height (along -z of
    #: F_h), the housing off the face. Default 0, the paper's seated measurement: lifted, nothing but the
    #: pads' torsional friction holds the part's rotation about the finger axis against the wall
    #: forces, and in the sim it turned in the grasp (1.2 mm slip over a grid, seed 0).
    measure_lift_m: float = 0.0
    #: project: Cartesian impedance of the grid moves; None: the driver's stiff default (what the
    #: paper's measurements used). A compliant one (e.g. Stiffness(2000, 100)) presses the walls less
    #: but did not avoid the sim's wedging events (seed 0: 49 N) and is not the default.
    stiffness: Optional[Stiffness] = None
    #: project: when a grid pose's wrench counts as settled (window, tolerances, timeout).
    settle: bp.SettleParams = REFINE_SETTLE
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def __post_init__(self):
        if self.yaw_wall_axis not in ("x", "y"):
            raise ValueError(f"RefineParams.yaw_wall_axis: expected 'x' or 'y', got {self.yaw_wall_axis!r}")
        for k in ("yaw_wall_force_min_n", "wall_fit_other_axis_max_n"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"RefineParams.{k}: expected a finite number >= 0 (N), got {v!r}")
        if self.centre_estimate not in CENTRE_ESTIMATES:
            raise ValueError(f"RefineParams.centre_estimate: expected one of {CENTRE_ESTIMATES}, got "
                             f"{self.centre_estimate!r}")
        for k in ("n_x", "n_y", "n_gamma", "fine_n_x", "fine_n_y", "fine_n_gamma"):
            v = getattr(self, k)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"RefineParams.{k}: expected an integer >= 1, got {v!r}")
        if not (math.isfinite(self.backoff_wait_s) and self.backoff_wait_s > 0):
            raise ValueError(f"RefineParams.backoff_wait_s: expected a positive number of s, got {self.backoff_wait_s!r}")
        if not (isinstance(self.grasp_force_n, (int, float)) and math.isfinite(self.grasp_force_n)
                and self.grasp_force_n > 0):
            raise ValueError(f"RefineParams.grasp_force_n: expected a positive number of N, got {self.grasp_force_n!r}")
        for k in ("xy_half_range_m", "gamma_half_range_rad", "fine_xy_half_range_m", "fine_gamma_half_range_rad",
                  "measure_lift_m"):
            v = getattr(self, k)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"RefineParams.{k}: expected a finite number >= 0, got {v!r}")

    @property
    def n_grid(self) -> int:
        """Grid poses measured: the paper's grid, plus the fine grid when on."""
        n = self.n_x * self.n_y * self.n_gamma
        return n + (self.fine_n_x * self.fine_n_y * self.fine_n_gamma if self.fine_pass else 0)


def _values(n: int, half: float) -> np.ndarray:
    return np.zeros(1) if n == 1 else np.linspace(-half, half, n)


def grid_offsets(p: RefineParams) -> list[tuple[float, float, float]]:
    """The (dx_m, dy_m, dgamma_rad) of Eq. (1)'s grid in F_h, in the order visited."""
    return _serpentine(_values(p.n_x, p.xy_half_range_m), _values(p.n_y, p.xy_half_range_m),
                       _values(p.n_gamma, p.gamma_half_range_rad))


def fine_grid_offsets(p: RefineParams) -> list[tuple[float, float, float]]:
    """The fine grid's offsets in F_h of the paper grid's argmin (project, see RefineParams.fine_pass)."""
    return _serpentine(_values(p.fine_n_x, p.fine_xy_half_range_m), _values(p.fine_n_y, p.fine_xy_half_range_m),
                       _values(p.fine_n_gamma, p.fine_gamma_half_range_rad))


def _serpentine(xs, ys, gs) -> list[tuple[float, float, float]]:
    """gamma outermost, then x, then y in a serpentine so that consecutive poses are one step apart."""
    out, k = [], 0
    for g in gs:
        for x in xs:
            for y in (ys if k % 2 == 0 else ys[::-1]):
                out.append((float(x), float(y), float(g)))
            k += 1
    return out


def offset_pose(dx_m: float, dy_m: float, dgamma_rad: float) -> np.ndarray:
    """T_delta in F_h: translate by (dx, dy, 0), then rotate by gamma about z (the insertion axis)."""
    return frames.translation(dx_m, dy_m, 0.0) @ frames.rot_z(dgamma_rad)


def z_axis_aligned(T: np.ndarray) -> np.ndarray:
    """T with its z axis turned to -z of F_R (straight down) about the TCP, keeping its yaw.

    The new x axis is the old one projected onto the horizontal plane (its heading is the yaw);
    y = z x x. The TCP position is unchanged.
    """
    T = frames.check_pose(T, "T_R_h")
    z = np.array([0.0, 0.0, -1.0])
    x = T[:3, 0] - np.dot(T[:3, 0], z) * z
    n = np.linalg.norm(x)
    if n < 1e-6:
        raise ValueError("T_R_h: its x axis is vertical, the pose is not top-down (assumption 1)")
    x = x / n
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2], out[:3, 3] = x, np.cross(z, x), z, T[:3, 3]
    return out


# --- leaves (small, specific to this procedure) ---------------------------------------------------------
class ZAxisAlign(Leaf):
    """Read a pose, write it z-axis aligned (``z_axis_aligned``), or unchanged when ``enabled`` is False."""

    def __init__(self, name: str, *, in_key: str, out_key: str, enabled: bool = True):
        super().__init__(name)
        self.in_key, self.out_key, self.enabled = in_key, out_key, enabled
        self.reads(in_key)
        self.writes(out_key)

    def step(self) -> Status:
        T = self.read_pose(self.in_key)
        if not self.enabled:
            self.write(self.out_key, T.copy())
            self.feedback_message = "z-axis alignment off: pose used as given"
            return Status.SUCCESS
        try:
            A = z_axis_aligned(T)
        except ValueError as e:
            raise BadInput(str(e)) from None
        self.write(self.out_key, A)
        _, ang = frames.distance(T, A)
        self.feedback_message = f"z axis aligned: turned by {math.degrees(ang):.3f} deg"
        return Status.SUCCESS


class SettleOrTimeout(WaitWrenchSettled):
    """WaitWrenchSettled that, at its timeout, still writes the mean of the last window (SUCCESS) and
    sets ``flag_key`` False; True when the wrench did settle. A leaf of this procedure (not in
    behaviours/): one unsettled grid pose must not end the refinement."""

    def __init__(self, name: str, arm, clock, *, settle: bp.SettleParams, key: str, flag_key: str):
        super().__init__(name, arm, clock, settle=settle, key=key)
        self.flag_key = flag_key
        self.writes(flag_key)

    def step(self) -> Status:
        status = super().step()
        if status == Status.SUCCESS:
            self.write(self.flag_key, True)
        elif status == Status.FAILURE and self._samples:
            t = self.clock.now()
            a = np.stack([s for ts, s in self._samples if ts >= t - self.p.window_s - bp.TIME_EPS_S])
            mean = a.mean(axis=0)
            self.write(self.key, Wrench(mean[:3], mean[3:]))
            self.write(self.flag_key, False)
            self.feedback_message = "not settled at the timeout; " + self.feedback_message + "; window mean taken"
            return Status.SUCCESS
        return status


class LayOutGrid(Leaf):
    """Start a grid stage: its offsets (dx, dy, dgamma) in F_h, its centre pose (copied from
    ``center_from``), index 0; the first stage also empties the measurements."""

    def __init__(self, name: str, offsets: list, stage: str, *, center_from: str, k: "RefineKeys",
                 reset_measurements: bool):
        super().__init__(name)
        self.offsets, self.stage, self.center_from, self.k = list(offsets), stage, center_from, k
        self.reset_measurements = reset_measurements
        self.reads(center_from)
        self.writes(k.center, k.grid, k.index, k.stage, *([k.measurements, k.last_pose] if reset_measurements else []))

    def step(self) -> Status:
        self.write(self.k.center, self.read_pose(self.center_from).copy())
        self.write(self.k.grid, list(self.offsets))
        self.write(self.k.index, 0)
        self.write(self.k.stage, self.stage)
        if self.reset_measurements:
            self.write(self.k.measurements, [])
            self.write(self.k.last_pose, self.read_pose(self.center_from).copy())
        self.feedback_message = f"{self.stage}: {len(self.offsets)} grid poses"
        return Status.SUCCESS


class NextGridPose(Leaf):
    """goal = T_center @ T_delta[i] @ Trans(0, 0, -lift) for the current index i (F_R)."""

    def __init__(self, name: str, k: "RefineKeys", lift_m: float = 0.0):
        super().__init__(name)
        self.k, self.lift_m = k, float(lift_m)
        self.reads(k.center, k.grid, k.index)
        self.writes(k.goal, k.blocked, k.regrasped)

    def step(self) -> Status:
        T = self.read_pose(self.k.center)
        grid, i = self.read(self.k.grid), self.read(self.k.index)
        if not (isinstance(i, int) and 0 <= i < len(grid)):
            raise BadInput(f"grid index {i!r} outside the grid of {len(grid)} poses")
        dx, dy, dg = grid[i]
        self.write(self.k.goal, T @ offset_pose(dx, dy, dg) @ frames.translation(z_m=-self.lift_m))
        self.write(self.k.blocked, False)
        self.write(self.k.regrasped, False)
        self.feedback_message = (f"grid pose {i + 1}/{len(grid)}: x {dx * 1e3:+.2f} mm, y {dy * 1e3:+.2f} mm, "
                                 f"gamma {math.degrees(dg):+.3f} deg")
        return Status.SUCCESS


class GridMoveStoppedByForce(Leaf):
    """The grid move was stopped on a force (its reflex or its guard), not by another fault: SUCCESS, the stop
    wrench written as this pose's wrench, marked not settled and blocked. Else FAILURE (a fault)."""

    def __init__(self, name: str, arm, guard: WrenchGuard, k: "RefineKeys"):
        super().__init__(name)
        self.arm, self.guard, self.k = arm, guard, k
        self.writes(k.wrench, k.settled, k.blocked)

    def step(self) -> Status:
        w = stop_wrench(self.arm, self.guard)
        if w is None:
            self.feedback_message = f"the grid move failed, not on a force: {self.guard.feedback_message}"
            return Status.FAILURE
        self.write(self.k.wrench, w)
        self.write(self.k.settled, False)
        self.write(self.k.blocked, True)
        self.feedback_message = f"blocked at {w}: recorded as this pose's wrench; backing off"
        return Status.SUCCESS


class NoteRegrasp(Leaf):
    """After the release and re-grasp at the grid's centre: this pose marked regrasped, and the centre is
    where the next blocked move backs off to (the arm is there, the part free of the walls)."""

    def __init__(self, name: str, k: "RefineKeys"):
        super().__init__(name)
        self.k = k
        self.reads(k.center)
        self.writes(k.regrasped, k.last_pose)

    def step(self) -> Status:
        self.write(self.k.regrasped, True)
        self.write(self.k.last_pose, self.read_pose(self.k.center).copy())
        self.feedback_message = "part re-grasped at the grid's centre"
        return Status.SUCCESS


class RecordObjective(Leaf):
    """Append the grid pose (as an offset from T_R_h_aligned in F_h) and |f| + |tau| of the settled wrench;
    advance the index."""

    def __init__(self, name: str, k: "RefineKeys"):
        super().__init__(name)
        self.k = k
        self.reads(k.wrench, k.settled, k.aligned, k.goal, k.grid, k.stage, k.blocked, k.regrasped)
        self.writes(k.index, k.measurements, k.last_pose)

    def step(self) -> Status:
        k = self.k
        w = check_wrench(self.read(k.wrench), f"blackboard key {k.wrench}")
        e = frames.inv(self.read_pose(k.aligned)) @ self.read_pose(k.goal)
        dx, dy, dg = float(e[0, 3]), float(e[1, 3]), math.atan2(e[1, 0], e[0, 0])
        value = w.force_norm_n + w.torque_norm_nm
        m = list(self.read(k.measurements))
        m.append({"dx_m": dx, "dy_m": dy, "dgamma_rad": dg, "value": float(value),
                  "force_n": [float(v) for v in w.force_n], "torque_nm": [float(v) for v in w.torque_nm],
                  "settled": bool(self.read(k.settled)), "stage": self.read(k.stage),
                  "blocked": bool(self.read(k.blocked)), "regrasped": bool(self.read(k.regrasped))})
        self.write(k.measurements, m)
        if not m[-1]["blocked"]:
            self.write(k.last_pose, self.read_pose(k.goal).copy())
        i, n = self.read(k.index), len(self.read(k.grid))
        self.write(k.index, i + 1)
        self.feedback_message = f"|f|+|tau| = {value:.3f} at grid pose {i + 1}/{n}"
        return Status.SUCCESS


class PickArgmin(Leaf):
    """T~_R_h = T_R_h_aligned @ T_delta of the least |f| + |tau| measured so far (Eq. 1).

    With ``centre_tolerance`` (project, not the paper's), x and y are instead the mean offset of the
    poses of ``stage`` whose |f| + |tau| is within ``centre_tolerance`` of that stage's least: the
    centre of the least-contact region. Inside the clearance the part touches no wall, so |f| + |tau|
    is flat there to within the sensor's noise and the argmin lands anywhere in it; its centre is the
    seated pose. gamma stays the argmin's. ``best`` is the argmin's index either way.
    """

    def __init__(self, name: str, k: "RefineKeys", *, centre_tolerance: Optional[float] = None,
                 stage: Optional[str] = None):
        super().__init__(name)
        if centre_tolerance is not None and not (math.isfinite(centre_tolerance) and centre_tolerance >= 0):
            raise ValueError(f"{name}: centre_tolerance must be a number >= 0, got {centre_tolerance!r}")
        self.k, self.centre_tolerance, self.stage = k, centre_tolerance, stage
        self.reads(k.aligned, k.measurements)
        self.writes(k.result, k.best)

    def step(self) -> Status:
        T = self.read_pose(self.k.aligned)
        m = self.read(self.k.measurements)
        if not m:
            raise BadInput("no grid measurement was recorded")
        best = int(np.argmin([e["value"] for e in m]))
        e = m[best]
        dx, dy, dg = e["dx_m"], e["dy_m"], e["dgamma_rad"]
        how = f"argmin ({e['stage']}): |f|+|tau| = {e['value']:.3f}"
        if self.centre_tolerance is not None:
            pool = [x for x in m if self.stage is None or x["stage"] == self.stage]
            if not pool:
                raise BadInput(f"no measurement of stage {self.stage!r}")
            v0 = min(x["value"] for x in pool)
            flat = [x for x in pool if x["value"] <= v0 + self.centre_tolerance]
            dx, dy = float(np.mean([x["dx_m"] for x in flat])), float(np.mean([x["dy_m"] for x in flat]))
            how = (f"centre of the {len(flat)} poses within {self.centre_tolerance:g} of the least "
                   f"{v0:.3f}; gamma of the {how}")
        self.write(self.k.result, check_pose(T @ offset_pose(dx, dy, dg), "T~_R_h"))
        self.write(self.k.best, best)
        self.feedback_message = (f"x {dx * 1e3:+.3f} mm, y {dy * 1e3:+.3f} mm, gamma {math.degrees(dg):+.3f} deg "
                                 f"in F_h: {how}")
        return Status.SUCCESS


class FitSeatedPose(Leaf):
    """T~_R_h from fits to the paper grid's wrenches (trees/_refine_estimate.py): x and y from the walls fitted
    to the lateral forces (each axis where both walls were touched, on the poses not pressing the other
    axis' walls), gamma from the sign change of the mean torque about z over the poses pressing the long
    walls (``RefineParams.yaw_wall_axis``); what a fit cannot tell keeps the argmin's value."""

    def __init__(self, name: str, k: "RefineKeys", *, yaw_wall_axis: str, yaw_wall_force_min_n: float,
                 other_axis_max_n: float):
        super().__init__(name)
        self.k = k
        self.other_axis_max_n = float(other_axis_max_n)
        self.yaw_axis = {"x": 0, "y": 1}[yaw_wall_axis]
        self.yaw_force_min_n = float(yaw_wall_force_min_n)
        self.reads(k.aligned, k.measurements, k.best)
        self.writes(k.result, k.wall_fit)

    def step(self) -> Status:
        T = self.read_pose(self.k.aligned)
        m = self.read(self.k.measurements)
        best = m[self.read(self.k.best)]
        pts = [e for e in m if e.get("stage", "paper grid") == "paper grid" and not e.get("blocked", False)]
        if len(pts) < MIN_FIT_POINTS:
            why = f"{len(pts)} unblocked paper-grid poses, a fit needs {MIN_FIT_POINTS}"
            self.write(self.k.wall_fit, {a: {"used": False, "why": why} for a in ("x", "y", "gamma")})
            self.feedback_message = f"argmin kept: {why}"
            return Status.SUCCESS
        # the force in F_G of each grid pose, turned into F_h of the aligned pose (by its gamma)
        f_h = np.array([frames.rot_z(e["dgamma_rad"])[:3, :3] @ np.asarray(e["force_n"], dtype=float) for e in pts])
        fx, fy = fit_walls_xy([e["dx_m"] for e in pts], [e["dy_m"] for e in pts], f_h[:, 0], f_h[:, 1],
                              other_axis_max_n=self.other_axis_max_n)
        pressing = np.abs(f_h[:, self.yaw_axis]) > self.yaw_force_min_n
        yaw_pts = [e for e, on in zip(pts, pressing) if on] if pressing.sum() >= MIN_FIT_POINTS else pts
        fg = fit_yaw([e["dgamma_rad"] for e in yaw_pts], [e["torque_nm"][2] for e in yaw_pts])
        dx = fx.centre_m if fx.used else best["dx_m"]
        dy = fy.centre_m if fy.used else best["dy_m"]
        dg = fg.gamma_rad if fg.used else best["dgamma_rad"]
        self.write(self.k.result, check_pose(T @ offset_pose(dx, dy, dg), "T~_R_h"))
        self.write(self.k.wall_fit, {"x": fx.to_json(), "y": fy.to_json(), "gamma": fg.to_json()})

        def how(used, why):
            return ("fit: " if used else "argmin: ") + why

        self.feedback_message = (f"x {dx * 1e3:+.3f} mm ({how(fx.used, fx.why)}); y {dy * 1e3:+.3f} mm "
                                 f"({how(fy.used, fy.why)}); gamma {math.degrees(dg):+.3f} deg ({how(fg.used, fg.why)})")
        return Status.SUCCESS


# --- the subtree builder ------------------------------------------------------------------------------
@dataclass(frozen=True)
class RefineKeys:
    """The blackboard keys of one refinement subtree."""

    start: str  # the pose to refine (read)
    aligned: str  # T_R_h after the z-axis alignment: the origin of every grid offset
    center: str  # centre of the grid stage being measured
    grid: str  # offsets of that stage
    stage: str  # its name ("paper grid" | "fine grid")
    index: str
    measurements: str  # every grid pose measured, all stages (list of dicts)
    goal: str
    wrench: str
    settled: str
    result: str  # T~_R_h (written)
    best: str  # index of the argmin in measurements
    wall_fit: str  # the fits of x, y and gamma (FitSeatedPose), when used
    blocked: str  # the current grid pose's move was stopped on a force
    last_pose: str  # the last grid pose reached and measured (where a blocked move backs off to)
    regrasped: str  # the current grid pose's wedge was relieved by releasing and re-grasping the part

    @staticmethod
    def with_prefix(prefix: str = KEY_PREFIX, start: str = keys.TARGET_T_R_H,
                    result: Optional[str] = None) -> "RefineKeys":
        return RefineKeys(start=start, aligned=f"{prefix}/T_R_h_aligned", center=f"{prefix}/grid_center",
                          grid=f"{prefix}/grid", stage=f"{prefix}/stage", index=f"{prefix}/index",
                          measurements=f"{prefix}/measurements", goal=f"{prefix}/T_R_G_goal",
                          wrench=f"{prefix}/wrench", settled=f"{prefix}/settled",
                          result=result or f"{prefix}/T_R_h_refined", best=f"{prefix}/best_index",
                          wall_fit=f"{prefix}/wall_fit", blocked=f"{prefix}/blocked",
                          last_pose=f"{prefix}/T_R_G_last_measured", regrasped=f"{prefix}/regrasped")


def _relieve(cell, p: "RefineParams", k: RefineKeys, back: MoveTo) -> py_trees.behaviour.Behaviour:
    """After a blocked grid move: wait for the wrench to fall within the limit and back off; when it does not
    (and ``p.release_on_wedge``), release the seated part and re-grasp it at the grid's centre."""
    arm, clock = cell.arm, cell.clock
    back_off = py_trees.composites.Sequence("BackOff", memory=True, children=[
        WaitWrenchWithin("WaitWrenchWithinLimit", arm, clock, limit=p.move_limit, timeout_s=p.backoff_wait_s),
        WrenchGuard("BackOffGuard", back, arm, p.move_limit),
    ])
    if not p.release_on_wedge:
        return back_off
    to_centre = MoveTo("MoveOpenToGridCentre", arm, p.move_limit, target_key=k.center, speed_scale=p.speed_scale,
                       stiffness=p.stiffness)
    return py_trees.composites.Selector("Relieve", memory=True, children=[
        back_off,
        py_trees.composites.Sequence("ReleaseAndRegrasp", memory=True, children=[
            OpenGripper("ReleaseSeatedPart", cell.gripper),
            WaitWrenchWithin("WaitWrenchWithinLimitReleased", arm, clock, limit=p.move_limit,
                             timeout_s=p.backoff_wait_s),
            WrenchGuard("RegraspMoveGuard", to_centre, arm, p.move_limit),
            CloseGripper("RegraspAtGridCentre", cell.gripper, force_n=p.grasp_force_n),
            NoteRegrasp("NoteRegrasp", k),
        ]),
    ])


def _grid_stage(cell, p: "RefineParams", k: RefineKeys, name: str, stage: str, offsets: list, center_from: str,
                first: bool, pick: PickArgmin) -> py_trees.behaviour.Behaviour:
    """LayOutGrid, then for each grid pose: next pose, guarded move, settle, record; then the argmin."""
    arm, clock = cell.arm, cell.clock
    move = MoveTo("MoveToGridPose", arm, p.move_limit, target_key=k.goal, speed_scale=p.speed_scale,
                  stiffness=p.stiffness)
    guard = WrenchGuard("GridMoveGuard", move, arm, p.move_limit)
    back = MoveTo("MoveBackToLastGridPose", arm, p.move_limit, target_key=k.last_pose, speed_scale=p.speed_scale,
                  stiffness=p.backoff_stiffness)
    grid_pose = py_trees.composites.Sequence("GridPose", memory=True, children=[
        NextGridPose("NextGridPose", k, p.measure_lift_m),
        py_trees.composites.Selector("MeasureOrBlocked", memory=True, children=[
            py_trees.composites.Sequence("Measure", memory=True, children=[
                guard,
                SettleOrTimeout("WaitWrenchSettled", arm, clock, settle=p.settle, key=k.wrench, flag_key=k.settled),
            ]),
            py_trees.composites.Sequence("Blocked", memory=True, children=[
                GridMoveStoppedByForce("GridMoveStoppedByForce?", arm, guard, k),
                _relieve(cell, p, k, back),
            ]),
        ]),
        RecordObjective("RecordObjective", k),
    ])
    return py_trees.composites.Sequence(name, memory=True, children=[
        LayOutGrid("LayOutGrid", offsets, stage, center_from=center_from, k=k, reset_measurements=first),
        py_trees.decorators.Repeat("ForEachGridPose", child=grid_pose, num_success=len(offsets)),
        pick,
    ])


def refinement_subtree(cell, params: Optional[RefineParams] = None, *, rkeys: Optional[RefineKeys] = None,
                       name: str = "RefineTargetProcedure") -> py_trees.behaviour.Behaviour:
    """The refinement as a Sequence (not guarded(), not checked: the caller does both).

    Reads the pose to refine from ``rkeys.start`` (default /vt/target/T_R_h) at tick time; writes
    T~_R_h to ``rkeys.result``, every grid measurement to ``rkeys.measurements``; ends at T~_R_h.
    With ``params.z_align`` False (e.g. a grasp whose seated pose is not top-down) the grid is laid
    around the start pose as given.
    """
    p = params or RefineParams()
    k = rkeys or RefineKeys.with_prefix()
    arm, clock = cell.arm, cell.clock
    children = [
        ZAxisAlign("ZAxisAlign", in_key=k.start, out_key=k.aligned, enabled=p.z_align),
        _grid_stage(cell, p, k, "PaperGrid", "paper grid", grid_offsets(p), k.aligned, first=True,
                    pick=PickArgmin("PickArgmin", k)),
    ]
    if p.centre_estimate == "wrench-fit":
        children.append(FitSeatedPose("FitSeatedPose", k, yaw_wall_axis=p.yaw_wall_axis,
                                      yaw_wall_force_min_n=p.yaw_wall_force_min_n,
                                      other_axis_max_n=p.wall_fit_other_axis_max_n))
    if p.fine_pass:
        pick = (PickArgmin("PickArgmin", k) if p.centre_tolerance is None else
                PickArgmin("PickLeastContactCentre", k, centre_tolerance=p.centre_tolerance, stage="fine grid"))
        children.append(_grid_stage(cell, p, k, "FineGrid", "fine grid", fine_grid_offsets(p), k.result,
                                    first=False, pick=pick))
    final = MoveTo("MoveToRefinedPose", arm, p.move_limit, target_key=k.result, speed_scale=p.speed_scale,
                   stiffness=p.stiffness)
    children += [
        WrenchGuard("FinalMoveGuard", final, arm, p.move_limit),
        SettleOrTimeout("WaitWrenchSettledAtRefined", arm, clock, settle=p.settle, key=k.wrench,
                        flag_key=k.settled),
    ]
    return py_trees.composites.Sequence(name, memory=True, children=children)


def build_tree(cell, params: Optional[RefineParams] = None,
               rkeys: Optional[RefineKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded refinement for ``cell`` (reads T_R_h from /vt/target/T_R_h), statically checked."""
    p = params or RefineParams()
    procedure = refinement_subtree(cell, p, rkeys=rkeys)
    root = guarded(procedure, cell.arm, cell.clock, p.safety.retreat, name="RefineTarget")
    return checked(root, p.safety.max_guard_limit)


# --- command line ------------------------------------------------------------------------------------------
def add_params_args(parser: argparse.ArgumentParser) -> None:
    d = RefineParams()
    g = parser.add_argument_group("refinement (Eq. 1; defaults are the paper's)")
    g.add_argument("--n-x", type=int, default=d.n_x, help=f"grid values of x in F_h (paper {d.n_x})")
    g.add_argument("--n-y", type=int, default=d.n_y, help=f"grid values of y in F_h (paper {d.n_y})")
    g.add_argument("--n-gamma", type=int, default=d.n_gamma, help=f"grid values of gamma (paper {d.n_gamma})")
    g.add_argument("--xy-half-range-m", type=float, default=d.xy_half_range_m,
                   help=f"x, y span [-r, r] m (paper {d.xy_half_range_m})")
    g.add_argument("--gamma-half-range-rad", type=float, default=d.gamma_half_range_rad,
                   help=f"gamma spans [-r, r] rad (paper pi/180 = {d.gamma_half_range_rad:.6f})")
    g.add_argument("--no-z-align", action="store_true", help="skip the z-axis alignment (not the paper's)")
    g.add_argument("--fine-pass", action="store_true",
                   help="after the paper's grid, the project's finer grid around its argmin (experimental)")
    g.add_argument("--centre-tolerance", type=float, default=d.centre_tolerance, metavar="N",
                   help="after the fine grid, take the centre of its poses within N (N + N·m) of the least "
                        f"|f|+|tau| (project; default {d.centre_tolerance}; omit for the argmin of Eq. 1)")
    g.add_argument("--argmin", action="store_true", help="T~_R_h is the argmin of Eq. (1), no centre estimate "
                   "(the paper's; default: x, y and gamma from fits to the grid's wrenches)")
    g.add_argument("--yaw-wall-axis", choices=("x", "y"), default=d.yaw_wall_axis,
                   help=f"axis of F_h across the opening's long walls, whose presses give the fit's gamma "
                        f"(project; default {d.yaw_wall_axis}, USB-A)")
    g.add_argument("--yaw-wall-force-min-n", type=float, default=d.yaw_wall_force_min_n,
                   help="least force across the long walls of a pose the yaw fit uses, N "
                        f"(project {d.yaw_wall_force_min_n:g})")
    g.add_argument("--wall-fit-other-axis-max-n", type=float, default=d.wall_fit_other_axis_max_n,
                   help="the x (y) wall fit uses poses whose force along y (x) is under this, N "
                        f"(project {d.wall_fit_other_axis_max_n:g})")
    g.add_argument("--speed-scale", type=float, default=d.speed_scale, help="speed scale of the grid moves")
    k = d.backoff_stiffness
    g.add_argument("--backoff-stiffness", type=_stiffness_arg, default=k, metavar="N_PER_M,NM_PER_RAD|stiff",
                   help="impedance of the back-off after a blocked grid move (project; default "
                        f"{k.translational_n_per_m:g},{k.rotational_nm_per_rad:g}; 'stiff': the driver's default)")
    g.add_argument("--no-release-on-wedge", action="store_true",
                   help="a blocked grid pose whose wrench stays beyond the limit is a fault, not relieved by "
                        "releasing and re-grasping the seated part (project; default: relieved)")
    g.add_argument("--grasp-force-n", type=float, default=d.grasp_force_n,
                   help=f"force of that re-grasp, N (paper {d.grasp_force_n:g})")


def _stiffness_arg(text: str) -> Optional[Stiffness]:
    """'K_T,K_R' (N/m, N·m/rad, both positive) or 'stiff' (None: the driver's stiff default)."""
    if text.strip().lower() == "stiff":
        return None
    try:
        k_t, k_r = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N_PER_M,NM_PER_RAD or 'stiff', got {text!r}") from None
    if not (math.isfinite(k_t) and math.isfinite(k_r) and k_t > 0 and k_r > 0):
        raise argparse.ArgumentTypeError(f"expected two positive stiffnesses, got {text!r}")
    return Stiffness(k_t, k_r)


def params_from_args(args: argparse.Namespace) -> RefineParams:
    return replace(RefineParams(), n_x=args.n_x, n_y=args.n_y, n_gamma=args.n_gamma,
                   xy_half_range_m=args.xy_half_range_m, gamma_half_range_rad=args.gamma_half_range_rad,
                   z_align=not args.no_z_align, fine_pass=args.fine_pass, speed_scale=args.speed_scale,
                   centre_tolerance=None if args.argmin else args.centre_tolerance, yaw_wall_axis=args.yaw_wall_axis,
                   yaw_wall_force_min_n=args.yaw_wall_force_min_n,
                   wall_fit_other_axis_max_n=args.wall_fit_other_axis_max_n, backoff_stiffness=args.backoff_stiffness,
                   release_on_wedge=not args.no_release_on_wedge, grasp_force_n=args.grasp_force_n,
                   centre_estimate="argmin" if args.argmin else RefineParams().centre_estimate)


def report_grid(measurements: list, best: int) -> None:
    """The paper grid as one |f|+|tau| table per gamma (rows x, columns y), then the fine grid's extremes."""
    paper = [m for m in measurements if m.get("stage", "paper grid") == "paper grid"]
    for g in sorted({round(m["dgamma_rad"], 9) for m in paper}):
        sel = [m for m in paper if round(m["dgamma_rad"], 9) == g]
        xs, ys = sorted({round(m["dx_m"], 9) for m in sel}), sorted({round(m["dy_m"], 9) for m in sel})
        table = {(round(m["dx_m"], 9), round(m["dy_m"], 9)): m["value"] for m in sel}
        rows = "; ".join(" ".join(f"{table.get((x, y), math.nan):5.2f}" for y in ys) for x in xs)
        print(f"[refine]   paper grid, gamma {math.degrees(g):+.3f} deg, rows x {xs[0] * 1e3:+.1f}..{xs[-1] * 1e3:+.1f}"
              f" mm, columns y: {rows}")
    for stage in sorted({m.get("stage", "paper grid") for m in measurements}):
        vals = np.array([m["value"] for m in measurements if m.get("stage", "paper grid") == stage])
        sel = [m for m in measurements if m.get("stage", "paper grid") == stage]
        blocked = sum(1 for m in sel if m.get("blocked", False))
        unsettled = sum(1 for m in sel if not m["settled"] and not m.get("blocked", False))
        print(f"[refine]   {stage}: {len(vals)} poses, |f|+|tau| min {vals.min():.3f}, median {np.median(vals):.3f}, "
              f"max {vals.max():.3f}; {unsettled} not settled within the timeout (window mean taken); {blocked} "
              "blocked (the move stopped on a force: stop wrench recorded, backed off)")
    e = measurements[best]
    print(f"[refine]   argmin ({e.get('stage')}): x {e['dx_m'] * 1e3:+.3f} mm, y {e['dy_m'] * 1e3:+.3f} mm, gamma "
          f"{math.degrees(e['dgamma_rad']):+.3f} deg in F_h of the aligned T_R_h: {e['value']:.3f}")


def main(argv=None) -> int:
    from trees._calibration_cli import main as calibration_main

    return calibration_main(argv, description=__doc__.splitlines()[0], name="refine_target", tag="refine",
                            add_params_args=add_params_args, params_from_args=params_from_args,
                            needs="taught", pose="T_R_h", made_by="trees/teach.py", step=_refine)


def _refine(cell, args, p: RefineParams, state, path) -> int:
    """The refinement on the ready cell: run it, report the grid, write T~_R_h to the state file."""
    from recordings import cell_state as cs
    from trees.teach import fmt_pose, obtained, run_procedure

    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, state.taught.T_R_h)
    root = build_tree(cell, p)
    print(f"[refine] phase 1: z-axis alignment; phase 2: grid of {p.n_x} x {p.n_y} x {p.n_gamma} = "
          f"{p.n_grid} poses in F_h (x, y in +-{p.xy_half_range_m * 1e3:g} mm, gamma in "
          f"+-{math.degrees(p.gamma_half_range_rad):g} deg)"
          + (f"; phase 3: fine grid of {p.fine_n_x} x {p.fine_n_y} x {p.fine_n_gamma} around its argmin"
             if p.fine_pass else "") + "; then move to the argmin of all")
    t0 = cell.clock.now()
    result, wall = run_procedure(root, cell, args)
    if not result.succeeded:
        print(f"[refine] FAILED: {result.failed_node}: {result.message}")
        return 1
    k = RefineKeys.with_prefix()
    bb = py_trees.blackboard.Blackboard
    T_ref, T_al, m, best = bb.get(k.result), bb.get(k.aligned), bb.get(k.measurements), bb.get(k.best)
    report_grid(m, best)
    state.set_refined(T_ref, T_al, m, best, obtained(PROCEDURE, p, args, cell.clock.now()))
    cs.save_state(state, path)
    d, a = frames.distance(state.taught.T_R_h, T_ref)
    print(f"[refine] wrench at T~_R_h: {bb.get(k.wrench)}")
    print(f"[refine] result: T~_R_h {fmt_pose(T_ref)} ({d * 1e3:.3f} mm, {math.degrees(a):.3f} deg from "
          f"T_R_h); cell time {cell.clock.now() - t0:.1f} s, wall {wall:.1f} s; written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
