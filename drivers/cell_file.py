"""The hardware cell file (TOML): load it with tomllib and validate every field, naming the bad one.

A cell file describes one real cell: the Franka's host, the DIGIT's and the RealSense's serials, the
flange-to-TCP and hand-to-camera transforms, the collision-free workspace box above the receptacle
(the paper's assumption 4), force, stiffness and collision settings and the relative dynamics, and optionally
the fixed window of the camera's frame that the camera driver delivers (drivers/camera_window.py).
``drivers/cells/example.toml`` documents each field; this module is the single reader of the format.

Frames: F_R the robot base, F_F the Franka flange (the hand and camera mount are fixed to it; the
"hand" of ``T_hand_camera`` is this flange frame), F_G the TCP between the fingertips, F_C the camera's
optical frame (z forward, x right, y down). Transforms are given as ``{ translation_m = [x, y, z],
rotvec_rad = [rx, ry, rz] }`` (rotation vector: axis times angle).
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation

from drivers import frames
from drivers.camera_window import window_problem


class CellFileError(ValueError):
    """A cell file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class WorkspaceBox:
    """The collision-free box above the receptacle, in F_R, that every TCP target must stay inside."""

    min_m: np.ndarray  # (x, y, z) lower corner in F_R, m
    max_m: np.ndarray  # (x, y, z) upper corner in F_R, m
    #: Largest angle between the TCP's approach axis (z of F_G) and the box's down axis (-z of F_R).
    max_tilt_rad: float

    def violation(self, T_R_G: np.ndarray) -> str:
        """Why ``T_R_G`` leaves the box ("" when it is inside)."""
        p = T_R_G[:3, 3]
        for i, axis in enumerate("xyz"):
            if not self.min_m[i] <= p[i] <= self.max_m[i]:
                return (f"target TCP {axis} = {p[i]:+.4f} m is outside the workspace box "
                        f"[{self.min_m[i]:+.4f}, {self.max_m[i]:+.4f}] m in F_R")
        tilt = math.acos(float(np.clip(-T_R_G[2, 2], -1.0, 1.0)))
        if tilt > self.max_tilt_rad:
            return (f"target approach axis is tilted {tilt:.4f} rad from straight down, more than the "
                    f"workspace's max_tilt_rad = {self.max_tilt_rad:.4f}")
        return ""


@dataclass(frozen=True)
class RobotSettings:
    """Connection, frames, dynamics and safety settings of the Franka arm."""

    host: str
    T_flange_tcp: np.ndarray  # F_G in F_F
    relative_dynamics_factor: tuple  # (velocity, acceleration, jerk), each in (0, 1]
    collision_torque_thresholds_nm: tuple  # 7 joint torques; the robot's own reflex above these
    collision_force_thresholds: tuple  # (fx, fy, fz) N and (tx, ty, tz) N·m; the robot's own reflex
    max_force_limit_n: float  # cap on every motion's WrenchLimit.force_n
    max_torque_limit_nm: float  # cap on every motion's WrenchLimit.torque_nm
    max_translational_stiffness_n_per_m: float  # cap on a compliant motion's stiffness
    max_rotational_stiffness_nm_per_rad: float
    done_tolerance_m: float  # a compliant (impedance) motion is done within this distance ...
    done_tolerance_rad: float  # ... and this angle of its target
    desk_user: str  # Franka Desk user for pilot-button confirmation in teach ("" = Enter on stdin)
    #: The Desk API of the robot: "system5" (an FR3 on System 5 or later) or "legacy" (a Panda, or an FR3
    #: before System 5); used only when ``desk_user`` is set.
    desk_api: str = "system5"


@dataclass(frozen=True)
class GripperSettings:
    """Franka Hand settings for the part's grasp."""

    speed_m_per_s: float
    grasp_width_m: float  # the part's width between the fingers
    epsilon_inner_m: float  # grasp succeeds if width - inner < d < width + outer
    epsilon_outer_m: float


@dataclass(frozen=True)
class DigitSettings:
    """The DIGIT tactile sensor and how its raw image maps onto the protocol's orientation."""

    serial: str
    intensity: int  # LED intensity 0..15
    flip_rows: bool  # mirror the raw sensor image top-bottom so rows run along +z of F_G
    flip_cols: bool  # mirror it left-right so columns run along +x of F_G


@dataclass(frozen=True)
class CameraSettings:
    """The wrist RealSense colour stream, and the fixed window of its frame the driver delivers, if any."""

    serial: str
    width: int
    height: int
    fps: int
    frame_timeout_s: float
    T_hand_camera: np.ndarray  # F_C (optical frame) in F_F
    #: The window (drivers/camera_window.py): its top-left pixel (u0, v0) in the frame and its size (W, H), px;
    #: both None: the whole frame is delivered.
    window_origin_px: Optional[tuple] = None
    window_size_px: Optional[tuple] = None

    @property
    def image_size_px(self) -> tuple:
        """(W, H) of the images the camera delivers: the window's where one is set, else the frame's."""
        return self.window_size_px if self.window_size_px is not None else (self.width, self.height)


@dataclass(frozen=True)
class CellSettings:
    """Everything a hardware cell is built from."""

    path: Path
    name: str
    robot: RobotSettings
    gripper: GripperSettings
    digit: DigitSettings
    camera: CameraSettings
    workspace: WorkspaceBox

    @property
    def T_G_C(self) -> np.ndarray:
        """Camera optical frame in F_G."""
        return frames.inv(self.robot.T_flange_tcp) @ self.camera.T_hand_camera


#: ``_Reader.raw``'s default for an optional field that has no value of its own.
_ABSENT = object()


class _Reader:
    """Reads typed, range-checked fields out of the parsed TOML and names each bad one."""

    def __init__(self, path: Path, data: dict):
        self.path = path
        self.data = data
        self.seen: set = set()

    def fail(self, field: str, what: str) -> CellFileError:
        return CellFileError(f"cell file {self.path}: field '{field}' {what}")

    def raw(self, field: str, default=None):
        """The value at dotted ``field``; ``default`` None means the field is required."""
        node = self.data
        parts = field.split(".")
        for i, part in enumerate(parts):
            if not isinstance(node, dict):
                raise self.fail(field, f"is missing ('{'.'.join(parts[:i])}' is not a table)")
            if part not in node:
                if default is not None:
                    return default
                raise self.fail(field, "is missing")
            node = node[part]
        self.seen.add(field)
        return node

    def text(self, field: str, default: str | None = None) -> str:
        v = self.raw(field, default)
        if not isinstance(v, str) or (default is None and not v.strip()):
            raise self.fail(field, f"must be a non-empty string, got {v!r}")
        return v

    def number(self, field: str, lo: float, hi: float, *, lo_open: bool = False, default=None) -> float:
        v = self.raw(field, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise self.fail(field, f"must be a number, got {v!r}")
        if v < lo or v > hi or (lo_open and v == lo):
            left = "(" if lo_open else "["
            raise self.fail(field, f"must be in {left}{lo:g}, {hi:g}], got {v!r}")
        return float(v)

    def integer(self, field: str, allowed) -> int:
        v = self.raw(field)
        if isinstance(v, bool) or not isinstance(v, int) or v not in allowed:
            what = (f"an integer in [{allowed[0]}, {allowed[-1]}]" if isinstance(allowed, range)
                    else f"one of {sorted(allowed)}")
            raise self.fail(field, f"must be {what}, got {v!r}")
        return v

    def pixels(self, field: str, lo: int) -> Optional[tuple]:
        """An optional pair of integers >= ``lo``, px; None when the field is absent."""
        v = self.raw(field, _ABSENT)
        if v is _ABSENT:
            return None
        if (not isinstance(v, list) or len(v) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) or x < lo for x in v)):
            raise self.fail(field, f"must be a list of 2 integers >= {lo} (px), got {v!r}")
        return tuple(v)

    def choice(self, field: str, allowed: tuple, default: str) -> str:
        v = self.raw(field, default)
        if v not in allowed:
            raise self.fail(field, f"must be one of {', '.join(repr(a) for a in allowed)}, got {v!r}")
        return v

    def flag(self, field: str, default: bool) -> bool:
        v = self.raw(field, default)
        if not isinstance(v, bool):
            raise self.fail(field, f"must be true or false, got {v!r}")
        return v

    def vector(self, field: str, n: int, lo: float, hi: float, *, lo_open: bool = False) -> tuple:
        v = self.raw(field)
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(field, f"must be a list of {n} numbers, got {v!r}")
        for i, x in enumerate(v):
            ok = (not isinstance(x, bool) and isinstance(x, (int, float)) and lo <= x <= hi
                  and not (lo_open and x == lo))
            if not ok:
                left = "(" if lo_open else "["
                raise self.fail(field, f"element {i} must be a number in {left}{lo:g}, {hi:g}], got {x!r}")
        return tuple(float(x) for x in v)

    def transform(self, field: str, max_translation_m: float) -> np.ndarray:
        t = self.vector(f"{field}.translation_m", 3, -max_translation_m, max_translation_m)
        r = self.vector(f"{field}.rotvec_rad", 3, -2 * math.pi, 2 * math.pi)
        return frames.pose(Rotation.from_rotvec(r), t)

    def reject_unknown(self) -> None:
        def walk(node: dict, prefix: str):
            for key, value in node.items():
                name = f"{prefix}{key}"
                if name in self.seen:
                    continue
                if isinstance(value, dict) and any(s.startswith(name + ".") for s in self.seen):
                    walk(value, name + ".")
                else:
                    raise self.fail(name, "is not a known cell-file field (misspelt?)")
        walk(self.data, "")


#: Largest |translation| accepted in a mount transform (flange-to-TCP, hand-to-camera), m.
MAX_MOUNT_OFFSET_M = 0.5
#: Largest coordinate accepted for the workspace box in F_R (the Franka's reach), m.
MAX_REACH_M = 1.2
#: Hard ceilings the cell file may not exceed (the Franka's collision thresholds go to 100 N / N·m).
CEILING_FORCE_N = 100.0
CEILING_TORQUE_NM = 100.0
CEILING_STIFFNESS_N_PER_M = 3000.0
CEILING_STIFFNESS_NM_PER_RAD = 300.0
#: ``robot.desk_api``: the Franka Desk API the pilot-button session speaks (drivers/franka.py, DESK_CLASSES).
DESK_APIS = ("system5", "legacy")


def load_cell_file(path: str | Path) -> CellSettings:
    """Parse and validate the cell file at ``path``; raise :class:`CellFileError` naming the bad field."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as e:
        raise CellFileError(f"cell file {path}: cannot be read ({e.strerror or e})") from e
    except tomllib.TOMLDecodeError as e:
        raise CellFileError(f"cell file {path}: is not valid TOML ({e})") from e
    r = _Reader(path, data)
    settings = CellSettings(
        path=path,
        name=r.text("name"),
        robot=_robot(r),
        gripper=_gripper(r),
        digit=DigitSettings(
            serial=r.text("digit.serial"),
            intensity=r.integer("digit.intensity", range(0, 16)),
            flip_rows=r.flag("digit.flip_rows", False),
            flip_cols=r.flag("digit.flip_cols", False),
        ),
        camera=_camera(r),
        workspace=_workspace(r),
    )
    r.reject_unknown()
    return settings


def _robot(r: _Reader) -> RobotSettings:
    max_force = r.number("robot.max_force_limit_n", 0.0, CEILING_FORCE_N, lo_open=True)
    max_torque = r.number("robot.max_torque_limit_nm", 0.0, CEILING_TORQUE_NM, lo_open=True)
    collision_force = r.vector("robot.collision_force_thresholds", 6, 0.0, CEILING_FORCE_N, lo_open=True)
    # The caps must sit below the robot's own Cartesian collision reflex, so that the per-motion Reaction
    # (force) and the driver's poll (torque) stop a motion before the reflex does: a force of norm L reaches
    # no axis threshold above L.
    if max_force >= min(collision_force[:3]):
        raise r.fail("robot.max_force_limit_n", f"must sit below the collision force thresholds "
                     f"(robot.collision_force_thresholds fx, fy, fz: {list(collision_force[:3])}), got {max_force:g}")
    if max_torque >= min(collision_force[3:]):
        raise r.fail("robot.max_torque_limit_nm", f"must sit below the collision torque thresholds "
                     f"(robot.collision_force_thresholds tx, ty, tz: {list(collision_force[3:])}), got {max_torque:g}")
    return RobotSettings(
        host=r.text("robot.host"),
        T_flange_tcp=r.transform("robot.T_flange_tcp", MAX_MOUNT_OFFSET_M),
        relative_dynamics_factor=r.vector("robot.relative_dynamics_factor", 3, 0.0, 1.0, lo_open=True),
        collision_torque_thresholds_nm=r.vector("robot.collision_torque_thresholds_nm", 7, 0.0,
                                                CEILING_TORQUE_NM, lo_open=True),
        collision_force_thresholds=collision_force,
        max_force_limit_n=max_force,
        max_torque_limit_nm=max_torque,
        max_translational_stiffness_n_per_m=r.number("robot.max_translational_stiffness_n_per_m", 0.0,
                                                     CEILING_STIFFNESS_N_PER_M, lo_open=True),
        max_rotational_stiffness_nm_per_rad=r.number("robot.max_rotational_stiffness_nm_per_rad", 0.0,
                                                     CEILING_STIFFNESS_NM_PER_RAD, lo_open=True),
        done_tolerance_m=r.number("robot.done_tolerance_m", 0.0, 0.01, lo_open=True),
        done_tolerance_rad=r.number("robot.done_tolerance_rad", 0.0, 0.1, lo_open=True),
        desk_user=r.text("robot.desk_user", ""),
        desk_api=r.choice("robot.desk_api", DESK_APIS, "system5"),
    )


def _camera(r: _Reader) -> CameraSettings:
    serial = r.text("camera.serial")
    width = r.integer("camera.width", {424, 640, 848, 1280, 1920})
    height = r.integer("camera.height", {240, 360, 480, 720, 800, 1080})
    origin, size = r.pixels("camera.window_origin_px", 0), r.pixels("camera.window_size_px", 1)
    if (origin is None) != (size is None):
        absent = "camera.window_size_px" if size is None else "camera.window_origin_px"
        raise r.fail(absent, "is missing (a window needs both camera.window_origin_px and camera.window_size_px)")
    if origin is not None and window_problem(origin, size, width, height):
        raise r.fail("camera.window_size_px", f"{list(size)} at camera.window_origin_px {list(origin)} must lie "
                                              f"inside the {width}x{height} frame (camera.width x camera.height)")
    return CameraSettings(
        serial=serial,
        width=width,
        height=height,
        fps=r.integer("camera.fps", {6, 15, 30, 60}),
        frame_timeout_s=r.number("camera.frame_timeout_s", 0.0, 10.0, lo_open=True),
        T_hand_camera=r.transform("camera.T_hand_camera", MAX_MOUNT_OFFSET_M),
        window_origin_px=origin,
        window_size_px=size,
    )


def _gripper(r: _Reader) -> GripperSettings:
    return GripperSettings(
        speed_m_per_s=r.number("gripper.speed_m_per_s", 0.0, 0.1, lo_open=True),
        grasp_width_m=r.number("gripper.grasp_width_m", 0.0, 0.08),
        epsilon_inner_m=r.number("gripper.epsilon_inner_m", 0.0, 0.08),
        epsilon_outer_m=r.number("gripper.epsilon_outer_m", 0.0, 0.08),
    )


def _workspace(r: _Reader) -> WorkspaceBox:
    lo = np.array(r.vector("workspace.min_m", 3, -MAX_REACH_M, MAX_REACH_M))
    hi = np.array(r.vector("workspace.max_m", 3, -MAX_REACH_M, MAX_REACH_M))
    for i, axis in enumerate("xyz"):
        if lo[i] >= hi[i]:
            raise r.fail("workspace.max_m", f"must exceed workspace.min_m on {axis}, "
                                            f"got {hi[i]:g} <= {lo[i]:g}")
    return WorkspaceBox(lo, hi, r.number("workspace.max_tilt_rad", 0.0, math.pi / 2))
