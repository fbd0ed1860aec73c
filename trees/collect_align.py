"""Collect the alignment set (paper Sec. IV-B-2): tactile images of grasps at sampled offsets from the target.

The part stays seated in the receptacle the whole time. Per sample ``i``: open the gripper, back out
along -z of F_G, move over to the sampled grasp pose raised by the same distance, move in to the grasp
pose ``T~_R_h @ grasp_offset(x, z, beta)`` (all guarded; the open fingers straddle the seated part),
close at 70 N, and if the gripper holds the part record the median of 5 tactile frames with the labels
(x, z, beta) (the commanded offset, as in the paper), the wrench, the TCP pose and the grasp width; a
grasp that holds nothing is rejected (logged in the store's rejected log, not stored as data). Then
open. The last 2 mm of the motion in are slow: at the corner of the range (z = -2 mm, |beta| = pi/15)
the tilted fingertips pass just above the receptacle's rim, and the fast approach's overshoot touched
it. A motion in that still meets the environment, or that the driver refuses, is rejected too
("approach blocked"): the arm backs out, guarded and compliant, and the next sample follows.
The offsets of sample ``i`` come from ``numpy.random.default_rng([seed, i])`` (``behaviours.sampling``),
``i`` counting stored plus rejected samples, so ``--resume`` continues the same sequence.

Labels are the commanded offsets (as in the paper). On the sim the part drifts inside the receptacle's
clearance (0.25 mm per side) over the first ~20 grasps and then rests against one wall, so the true
grasp differs from the label by up to about 0.3 mm in x (z within 0.05 mm, beta within 0.008 rad).

Tree (checked when built; every motion under a WrenchGuard; the procedure under guarded()):

    CollectAlign (Sequence)
      GuardedAlignCollection (Selector: guarded())
        AlignCollection (Sequence)
          Target: Teach | SetTarget (refined target from the cell state / the store when resuming)
          [SeatPart: SeatAboveGuard -> MoveAboveTarget, SeatGuard -> InsertAtTarget]  (--seat insert)
          OpenStore                       (the zarr store; its metadata holds the target)
          SampleLoop (until --samples are stored)
            Sample (Sequence)
              DrawOffset, OpenGripper,
              OutGuard -> MoveOut, OverGuard -> MoveOver, TareWrench,
              GraspOrSkip (Selector)
                GraspAndRecord: NearGuard -> MoveNear, InGuard -> MoveIn (slow), CloseGripper (70 N),
                  KeepOrReject (Selector): [Reject: NotHolding, RejectSample],
                                           [Keep: IsHolding, ReadTactile (median of 5), ReadWrench (+pose),
                                                  StoreSample],
                  Release (OpenGripper)
                ApproachBlocked: ApproachFailed, RejectBlocked, StopArm, BackOutGuard -> BackOut
              RejectLimit (fail after too many rejects in a row)
          LeaveGuard -> LeaveSeatedPart   (back out along -z of F_G; the part stays seated, gripper open)
        OnFailure: NoteFailure, SafeRetreat, ProcedureFailed

Where the target comes from (``--target-from``): ``teach`` asks the operator (``arm.teach()``; on the
sim the simulated operator seats the held part and reports its pose with about 1 mm / 1 deg error);
``state`` reads the refined target T~_R_h from the cell state file that ``trees/refine_target.py``
writes (``recordings.cell_state``, ``--state DIR``). On the sim the part must then be held at the grasp
the state was taught with (``--sim-initial-grasp``), and the paper's ranges assume that grasp is the low
reference grasp (see ``SIM_TEACH_GRASP``). On ``--resume`` the target is the one stored in the dataset's
metadata, so every label of the store keeps one meaning; the part is (re)seated by ``--seat`` (``auto``: the sim's
operator re-seats it, hardware assumes it is still seated).

Run: ``python trees/collect_align.py [--samples N] [--seed S] [--out DIR] [--resume]``; exit 0 when the
collection is complete, 1 when it failed (the store keeps every sample stored so far: resume it),
2 on bad usage.
"""
from __future__ import annotations

import argparse
import dataclasses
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
from behaviours.base import BadInput, Leaf, check_pose
from behaviours.gripper import CloseGripper, OpenGripper
from behaviours.composites import RepeatUntilDone
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy, MoveTo, StopArm
from behaviours.retreat import guarded
from behaviours.sensing import ReadTactile, ReadWrench, TareWrench
from behaviours.teach import Teach
from drivers import frames
from drivers.protocol import Frame, Wrench, WrenchLimit
from trees._collection import (Monitor, add_param_args, add_run_args, add_store_args, make_cell, param_values,
                               parse, print_summary, refuse_other_settings, run_monitored)
from behaviours.sampling import check_range, draw_uniform

#: Default store location (relative to the working directory).
DEFAULT_OUT = "recordings/align"
#: The dataset kind in the store's attributes.
KIND = "align"
#: The simulated cell's grasp for this procedure (``--sim-initial-grasp``): the reference grasp, fingertips
#: at the housing's bottom edge. The paper's offsets are relative to the taught grasp and run up the
#: housing (z in [-8, -2] mm), so the operator must teach at the low grasp where that range starts. The
#: sim's default scenario grasps at z = -5 mm; sampled from a target taught there, z reaches -13 mm from
#: the reference, where the pads hold only the housing's top edge and levered the part 4 mm out of the
#: receptacle in our runs.
SIM_TEACH_GRASP = (0.0, 0.0, 0.0)
#: Reason logged for a grasp that closed on nothing.
REJECT_NOT_HELD = "part not held"
#: Reason logged when the motion in met the environment (reflex / guard) or was refused before the grasp.
REJECT_BLOCKED = "approach blocked"


@dataclass(frozen=True)
class AlignParams:
    """Every number of the alignment collection. Paper values cite Sec. IV-B-2; *project* values are ours."""

    #: paper (Sec. IV-B-2, "We collect 2000 data points"): stored samples.
    samples: int = 2000
    #: paper (Sec. IV-B-2): grasp offset x in F_G, uniform in [-3, 3] mm (m).
    x_range_m: tuple = (-0.003, 0.003)
    #: paper (Sec. IV-B-2): grasp offset z in F_G, uniform in [-8, -2] mm (m); z < 0 is away from the tip.
    z_range_m: tuple = (-0.008, -0.002)
    #: paper (Sec. IV-B-2): grasp rotation beta about y of F_G, uniform in [-pi/15, pi/15] (rad).
    beta_range_rad: tuple = (-math.pi / 15, math.pi / 15)
    #: paper (Sec. IV-B-2 mentions "5, 10 and 20 samples" for x, z, beta): when set, e.g. (5, 10, 20),
    #: each value is drawn uniformly from that many evenly spaced levels; None (default) draws continuously.
    levels: Optional[tuple] = None
    #: paper (Sec. IV-B): the gripper closes at 70 N.
    grasp_force_n: float = bp.GRASP_FORCE_N
    #: paper (Sec. IV-B-2): median over 5 consecutive tactile frames.
    tactile_median_frames: int = bp.TACTILE_MEDIAN_FRAMES
    #: project: opening of the fingers between grasps (m); 16 mm clear on each side of the 7 mm housing.
    open_width_m: float = bp.OPEN_WIDTH_M
    #: project: how far the open gripper backs out along -z of F_G before moving over (m), so the
    #: fingertips' sweep over the board during the lateral move and the rotation stays clear of it.
    retract_m: float = 0.010
    #: project: speed scale of the out and over motions, in (0, 1].
    move_speed_scale: float = 1.0
    #: project: speed scale of the motion in, to ``contact_zone_m`` above the grasp pose, in (0, 1] ...
    approach_speed_scale: float = 0.5
    #: ... and of its last ``contact_zone_m`` (m), slow: at the corner of the range (z = -2 mm,
    #: |beta| = pi/15) the tilted fingertips can meet the receptacle's rim there, and a slow contact
    #: stops at the reflex limit instead of pressing in past it.
    contact_zone_m: float = 0.002
    contact_speed_scale: float = 0.1
    #: project: the guard (and reflex) of the free motions: nothing should touch (N, N·m).
    free_motion_force_n: float = 10.0
    free_motion_torque_nm: float = 1.0
    #: project: a collection that rejects this many grasps in a row fails (something is wrong).
    max_consecutive_rejects: int = 10
    #: project (``--seat insert`` only): approach height above the target before inserting (m) ...
    seat_approach_m: float = 0.010
    #: ... the insertion's speed scale ...
    seat_speed_scale: float = 0.1
    #: ... and its guard: the paper's 15 N insertion limit (Algorithm 1, line 13), 1.5 N·m.
    seat_force_n: float = bp.INSERTION_FORCE_LIMIT_N
    seat_torque_nm: float = 1.5
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)

    def validated(self) -> "AlignParams":
        """Self, or ValueError naming the bad field."""
        if int(self.samples) < 1:
            raise ValueError(f"samples: must be >= 1, got {self.samples!r}")
        for name in ("x_range_m", "z_range_m", "beta_range_rad"):
            check_range(getattr(self, name), name)
        if self.levels is not None and (len(self.levels) != 3 or any(int(n) < 1 for n in self.levels)):
            raise ValueError(f"levels: expected three positive counts (x, z, beta), got {self.levels!r}")
        for name in ("grasp_force_n", "open_width_m", "retract_m", "free_motion_force_n", "free_motion_torque_nm",
                     "seat_approach_m", "seat_force_n", "seat_torque_nm"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
        if not (0 <= self.contact_zone_m < self.retract_m):
            raise ValueError(f"contact_zone_m: must be in [0, retract_m), got {self.contact_zone_m!r}")
        for name in ("move_speed_scale", "approach_speed_scale", "contact_speed_scale", "seat_speed_scale"):
            v = getattr(self, name)
            if not (0 < v <= 1):
                raise ValueError(f"{name}: must be in (0, 1], got {v!r}")
        if int(self.tactile_median_frames) < 1 or int(self.max_consecutive_rejects) < 1:
            raise ValueError("tactile_median_frames and max_consecutive_rejects must be >= 1")
        return self

    def ranges(self) -> tuple:
        return (check_range(self.x_range_m, "x_range_m"), check_range(self.z_range_m, "z_range_m"),
                check_range(self.beta_range_rad, "beta_range_rad"))

    def to_json(self) -> dict:
        """Every parameter as plain JSON (the store's metadata), except ``samples``: the store's committed
        count says how many samples it holds, and a resume may extend a collection with a larger one."""
        def clean(v):
            if dataclasses.is_dataclass(v):
                return {f.name: clean(getattr(v, f.name)) for f in dataclasses.fields(v)}
            if isinstance(v, (tuple, list)):
                return [clean(x) for x in v]
            if isinstance(v, float) and not math.isfinite(v):
                return str(v)
            return v
        out = clean(self)
        out.pop("samples")
        return out


def draw_offset(seed: int, index: int, p: AlignParams) -> tuple:
    """The commanded grasp offset (x_m, z_m, beta_rad) of sample ``index`` of the collection ``seed``."""
    return draw_uniform(seed, index, p.ranges(), p.levels)


# --- the store ---------------------------------------------------------------------------------------
class MemoryStore:
    """The store's interface kept in memory (dry runs on the fake cell, tests): append, reject, counts."""

    def __init__(self):
        self.samples: list = []
        self.rejected: list = []
        self.metadata: Optional[dict] = None
        self.stored_target: Optional[np.ndarray] = None
        self.reasons: dict = {}  # reason -> rejects in this run

    def open(self, metadata: dict) -> None:
        self.metadata = metadata

    def append(self, sample: dict) -> int:
        self.samples.append({k: np.array(v, copy=True) for k, v in sample.items()})
        return len(self.samples) - 1

    def reject(self, reason: str, record: Optional[dict] = None) -> int:
        self.reasons[reason] = self.reasons.get(reason, 0) + 1
        self.rejected.append({"reason": reason, "record": dict(record or {})})
        return len(self.rejected) - 1

    def __len__(self) -> int:
        return len(self.samples)

    @property
    def n_rejected(self) -> int:
        return len(self.rejected)

    def close(self) -> None:
        pass


class ZarrStore:
    """A ``recordings.DatasetWriter`` opened when the target is known (its pose is part of the metadata).

    With ``resume`` the existing store's target is read back first (``stored_target``) so that the
    resumed run commands offsets from the very same pose; the writer then refuses to resume if any other
    metadata (cell, scenario, sensor, parameters, seeds) differs.
    """

    def __init__(self, path, spec: dict, *, resume: bool):
        from recordings import layout, open_dataset

        self.path, self.spec, self.resume = Path(path), spec, resume
        self.writer = None
        self.reasons: dict = {}  # reason -> rejects in this run
        self.stored_target: Optional[np.ndarray] = None
        self.stored_metadata: Optional[dict] = None
        if (self.path / "zarr.json").exists():
            if not resume:
                raise FileExistsError(f"{self.path}: a dataset exists; pass --resume to continue it or "
                                      "choose another --out")
            ds = open_dataset(self.path)
            if ds.kind != KIND:
                raise ValueError(f"{self.path}: a {ds.kind!r} dataset, not {KIND!r}")
            self.stored_metadata = ds.metadata
            self.stored_target = np.asarray(ds.metadata["target"]["T_R_h"], dtype=float)
            self._counts = (len(ds), int(ds.attrs[layout.REJECTED_COMMITTED]))
        else:
            self._counts = (0, 0)

    def differences(self, metadata: dict) -> list:
        """Where ``metadata`` differs from the stored one (the target aside): dotted names; [] when resumable."""
        if self.stored_metadata is None:
            return []
        from recordings import metadata_differences

        return metadata_differences(self.stored_metadata, dict(metadata, target=self.stored_metadata["target"]))

    def open(self, metadata: dict) -> None:
        from recordings import DatasetWriter

        if self.stored_metadata is not None:  # resuming: the stored target is part of the metadata
            metadata = dict(metadata, target=self.stored_metadata["target"])
        self.writer = DatasetWriter(self.path, self.spec, metadata, kind=KIND, resume=self.resume)

    def append(self, sample: dict) -> int:
        return self.writer.append(sample)

    def reject(self, reason: str, record: Optional[dict] = None) -> int:
        index = self.writer.reject(reason, record)
        self.reasons[reason] = self.reasons.get(reason, 0) + 1
        return index

    def __len__(self) -> int:
        return len(self.writer) if self.writer is not None else self._counts[0]

    @property
    def n_rejected(self) -> int:
        return self.writer.n_rejected if self.writer is not None else self._counts[1]

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def align_arrays(cell) -> dict:
    """The arrays of the alignment set for this cell's tactile sensor (``recordings.specs.align_spec``)."""
    from recordings.specs import align_spec

    shape = tuple(getattr(cell.tactile, "frame_shape", (240, 320, 3)))
    return align_spec(shape[:2])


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


def collection_metadata(cell, p: AlignParams, *, seed: int, T_R_h: np.ndarray, target_source: str) -> dict:
    """What the store records besides the data: cell and scenario, sensor, parameters, seeds, frames, units."""
    info = dict(getattr(cell, "info", {}) or {})
    tactile = cell.tactile
    sensor = {"class": type(tactile).__name__, "frame_shape": list(getattr(tactile, "frame_shape", ())),
              "rate_hz": getattr(tactile, "rate_hz", None), "median_frames": int(p.tactile_median_frames),
              "orientation": "rows along +z of F_G (toward the fingertip), columns along +x of F_G"}
    renderer = getattr(tactile, "renderer", None)
    if renderer is not None and dataclasses.is_dataclass(getattr(renderer, "config", None)):
        sensor["renderer"] = _jsonable(renderer.config)
    return {
        "procedure": "collect_align (paper Sec. IV-B-2)",
        "cell": {"name": getattr(cell, "name", "cell"), "driver": type(cell.arm).__module__,
                 "seed": info.get("seed"), "scenario": _jsonable(info.get("scenario")),
                 "config": _jsonable(info.get("config"))},
        "sensor": sensor,
        "gripper": {"class": type(cell.gripper).__name__, "grasp_force_n": float(p.grasp_force_n),
                    "open_width_m": float(p.open_width_m)},
        "parameters": p.to_json(),
        "seeds": {"offsets": int(seed), "cell": info.get("seed"),
                  "offset_generator": "numpy.random.default_rng([seed, sample_index]).random(3), "
                                      "scaled to x_range_m, z_range_m, beta_range_rad"},
        "target": {"T_R_h": np.asarray(T_R_h, dtype=float).tolist(), "source": target_source,
                   "frame": "F_R <- F_h (the gripper pose with the part seated)", "unit": "m"},
        "frames": {"labels": "x_m, z_m, beta_rad: the commanded grasp offset in F_G, T_R_G = T_R_h @ "
                             "translation(x, 0, z) @ rot_y(beta) (drivers.frames.grasp_offset)",
                   "T_R_G": "measured TCP pose in F_R after the grasp closed",
                   "wrench_G": "wrench the tool exerts on the environment, F_G at the TCP, tared in free "
                               "space just before the motion in",
                   "grasp_id": "sample index of the offset sequence (stored + rejected before it)"},
        "units": {"length": "m", "angle": "rad", "force": "N", "torque": "N·m", "image": "uint8 RGB"},
    }


# --- leaves ------------------------------------------------------------------------------------------
class SetTarget(Leaf):
    """Write the target pose T_R_h from a zero-argument callable (resolved at tick time) to the blackboard."""

    def __init__(self, name: str, source: Callable[[], np.ndarray], *, key: str = keys.TARGET_T_R_H):
        super().__init__(name)
        self.source, self.key = source, key
        self.writes(key)

    def step(self) -> Status:
        try:
            T = self.source()
        except BadInput:
            raise
        except Exception as e:  # noqa: BLE001
            raise BadInput(f"target source raised {type(e).__name__}: {e}") from None
        self.write(self.key, check_pose(T, "target pose T_R_h"))
        self.feedback_message = f"T_R_h at {np.round(T[:3, 3], 4).tolist()} m"
        return Status.SUCCESS


class OpenStore(Leaf):
    """Open the store once the target is known; its metadata (``metadata_fn(T_R_h)``) includes it."""

    def __init__(self, name: str, store, metadata_fn: Callable[[np.ndarray], dict], *,
                 key: str = keys.TARGET_T_R_H):
        super().__init__(name)
        self.store, self.metadata_fn, self.key = store, metadata_fn, key
        self.reads(key)
        self.opened = False

    def step(self) -> Status:
        if not self.opened:
            T = self.read_pose(self.key)
            try:
                self.store.open(self.metadata_fn(T))
            except (ValueError, FileExistsError, RuntimeError, OSError) as e:
                raise BadInput(f"cannot open the store: {e}") from None
            self.opened = True
        self.feedback_message = f"store open: {len(self.store)} samples, {self.store.n_rejected} rejected"
        return Status.SUCCESS


@dataclass
class SampleLabel:
    """The sample in flight (blackboard ``keys.RECORD_LABEL``): index, commanded offset, grasp pose."""

    index: int
    x_m: float
    z_m: float
    beta_rad: float
    T_R_G: np.ndarray  # the commanded grasp pose, F_R

    def record(self) -> dict:
        return {"index": self.index, "x_m": self.x_m, "z_m": self.z_m, "beta_rad": self.beta_rad}


class DrawOffset(Leaf):
    """Draw the offset of the next sample (index = stored + rejected) and its grasp pose T_R_h @ offset."""

    def __init__(self, name: str, store, seed: int, p: AlignParams, *, target_key: str = keys.TARGET_T_R_H,
                 key: str = keys.RECORD_LABEL):
        super().__init__(name)
        self.store, self.seed, self.p, self.target_key, self.key = store, int(seed), p, target_key, key
        self.reads(target_key)
        self.writes(key)

    def step(self) -> Status:
        T_R_h = self.read_pose(self.target_key)
        index = len(self.store) + self.store.n_rejected
        x, z, beta = draw_offset(self.seed, index, self.p)
        label = SampleLabel(index, x, z, beta, T_R_h @ frames.grasp_offset(x, z, beta))
        self.write(self.key, label)
        self.feedback_message = f"sample {index}: x={x * 1e3:+.2f} mm z={z * 1e3:+.2f} mm beta={beta:+.4f} rad"
        return Status.SUCCESS


class NotHolding(Leaf):
    """SUCCESS when the last grasp closed on nothing (the gripper is not holding), else FAILURE."""

    def __init__(self, name: str, gripper):
        super().__init__(name)
        self.gripper = gripper

    def step(self) -> Status:
        if self.gripper.is_holding():
            self.feedback_message = "holding the part"
            return Status.FAILURE
        self.feedback_message = f"not holding (width {self.gripper.width():.4f} m)"
        return Status.SUCCESS


class RejectSample(Leaf):
    """Log the sample in flight in the store's rejected log (reason and offset); SUCCESS."""

    def __init__(self, name: str, store, gripper, *, reason: str = REJECT_NOT_HELD, key: str = keys.RECORD_LABEL,
                 detail: Optional[Callable[[], str]] = None, counter: Optional["RejectSample"] = None):
        super().__init__(name)
        self.store, self.gripper, self.reason, self.key, self.detail = store, gripper, reason, key, detail
        self.counter = counter  # share the in-a-row count with another RejectSample
        self.reads(key)
        self._in_a_row = 0

    @property
    def in_a_row(self) -> int:
        return self.counter.in_a_row if self.counter is not None else self._in_a_row

    @in_a_row.setter
    def in_a_row(self, v: int) -> None:
        if self.counter is not None:
            self.counter.in_a_row = v
        else:
            self._in_a_row = v

    def step(self) -> Status:
        label = self.read(self.key)
        record = dict(label.record(), grasp_width_m=float(self.gripper.width()))
        if self.detail is not None:
            record["detail"] = str(self.detail())
        try:
            self.store.reject(self.reason, record)
        except (ValueError, OSError) as e:
            raise BadInput(f"store.reject: {e}") from None
        self.in_a_row += 1
        self.feedback_message = f"sample {label.index} rejected: {self.reason} ({self.in_a_row} in a row)"
        return Status.SUCCESS


class RejectLimit(Leaf):
    """FAILURE once ``max_in_a_row`` grasps in a row held nothing (something is wrong), else SUCCESS."""

    def __init__(self, name: str, rejecter: RejectSample, max_in_a_row: int):
        super().__init__(name)
        self.rejecter, self.max_in_a_row = rejecter, int(max_in_a_row)

    def step(self) -> Status:
        if self.rejecter.in_a_row >= self.max_in_a_row:
            self.feedback_message = f"{self.rejecter.in_a_row} grasps in a row held nothing"
            return Status.FAILURE
        self.feedback_message = f"{self.rejecter.in_a_row} rejects in a row (limit {self.max_in_a_row})"
        return Status.SUCCESS


class ApproachFailed(Leaf):
    """SUCCESS when the guarded motion in (``guard``) ended in FAILURE (contact before the grasp pose, or
    the driver refused it), writing why to ``feedback_message``; FAILURE otherwise, so that any other
    failure of the grasp still fails the procedure."""

    def __init__(self, name: str, *guards: WrenchGuard):
        super().__init__(name)
        self.guards = guards

    def step(self) -> Status:
        failed = [g for g in self.guards if g.status == Status.FAILURE]
        if not failed:
            self.feedback_message = "the motion in did not fail"
            return Status.FAILURE
        msg = failed[0].feedback_message or failed[0].decorated.feedback_message or ""
        self.feedback_message = msg[4:] if msg.startswith("ok: ") else msg
        return Status.SUCCESS


class IsHolding(NotHolding):
    """SUCCESS when the gripper holds the part."""

    def step(self) -> Status:
        return Status.FAILURE if super().step() == Status.SUCCESS else Status.SUCCESS


class StoreSample(Leaf):
    """Append the sample in flight: tactile median, labels, measured pose, wrench, grasp width, index."""

    def __init__(self, name: str, store, gripper, rejecter: Optional[RejectSample] = None, *,
                 label_key: str = keys.RECORD_LABEL, tactile_key: str = keys.TACTILE_IMAGE,
                 wrench_key: str = keys.WRENCH, pose_key: str = keys.POSE_T_R_G):
        super().__init__(name)
        self.store, self.gripper, self.rejecter = store, gripper, rejecter
        self.label_key, self.tactile_key, self.wrench_key, self.pose_key = label_key, tactile_key, wrench_key, pose_key
        self.reads(label_key, tactile_key, wrench_key, pose_key)

    def step(self) -> Status:
        label = self.read(self.label_key)
        w = self.read(self.wrench_key)
        if not isinstance(w, Wrench):
            raise BadInput(f"{self.wrench_key}: expected a Wrench, got {type(w).__name__}")
        sample = {"tactile_rgb": self.read(self.tactile_key), "x_m": label.x_m, "z_m": label.z_m,
                  "beta_rad": label.beta_rad, "T_R_G": self.read_pose(self.pose_key), "wrench_G": w.as_array(),
                  "grasp_width_m": float(self.gripper.width()), "grasp_id": int(label.index)}
        try:
            n = self.store.append(sample) + 1
        except (ValueError, OSError) as e:
            raise BadInput(f"store.append: {e}") from None
        if self.rejecter is not None:
            self.rejecter.in_a_row = 0
        self.feedback_message = f"sample {label.index} stored ({n} in the store)"
        return Status.SUCCESS


# --- the tree ----------------------------------------------------------------------------------------
def load_refined_target(cell, state_dir=None) -> np.ndarray:
    """The refined target T~_R_h from the cell state file (``recordings.cell_state``, refine_target.py).

    ``state_dir``: the folder of the state file (default ``recordings/<cell name>/``). Raises
    ``recordings.cell_state.CellStateError`` (a ValueError) naming the file when there is no refined target.
    """
    from recordings import cell_state as cs

    path = cs.state_path(Path(state_dir) if state_dir else cs.default_state_dir(cell.name))
    state = cs.load_state(path)
    if state.refined is None:
        raise cs.CellStateError(f"{path}: no refined target T~_R_h (run trees/refine_target.py first)")
    return np.asarray(state.refined.T_R_h, dtype=float)


def build_tree(cell, params: Optional[AlignParams] = None, *, store=None, seed: int = 0,
               target: Optional[Callable[[], np.ndarray]] = None, target_source: str = "teach",
               seat: str = "none") -> py_trees.behaviour.Behaviour:
    """Build the alignment collection for ``cell`` and run the static guard check (raises if unsafe).

    ``store``: a ``ZarrStore`` / ``MemoryStore`` (default: a new MemoryStore, e.g. a dry run).
    ``target``: a zero-argument callable giving T_R_h at tick time; None asks the operator (Teach leaf),
    unless the store holds a target (resume). ``seat``: ``none`` (the part is seated already), ``teach``
    (the operator seats it; the pose it reports is not used), ``insert`` (guarded insertion at the target).
    """
    p = (params or AlignParams()).validated()
    if seat not in ("none", "teach", "insert"):
        raise ValueError(f"seat: expected none, teach or insert, got {seat!r}")
    store = store if store is not None else MemoryStore()
    arm, gripper, clock = cell.arm, cell.gripper, cell.clock
    free = WrenchLimit(force_n=p.free_motion_force_n, torque_nm=p.free_motion_torque_nm)
    seat_limit = WrenchLimit(force_n=p.seat_force_n, torque_nm=p.seat_torque_nm)
    back = frames.translation(z_m=-p.retract_m)

    stored = getattr(store, "stored_target", None)
    if stored is not None:
        target, target_source = (lambda: stored), "stored"
    prepare = []
    if target is None:
        prepare.append(Teach("Teach", arm))
        if seat == "teach":
            seat = "none"  # Teach has seated it
    else:
        if seat == "teach":
            prepare.append(_SeatByOperator("SeatByOperator", arm))
        prepare.append(SetTarget("SetTarget", target))
    if seat == "insert":
        above = MoveTo("MoveAboveTarget", arm, free, target_key=keys.TARGET_T_R_H,
                       convert=lambda T: np.asarray(T) @ frames.translation(z_m=-p.seat_approach_m),
                       speed_scale=p.move_speed_scale)
        insert = MoveTo("InsertAtTarget", arm, seat_limit, target_key=keys.TARGET_T_R_H,
                        speed_scale=p.seat_speed_scale)
        prepare.append(py_trees.composites.Sequence("SeatPart", memory=True, children=[
            TareWrench("TareBeforeSeat", arm),
            WrenchGuard("SeatAboveGuard", above, arm, free),
            WrenchGuard("SeatGuard", insert, arm, seat_limit)]))

    def metadata_fn(T_R_h):
        return collection_metadata(cell, p, seed=seed, T_R_h=T_R_h, target_source=target_source)

    rejecter = RejectSample("RejectSample", store, gripper)
    retreat = p.safety.retreat
    near = frames.translation(z_m=-p.contact_zone_m)
    near_guard = WrenchGuard("NearGuard", MoveTo("MoveNear", arm, free, target_key=keys.RECORD_LABEL,
                                                 convert=lambda lab: lab.T_R_G @ near,
                                                 speed_scale=p.approach_speed_scale), arm, free)
    in_guard = WrenchGuard("InGuard", MoveTo("MoveIn", arm, free, target_key=keys.RECORD_LABEL,
                                             convert=lambda lab: lab.T_R_G, speed_scale=p.contact_speed_scale),
                           arm, free)
    approach_failed = ApproachFailed("ApproachFailed", near_guard, in_guard)
    grasp_and_record = py_trees.composites.Sequence("GraspAndRecord", memory=True, children=[
        near_guard,
        in_guard,
        CloseGripper("CloseGripper", gripper, force_n=p.grasp_force_n, require_object=False),
        py_trees.composites.Selector("KeepOrReject", memory=True, children=[
            py_trees.composites.Sequence("Reject", memory=True, children=[
                NotHolding("NotHolding", gripper), rejecter]),
            py_trees.composites.Sequence("Keep", memory=True, children=[
                IsHolding("IsHolding", gripper),
                ReadTactile("ReadTactile", cell.tactile, n_frames=int(p.tactile_median_frames)),
                ReadWrench("ReadWrench", arm, pose_key=keys.POSE_T_R_G),
                StoreSample("StoreSample", store, gripper, rejecter)]),
        ]),
        OpenGripper("Release", gripper, width_m=p.open_width_m),
    ])
    # The fingers met the board or the rim on the way in (or the pose was refused): log the sample as
    # rejected, back out compliantly along -z of F_G, guarded, and go on with the next sample.
    blocked = py_trees.composites.Sequence("ApproachBlocked", memory=True, children=[
        approach_failed,
        RejectSample("RejectBlocked", store, gripper, reason=REJECT_BLOCKED, counter=rejecter,
                     detail=lambda: approach_failed.feedback_message),
        StopArm("StopArm", arm),
        WrenchGuard("BackOutGuard", MoveBy("BackOut", arm, retreat.limit, offset=back, frame=Frame.GRIPPER,
                                           speed_scale=retreat.speed_scale, stiffness=retreat.stiffness),
                    arm, retreat.limit),
    ])
    sample = py_trees.composites.Sequence("Sample", memory=True, children=[
        DrawOffset("DrawOffset", store, seed, p),
        OpenGripper("OpenGripper", gripper, width_m=p.open_width_m),
        WrenchGuard("OutGuard", MoveBy("MoveOut", arm, free, offset=back, frame=Frame.GRIPPER,
                                       speed_scale=p.move_speed_scale), arm, free),
        WrenchGuard("OverGuard", MoveTo("MoveOver", arm, free, target_key=keys.RECORD_LABEL,
                                        convert=lambda lab: lab.T_R_G @ back, speed_scale=p.move_speed_scale),
                    arm, free),
        TareWrench("TareWrench", arm),
        py_trees.composites.Selector("GraspOrSkip", memory=True, children=[grasp_and_record, blocked]),
        RejectLimit("RejectLimit", rejecter, int(p.max_consecutive_rejects)),
    ])
    procedure = py_trees.composites.Sequence("AlignCollection", memory=True, children=[
        *prepare,
        OpenStore("OpenStore", store, metadata_fn),
        RepeatUntilDone("SampleLoop", sample, done=lambda: len(store) >= int(p.samples),
                        idle_message="nothing left to collect"),
        OpenGripper("OpenAtEnd", gripper, width_m=p.open_width_m),
        WrenchGuard("LeaveGuard", MoveBy("LeaveSeatedPart", arm, free, offset=back, frame=Frame.GRIPPER,
                                         speed_scale=p.move_speed_scale), arm, free),
    ])
    root = py_trees.composites.Sequence("CollectAlign", memory=True, children=[
        guarded(procedure, arm, clock, p.safety.retreat, name="GuardedAlignCollection")])
    root.store = store
    return checked(root, p.safety.max_guard_limit)


class _SeatByOperator(Leaf):
    """Ask the operator to seat the held part (``arm.teach()``); the pose it reports is not used."""

    def __init__(self, name: str, arm):
        super().__init__(name)
        self.arm = arm

    def step(self) -> Status:
        check_pose(self.arm.teach(), "pose from arm.teach()")
        self.feedback_message = "part seated by the operator"
        return Status.SUCCESS


# --- the command line --------------------------------------------------------------------------------
_CLI_SKIP = ("safety", "samples")


def _add_param_args(parser: argparse.ArgumentParser) -> None:
    """One option per field of AlignParams (tuples take their values in a row)."""
    levels = dict(type=int, nargs=3, metavar=("NX", "NZ", "NBETA"),
                  help="draw from evenly spaced levels instead of continuously (e.g. 5 10 20)")
    add_param_args(parser, AlignParams, _CLI_SKIP, special={"levels": levels}, tuple_metavar=("LO", "HI"))


def params_from_args(args: argparse.Namespace) -> AlignParams:
    return AlignParams(samples=args.samples, **param_values(args, AlignParams, _CLI_SKIP)).validated()


def main(argv=None) -> int:
    from trees import cli

    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]))
    parser.add_argument("--samples", type=int, default=AlignParams.samples,
                        help=f"samples to store (paper: {AlignParams.samples})")
    add_store_args(parser, DEFAULT_OUT)
    parser.add_argument("--target-from", choices=("teach", "state"), default="teach",
                        help="target pose: ask the operator (teach) or the refined T~_R_h of the cell state file")
    parser.add_argument("--state", metavar="DIR", default=None,
                        help="folder of the cell state file for --target-from state (default recordings/<cell name>/)")
    parser.add_argument("--seat", choices=("auto", "none", "teach", "insert"), default="auto",
                        help="how the part gets seated before the first sample (auto: teach seats it; "
                             "with a stored or state target, the sim's operator re-seats it, hardware: none)")
    add_run_args(parser, SIM_TEACH_GRASP, ": the low grasp where the paper's z range starts")
    _add_param_args(parser)
    args, p = parse(parser, argv, params_from_args)

    cell = make_cell(args)
    try:
        store = ZarrStore(args.out, align_arrays(cell), resume=args.resume)
    except (FileExistsError, ValueError, KeyError) as e:
        cell.close()
        parser.error(str(e))
    target, source = None, "teach"
    if args.target_from == "state" and store.stored_target is None:
        try:
            T_state = load_refined_target(cell, args.state)
        except ValueError as e:
            cell.close()
            parser.error(f"--target-from state: {e}")
        target, source = (lambda: T_state), "state (refined T~_R_h)"
    seat = args.seat
    if seat == "auto":
        uses_teach = target is None and store.stored_target is None
        seat = "none" if uses_teach or args.driver == "hardware" else "teach"
    if store.stored_target is not None:
        differ = store.differences(collection_metadata(cell, p, seed=args.seed, T_R_h=store.stored_target,
                                                       target_source="stored"))
        refuse_other_settings(parser, cell, args.out, differ)
    root = build_tree(cell, p, store=store, seed=args.seed, target=target, target_source=source, seat=seat)

    monitor = Monitor(cell, store, p.samples, desc="collect_align", postfix=lambda: {"rejected": store.n_rejected},
                      quiet=args.quiet)
    try:
        result = run_monitored(root, cell, args, monitor, 3000 * p.samples)
    finally:
        monitor.close()
        store.close()
        cell.close()
    print_summary("collect_align", result, args.out, store, monitor, reasons=store.reasons)
    return 0 if result.succeeded and len(store) >= p.samples else 1


if __name__ == "__main__":
    sys.exit(main())
