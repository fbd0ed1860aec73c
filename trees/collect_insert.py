"""Collect the insertion set (paper Sec. IV-B-3): wrist images at poses above the target, per grasp.

Grasps: the paper's 5 x 5 x 5 grid (125) of offsets (x, z, beta) in F_G over x in [-3, 3] mm, z in
[-8, -2] mm, beta in [-pi/15, pi/15]; the run visits them in a seeded shuffle (``numpy.random.
default_rng(seed).permutation``), and ``--grasps N`` takes the first N of that order. ``grasp_id`` is
the grasp's index in the grid (x slowest, beta fastest), ``grasp_order`` its place in the run.

Start: the part is seated in the receptacle and held (the calibration left it so; on the simulated cell a
fresh process has the part in hand above the receptacle, and the simulated operator re-seats it with
``arm.teach()``; on hardware, ``--seat none``: the operator makes sure the part sits in the receptacle,
held by the gripper at about T~_R_h -- also before a ``--resume`` --, since the first motion is a guarded
move to T~_R_h).
Then per grasp ``g`` (grasp_order k):

1. re-grasp the seated part at ``T~_R_h @ grasp_offset(g)``: open, move out along -z of F_G, over to the
   new grasp pose raised by the same distance, in, close at 70 N (each motion guarded);
2. the target of this grasp ``T~_R_h(g)`` by ``--refine``:
   ``per-grasp`` (the paper's ZAWFG): the min-wrench grid search of Eq. (1) (``trees/refine_target.py``'s
   ``refinement_subtree``, without a second z-axis alignment: for beta != 0 the gripper is tilted *on
   purpose*) on this grasp: the grid moves the seated part by (x, y, gamma) in F_h of T~_R_h, the
   gripper following at ``candidate @ grasp_offset(g)`` (the subtree's moves get that converter), and
   T~_R_h(g) = argmin @ grasp_offset(g). (``refine_grid_frame = "gripper"`` lays the grid in the gripper
   frame at T~_R_h @ grasp_offset(g) instead; there, for beta != 0, an x step pushes the seated part
   along the insertion axis by sin(beta) of it. On the sim, with the paper's 5 x 5 x 4 grid over +-1 mm,
   both frames tripped the refinement's 25 N guard at the grasp (0, -6.5 mm, pi/15));
   ``once`` (ZAWF): ``T~_R_h @ grasp_offset(g)`` with T~_R_h from the single refinement;
   ``none`` (ZA): ``z_axis_aligned(T_R_h) @ grasp_offset(g)``, the taught pose only z-axis aligned;
3. ``T_unplug(g)`` = ``T~_R_h(g)`` raised by ``z_min`` plus ``unplug_margin_m`` (project: 1 mm, find_zmin's
   default step; 0 is the paper's T_unplug) straight up (+z of F_R); the part is unplugged by lifting it
   straight up from where it sits (the re-grasp pose) to the highest sample layer. The margin: z_min is
   the first 1 mm step at which a 1 mm probe moves freely, and a tip still inside the opening can pass
   that probe (sim, wall-fit cell state: z_min 11 mm, the tip about 0.5 mm inside the 11.5 mm shell),
   while the lowest layer's poses go 5 mm sideways (there they met the face at 10 N);
4. the poses: 5 x 5 x 5 translations in F_R relative to T_unplug(g), x, y in [-5, 5] mm, and the paper's
   z in [-5, 0] mm, which this code reads as **0 to 5 mm above T_unplug(g)**: the paper counts z toward
   the board as positive (like z of F_G, which points down), and a pose below T_unplug would push the part
   back into the receptacle's face. At each translation one sample without rotation and two with a
   rotation about the gripper's y axis (about the TCP) drawn from (h/5 mm) U[-pi/15, 0] and
   (h/5 mm) U[0, pi/15], h the height above T_unplug (the paper's |z|): 375 poses per grasp.
   ``--poses-per-grasp N`` keeps ceil(N/3) translations, the first of a seeded shuffle, and the first N
   of their poses. Visiting order: layer by layer from the highest to the lowest, a serpentine in each
   layer, the three samples of a translation in a row; each move goes across at the higher of its two
   heights and then straight down, so no path runs below its end points; a rotated pose is only ever
   reached from a pose at least as high, and the rotation allowed shrinks as the arm comes down (it is 0
   on the lowest layer): the arm never sweeps low across the receptacle while rotated. Every move is
   guarded.
5. each sample: the wrist image, the measured T_R_G, the gripper's ``gripper_in_h(T~_R_h, T_R_G)``
   (beta, x, y; F_h = the reference refined target T~_R_h of the calibration) and the height z_h, the
   label action back to T_unplug(g) in F_R (pi_vis's pose input is minus the label: the gripper relative
   to its goal, what the execution tree's QueryPiVis feeds it, ``behaviours.policies.gripper_from_goal``)
   (``dx_m``, ``dy_m``: target minus measured translation in F_R; ``dbeta_rad``: target minus measured
   rotation about the gripper's y axis, both measured as the beta of ``gripper_in_h``), the grasp index,
   its place in the run, the grasp (x, z, beta), T_unplug(g) and the commanded offset;
6. after the last pose: move to T_unplug(g), descend to T~_R_h(g) (guarded at the paper's 15 N; reaching
   it, within ``reached_tolerance_m`` = 1 mm along the insertion axis, is a successful re-insertion, also
   when the reflex stopped the descent there -- a part that slipped up in the grasp bottoms out early --;
   the reflex or the guard stopping it further up, on the face or jammed, is a failure), open: the part is
   reset in the receptacle.

A failed re-insertion is logged in the store's rejected log (``writer.reject`` with the reason and the
grasp) and ends the run, as in the paper's ablation (Sec. VI-A, Table II): the number of successful
re-insertions before the first failure is the ZA / ZAWF / ZAWFG figure; it is printed, kept in the
store's insertion log and, at the end, in the store's root attribute ``insertions``.

Calibration (``--calibration``): ``state`` takes T_R_h, T~_R_h and z_min from the cell state file
(``recordings.cell_state``; written by trees/teach.py, refine_target.py and find_zmin.py) and fails with
exit 2 naming what is missing; ``run`` runs those three procedures first, as subtrees of this tree, and
writes their results to the state file; ``auto`` (default) uses the state file when it holds all three for
this driver (and, on the sim, this seed), else runs them. On ``--resume`` the calibration stored in the
dataset's metadata is used, so every label of the store keeps one meaning.

Resume (``--resume``): samples are appended in a fixed order (grasp_order k, pose j), and each finished
re-insertion is logged (``insertions.json`` in the store folder, written atomically). The run continues at
k = the number of logged re-insertions, j = the samples stored beyond k full grasps: after a SIGKILL at
most the sample in flight is lost and none is duplicated. A grasp interrupted mid-way is set up again --
re-grasp and, with per-grasp, refine -- before its remaining poses are visited (its earlier samples keep
the target of the earlier refinement: on the simulated cell that refinement is deterministic, on hardware
it may differ by a grid step; the T_unplug stored per sample says which target each label refers to).
A store whose log ends in a failed re-insertion is not resumed (the ablation ended there).

Tree (checked when built; every motion under a WrenchGuard; the procedure under guarded()):

    CollectInsert (Sequence)
      GuardedInsertCollection (Selector: guarded())
        InsertCollection (Sequence)
          Calibrate: Teach, RefineTargetProcedure, FindZminProcedure, CalibrationFromBlackboard  (run)
            | [SeatByOperator], SetCalibration                                             (state, resume)
          OpenStore
          StartGuard -> MoveToRefinedTarget         (the seated part, held, at T~_R_h)
          GraspLoop (until --grasps are done)
            Grasp (Sequence)
              NextGrasp                              k, g, first pose j (from the store and the log)
              Regrasp: OpenGripper, OutGuard -> MoveOut, OverGuard -> MoveOver, TareWrench,
                       NearGuard -> MoveNear, InGuard -> MoveIn (slow), CloseGripper (70 N, must hold)
              GraspTarget: [SetRefineStart, RefineTargetProcedure (per grasp)], SetGraspTarget
              UnplugGuard -> Unplug                  straight up (+z of F_R) to the highest layer
              PoseLoop (until this grasp's poses are stored)
                Pose: NextPose, AcrossGuard -> MoveAcross (at the higher height), PoseGuard -> MoveToPose
                      (straight down), ReadCamera, StoreSample
              AboveGuard -> MoveOverUnplug, UnplugHeightGuard -> MoveToUnplug
              Reinsert (Selector): [DescendOrStop: ReinsertGuard -> DescendToTarget | DescentStopped,
                                    ReachedTarget (TCP within 1 mm of T~_R_h(g) along the axis)]
                                   | RecordFailedReinsertion (FAILURE: ends the run)
              OpenGripper (reset), RecordReinsertion
          OpenAtEnd, LeaveGuard -> LeaveSeatedPart
        OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

Run: ``python trees/collect_insert.py [--refine per-grasp|once|none] [--grasps N] [--poses-per-grasp N]
[--seed S] [--out DIR] [--resume]``; exit 0 when the collection is complete, 1 when it failed (a failed
re-insertion, a guard trip, ...; the store keeps what was stored), 2 on bad usage or a bad state file.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import py_trees
from py_trees.common import Status

from behaviours import keys, params as bp
from behaviours.base import BadInput, Leaf, check_image, check_pose
from behaviours.gripper import CloseGripper, OpenGripper
from behaviours.composites import RepeatUntilDone
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy, MoveTo
from behaviours.policies import gripper_in_h
from behaviours.retreat import guarded
from behaviours.sensing import ReadCamera, TareWrench, WaitWrenchSettled
from behaviours.teach import Teach
from drivers import frames
from drivers.protocol import Frame, WrenchLimit
from recordings.cell_state import write_json_atomic
from trees._collection import (Monitor, add_param_args, add_run_args, add_store_args, make_cell, param_values,
                               parse, print_summary, refuse_other_settings, run_monitored)
from trees.find_zmin import ZminKeys, ZminParams, zmin_subtree
from trees.refine_target import RefineKeys, RefineParams, refinement_subtree, z_axis_aligned

PROCEDURE = "trees/collect_insert.py"
#: Default store location (relative to the working directory).
DEFAULT_OUT = "recordings/insert"
#: The dataset kind in the store's attributes.
KIND = "insert"
#: The insertion log in the store folder (one entry per finished re-insertion; atomic JSON).
INSERTION_LOG = "insertions.json"
#: Reason logged (rejected log) for a failed re-insertion.
REJECT_REINSERTION = "re-insertion failed"
REFINE_MODES = ("per-grasp", "once", "none")
#: The simulated cell's grasp when the operator teaches (``--sim-initial-grasp``): the reference grasp,
#: fingertips at the housing's bottom edge, where the paper's grasp z range ([-8, -2] mm, up the housing)
#: starts (as trees/collect_align.py; the sim's default scenario grasps at z = -5 mm).
SIM_TEACH_GRASP = (0.0, 0.0, 0.0)
#: The paper's names of the three modes (Sec. VI-A).
PAPER_NAMES = {"per-grasp": "ZAWFG", "once": "ZAWF", "none": "ZA"}

# blackboard keys of this procedure
K = "/vt/insert"
KEY_CALIBRATION = f"{K}/calibration"  # Calibration
KEY_GRASP = f"{K}/grasp"  # GraspInFlight
KEY_POSE = f"{K}/pose"  # PoseInFlight
KEY_REFINE_PREFIX = f"{K}/refine"


@dataclass(frozen=True)
class InsertParams:
    """Every number of the insertion collection. Paper values cite Sec. IV-B-3; *project* values are ours."""

    #: paper: 125 grasps (5 x 5 x 5 grid); the run takes the first ``grasps`` of a seeded shuffle.
    grasps: int = 125
    #: paper: 375 poses per grasp (125 translations x 3 rotations).
    poses_per_grasp: int = 375
    #: paper: grid levels of the grasp (x, z, beta): 5 each.
    grasp_levels: tuple = (5, 5, 5)
    #: paper (same ranges as Sec. IV-B-2): grasp x in F_G, [-3, 3] mm (m).
    grasp_x_range_m: tuple = (-0.003, 0.003)
    #: paper: grasp z in F_G, [-8, -2] mm (m); z < 0 is away from the plug's tip.
    grasp_z_range_m: tuple = (-0.008, -0.002)
    #: paper: grasp beta about y of F_G, [-pi/15, pi/15] (rad).
    grasp_beta_range_rad: tuple = (-math.pi / 15, math.pi / 15)
    #: project: T_unplug(g) is T~_R_h(g) raised by z_min plus this (m; 1 mm, find_zmin's default step; 0 is
    #: the paper's), so that the lowest layer's 5 mm lateral moves start with the tip out of the receptacle
    #: (see the module doc). Stores from before this field were collected with 0 and resume as such.
    unplug_margin_m: float = 0.001
    #: paper: translation levels (x, y, z) around T_unplug: 5 each.
    translation_levels: tuple = (5, 5, 5)
    #: paper: x in F_R relative to T_unplug(g), [-5, 5] mm (m).
    x_range_m: tuple = (-0.005, 0.005)
    #: paper: y in F_R relative to T_unplug(g), [-5, 5] mm (m).
    y_range_m: tuple = (-0.005, 0.005)
    #: paper: z in [-5, 0] mm, read here as a height of 0 to 5 mm above T_unplug(g) (see the module doc).
    height_range_m: tuple = (0.0, 0.005)
    #: paper: rotation about the gripper's y axis of the two rotated samples, scaled by height / max height:
    #: (h / 5 mm) U[-pi/15, 0] and (h / 5 mm) U[0, pi/15] (rad).
    rotation_range_rad: tuple = (-math.pi / 15, math.pi / 15)
    #: paper (Table II): how the target of each grasp is found: per-grasp (ZAWFG), once (ZAWF), none (ZA).
    refine: str = "per-grasp"
    #: paper (Sec. IV-B-1): the per-grasp refinement's grid (5 x 5 x 4 over +-1 mm, +-1 deg); no second
    #: z-axis alignment (the grasp pose is aligned by construction).
    refine_params: RefineParams = field(default_factory=lambda: RefineParams(z_align=False))
    #: project: the frame the per-grasp grid is laid in. ``F_h`` (default): the grid moves the seated *part*
    #: by (x, y, gamma) in F_h of T~_R_h, the gripper following at ``candidate @ grasp_offset(g)`` (the
    #: paper: "x, y, gamma are in F_h"); ``gripper``: the grid in the gripper frame at T~_R_h @ grasp_offset(g)
    #: (what refinement_subtree does on its own), where for beta != 0 an x step of 1 mm pushes the seated
    #: part 0.21 mm along the insertion axis (sim, paper grid, beta = pi/15: the reflex tripped at 28 N; the
    #: F_h grid tripped too, at 26 N: the +-1 mm grid pushes the part 0.75 mm past the clearance either way).
    refine_grid_frame: str = "F_h"
    #: paper (Sec. IV-B): the gripper closes at 70 N.
    grasp_force_n: float = bp.GRASP_FORCE_N
    #: project: opening of the fingers for a re-grasp (m).
    open_width_m: float = bp.OPEN_WIDTH_M
    #: project: how far the open gripper backs out along -z of F_G before moving over (m).
    retract_m: float = 0.010
    #: project: speed scale of the free motions (out, over, sample poses), in (0, 1].
    move_speed_scale: float = 1.0
    #: project: speed scale of the straight-down leg onto a sample pose (each move goes across at the
    #: higher of the two heights, then down), in (0, 1].
    descent_speed_scale: float = 0.1
    #: project: speed scale of the motion in onto the grasp (to ``contact_zone_m`` above it) and of the
    #: unplug, in (0, 1] ...
    approach_speed_scale: float = 0.5
    #: ... and of the re-grasp's last ``contact_zone_m`` (m), slow: at the corner of the grasp range
    #: (z = -2 mm, |beta| = pi/15) the tilted fingertips pass just above the receptacle's rim, and the
    #: fast approach's overshoot met it (20 N on the 10 N guard, seed 10, third grasp); as in
    #: trees/collect_align.py.
    contact_zone_m: float = 0.002
    contact_speed_scale: float = 0.1
    #: project: guard (and reflex) of the free motions: nothing should touch (N, N·m).
    free_motion_force_n: float = 10.0
    free_motion_torque_nm: float = 1.0
    #: project: guard of the unplug (the part slides out of the receptacle, friction) and of the move
    #: from the seated pose to T~_R_h at the start (N, N·m).
    unplug_force_n: float = 20.0
    unplug_torque_nm: float = 2.0
    #: paper (Algorithm 1, line 13): the re-insertion stops at 15 N; 1.5 N·m (project).
    reinsert_force_n: float = bp.INSERTION_FORCE_LIMIT_N
    reinsert_torque_nm: float = 1.5
    #: project: speed scale of the re-insertion descent, in (0, 1].
    reinsert_speed_scale: float = 0.1
    #: project: the re-insertion reached T~_R_h(g) when the TCP ends within this along the insertion axis (m).
    #: A miss or a jam stops the 11.5 mm plug millimetres short (usually by the reflex); a part that slipped
    #: in the grasp while seated (sim: up to 0.7 mm at the z = -8 mm grasps) seats with the TCP that much off.
    reached_tolerance_m: float = 0.001
    #: project: guard of the teach hold in the in-tree calibration (the operator's push leaves a few N).
    teach_hold_limit: WrenchLimit = WrenchLimit(force_n=20.0, torque_nm=2.0)
    #: paper (Sec. IV-B-1) grids of the in-tree calibration (``--calibration run``).
    calibration_refine: RefineParams = field(default_factory=RefineParams)
    calibration_zmin: ZminParams = field(default_factory=ZminParams)
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def validated(self) -> "InsertParams":
        """Self, or ValueError naming the bad field."""
        if int(self.grasps) < 1 or int(self.grasps) > self.n_grid_grasps:
            raise ValueError(f"grasps: must be in [1, {self.n_grid_grasps}], got {self.grasps!r}")
        if int(self.poses_per_grasp) < 1 or int(self.poses_per_grasp) > 3 * self.n_translations:
            raise ValueError(f"poses_per_grasp: must be in [1, {3 * self.n_translations}], got {self.poses_per_grasp!r}")
        if self.refine not in REFINE_MODES:
            raise ValueError(f"refine: expected one of {REFINE_MODES}, got {self.refine!r}")
        if self.refine_grid_frame not in ("F_h", "gripper"):
            raise ValueError(f"refine_grid_frame: expected F_h or gripper, got {self.refine_grid_frame!r}")
        for name in ("grasp_levels", "translation_levels"):
            v = getattr(self, name)
            if len(v) != 3 or any(int(n) < 1 for n in v):
                raise ValueError(f"{name}: expected three positive counts, got {v!r}")
        for name in ("grasp_x_range_m", "grasp_z_range_m", "grasp_beta_range_rad", "x_range_m", "y_range_m",
                     "height_range_m", "rotation_range_rad"):
            _range(getattr(self, name), name)
        _check_unplug_margin(self.unplug_margin_m)
        if self.height_range_m[0] < 0:
            raise ValueError(f"height_range_m: heights below T_unplug would collide, got {self.height_range_m}")
        lo, hi = self.rotation_range_rad
        if not lo <= 0 <= hi:
            raise ValueError(f"rotation_range_rad: expected lo <= 0 <= hi, got {self.rotation_range_rad}")
        for name in ("grasp_force_n", "open_width_m", "retract_m", "free_motion_force_n", "free_motion_torque_nm",
                     "unplug_force_n", "unplug_torque_nm", "reinsert_force_n", "reinsert_torque_nm",
                     "reached_tolerance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        if not (0 <= self.contact_zone_m < self.retract_m):
            raise ValueError(f"contact_zone_m: must be in [0, retract_m), got {self.contact_zone_m!r}")
        for name in ("move_speed_scale", "descent_speed_scale", "approach_speed_scale", "contact_speed_scale",
                     "reinsert_speed_scale"):
            v = getattr(self, name)
            if not (0 < v <= 1):
                raise ValueError(f"{name}: must be in (0, 1], got {v!r}")
        return self

    @property
    def n_grid_grasps(self) -> int:
        return int(np.prod([int(n) for n in self.grasp_levels]))

    @property
    def n_translations(self) -> int:
        return int(np.prod([int(n) for n in self.translation_levels]))

    @property
    def total_samples(self) -> int:
        return int(self.grasps) * int(self.poses_per_grasp)

    def to_json(self) -> dict:
        """Every parameter as JSON (the store's metadata), except ``grasps``: a resume may extend the run."""
        out = _jsonable(self)
        out.pop("grasps")
        return out


def _range(r, name: str) -> tuple:
    try:
        lo, hi = (float(v) for v in r)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (lo, hi), got {r!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"{name}: expected finite lo <= hi, got ({lo}, {hi})")
    return lo, hi


def _levels(r, n: int) -> np.ndarray:
    lo, hi = r
    return np.array([(lo + hi) / 2]) if int(n) == 1 else np.linspace(lo, hi, int(n))


def _jsonable(v):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (tuple, list)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return repr(v)


# --- the plan: grasps and poses, functions of (seed, parameters) only -------------------------------------
def grasp_grid(p: InsertParams) -> list:
    """The grid of grasps (x_m, z_m, beta_rad) in F_G; index = grasp_id (x slowest, beta fastest)."""
    xs = _levels(p.grasp_x_range_m, p.grasp_levels[0])
    zs = _levels(p.grasp_z_range_m, p.grasp_levels[1])
    bs = _levels(p.grasp_beta_range_rad, p.grasp_levels[2])
    return [(float(x), float(z), float(b)) for x in xs for z in zs for b in bs]


def grasp_order(seed: int, p: InsertParams) -> list:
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


def pose_plan(seed: int, grasp_id: int, p: InsertParams) -> list:
    """The ``poses_per_grasp`` poses of grasp ``grasp_id`` in visiting order (see the module docstring).

    Translations: the grid of ``translation_levels`` over x, y (F_R) and the height; with fewer than all
    poses, the first ceil(N / 3) of a seeded shuffle. Ordered from the highest layer to the lowest, a
    serpentine in each layer; per translation: no rotation, then (h / h_max) U[lo, 0], then (h / h_max) U[0, hi].
    """
    xs = _levels(p.x_range_m, p.translation_levels[0])
    ys = _levels(p.y_range_m, p.translation_levels[1])
    hs = _levels(p.height_range_m, p.translation_levels[2])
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


# --- calibration ------------------------------------------------------------------------------------------
@dataclass
class Calibration:
    """What the collection needs from the calibration: taught T_R_h, refined T~_R_h (F_R), z_min (m)."""

    T_R_h: np.ndarray
    T_R_h_refined: np.ndarray
    z_min_m: float
    source: str = "state"

    def to_json(self) -> dict:
        return {"T_R_h": np.asarray(self.T_R_h, float).tolist(),
                "T_R_h_refined": np.asarray(self.T_R_h_refined, float).tolist(),
                "z_min_m": float(self.z_min_m), "source": self.source,
                "frames": "T_R_h, T_R_h_refined: F_R <- F_h (gripper pose with the part seated, row-major "
                          "4x4, m); z_min_m: find_zmin's minimum unplug height along -z of F_G from "
                          "T_R_h_refined (m); T_unplug adds parameters.unplug_margin_m"}

    @staticmethod
    def from_json(d: dict) -> "Calibration":
        return Calibration(np.asarray(d["T_R_h"], float), np.asarray(d["T_R_h_refined"], float),
                           float(d["z_min_m"]), str(d.get("source", "stored")))


def state_teach_grasp(state) -> tuple:
    """The sim grasp the state's T_R_h was taught at: ``sim_initial_grasp`` in the teach's recorded parameters
    (trees/execute_insert.py's calibrate_sim and this tree's in-tree calibration record it), else the sim
    scenario's default grasp (trees/teach.py on a default cell)."""
    par = state.taught.obtained.parameters if state.taught is not None else {}
    g = par.get("sim_initial_grasp") if isinstance(par, dict) else None
    if g is not None and len(g) == 3:
        return tuple(float(v) for v in g)
    from drivers.sim.scenario import Scenario

    return tuple(float(v) for v in Scenario().initial_grasp)


def calibration_from_state(state, *, driver: str, seed: Optional[int] = None,
                           sim_initial_grasp: Optional[tuple] = None) -> Calibration:
    """The calibration of a ``recordings.cell_state.CellState``, or ValueError saying what is missing or
    does not fit this run (another driver; on the sim, a target taught at another grasp than the one the
    part is held at now). A sim state from another seed is accepted: the receptacle is the scenario's, the
    same for every seed (only the simulated operator's error and the sensor noise differ)."""
    missing = [n for n, v in (("taught T_R_h (trees/teach.py)", state.taught),
                              ("refined T~_R_h (trees/refine_target.py)", state.refined),
                              ("z_min (trees/find_zmin.py)", state.z_min)) if v is None]
    if missing:
        raise ValueError("the cell state file lacks " + ", ".join(missing))
    for name, entry in (("T_R_h", state.taught), ("T~_R_h", state.refined), ("z_min", state.z_min)):
        o = entry.obtained
        if o.driver != driver:
            raise ValueError(f"{name} was obtained with --driver {o.driver}, not {driver}")
    if driver == "sim" and sim_initial_grasp is not None:
        taught_at = state_teach_grasp(state)
        if not np.allclose(taught_at, sim_initial_grasp, atol=1e-9):
            raise ValueError(f"T_R_h was taught at the sim grasp {taught_at}, but this run holds the part at "
                             f"{tuple(sim_initial_grasp)}: pass --sim-initial-grasp {' '.join(map(repr, taught_at))}")
    return Calibration(state.taught.T_R_h, state.refined.T_R_h, float(state.z_min.z_min_m), "state")


# --- stores -----------------------------------------------------------------------------------------------
class MemoryStore:
    """The store's interface kept in memory (dry runs on the fake cell, tests): samples, rejects, insertions."""

    def __init__(self):
        self.samples: list = []
        self.rejected: list = []
        self.insertions: list = []
        self.metadata: Optional[dict] = None
        self.stored_calibration: Optional[Calibration] = None

    def open(self, metadata: dict) -> None:
        self.metadata = metadata

    def append(self, sample: dict) -> int:
        self.samples.append({k: np.array(v, copy=True) for k, v in sample.items()})
        return len(self.samples) - 1

    def reject(self, reason: str, record: Optional[dict] = None) -> int:
        self.rejected.append({"reason": reason, "record": dict(record or {})})
        return len(self.rejected) - 1

    def log_insertion(self, entry: dict) -> None:
        self.insertions.append(dict(entry))

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def n_rejected(self) -> int:
        return len(self.rejected)

    def close(self, summary: Optional[dict] = None) -> None:
        if summary is not None and self.metadata is not None:
            self.metadata = dict(self.metadata, insertions=summary)


#: frames.T_R_unplug of the stores written before InsertParams.unplug_margin_m (they raised T_unplug by z_min).
_T_R_UNPLUG_BEFORE_MARGIN = "T~_R_h(g) translated by +z_min along z of F_R"


def _as_current(stored: dict) -> dict:
    """Stored metadata as this code writes it: a store from before ``unplug_margin_m`` reads as margin 0."""
    params = stored.get("parameters") or {}
    if "unplug_margin_m" in params or stored.get("frames", {}).get("T_R_unplug") != _T_R_UNPLUG_BEFORE_MARGIN:
        return stored
    frames_doc = dict(stored["frames"], T_R_unplug=collection_frames_doc()["T_R_unplug"])
    return dict(stored, parameters=dict(params, unplug_margin_m=0.0), frames=frames_doc)


class ZarrStore:
    """A ``recordings.DatasetWriter`` (kind ``insert``) plus the insertion log next to it.

    With ``resume`` the existing store's calibration is read back first (``stored_calibration``) so the
    resumed run uses the very same targets; the writer refuses to resume if other metadata differs.
    """

    def __init__(self, path, spec: dict, *, resume: bool):
        from recordings import open_dataset

        self.path, self.spec, self.resume = Path(path), spec, resume
        self.writer = None
        self.stored_calibration: Optional[Calibration] = None
        self.stored_metadata: Optional[dict] = None
        self.insertions: list = []
        self._counts = (0, 0)
        if (self.path / "zarr.json").exists():
            if not resume:
                raise FileExistsError(f"{self.path}: a dataset exists; pass --resume to continue it or "
                                      "choose another --out")
            ds = open_dataset(self.path)
            if ds.kind != KIND:
                raise ValueError(f"{self.path}: a {ds.kind!r} dataset, not {KIND!r}")
            self.stored_metadata = ds.metadata
            self.stored_calibration = Calibration.from_json(ds.metadata["calibration"])
            self.stored_calibration.source = "stored"
            self._counts = (len(ds), ds.attrs.get("rejected_committed", 0))
            log = self.path / INSERTION_LOG
            if log.exists():
                self.insertions = list(json.loads(log.read_text(encoding="utf-8"))["entries"])
        elif resume:
            raise FileNotFoundError(f"{self.path}: no dataset to resume")

    def differences(self, metadata: dict) -> list:
        """Where ``metadata`` differs from the stored one (calibration aside): dotted names; [] when resumable."""
        if self.stored_metadata is None:
            return []
        from recordings import metadata_differences

        return metadata_differences(_as_current(self.stored_metadata),
                                    dict(metadata, calibration=self.stored_metadata["calibration"]))

    def open(self, metadata: dict) -> None:
        from recordings import DatasetWriter

        if self.stored_metadata is not None:
            metadata = dict(metadata, calibration=self.stored_metadata["calibration"])
        self.writer = DatasetWriter(self.path, self.spec, metadata, kind=KIND, resume=self.resume)

    def append(self, sample: dict) -> int:
        return self.writer.append(sample)

    def reject(self, reason: str, record: Optional[dict] = None) -> int:
        return self.writer.reject(reason, record)

    def log_insertion(self, entry: dict) -> None:
        """Append one finished re-insertion to the log (atomic replace of the whole file)."""
        self.insertions.append(_jsonable(entry))
        write_json_atomic(self.path / INSERTION_LOG, {"format": "vtinsert.insertion_log", "entries": self.insertions})

    def __len__(self) -> int:
        return len(self.writer) if self.writer is not None else self._counts[0]

    @property
    def n_rejected(self) -> int:
        return self.writer.n_rejected if self.writer is not None else self._counts[1]

    def close(self, summary: Optional[dict] = None) -> None:
        """Close the writer; then, with ``summary``, write it to the store's root attribute ``insertions``."""
        if self.writer is None:
            return
        self._counts = (len(self.writer), self.writer.n_rejected)
        self.writer.close()
        self.writer = None
        if summary is not None:
            import zarr

            zarr.open_group(self.path, mode="r+").attrs.update({"insertions": _jsonable(summary)})


def insert_arrays(cell) -> dict:
    """The arrays of the insertion set for this cell's camera: ``recordings.specs.insert_spec`` plus the
    grasp, the run order, the target and the commanded offset of each sample."""
    from recordings.specs import ArraySpec, insert_spec

    k = getattr(cell.camera, "intrinsics", None)
    hw = (k.height, k.width) if k is not None else (480, 640)
    spec = dict(insert_spec(hw))
    ref = "F_h = T~_R_h of the calibration (the reference refined target; what QueryPiVis uses)"
    spec["x_h_m"] = ArraySpec((), "float64", "m", ref, "gripper x in F_h (input of pi_vis)")
    spec["y_h_m"] = ArraySpec((), "float64", "m", ref, "gripper y in F_h (input of pi_vis)")
    spec["z_h_m"] = ArraySpec((), "float64", "m", ref, "gripper z in F_h (negative: above the target)")
    spec["beta_h_rad"] = ArraySpec((), "float64", "rad", ref, "gripper rotation about y in F_h (input of pi_vis)")
    spec["dx_m"] = ArraySpec((), "float64", "m", "F_R", "label: T_unplug(g) minus measured TCP, x")
    spec["dy_m"] = ArraySpec((), "float64", "m", "F_R", "label: T_unplug(g) minus measured TCP, y")
    spec["dbeta_rad"] = ArraySpec((), "float64", "rad", "about y of F_G",
                                  "label: beta_h of T_unplug(g) minus beta_h of the measured TCP")
    spec["grasp_id"] = ArraySpec((), "int64", "1", "-", "grasp index in the 5 x 5 x 5 grid (grasp_grid)")
    spec["grasp_order"] = ArraySpec((), "int64", "1", "-", "place of the grasp in this run (0 first)")
    spec["pose_index"] = ArraySpec((), "int64", "1", "-", "place of the pose in the grasp's visiting order")
    spec["grasp_xzb"] = ArraySpec((3,), "float64", "m, m, rad", "F_G", "the grasp (x, z, beta) offset from F_h")
    spec["T_R_unplug"] = ArraySpec((4, 4), "float64", "m", "F_R <- F_G", "T_unplug(g): the label's target")
    spec["offset_cmd"] = ArraySpec((4,), "float64", "m, m, m, rad", "F_R (x, y, height), F_G (rotation about y)",
                                   "commanded offset from T_unplug(g): x, y, height above, rotation")
    return spec


def collection_metadata(cell, p: InsertParams, *, seed: int, calibration: Calibration) -> dict:
    """What the store records besides the data: cell and scenario, camera, parameters, seeds, frames, units."""
    info = dict(getattr(cell, "info", {}) or {})
    cam = cell.camera
    k = getattr(cam, "intrinsics", None)
    return {
        "procedure": "collect_insert (paper Sec. IV-B-3)",
        "refine": p.refine, "paper_name": PAPER_NAMES[p.refine],
        "cell": {"name": getattr(cell, "name", "cell"), "driver": type(cell.arm).__module__,
                 "seed": info.get("seed"), "scenario": _jsonable(info.get("scenario")),
                 "config": _jsonable(info.get("config"))},
        "camera": {"class": type(cam).__name__, "intrinsics": _jsonable(dataclasses.asdict(k)) if k else None,
                   "T_G_C": _jsonable(getattr(cam, "T_G_C", None))},
        "gripper": {"class": type(cell.gripper).__name__, "grasp_force_n": float(p.grasp_force_n)},
        "parameters": p.to_json(),
        "seeds": {"collection": int(seed), "cell": info.get("seed"),
                  "grasp_order": "numpy.random.default_rng([seed, 0x6A5]).permutation(n_grid_grasps)",
                  "translations": "numpy.random.default_rng([seed, 0x705E, grasp_id]).permutation (subset)",
                  "rotations": "numpy.random.default_rng([seed, 0x207, grasp_id, translation]).random(2)"},
        "calibration": calibration.to_json(),
        "frames": collection_frames_doc(),
        "units": {"length": "m", "angle": "rad", "force": "N", "torque": "N·m", "image": "uint8 RGB"},
    }


def collection_frames_doc() -> dict:
    """The frames and meaning of every array of the store (its metadata's ``frames``)."""
    return {
        "T_R_G": "measured TCP pose in F_R when the image was taken",
        "x_h_m, y_h_m, beta_h_rad": "behaviours.policies.gripper_in_h(T~_R_h, T_R_G): pi_vis's pose input, "
                                    "F_h = calibration.T_R_h_refined",
        "z_h_m": "z of inv(T~_R_h) @ T_R_G (z of F_h points into the receptacle: negative is above)",
        "dx_m, dy_m, dbeta_rad": "label: action from T_R_G back to T_R_unplug (translation in F_R; rotation "
                                 "about y of F_G as the difference of beta_h)",
        "T_R_unplug": "T~_R_h(g) translated by z_min + unplug_margin_m along +z of F_R",
        "grasp_xzb": "grasp offset: T_R_G at the grasp = T~_R_h @ frames.grasp_offset(x, z, beta)",
        "offset_cmd": "commanded pose = translation(x, y, height) @ T_R_unplug @ rot_y(rotation)",
        "height": "the paper's z in [-5, 0] mm read as 0 to 5 mm above T_unplug(g)",
    }


# --- leaves -----------------------------------------------------------------------------------------------
@dataclass
class GraspInFlight:
    """The grasp in progress (blackboard KEY_GRASP)."""

    order: int  # k
    grasp_id: int
    x_m: float
    z_m: float
    beta_rad: float
    first_pose: int  # j of the first pose still to store
    plan: list  # PlannedPose
    T_R_G_grasp: np.ndarray  # T~_R_h @ grasp_offset(g)
    T_target: Optional[np.ndarray] = None  # T~_R_h(g)
    T_unplug: Optional[np.ndarray] = None
    next_pose: int = 0

    def record(self) -> dict:
        return {"grasp_order": self.order, "grasp_id": self.grasp_id, "x_m": self.x_m, "z_m": self.z_m,
                "beta_rad": self.beta_rad}


class SetCalibration(Leaf):
    """Write the calibration from a zero-argument callable (resolved at tick time)."""

    def __init__(self, name: str, source: Callable[[], Calibration], *, key: str = KEY_CALIBRATION):
        super().__init__(name)
        self.source, self.key = source, key
        self.writes(key)

    def step(self) -> Status:
        try:
            c = self.source()
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001
            raise BadInput(f"calibration source raised {type(e).__name__}: {e}") from None
        check_pose(c.T_R_h, "calibration T_R_h")
        check_pose(c.T_R_h_refined, "calibration T~_R_h")
        if not (math.isfinite(c.z_min_m) and c.z_min_m > 0):
            raise BadInput(f"calibration z_min must be a positive number of m, got {c.z_min_m!r}")
        self.write(self.key, c)
        self.feedback_message = f"calibration from {c.source}: z_min {c.z_min_m * 1e3:.1f} mm"
        return Status.SUCCESS


class CalibrationFromBlackboard(Leaf):
    """After the in-tree calibration: T_R_h, T~_R_h and z_min from the calibration subtrees' keys."""

    def __init__(self, name: str, *, taught_key: str, refined_key: str, zmin_key: str, key: str = KEY_CALIBRATION):
        super().__init__(name)
        self.taught_key, self.refined_key, self.zmin_key, self.key = taught_key, refined_key, zmin_key, key
        self.reads(taught_key, refined_key, zmin_key)
        self.writes(key)

    def step(self) -> Status:
        c = Calibration(self.read_pose(self.taught_key).copy(), self.read_pose(self.refined_key).copy(),
                        float(self.read(self.zmin_key)), "calibrated in this run")
        self.write(self.key, c)
        self.feedback_message = f"calibrated: z_min {c.z_min_m * 1e3:.1f} mm"
        return Status.SUCCESS


class SeatByOperator(Leaf):
    """Ask the operator to seat the held part (``arm.teach()``); the pose it reports is not used."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm

    def step(self) -> Status:
        check_pose(self.arm.teach(), "pose from arm.teach()")
        self.feedback_message = "part seated by the operator"
        return Status.SUCCESS


class OpenStore(Leaf):
    """Open the store once the calibration is known (it is part of the metadata)."""

    def __init__(self, name: str, store, metadata_fn: Callable[[Calibration], dict]):
        super().__init__(name)
        self.store, self.metadata_fn = store, metadata_fn
        self.reads(KEY_CALIBRATION)
        self.opened = False

    def step(self) -> Status:
        if not self.opened:
            try:
                self.store.open(self.metadata_fn(self.read(KEY_CALIBRATION)))
            except (ValueError, FileExistsError, RuntimeError, OSError) as e:
                raise BadInput(f"cannot open the store: {e}") from None
            self.opened = True
        self.feedback_message = f"store open: {len(self.store)} samples"
        return Status.SUCCESS


def progress(store, p: InsertParams) -> tuple:
    """(k, j, failed): the grasp_order to do next, its first pose to store, and whether the log ends in a failure."""
    log = list(getattr(store, "insertions", []))
    failed = bool(log) and not log[-1].get("success", False)
    k = sum(1 for e in log if e.get("success", False))
    j = len(store) - k * int(p.poses_per_grasp)
    if not 0 <= j <= int(p.poses_per_grasp):
        raise BadInput(f"the store holds {len(store)} samples but its insertion log {k} finished grasps of "
                       f"{p.poses_per_grasp} poses: they do not fit together")
    return k, j, failed


class NextGrasp(Leaf):
    """Set up the grasp in flight: k and the first pose from the store and the insertion log."""

    def __init__(self, name: str, store, seed: int, p: InsertParams):
        super().__init__(name)
        self.store, self.seed, self.p = store, int(seed), p
        self.order = grasp_order(seed, p)
        self.grid = grasp_grid(p)
        self.reads(KEY_CALIBRATION)
        self.writes(KEY_GRASP)

    def step(self) -> Status:
        c = self.read(KEY_CALIBRATION)
        k, j, failed = progress(self.store, self.p)
        if failed:
            raise BadInput("the insertion log ends in a failed re-insertion: the run ended there")
        if k >= int(self.p.grasps):
            raise BadInput(f"all {self.p.grasps} grasps are done")
        gid = self.order[k]
        x, z, b = self.grid[gid]
        g = GraspInFlight(k, gid, x, z, b, j, pose_plan(self.seed, gid, self.p),
                          np.asarray(c.T_R_h_refined, float) @ frames.grasp_offset(x, z, b), next_pose=j)
        self.write(KEY_GRASP, g)
        self.feedback_message = (f"grasp {k + 1}/{self.p.grasps} (id {gid}): x {x * 1e3:+.2f} mm, z {z * 1e3:+.2f} mm,"
                                 f" beta {math.degrees(b):+.2f} deg; poses from {j}")
        return Status.SUCCESS


class GraspTool:
    """The grasp offset the per-grasp refinement's motions apply (``refine_grid_frame`` F_h): set per grasp."""

    def __init__(self):
        self.G = np.eye(4)

    def __call__(self, T_R_h_candidate) -> np.ndarray:
        return np.asarray(T_R_h_candidate, dtype=float) @ self.G


class SetRefineStart(Leaf):
    """Per-grasp refinement: its start pose, T~_R_h (grid in F_h; ``tool`` set to the grasp offset) or
    T~_R_h @ grasp_offset(g) (grid in the gripper frame, ``tool`` None)."""

    def __init__(self, name: str, start_key: str, tool: Optional[GraspTool]):
        super().__init__(name)
        self.start_key, self.tool = start_key, tool
        self.reads(KEY_GRASP, KEY_CALIBRATION)
        self.writes(start_key)

    def step(self) -> Status:
        g = self.read(KEY_GRASP)
        if self.tool is not None:
            self.tool.G = frames.grasp_offset(g.x_m, g.z_m, g.beta_rad)
            self.write(self.start_key, np.asarray(self.read(KEY_CALIBRATION).T_R_h_refined, float).copy())
            self.feedback_message = "refinement of the part's pose in F_h, the gripper at candidate @ grasp"
        else:
            self.write(self.start_key, g.T_R_G_grasp.copy())
            self.feedback_message = "refinement around the grasp pose, grid in the gripper frame"
        return Status.SUCCESS


def attach_tool(subtree: py_trees.behaviour.Behaviour, tool: GraspTool) -> int:
    """Make every MoveTo of ``subtree`` (the refinement's grid and final moves, which read part poses in F_R
    from the blackboard) command ``tool(pose)``; returns how many. Raises when there is none or one that
    already converts (the refinement subtree changed shape: then this tree needs a look)."""
    n = 0
    for node in subtree.iterate():
        if isinstance(node, MoveTo):
            src = getattr(node, "target", None)
            if src is None or getattr(src, "key", None) is None or getattr(src, "convert", "missing") is not None:
                raise RuntimeError(f"{node.name}: expected a MoveTo reading a blackboard key without a converter")
            src.convert = tool
            n += 1
    if n == 0:
        raise RuntimeError("the refinement subtree has no MoveTo to attach the grasp offset to")
    return n


#: The largest unplug margin accepted (m): a larger one is more likely mm typed as m.
MAX_UNPLUG_MARGIN_M = 0.01


def _check_unplug_margin(v) -> float:
    """``v`` as a float in [0, MAX_UNPLUG_MARGIN_M] m, or ValueError naming unplug_margin_m."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 <= v <= MAX_UNPLUG_MARGIN_M):
        raise ValueError(f"unplug_margin_m: expected a number of m in [0, {MAX_UNPLUG_MARGIN_M}], got {v!r}")
    return float(v)


class SetGraspTarget(Leaf):
    """T~_R_h(g) by the mode, and T_unplug(g) = T~_R_h(g) raised by z_min + ``unplug_margin_m`` along +z of F_R."""

    def __init__(self, name: str, mode: str, *, unplug_margin_m: float, refined_key: Optional[str] = None,
                 tool: Optional[GraspTool] = None):
        super().__init__(name)
        self.mode, self.refined_key, self.tool = mode, refined_key, tool
        self.unplug_margin_m = _check_unplug_margin(unplug_margin_m)
        self.reads(KEY_GRASP, KEY_CALIBRATION, *([refined_key] if refined_key else []))

    def step(self) -> Status:
        g, c = self.read(KEY_GRASP), self.read(KEY_CALIBRATION)
        G = frames.grasp_offset(g.x_m, g.z_m, g.beta_rad)
        if self.mode == "per-grasp":
            T = self.read_pose(self.refined_key)
            if self.tool is not None:
                T = self.tool(T)
        elif self.mode == "once":
            T = np.asarray(c.T_R_h_refined, float) @ G
        else:
            try:
                T = z_axis_aligned(np.asarray(c.T_R_h, float)) @ G
            except ValueError as e:
                raise BadInput(str(e)) from None
        g.T_target = check_pose(T, "T~_R_h(g)").copy()
        g.T_unplug = frames.translation(z_m=float(c.z_min_m) + self.unplug_margin_m) @ g.T_target
        d, a = frames.distance(g.T_R_G_grasp, g.T_target)
        self.feedback_message = (f"{PAPER_NAMES[self.mode]} target: {d * 1e3:.3f} mm, {math.degrees(a):.3f} deg "
                                 "from T~_R_h @ grasp")
        return Status.SUCCESS


def via_at_height(T_goal: np.ndarray, T_now: np.ndarray) -> np.ndarray:
    """``T_goal`` raised (+z of F_R) to the height of ``T_now`` when that is higher: the lateral leg of a
    move that goes across first and then straight down, so it never runs lower than its end points."""
    T = np.array(T_goal, dtype=float)
    T[2, 3] = max(T[2, 3], float(T_now[2, 3]))
    return T


class NextPose(Leaf):
    """The commanded pose of the next pose of the grasp and its via point (KEY_POSE: (plan, T_via, T_goal))."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm
        self.reads(KEY_GRASP)
        self.writes(KEY_POSE)

    def step(self) -> Status:
        g = self.read(KEY_GRASP)
        pp = g.plan[g.next_pose]
        T = pp.T_R_G(g.T_unplug)
        self.write(KEY_POSE, (pp, via_at_height(T, check_pose(self.arm.pose(), "arm pose")), T))
        self.feedback_message = (f"pose {pp.index + 1}/{len(g.plan)}: x {pp.x_m * 1e3:+.1f} y {pp.y_m * 1e3:+.1f} "
                                 f"h {pp.height_m * 1e3:+.2f} mm, rot {math.degrees(pp.rotation_rad):+.2f} deg")
        return Status.SUCCESS


class StoreSample(Leaf):
    """Append the sample: image, measured T_R_G, pose in F_h, label back to T_unplug(g), grasp, indices."""

    def __init__(self, name: str, store, arm, *, image_key: str = keys.CAMERA_IMAGE):
        super().__init__(name)
        self.store, self.arm, self.image_key = store, arm, image_key
        self.reads(KEY_GRASP, KEY_POSE, KEY_CALIBRATION, image_key)

    def step(self) -> Status:
        g, c = self.read(KEY_GRASP), self.read(KEY_CALIBRATION)
        pp = self.read(KEY_POSE)[0]
        img = check_image(self.read(self.image_key), f"blackboard key {self.image_key}")
        T = check_pose(self.arm.pose(), "arm pose")
        T_h = np.asarray(c.T_R_h_refined, float)
        beta, x, y = gripper_in_h(T_h, T)
        dx, dy, db = label_action(T_h, T, g.T_unplug)
        sample = {"camera_rgb": img, "T_R_G": T, "x_h_m": x, "y_h_m": y,
                  "z_h_m": float((frames.inv(T_h) @ T)[2, 3]), "beta_h_rad": beta, "dx_m": dx, "dy_m": dy,
                  "dbeta_rad": db, "grasp_id": int(g.grasp_id), "grasp_order": int(g.order),
                  "pose_index": int(pp.index), "grasp_xzb": np.array([g.x_m, g.z_m, g.beta_rad]),
                  "T_R_unplug": g.T_unplug, "offset_cmd": pp.offset()}
        try:
            n = self.store.append(sample) + 1
        except (ValueError, OSError) as e:
            raise BadInput(f"store.append: {e}") from None
        g.next_pose = pp.index + 1
        self.feedback_message = f"sample {n} stored (grasp {g.order}, pose {pp.index})"
        return Status.SUCCESS


class DescentStopped(Leaf):
    """After the guarded descent failed (reflex or guard): note why and SUCCEED, so that ReachedTarget judges
    by where the TCP stopped (a part that slipped up in the grasp bottoms out before the TCP reaches T~_R_h(g)
    and trips the reflex there, seated)."""

    def __init__(self, name: str, descent: py_trees.behaviour.Behaviour):
        super().__init__(name)
        self.descent = descent
        self.last: Optional[str] = None

    def step(self) -> Status:
        self.last = self.descent.feedback_message
        self.feedback_message = f"the descent was stopped: {self.last}"
        return Status.SUCCESS


class ReachedTarget(Leaf):
    """SUCCESS when the TCP is within ``tol`` of T~_R_h(g) along the insertion axis (z of the target),
    however the descent ended; FAILURE (a miss or a jam: the plug stopped short) otherwise."""

    def __init__(self, name: str, arm, tol_m: float, stopped: Optional[DescentStopped] = None):
        super().__init__(name)
        self.arm, self.tol_m, self.stopped = arm, float(tol_m), stopped
        self.last: Optional[tuple] = None  # (grasp_order, message) of the last check
        self.reads(KEY_GRASP)

    def step(self) -> Status:
        g = self.read(KEY_GRASP)
        T = check_pose(self.arm.pose(), "arm pose")
        err = float(np.dot(T[:3, 3] - g.T_target[:3, 3], g.T_target[:3, 2]))
        g.reinsert_axis_error_m = err
        ok = abs(err) <= self.tol_m
        how = ""
        if self.stopped is not None and self.stopped.status == Status.SUCCESS:
            how = f" (the descent was stopped: {self.stopped.last})"
        g.reinsert_how = "stopped at the bottom" if how else "reached"
        if ok:
            self.feedback_message = f"re-inserted: {err * 1e3:+.3f} mm from T~_R_h(g) along the axis{how}"
        else:
            self.feedback_message = (f"the descent ended {err * 1e3:+.3f} mm from T~_R_h(g) along the axis "
                                     f"(tolerance {self.tol_m * 1e3:g} mm){how}")
        self.last = (g.order, self.feedback_message)
        return Status.SUCCESS if ok else Status.FAILURE


class RecordFailedReinsertion(Leaf):
    """Log the failed re-insertion (rejected log + insertion log) and FAIL: the run ends here."""

    def __init__(self, name: str, store, clock, descent: py_trees.behaviour.Behaviour, reached: ReachedTarget):
        super().__init__(name)
        self.store, self.clock, self.descent, self.reached = store, clock, descent, reached
        self.reads(KEY_GRASP)

    def step(self) -> Status:
        g = self.read(KEY_GRASP)
        if self.reached.last is not None and self.reached.last[0] == g.order:
            why = self.reached.last[1]
        else:
            why = f"the descent was stopped: {self.descent.feedback_message}"
        rec = dict(g.record(), why=why, cell_time_s=float(self.clock.now()),
                   T_target=np.asarray(g.T_target).tolist())
        try:
            self.store.reject(REJECT_REINSERTION, rec)
            self.store.log_insertion(dict(g.record(), success=False, why=why, cell_time_s=float(self.clock.now())))
        except (ValueError, OSError) as e:
            raise BadInput(f"store: {e}") from None
        self.feedback_message = f"re-insertion of grasp {g.order} (id {g.grasp_id}) failed: {why}"
        return Status.FAILURE


class RecordReinsertion(Leaf):
    """Log the successful re-insertion of the grasp in flight (the resume point moves past it)."""

    def __init__(self, name: str, store, clock):
        super().__init__(name)
        self.store, self.clock = store, clock
        self.reads(KEY_GRASP)

    def step(self) -> Status:
        g = self.read(KEY_GRASP)
        try:
            self.store.log_insertion(dict(g.record(), success=True, cell_time_s=float(self.clock.now()),
                                          axis_error_m=getattr(g, "reinsert_axis_error_m", None),
                                          how=getattr(g, "reinsert_how", None)))
        except (ValueError, OSError) as e:
            raise BadInput(f"insertion log: {e}") from None
        self.feedback_message = f"grasp {g.order} re-inserted ({len(self.store.insertions)} logged)"
        return Status.SUCCESS


# --- the tree ---------------------------------------------------------------------------------------------
def _grasp_done(store, p: InsertParams) -> bool:
    try:
        k, _, failed = progress(store, p)
    except BadInput:
        return False  # NextGrasp will fail with the message
    return (not failed) and k >= int(p.grasps)  # a failure in the log: NextGrasp fails naming it


def build_tree(cell, params: Optional[InsertParams] = None, *, store=None, seed: int = 0,
               calibration: Optional[Callable[[], Calibration]] = None, seat: str = "none"
               ) -> py_trees.behaviour.Behaviour:
    """Build the insertion collection for ``cell`` and run the static guard check (raises if unsafe).

    ``store``: a ``ZarrStore`` / ``MemoryStore`` (default: a new MemoryStore). ``calibration``: a
    zero-argument callable giving the Calibration at tick time; None runs teach, refinement and z_min in
    the tree first (unless the store holds a calibration: resume). ``seat``: ``none`` (the part is seated
    already) or ``teach`` (the operator seats it first; with a given calibration only).
    """
    p = (params or InsertParams()).validated()
    if seat not in ("none", "teach"):
        raise ValueError(f"seat: expected none or teach, got {seat!r}")
    store = store if store is not None else MemoryStore()
    arm, gripper, clock = cell.arm, cell.gripper, cell.clock
    free = WrenchLimit(force_n=p.free_motion_force_n, torque_nm=p.free_motion_torque_nm)
    unplug = WrenchLimit(force_n=p.unplug_force_n, torque_nm=p.unplug_torque_nm)
    reinsert = WrenchLimit(force_n=p.reinsert_force_n, torque_nm=p.reinsert_torque_nm)
    back = frames.translation(z_m=-p.retract_m)

    stored = getattr(store, "stored_calibration", None)
    if stored is not None:
        calibration = (lambda: stored)
    if calibration is None:
        rk = RefineKeys.with_prefix(start=keys.TARGET_T_R_H)
        zk = ZminKeys.with_prefix(start=rk.result)
        hold = MoveBy("HoldTaughtPose", arm, p.teach_hold_limit, offset=np.eye(4), frame=Frame.GRIPPER)
        prepare = [py_trees.composites.Sequence("Calibrate", memory=True, children=[
            TareWrench("TareInFreeAir", arm),
            Teach("Teach", arm, key=keys.TARGET_T_R_H),
            WrenchGuard("HoldGuard", hold, arm, p.teach_hold_limit),
            WaitWrenchSettled("WaitWrenchSettled", arm, clock, settle=p.calibration_refine.settle, key=keys.WRENCH),
            refinement_subtree(cell, dataclasses.replace(p.calibration_refine, grasp_force_n=p.grasp_force_n),
                               rkeys=rk),
            zmin_subtree(cell, p.calibration_zmin, zkeys=zk),
            CalibrationFromBlackboard("CalibrationFromBlackboard", taught_key=keys.TARGET_T_R_H,
                                      refined_key=rk.result, zmin_key=zk.z_min),
        ])]
    else:
        prepare = ([SeatByOperator("SeatByOperator", arm)] if seat == "teach" else []) + [
            SetCalibration("SetCalibration", calibration)]

    def metadata_fn(c: Calibration) -> dict:
        return collection_metadata(cell, p, seed=seed, calibration=c)

    def grasp_pose(convert):
        return lambda g: convert(g.T_R_G_grasp)

    near = frames.translation(z_m=-p.contact_zone_m)
    regrasp = py_trees.composites.Sequence("Regrasp", memory=True, children=[
        OpenGripper("OpenGripper", gripper, width_m=p.open_width_m),
        WrenchGuard("OutGuard", MoveBy("MoveOut", arm, free, offset=back, frame=Frame.GRIPPER,
                                       speed_scale=p.move_speed_scale), arm, free),
        WrenchGuard("OverGuard", MoveTo("MoveOver", arm, free, target_key=KEY_GRASP,
                                        convert=grasp_pose(lambda T: T @ back), speed_scale=p.move_speed_scale),
                    arm, free),
        TareWrench("TareWrench", arm),
        WrenchGuard("NearGuard", MoveTo("MoveNear", arm, free, target_key=KEY_GRASP,
                                        convert=grasp_pose(lambda T: T @ near), speed_scale=p.approach_speed_scale),
                    arm, free),
        WrenchGuard("InGuard", MoveTo("MoveIn", arm, free, target_key=KEY_GRASP, convert=grasp_pose(lambda T: T),
                                      speed_scale=p.contact_speed_scale), arm, free),
        CloseGripper("CloseGripper", gripper, force_n=p.grasp_force_n, require_object=True),
    ])
    if p.refine == "per-grasp":
        rk_g = RefineKeys.with_prefix(KEY_REFINE_PREFIX, start=f"{KEY_REFINE_PREFIX}/start")
        tool = GraspTool() if p.refine_grid_frame == "F_h" else None
        refine = refinement_subtree(cell, dataclasses.replace(p.refine_params, grasp_force_n=p.grasp_force_n),
                                    rkeys=rk_g, name="RefineTargetPerGrasp")
        if tool is not None:
            attach_tool(refine, tool)
        target = py_trees.composites.Sequence("GraspTarget", memory=True, children=[
            SetRefineStart("SetRefineStart", rk_g.start, tool),
            refine,
            SetGraspTarget("SetGraspTarget", p.refine, unplug_margin_m=p.unplug_margin_m,
                           refined_key=rk_g.result, tool=tool)])
    else:
        target = SetGraspTarget("SetGraspTarget", p.refine, unplug_margin_m=p.unplug_margin_m)
    top = float(max(p.height_range_m))

    pose = py_trees.composites.Sequence("Pose", memory=True, children=[
        NextPose("NextPose", arm),
        WrenchGuard("AcrossGuard", MoveTo("MoveAcross", arm, free, target_key=KEY_POSE, convert=lambda v: v[1],
                                          speed_scale=p.move_speed_scale), arm, free),
        WrenchGuard("PoseGuard", MoveTo("MoveToPose", arm, free, target_key=KEY_POSE, convert=lambda v: v[2],
                                        speed_scale=p.descent_speed_scale), arm, free),
        ReadCamera("ReadCamera", cell.camera),
        StoreSample("StoreSample", store, arm),
    ])
    descent = WrenchGuard("ReinsertGuard", MoveTo("DescendToTarget", arm, reinsert, target_key=KEY_GRASP,
                                                  convert=lambda g: g.T_target, speed_scale=p.reinsert_speed_scale),
                          arm, reinsert)
    stopped = DescentStopped("DescentStopped", descent)
    reached = ReachedTarget("ReachedTarget", arm, p.reached_tolerance_m, stopped)
    grasp = py_trees.composites.Sequence("Grasp", memory=True, children=[
        NextGrasp("NextGrasp", store, seed, p),
        regrasp,
        target,
        WrenchGuard("UnplugGuard", MoveTo("Unplug", arm, unplug, target_key=KEY_GRASP,
                                          convert=lambda g: unplug_pose(arm.pose(), g.T_unplug, top),
                                          speed_scale=p.approach_speed_scale), arm, unplug),
        RepeatUntilDone("PoseLoop", pose, done=lambda: _poses_done(store, p)),
        WrenchGuard("AboveGuard", MoveTo("MoveOverUnplug", arm, free, target_key=KEY_GRASP,
                                         convert=lambda g: via_at_height(g.T_unplug, arm.pose()),
                                         speed_scale=p.move_speed_scale), arm, free),
        WrenchGuard("UnplugHeightGuard", MoveTo("MoveToUnplug", arm, free, target_key=KEY_GRASP,
                                                convert=lambda g: g.T_unplug, speed_scale=p.descent_speed_scale),
                    arm, free),
        py_trees.composites.Selector("Reinsert", memory=True, children=[
            py_trees.composites.Sequence("ReinsertAndCheck", memory=True, children=[
                py_trees.composites.Selector("DescendOrStop", memory=True, children=[descent, stopped]), reached]),
            RecordFailedReinsertion("RecordFailedReinsertion", store, clock, descent, reached)]),
        OpenGripper("ResetPart", gripper, width_m=p.open_width_m),
        RecordReinsertion("RecordReinsertion", store, clock),
    ])
    procedure = py_trees.composites.Sequence("InsertCollection", memory=True, children=[
        *prepare,
        OpenStore("OpenStore", store, metadata_fn),
        WrenchGuard("StartGuard", MoveTo("MoveToRefinedTarget", arm, unplug, target_key=KEY_CALIBRATION,
                                         convert=lambda c: c.T_R_h_refined, speed_scale=p.approach_speed_scale),
                    arm, unplug),
        RepeatUntilDone("GraspLoop", grasp, done=lambda: _grasp_done(store, p)),
        OpenGripper("OpenAtEnd", gripper, width_m=p.open_width_m),
        WrenchGuard("LeaveGuard", MoveBy("LeaveSeatedPart", arm, free, offset=back, frame=Frame.GRIPPER,
                                         speed_scale=p.move_speed_scale), arm, free),
    ])
    root = py_trees.composites.Sequence("CollectInsert", memory=True, children=[
        guarded(procedure, arm, clock, p.safety.retreat, name="GuardedInsertCollection")])
    root.store = store
    return checked(root, p.safety.max_guard_limit)


def unplug_pose(T_now: np.ndarray, T_unplug: np.ndarray, top_m: float) -> np.ndarray:
    """Straight up (+z of F_R) from where the part sits to ``top_m`` above T_unplug's height."""
    T_now = check_pose(T_now, "arm pose")
    return frames.translation(z_m=float(T_unplug[2, 3] + top_m - T_now[2, 3])) @ T_now


def _poses_done(store, p: InsertParams) -> bool:
    try:
        _, j, _ = progress(store, p)
    except BadInput:
        return False
    return j >= int(p.poses_per_grasp)


# --- the command line -------------------------------------------------------------------------------------
_CLI_SKIP = ("safety", "grasps", "poses_per_grasp", "refine", "refine_params", "calibration_refine",
             "calibration_zmin", "teach_hold_limit")


def _add_param_args(parser: argparse.ArgumentParser) -> None:
    """One option per scalar/tuple field of InsertParams; the refinement grid through --refine-n-*."""
    g = add_param_args(parser, InsertParams, _CLI_SKIP)
    d = RefineParams()
    g.add_argument("--refine-grid", type=int, nargs=3, default=None, metavar=("NX", "NY", "NGAMMA"),
                   help=f"grid of the per-grasp refinement (paper {d.n_x} {d.n_y} {d.n_gamma})")
    g.add_argument("--calibration-grid", type=int, nargs=3, default=None, metavar=("NX", "NY", "NGAMMA"),
                   help=f"grid of the in-tree calibration's refinement (paper {d.n_x} {d.n_y} {d.n_gamma})")
    g.add_argument("--no-release-on-wedge", action="store_true",
                   help="in either refinement, a grid pose left wedged is a fault, not relieved by releasing and "
                        "re-grasping the seated part (trees/refine_target.py; default: relieved)")


def params_from_args(args: argparse.Namespace) -> InsertParams:
    kw = {"grasps": args.grasps, "poses_per_grasp": args.poses_per_grasp, "refine": args.refine,
          **param_values(args, InsertParams, _CLI_SKIP)}
    if args.refine_grid is not None:
        nx, ny, ng = args.refine_grid
        kw["refine_params"] = dataclasses.replace(RefineParams(z_align=False), n_x=nx, n_y=ny, n_gamma=ng)
    if args.calibration_grid is not None:
        nx, ny, ng = args.calibration_grid
        kw["calibration_refine"] = dataclasses.replace(RefineParams(), n_x=nx, n_y=ny, n_gamma=ng)
    if args.no_release_on_wedge:
        for name, default in (("refine_params", RefineParams(z_align=False)), ("calibration_refine", RefineParams())):
            kw[name] = dataclasses.replace(kw.get(name, default), release_on_wedge=False)
    return InsertParams(**kw).validated()


def insertions_summary(store, p: InsertParams) -> dict:
    """The ablation's figure: successful re-insertions before the first failure, and where it failed."""
    log = list(store.insertions)
    first_fail = next((e for e in log if not e.get("success")), None)
    n_ok = sum(1 for e in (log[: log.index(first_fail)] if first_fail else log) if e.get("success"))
    return {"refine": p.refine, "paper_name": PAPER_NAMES[p.refine], "grasps_planned": int(p.grasps),
            "successful_before_first_failure": n_ok, "attempted": len(log),
            "first_failure": first_fail, "complete": first_fail is None and n_ok >= int(p.grasps)}


def main(argv=None) -> int:
    from recordings import cell_state as cs
    from trees import cli
    from trees.teach import add_state_args, obtained, state_file

    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    add_state_args(parser)
    parser.add_argument("--refine", choices=REFINE_MODES, default=InsertParams.refine,
                        help="target per grasp: per-grasp refinement (ZAWFG, the paper's), the single "
                             "refinement (ZAWF) or the z-axis-aligned taught pose (ZA)")
    parser.add_argument("--grasps", type=int, default=InsertParams.grasps,
                        help=f"grasps: the first N of the seeded shuffle of the grid (paper {InsertParams.grasps})")
    parser.add_argument("--poses-per-grasp", type=int, default=InsertParams.poses_per_grasp,
                        help=f"poses per grasp (paper {InsertParams.poses_per_grasp})")
    add_store_args(parser, DEFAULT_OUT)
    parser.add_argument("--calibration", choices=("auto", "state", "run"), default="auto",
                        help="T_R_h, T~_R_h, z_min: from the cell state file (state), by running teach, refine "
                             "and find_zmin first (run), or the state file when complete, else run (auto)")
    parser.add_argument("--seat", choices=("auto", "none", "teach"), default="auto",
                        help="with a calibration from the state file or the store: how the part gets seated "
                             "first (auto: the sim's operator re-seats it; hardware: it is seated already)")
    add_run_args(parser, SIM_TEACH_GRASP)
    _add_param_args(parser)
    args, p = parse(parser, argv, params_from_args)

    cell = make_cell(args)
    try:
        store = ZarrStore(args.out, insert_arrays(cell), resume=args.resume)
    except (FileExistsError, FileNotFoundError, ValueError, KeyError) as e:
        cell.close()
        parser.error(str(e))
    if store.stored_calibration is not None:
        try:
            k, j, failed = progress(store, p)
        except BadInput as e:
            cell.close()
            parser.error(f"--resume: {e}")
        if failed:
            cell.close()
            summary = insertions_summary(store, p)
            print(f"collect_insert: {args.out} ended at a failed re-insertion ({summary['first_failure']}); "
                  f"{summary['successful_before_first_failure']} successful before it; nothing to resume")
            return 1
        differ = store.differences(collection_metadata(cell, p, seed=args.seed, calibration=store.stored_calibration))
        refuse_other_settings(parser, cell, args.out, differ)
        print(f"[insert] resuming {args.out}: {len(store)} samples, {k} grasps done; grasp {k} from pose {j} "
              "(its setup -- re-grasp and refinement -- is done again)")

    path = state_file(args, cell)
    calibration, source = None, "run"
    if store.stored_calibration is None and args.calibration in ("auto", "state"):
        try:
            st = cs.load_state(path)
            c = calibration_from_state(st, driver=args.driver, seed=args.seed if args.driver == "sim" else None,
                                       sim_initial_grasp=tuple(args.sim_initial_grasp))
            calibration, source = (lambda: c), f"state file {path}"
            if args.driver == "sim" and st.taught.obtained.seed != args.seed:
                print(f"[insert] note: the state was calibrated on the sim with seed {st.taught.obtained.seed}, this "
                      f"run has seed {args.seed} (same receptacle; the state's taught pose is the operator's of "
                      "that seed)")
        except (cs.CellStateError, ValueError) as e:
            if args.calibration == "state":
                cell.close()
                print(f"collect_insert: {path}: {e}; run trees/teach.py, trees/refine_target.py and "
                      "trees/find_zmin.py first, or pass --calibration run", file=sys.stderr)
                return 2
            print(f"[insert] no usable calibration in {path} ({e}): running teach, refinement, z_min first")
    elif store.stored_calibration is not None:
        source = "the store's metadata"
    seat = args.seat
    if seat == "auto":
        seat = "teach" if args.driver == "sim" and (calibration is not None or store.stored_calibration is not None) \
            else "none"
    root = build_tree(cell, p, store=store, seed=args.seed, calibration=calibration, seat=seat)
    print(f"[insert] {PAPER_NAMES[p.refine]} ({p.refine}); {p.grasps} grasps x {p.poses_per_grasp} poses; "
          f"calibration from {source}; store {args.out}")

    monitor = Monitor(cell, store, p.total_samples, desc="collect_insert", refresh_ticks=500, quiet=args.quiet,
                      postfix=lambda: {"inserted": sum(1 for e in store.insertions if e.get("success"))})
    summary = None
    try:
        result = run_monitored(root, cell, args, monitor, 2000 * p.total_samples + 20000 * p.grasps)
        summary = insertions_summary(store, p)
        bb = py_trees.blackboard.Blackboard
        if calibration is None and store.stored_calibration is None and bb.exists(KEY_CALIBRATION):
            c = bb.get(KEY_CALIBRATION)  # calibrated in this run: keep it for later procedures
            try:
                state = cs.load_or_new(path, cell.name)
                rk = RefineKeys.with_prefix(start=keys.TARGET_T_R_H)
                zk = ZminKeys.with_prefix(start=rk.result)
                teach_par = {"hold_limit": p.teach_hold_limit}
                if args.driver == "sim":
                    teach_par["sim_initial_grasp"] = list(args.sim_initial_grasp)
                state.set_taught(c.T_R_h, obtained("trees/teach.py (in collect_insert)", teach_par, args, 0.0))
                state.set_refined(c.T_R_h_refined, bb.get(rk.aligned), bb.get(rk.measurements), bb.get(rk.best),
                                  obtained("trees/refine_target.py (in collect_insert)", p.calibration_refine, args, 0.0))
                state.set_z_min(c.z_min_m, bb.get(zk.steps),
                                obtained("trees/find_zmin.py (in collect_insert)", p.calibration_zmin, args, 0.0))
                cs.save_state(state, path)
                print(f"[insert] calibration written to {path}")
            except (cs.CellStateError, ValueError, KeyError) as e:
                print(f"[insert] could not write the calibration to {path}: {e}", file=sys.stderr)
    finally:
        monitor.close()
        store.close(summary)
        cell.close()
    ablation = (f"  {PAPER_NAMES[p.refine]}: {summary['successful_before_first_failure']} successful re-insertions "
                f"before the first failure (of {p.grasps} grasps planned)"
                + (f"; first failure: grasp {summary['first_failure']['grasp_order']} (id "
                   f"{summary['first_failure']['grasp_id']}): {summary['first_failure']['why']}"
                   if summary["first_failure"] else ""))
    print_summary("collect_insert", result, args.out, store, monitor, extra=[ablation], per=100)
    return 0 if result.succeeded and summary["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
