"""The refinement of the taught target (Sec. IV-B1, Eq. 1) as a subtree: z-axis alignment, then the
min-wrench grid search around the aligned pose, optionally the project's wrench fit of the seated pose.

``refinement_subtree`` builds the procedure (not guarded, not checked) for any tree that refines a seated
pose, e.g. trees/refine_target.py and the per-grasp refinement of trees/collect_insert.py; its blackboard
keys (``RefineKeys``) are prefixed so that several can coexist. ``refine_target_tree`` is the guarded,
statically checked tree that trees/refine_target.py runs (and the sim calibration, behaviours/calibration.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import py_trees
from py_trees.common import Status

from drivers import frames
from drivers.protocol import Stiffness, WrenchLimit

from . import keys, params as bp
from .base import BadInput, Leaf, check_pose, check_wrench
from .gripper import CloseGripper, OpenGripper
from .guard_check import checked
from .guards import WrenchGuard, stop_wrench
from .motion import MoveTo
from .refine_fit import MIN_FIT_POINTS, fit_walls_xy, fit_yaw
from .retreat import guarded
from .sensing import SettleOrTimeout, WaitWrenchWithin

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

#: project: settling at a grid pose. In contact the wrench chatters, so the library's free-air tolerance is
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
    #: project, experimental, off by default: after the paper's grid, a finer grid around its argmin
    #: (5 x 5 in +-0.5 mm: half the paper's spacing; gamma kept at the argmin's, since a yaw within +-1 deg
    #: does not bring this part's corners to the walls).
    fine_pass: bool = False
    #: project: number of x values of the fine grid.
    fine_n_x: int = 5
    #: project: number of y values of the fine grid.
    fine_n_y: int = 5
    #: project: number of gamma values of the fine grid.
    fine_n_gamma: int = 1
    #: project: the fine grid's x and y span [-r, r] (m).
    fine_xy_half_range_m: float = GRID_XY_HALF_RANGE_M / 2
    #: project: the fine grid's gamma spans [-r, r] (rad).
    fine_gamma_half_range_rad: float = 0.0
    #: project: how T~_R_h is taken from the grid, "wrench-fit" or "argmin" (the paper's Eq (1)): wrench-fit
    #: takes x and y from the walls fitted to the lateral forces, gamma from the sign change of the mean torque
    #: about z (behaviours/refine_fit.py). What a fit cannot tell keeps the argmin; with the fine pass on, the
    #: fine grid is laid around the fit's pose and its own pick is final.
    centre_estimate: str = "wrench-fit"
    #: project: axis of F_h across the opening's long walls, x or y (USB-A: y, the shell's thin side), whose
    #: presses give the wrench fit's gamma. A part turned off the opening's yaw touches a long wall with one corner, up
    #: to half the shell's width from the axis; a short wall gives the torque little lever.
    yaw_wall_axis: str = "y"
    #: project: least force across the long walls of a pose the yaw fit uses (N); fewer than 4 such poses:
    #: every pose is used.
    yaw_wall_force_min_n: float = 2.0
    #: project: the x (y) wall fit uses the poses whose force along y (x) is under this (N). A press on the
    #: other axis' walls adds their friction (behaviours/refine_fit.fit_walls_xy).
    wall_fit_other_axis_max_n: float = 2.0
    #: project: with the fine grid, T~_R_h's x and y are the centre of the fine-grid poses whose
    #: |f| + |tau| is within this much (N + N·m) of the least (see PickArgmin); none: the argmin of Eq (1).
    centre_tolerance: Optional[float] = None
    #: project: guard (and reflex) of every grid move; the part is seated, up to ~2 mm and 2 deg off. At
    #: the static check's ceiling: the sim's contact wrench has one-cycle spikes near it.
    move_limit: WrenchLimit = WrenchLimit(force_n=30.0, torque_nm=3.0)
    #: project: after a grid move stopped on a force, wait up to this (s) for the wrench to fall within
    #: ``move_limit`` before backing off under that guard (it would trip on the stop wrench itself); a part
    #: still pressed beyond it is a fault.
    backoff_wait_s: float = 0.5
    #: project: Cartesian impedance of the back-off after a blocked grid move; none: the driver's stiff
    #: default. Compliant (the safe retreat's) so that a part the blocked move wedged, or turned in the grasp,
    #: is not pressed harder on the way back: the back-off ends where the contact lets it, and the next grid
    #: move starts from there.
    backoff_stiffness: Optional[Stiffness] = bp.RETREAT_STIFFNESS
    #: project: relieve a blocked grid pose whose wrench stays beyond ``move_limit`` for ``backoff_wait_s`` by
    #: letting go of the seated part (it stays in the receptacle), moving the open fingers to the grid's centre
    #: and closing them there at ``grasp_force_n``; False: such a pose is a fault. A grid offset can turn the
    #: part in the grasp and leave it squeezed between the walls and the pads, which neither a wait nor a
    #: back-off ends; letting go does.
    release_on_wedge: bool = True
    #: project: how many grid poses in a row may be relieved by a release and re-grasp. A pose that wedges right
    #: after a re-grasp tells that the re-grasp did not restore the grasp (the part, left leaning in the
    #: receptacle, turned between the closing pads): every further grid pose would press the turned part into the
    #: walls, so the refinement ends there, a fault, instead of measuring a grasp it no longer holds.
    max_consecutive_regrasps: int = 1
    #: paper: the grasp force (70 N), for the re-grasp.
    grasp_force_n: float = bp.GRASP_FORCE_N
    #: project: speed scale of the grid moves (sub-mm moves, acceleration-limited).
    speed_scale: float = 0.5
    #: project: measure each grid pose this far above the seated height (m, along -z of F_h); 0: the paper's
    #: seated measurement. Lifted, only the pads' torsional friction holds the part's rotation about the
    #: finger axis against the wall forces, and it turns in the grasp.
    measure_lift_m: float = 0.0
    #: project: Cartesian impedance of the grid moves; none: the driver's stiff default (what the paper's
    #: measurements used). A compliant one presses the walls less but does not avoid wedging.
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
        for k in ("n_x", "n_y", "n_gamma", "fine_n_x", "fine_n_y", "fine_n_gamma", "max_consecutive_regrasps"):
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


# --- leaves -------------------------------------------------------------------------------------------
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
    """The grid pose's move or settle was stopped on a force (the reflex or the guard), not by another fault:
    SUCCESS, the stop wrench written as this pose's wrench, marked not settled and blocked. Else FAILURE (a fault)."""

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


class RegraspAllowed(Leaf):
    """Before a release and re-grasp: SUCCESS unless the last ``max_consecutive`` grid poses measured were each
    relieved by one already (a wedge again right after a re-grasp: the grasp was not restored), FAILURE then."""

    def __init__(self, name: str, k: "RefineKeys", max_consecutive: int):
        super().__init__(name)
        self.k, self.max_consecutive = k, int(max_consecutive)
        self.reads(k.measurements)

    def step(self) -> Status:
        m = self.read(self.k.measurements)
        streak = 0
        for e in reversed(m):
            if not e.get("regrasped"):
                break
            streak += 1
        if streak >= self.max_consecutive:
            self.feedback_message = (f"wedged again after {streak} re-grasp(s) in a row: the re-grasp did not restore "
                                     "the grasp (the part turned between the pads); the refinement stops here")
            return Status.FAILURE
        self.feedback_message = f"{streak} re-grasp(s) in a row so far (at most {self.max_consecutive})"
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
    """T~_R_h from fits to the paper grid's wrenches (behaviours/refine_fit.py): x and y from the walls fitted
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


# --- the subtree builders -------------------------------------------------------------------------------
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
            RegraspAllowed("RegraspAllowed?", k, p.max_consecutive_regrasps),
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
    """LayOutGrid, then for each grid pose: next pose, move and settle under one guard (the part is in contact
    while the arm holds the pose too), record; then the argmin."""
    arm, clock = cell.arm, cell.clock
    move = MoveTo("MoveToGridPose", arm, p.move_limit, target_key=k.goal, speed_scale=p.speed_scale,
                  stiffness=p.stiffness)
    settle = SettleOrTimeout("WaitWrenchSettled", arm, clock, settle=p.settle, key=k.wrench, flag_key=k.settled)
    guard = WrenchGuard("GridPoseGuard", py_trees.composites.Sequence("MoveAndSettle", memory=True,
                                                                      children=[move, settle]), arm, p.move_limit)
    back = MoveTo("MoveBackToLastGridPose", arm, p.move_limit, target_key=k.last_pose, speed_scale=p.speed_scale,
                  stiffness=p.backoff_stiffness)
    grid_pose = py_trees.composites.Sequence("GridPose", memory=True, children=[
        NextGridPose("NextGridPose", k, p.measure_lift_m),
        py_trees.composites.Selector("MeasureOrBlocked", memory=True, children=[
            guard,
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


def refine_target_tree(cell, params: Optional[RefineParams] = None,
                       rkeys: Optional[RefineKeys] = None) -> py_trees.behaviour.Behaviour:
    """The guarded refinement for ``cell`` (reads T_R_h from ``rkeys.start``, default /vt/target/T_R_h),
    statically checked: RefineTarget (Selector: guarded()) over RefineTargetProcedure."""
    p = params or RefineParams()
    procedure = refinement_subtree(cell, p, rkeys=rkeys)
    root = guarded(procedure, cell.arm, cell.clock, p.safety.retreat, name="RefineTarget")
    return checked(root, p.safety.max_guard_limit)
