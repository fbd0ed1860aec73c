"""The dry run of a hardware cell (``--driver hardware --cell FILE --dry-run``): the hardware drivers
(drivers/franka.py, digit.py, realsense.py, put together by drivers/hardware.py) run unchanged on stand-ins of
the vendor modules, in a small fake world, so that an integrator can walk every procedure before the first
real motion. Nothing connects to a device, and nothing a dry run prints is a measurement.

What is replaced: franky's ``Robot``, ``Gripper``, ``Desk``/``DeskWebSession`` and ``Reaction`` (franky's
motion types, ``Affine``, ``Measure`` and the conditions stay franky's own: franky-control must be installed),
digit-interface's ``Digit`` and pyrealsense2's ``pipeline``/``config`` (those two need not be installed).
The stand-ins are the vendor fakes of drivers/vendor_fakes.py, which follow the vendors' sources, with
the fake world below driving them; the cell's clock is simulated (``drivers.fake.FakeClock``), so a dry run
runs as fast as the CPU allows.

The fake world (``DryRunWorld``; its numbers are ``DryRunParams``, dry-run values, none measured):

* A receptacle straight below the centre of the cell file's workspace box, its seated TCP pose
  ``floor_clearance_m`` above the box's floor (the cell file says the floor sits a few mm below it), open
  ``depth_m`` deep with ``clearance_m`` of lateral play. Each dry run starts as a procedure on hardware does:
  the part seated and held at the reference grasp, the arm where an operator left it (``teach_offset_m``
  off the receptacle's axis, within the play).
* The wrench: a spring of ``stiffness_n_per_m`` wherever the held part's tip goes into the bottom, into the
  board's face (when it misses the opening) or into the walls, and a torsional one when the part inside is
  turned about its axis beyond the yaw play (tilt is not modelled); reported as libfranka's ``O_F_ext_hat_K`` (the
  wrench on the environment in base axes at K), with a payload bias in base axes (``payload_bias_n``: the
  driver's tare must take it off) and seeded noise. The robot's collision thresholds (cell file) end a motion
  with a ``ControlException`` as libfranka's reflex does.
* Motions: a pose motion runs a minimum-jerk path to its target at franky's velocity and acceleration
  limits times the relative dynamics (the cell file's times the motion's), rigidly; an impedance motion
  runs the same path but yields to contact as its stiffness says (a quasi-static spring balance); a stop
  motion holds where it is. The 1 kHz loop is stepped in 1 ms steps: each step evaluates the running motion's
  Reaction conditions (the very ``franky.Condition`` the driver built, read from its printed expression) and,
  when one holds, switches to the reaction's motion and calls its callbacks, as franky's control loop does.
* The gripper moves its fingers at the commanded speed; a grasp holds the part when the part is between the
  fingers (``grasp_width_m`` of the cell file), and opening lets go of it (the part stays where it was let go:
  there is no gravity).
* Tactile frames (240 x 320, the DIGIT's QVGA): a gel under three lights with the imprint of the held part
  where the grasp puts it (rows along +z of F_G, columns along +x), written back into the sensor's raw
  orientation as the cell file's ``digit.flip_*`` say, so the driver's flips undo it. Camera frames (the cell
  file's size): the board, the receptacle's opening and the plug, seen through the cell file's camera mount
  with nominal pinhole intrinsics.
* The operator's confirmation in teach is given at once and said so (the Enter prompt; with
  ``robot.desk_user`` the pilot's check button, through the fake Desk, so the Desk path runs too).
"""
from __future__ import annotations

import collections
import dataclasses
import re
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

import cv2
import numpy as np

from drivers import frames
from drivers.cell_file import CellSettings, load_cell_file
from drivers.fake import FakeClock
from drivers.hardware import Vendors, make_hardware_cell, require
from drivers.vendor_fakes import (FakeConfig, FakeDesk, FakeDigit, FakeFuture, FakeGripper, FakeIntrinsics,
                                  FakePipeline, FakeRobot)

#: What every dry run says first, and what its results are.
BANNER = ("DRY RUN: the hardware drivers run on stand-ins of franky, digit-interface and pyrealsense2 in a fake "
          "world (drivers/dry_run.py); no device is connected, nothing moves, time is simulated. Its forces, "
          "images, poses and results are NOT measurements.")
#: Appended to what a dry run's results are written to (cell name suffix): a dry run's state and stores never
#: pass for the real cell's.
NAME_SUFFIX = "-dry-run"
#: The 1 kHz control loop's step, s.
CONTROL_STEP_S = 0.001
#: Franka's Cartesian limits (franky's defaults for a relative dynamics factor of 1): m/s, m/s^2, rad/s, rad/s^2.
MAX_VELOCITY_M_PER_S = 1.7
MAX_ACCELERATION_M_PER_S2 = 13.0
MAX_ROTATION_RAD_PER_S = 2.5
MAX_ANGULAR_ACCELERATION_RAD_PER_S2 = 25.0
#: How long franky's stop motions take to come to rest in the dry run, s (CartesianStopMotion holds 50 ms).
STOP_DURATION_S = 0.05


def note(message: str) -> None:
    """A dry-run note: on the procedures' logger ("vtinsert", console and log file) once it is set up, else
    on stdout."""
    import logging

    if logging.getLogger("vtinsert").handlers:
        logging.getLogger("vtinsert.dry_run").info(message)
    else:
        print(message, flush=True)


@dataclass(frozen=True)
class DryRunParams:
    """The fake world's numbers: dry-run values, chosen so that the procedures have something to find."""

    #: the seated TCP this far above the workspace box's floor, m
    floor_clearance_m: float = 0.005
    #: how deep the part goes into the receptacle (what find_zmin should find, to within its 1 mm step), m
    depth_m: float = 0.008
    #: lateral play of the part in the receptacle, each side, m
    clearance_m: float = 0.0003
    #: a tip this close to the receptacle's axis enters the opening (the chamfer); farther out it meets the face, m
    capture_m: float = 0.002
    #: spring of the bottom, the face and the walls, N/m
    stiffness_n_per_m: float = 10000.0
    #: yaw play of the part in the receptacle (about its axis), each side, rad
    yaw_play_rad: float = 0.003
    #: torsional spring of the walls beyond the yaw play, N·m/rad
    rotational_stiffness_nm_per_rad: float = 20.0
    #: where the operator left the seated part, (x, y) from the receptacle's axis in F_R, m
    teach_offset_m: tuple = (0.0002, -0.0001)
    #: payload error in O_F_ext_hat_K (base axes), N: the driver's tare takes it off
    payload_bias_n: tuple = (0.0, 0.0, -0.3)
    #: standard deviation of the force noise, N
    force_noise_n: float = 0.02
    #: the part: width along x of F_p, thickness along y, length above the tip (the DIGIT imprint, the camera), m
    part_size_m: tuple = (0.012, 0.0045, 0.030)
    #: the receptacle's opening in the board, along x and y of the receptacle frame, m
    opening_m: tuple = (0.0125, 0.0051)
    #: seed of the noise
    seed: int = 0


class DryRunWorld:
    """The fake world of one dry run on ``settings``' cell, stepped by ``clock`` (``FakeClock.subscribe``).

    Frames: the receptacle frame F_rec is the seated TCP pose (z down, into the receptacle); the part frame F_p
    has its origin at the plug's tip, z along its insertion axis; held, the part keeps its pose in F_G.
    """

    def __init__(self, settings: CellSettings, clock: FakeClock, params: Optional[DryRunParams] = None,
                 say: Callable[[str], None] = note):
        self.settings, self.clock, self.params, self.say = settings, clock, params or DryRunParams(), say
        p = self.params
        ws = settings.workspace
        centre = 0.5 * (ws.min_m + ws.max_m)
        self.T_R_rec = frames.translation(centre[0], centre[1], ws.min_m[2] + p.floor_clearance_m) @ frames.rot_x(np.pi)
        start = self.T_R_rec.copy()
        start[:2, 3] += np.asarray(p.teach_offset_m, dtype=float)
        #: the TCP pose the arm starts at (the part seated, held at the reference grasp)
        self.T_R_G_start = start
        self.T_R_p = start.copy()
        self.T_G_p: Optional[np.ndarray] = np.eye(4)
        self.rng = np.random.default_rng(p.seed)
        self.robot: Optional[DryRunRobot] = None
        self.gripper: Optional[DryRunGripper] = None
        self.confirmations = 0
        self._t = clock.now()
        clock.subscribe(self._on_advance)

    # --- time ----------------------------------------------------------------------------------------------
    def _on_advance(self) -> None:
        dt, self._t = self.clock.now() - self._t, self.clock.now()
        if self.robot is not None:
            self.robot.run_for(dt)
        if self.gripper is not None:
            self.gripper.step()

    # --- the part --------------------------------------------------------------------------------------------
    @property
    def held(self) -> bool:
        return self.T_G_p is not None

    def part_pose(self, T_R_G: np.ndarray) -> np.ndarray:
        """The part's pose in F_R with the TCP at ``T_R_G`` (where it was let go, when not held)."""
        return T_R_G @ self.T_G_p if self.held else self.T_R_p

    def between_fingers(self, T_R_G: np.ndarray) -> bool:
        """Whether closing the fingers at ``T_R_G`` takes the part: its tip within the pads' reach in F_G."""
        if self.held:
            return True
        tip = (frames.inv(T_R_G) @ self.T_R_p)[:3, 3]
        return abs(tip[0]) < 0.008 and abs(tip[1]) < 0.003 and -0.008 < tip[2] < self.params.part_size_m[2]

    def attach(self, T_R_G: np.ndarray) -> None:
        if not self.held:
            self.T_G_p = frames.inv(T_R_G) @ self.T_R_p

    def release(self, T_R_G: np.ndarray) -> None:
        if self.held:
            self.T_R_p = T_R_G @ self.T_G_p
            self.T_G_p = None

    # --- contact ---------------------------------------------------------------------------------------------
    def _regions(self, q: np.ndarray) -> tuple:
        """(inside the opening, the height of the floor below the tip along z of F_rec) for a tip at ``q``."""
        p = self.params
        inside = abs(q[0]) <= p.capture_m and abs(q[1]) <= p.capture_m
        return inside, (0.0 if inside else -p.depth_m)

    def tip_in_receptacle(self, T_R_G: np.ndarray) -> np.ndarray:
        """The held part's tip in F_rec (z down: 0 seated, -depth at the face)."""
        return (frames.inv(self.T_R_rec) @ self.part_pose(T_R_G))[:3, 3]

    def contact_force_rec(self, q: np.ndarray) -> np.ndarray:
        """The force the part exerts on the receptacle and board, in F_rec, for a tip at ``q`` (F_rec)."""
        p, k = self.params, self.params.stiffness_n_per_m
        f = np.zeros(3)
        if q[2] <= -p.depth_m:  # above the face: free
            return f
        inside, floor = self._regions(q)
        f[2] = k * max(q[2] - floor, 0.0)
        if inside:
            for i in (0, 1):
                f[i] = k * np.sign(q[i]) * max(abs(q[i]) - p.clearance_m, 0.0)
        return f

    def contact_torque_rec(self, T_R_G: np.ndarray) -> float:
        """The torque about the receptacle's axis (z of F_rec) the held part exerts on the walls when it is
        inside and turned beyond the yaw play, N·m."""
        p = self.params
        q = self.tip_in_receptacle(T_R_G)
        if q[2] <= -p.depth_m or not self._regions(q)[0]:
            return 0.0
        R = self.T_R_rec[:3, :3].T @ self.part_pose(T_R_G)[:3, :3]
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        return p.rotational_stiffness_nm_per_rad * np.sign(yaw) * max(abs(yaw) - p.yaw_play_rad, 0.0)

    def yield_to_contact(self, T_R_G_cmd: np.ndarray, stiffness_n_per_m: float) -> np.ndarray:
        """The TCP pose where an impedance motion commanded to ``T_R_G_cmd`` comes to rest against the contact
        springs (each axis of F_rec on its own: robot spring and contact spring in balance)."""
        if not self.held:
            return T_R_G_cmd
        p, k = self.params, self.params.stiffness_n_per_m
        c = self.tip_in_receptacle(T_R_G_cmd)
        if c[2] <= -p.depth_m:
            return T_R_G_cmd
        q = c.copy()
        inside, floor = self._regions(c)
        w = k / (k + stiffness_n_per_m)
        if c[2] > floor:
            q[2] = c[2] - w * (c[2] - floor)
        if inside:
            for i in (0, 1):
                excess = abs(c[i]) - p.clearance_m
                if excess > 0:
                    q[i] = c[i] - np.sign(c[i]) * w * excess
        T = T_R_G_cmd.copy()
        T[:3, 3] += self.T_R_rec[:3, :3] @ (q - c)
        return T

    def O_F_ext_hat_K(self, T_R_G: np.ndarray, p_K: np.ndarray) -> np.ndarray:
        """libfranka's external wrench estimate with the TCP at ``T_R_G``: the force on the environment in
        base axes and its torque about K (at ``p_K``), plus the payload bias and noise."""
        F = np.zeros(6)
        if self.held:
            q = self.tip_in_receptacle(T_R_G)
            R = self.T_R_rec[:3, :3]
            f_R = R @ self.contact_force_rec(q)
            tip_R = self.part_pose(T_R_G)[:3, 3]
            tau_R = R @ np.array([0.0, 0.0, self.contact_torque_rec(T_R_G)])
            F[:3], F[3:] = f_R, np.cross(tip_R - p_K, f_R) + tau_R
        F[:3] += np.asarray(self.params.payload_bias_n, dtype=float)
        F += self.rng.normal(0.0, self.params.force_noise_n, 6) * np.array([1, 1, 1, 0.01, 0.01, 0.01])
        return F

    # --- the operator ------------------------------------------------------------------------------------------
    def confirm(self) -> None:
        """The operator's confirmation in teach (Enter), given at once."""
        self.confirmations += 1
        self.say("DRY RUN: the operator's confirmation (Enter) is given automatically; the taught pose is "
                 "where the fake world's arm stands (the part seated)")

    # --- images -------------------------------------------------------------------------------------------------
    def tactile_rgb(self, T_R_G: np.ndarray, intensity: int) -> np.ndarray:
        """The protocol's tactile frame (240 x 320 RGB, rows along +z of F_G, columns along +x of F_G)."""
        img = _gel_background() * (0.4 + 0.6 * intensity / 15.0)
        if self.held:
            T_G_p = self.T_G_p
            s = self.params.part_size_m
            # the part's side in the x-z plane of F_G: its width along x_p, from the tip up along -z_p
            corners_p = np.array([[-s[0] / 2, 0, 0, 1], [s[0] / 2, 0, 0, 1], [s[0] / 2, 0, -s[2], 1],
                                  [-s[0] / 2, 0, -s[2], 1]]).T
            c = (T_G_p @ corners_p)[:3]
            px_per_m = 320 / 0.020  # the gel: about 20 mm along x, 15 mm along z
            cols = 160 + c[0] * px_per_m
            rows = 120 + c[2] * px_per_m
            mask = np.zeros((240, 320), np.uint8)
            corners_px = np.round(np.stack([cols, rows], 1) * 16).astype(np.int32)
            cv2.fillPoly(mask, [corners_px], 255, cv2.LINE_AA, shift=4)
            m = cv2.GaussianBlur(mask, (0, 0), 3.0).astype(np.float32)[..., None] / 255.0
            img = img * (1.0 - 0.45 * m) + 0.45 * m * np.array([90.0, 60.0, 140.0])
        img = img + self.rng.normal(0.0, 2.0, img.shape)
        return np.clip(img, 0, 255).astype(np.uint8)

    def tactile_raw_bgr(self, T_R_G: np.ndarray, intensity: int) -> np.ndarray:
        """The DIGIT's raw BGR frame: the protocol frame mirrored back as the cell file's flips say."""
        rgb = self.tactile_rgb(T_R_G, intensity)
        d = self.settings.digit
        if d.flip_rows:
            rgb = rgb[::-1, :]
        if d.flip_cols:
            rgb = rgb[:, ::-1]
        return np.ascontiguousarray(rgb[..., ::-1])

    def intrinsics(self) -> FakeIntrinsics:
        """Nominal pinhole intrinsics of the cell's colour stream (a D435's field of view, no distortion)."""
        w, h = self.settings.camera.width, self.settings.camera.height
        f = 615.0 * w / 640.0
        return FakeIntrinsics(w, h, f, f, (w - 1) / 2.0, (h - 1) / 2.0, "brown_conrady", (0.0,) * 5)

    def camera_bgr(self, T_R_G: np.ndarray) -> np.ndarray:
        """The wrist camera's BGR frame: the board, the opening and the plug, through the camera mount."""
        w, h = self.settings.camera.width, self.settings.camera.height
        i = self.intrinsics()
        T_C_R = frames.inv(T_R_G @ self.settings.T_G_C)
        img = np.full((h, w, 3), 40, np.uint8)

        def draw(T_R_x, corners_xy, z, colour):
            pts = np.array([[x, y, z, 1.0] for x, y in corners_xy]).T
            c = (T_C_R @ T_R_x @ pts)[:3]
            if np.any(c[2] <= 1e-3):
                return
            uv = np.stack([i.fx * c[0] / c[2] + i.ppx, i.fy * c[1] / c[2] + i.ppy], 1)
            cv2.fillPoly(img, [np.round(uv * 16).astype(np.int32)], colour, cv2.LINE_AA, shift=4)

        p = self.params
        face = -p.depth_m
        board, (ox, oy) = 0.06, (p.opening_m[0] / 2, p.opening_m[1] / 2)
        draw(self.T_R_rec, [(-board, -board), (board, -board), (board, board), (-board, board)], face, (150, 150, 150))
        draw(self.T_R_rec, [(-ox, -oy), (ox, -oy), (ox, oy), (-ox, oy)], face, (20, 20, 20))
        sx, sy = p.part_size_m[0] / 2, p.part_size_m[1] / 2
        draw(self.part_pose(T_R_G), [(-sx, -sy), (sx, -sy), (sx, sy), (-sx, sy)], 0.0, (200, 210, 215))
        noise = self.rng.integers(-3, 4, img.shape, dtype=np.int16)
        return np.clip(img.astype(np.int16) + noise, 0, 255).astype(np.uint8)


_GEL = None


def _gel_background() -> np.ndarray:
    """The gel under the DIGIT's three lights: red, green and blue gradients from three sides (RGB, float)."""
    global _GEL
    if _GEL is None:
        r, c = np.mgrid[0:240, 0:320].astype(np.float32)
        _GEL = np.stack([150 + 60 * (c / 320), 140 + 60 * (1 - r / 240), 150 + 60 * (1 - c / 320)], -1)
    return _GEL


# --- franky's Reaction conditions, read from their printed expression -------------------------------------------
_TOKEN = re.compile(r"\s*(?:(?P<num>\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)|"
                    r"(?P<name>Measure\.REL_TIME|Measure\.ABS_TIME|F_x|F_y|F_z|true|false)|"
                    r"(?P<op>&&|\|\||==|!=|>=|<=|[()+\-*/^<>!]))")
_NAMES = {"F_x": "F_x", "F_y": "F_y", "F_z": "F_z", "Measure.REL_TIME": "rel_time", "Measure.ABS_TIME": "abs_time",
          "true": "True", "false": "False"}
_OPS = {"&&": " and ", "||": " or ", "!": " not ", "^": "**"}


def compile_condition(condition) -> Callable[[np.ndarray, float, float], bool]:
    """A function (O_F_ext_hat_K, rel_time_s, abs_time_s) -> bool of a ``franky.Condition``.

    franky 2.0.0 prints a condition as its expression (``repr``: e.g. ``((F_x) - (0.1))^(2) + ... >
    100.0``; Measure.FORCE_X/Y/Z are F_x/F_y/F_z and read O_F_ext_hat_K, include/franky/motion/measure.hpp);
    only those names, numbers, arithmetic, comparisons and ``&& || !`` are accepted, anything else is a
    ValueError naming the expression.
    """
    text = repr(condition).strip()
    pos, out = 0, []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None:
            raise ValueError(f"dry run: cannot read the franky condition {text!r} (at {text[pos:]!r})")
        pos = m.end()
        if m.group("num") is not None:
            out.append(m.group("num"))
        elif m.group("name") is not None:
            out.append(_NAMES[m.group("name")])
        else:
            out.append(_OPS.get(m.group("op"), m.group("op")))
    try:
        code = compile("".join(out), "<franky condition>", "eval")
    except SyntaxError as e:
        raise ValueError(f"dry run: cannot read the franky condition {text!r} ({e})") from None

    def holds(F: np.ndarray, rel_time: float = 0.0, abs_time: float = 0.0) -> bool:
        values = {"F_x": float(F[0]), "F_y": float(F[1]), "F_z": float(F[2]), "rel_time": rel_time,
                  "abs_time": abs_time}
        return bool(eval(code, {"__builtins__": {}}, values))  # noqa: S307 - tokens checked above

    holds.expression = text
    return holds


def _recording_reaction_type(base: type) -> type:
    """A subclass of one of franky's reaction types that keeps its condition, motion and callbacks for the fake
    control loop (franky's own keeps them in C++, out of reach)."""
    pybind_base = next(b for b in base.__mro__ if b.__module__.startswith("franky._franky"))

    class Recording(base):
        def __new__(cls, condition, motion=None):  # past franky.Reaction.__new__'s dispatch, into this class
            return pybind_base.__new__(cls, condition, motion)

        def __init__(self, condition, motion=None):
            super().__init__(condition, motion)
            self.dry_run_holds = compile_condition(condition)
            self.dry_run_motion = motion
            self.dry_run_callbacks = []

        def register_callback(self, callback):
            self.dry_run_callbacks.append(callback)
            super().register_callback(callback)

    Recording.__name__ = Recording.__qualname__ = f"DryRun{base.__name__}"
    return Recording


def make_reaction_factory(fk) -> Callable:
    """``franky.Reaction`` for the dry run: the same dispatch on the motion's type (franky/reaction.py), into
    the recording subclasses."""
    types_ = [_recording_reaction_type(getattr(fk, name)) for name in (
        "CartesianPoseReaction", "CartesianVelocityReaction", "JointPositionReaction", "JointVelocityReaction",
        "TorqueReaction")]

    alive = collections.deque(maxlen=64)  # pybind11 hands back these very objects only while they live

    def Reaction(condition, motion):
        for cls in types_:
            if isinstance(motion, cls._motion_type):
                reaction = cls(condition, motion)
                alive.append(reaction)
                return reaction
        raise TypeError(f"Unknown motion type {type(motion)}.")

    return Reaction


# --- the robot -------------------------------------------------------------------------------------------------
def _min_jerk(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class DryRunRobot(FakeRobot):
    """``FakeRobot`` whose motions the fake world runs in 1 ms control steps (see the module docstring)."""

    TEST_ONLY = FakeRobot.TEST_ONLY | {"world", "run_for", "dynamics", "reflexes"}

    def __init__(self, world: DryRunWorld, relative_dynamics_factor=None):
        super().__init__(world.T_R_G_start, world.settings.robot.T_flange_tcp)
        self.world = world
        v = getattr(relative_dynamics_factor, "velocity", 1.0) if relative_dynamics_factor is not None else 1.0
        a = getattr(relative_dynamics_factor, "acceleration", 1.0) if relative_dynamics_factor is not None else 1.0
        #: the robot's relative dynamics (velocity, acceleration), franky's Robot(relative_dynamics_factor=...)
        self.dynamics = (float(v), float(a))
        self.reflexes = 0  # Reactions that fired
        self.time_s = 0.0  # control-loop time
        self._path = None  # (O_T_EE start, O_T_EE end, duration s, motion's start time, ends on its own)
        self._stiffness: Optional[float] = None
        self._pending = 0.0  # cell time not yet run by the loop, s
        self._update_wrench()

    # --- the TCP and the wrench
    def _tcp(self, O_T_EE: np.ndarray) -> np.ndarray:
        return O_T_EE @ frames.inv(self.F_T_EE) @ self.T_F_G

    def _ee(self, T_R_G: np.ndarray) -> np.ndarray:
        return T_R_G @ frames.inv(self.T_F_G) @ self.F_T_EE

    def _update_wrench(self) -> None:
        self.O_F_ext_hat_K = self.world.O_F_ext_hat_K(self._tcp(self.O_T_EE), (self.O_T_EE @ self.EE_T_K)[:3, 3])

    def _next_state_time_s(self) -> float:
        """The robot time of a state read now: the control loop's (``run_for`` moves it with the cell clock)."""
        return self.time_s

    # --- a motion starts (move, or a reaction's motion)
    def _take(self, motion) -> None:
        super()._take(motion)
        fk = self._fk
        start = self.O_T_EE.copy()
        self._stiffness = None
        if isinstance(motion, fk.CartesianMotion):
            if motion.reference_type != fk.ReferenceType.Absolute:
                raise fk.InvalidMotionTypeException("dry run: only absolute CartesianMotions are modelled")
            end = np.array(motion.target.pose.end_effector_pose.matrix) @ frames.inv(np.array(motion.ee_frame.matrix))
            rdf = motion.relative_dynamics_factor
            scale = (self.dynamics[0] * rdf.velocity, self.dynamics[1] * rdf.acceleration)
            self._path = (start, end, self._duration(start, end, scale), self.time_s, True)
        elif isinstance(motion, fk.CartesianImpedanceMotion):
            end = np.array(motion.target.matrix)
            if motion.params.target_type == fk.ReferenceType.Relative:
                end = start @ end
            self._stiffness = float(np.asarray(motion.params.stiffness)[0, 0])
            self._path = (start, end, self._duration(start, end, self.dynamics), self.time_s, False)
        else:  # a stop motion (CartesianStopMotion, TorqueStopMotion): comes to rest where it is
            self._path = (start, start, STOP_DURATION_S, self.time_s, True)

    @staticmethod
    def _duration(start: np.ndarray, end: np.ndarray, scale: tuple) -> float:
        d, a = frames.distance(start, end)
        v_s, a_s = max(scale[0], 1e-6), max(scale[1], 1e-6)
        return max(1.875 * d / (MAX_VELOCITY_M_PER_S * v_s), np.sqrt(5.77 * d / (MAX_ACCELERATION_M_PER_S2 * a_s)),
                   1.875 * a / (MAX_ROTATION_RAD_PER_S * v_s),
                   np.sqrt(5.77 * a / (MAX_ANGULAR_ACCELERATION_RAD_PER_S2 * a_s)), CONTROL_STEP_S)

    def _commanded(self, t: float) -> np.ndarray:
        start, end, duration, _, _ = self._path
        s = _min_jerk(t / duration)
        T = np.eye(4)
        T[:3, 3] = start[:3, 3] + s * (end[:3, 3] - start[:3, 3])
        rv = frames.rotvec_fast(start[:3, :3].T @ end[:3, :3])
        angle = float(np.linalg.norm(rv))
        T[:3, :3] = start[:3, :3] @ (frames.rotate_about(rv / angle, s * angle) if angle > 1e-12 else np.eye(3))
        return T

    # --- the control loop
    def run_for(self, dt: float) -> None:
        """Run the control loop for ``dt`` seconds of cell time, in 1 ms steps (a remainder carries over)."""
        self._pending += dt
        n = int(self._pending / CONTROL_STEP_S + 1e-9)
        self._pending -= n * CONTROL_STEP_S
        for _ in range(n):
            if self._running:
                self._control_step()
            else:
                self.time_s += CONTROL_STEP_S
        if not self._running:
            self._update_wrench()

    def _control_step(self) -> None:
        self.time_s += CONTROL_STEP_S
        _, _, duration, t0, ends = self._path
        t = self.time_s - t0
        T_cmd = self._commanded(t)
        if self._stiffness is not None:
            T_cmd = self._ee(self.world.yield_to_contact(self._tcp(T_cmd), self._stiffness))
        self.O_T_EE = T_cmd
        self._update_wrench()
        limits = self.collision_behavior[1] if self.collision_behavior else None
        if limits is not None and np.any(np.abs(self.O_F_ext_hat_K) > np.asarray(limits)):
            self.has_errors = True
            self.fail(self._fk.ControlException(
                "libfranka: Motion aborted by reflex! [\"cartesian_reflex\"] (dry run: the fake world's wrench "
                f"{np.round(self.O_F_ext_hat_K, 2).tolist()} passed the collision thresholds)"))
            return
        for reaction in list(getattr(self._motion, "reactions", None) or ()):
            holds = getattr(reaction, "dry_run_holds", None)
            if holds is not None and holds(self.O_F_ext_hat_K, t, self.time_s):
                self.reflexes += 1
                self._take(reaction.dry_run_motion)
                state = self.state
                for callback in reaction.dry_run_callbacks:
                    callback(state, t, self.time_s)
                return
        if ends and t >= duration:
            self.finish()

    # --- franky.Robot: waiting for a motion lets the loop run (the virtual clock does not move meanwhile)
    def _complete(self) -> None:
        steps = 0
        while self._running and steps < 60_000:
            self._control_step()
            steps += 1


class DryRunFuture(FakeFuture):
    """``FakeFuture`` that is done once the fake world's clock reaches ``done_at``."""

    TEST_ONLY = FakeFuture.TEST_ONLY | {"clock", "done_at"}

    def __init__(self, clock, done_at: float, result: bool = True):
        super().__init__(False, result)
        self.clock, self.done_at = clock, done_at

    def wait(self, timeout=None):
        self.done = self.clock.now() >= self.done_at - 1e-9
        return self.done

    def get(self):
        self.wait()
        return super().get()


class DryRunGripper(FakeGripper):
    """``FakeGripper`` whose fingers move at the commanded speed and take the part when it is between them."""

    TEST_ONLY = FakeGripper.TEST_ONLY | {"world", "step"}

    def __init__(self, world: DryRunWorld):
        super().__init__()
        self.world = world
        self.width = world.settings.gripper.grasp_width_m if world.held else self.max_width
        self.is_grasped = world.held
        self.future = DryRunFuture(world.clock, world.clock.now())
        self._action = None  # (start width, end width, start time, end time, grasps)

    def _tcp(self) -> np.ndarray:
        r = self.world.robot
        return r._tcp(r.O_T_EE) if r is not None else self.world.T_R_G_start

    def _start(self, width: float, speed: float, grasps: bool) -> DryRunFuture:
        now = self.world.clock.now()
        duration = abs(width - self.width) / max(float(speed), 1e-6)
        self._action = (self.width, width, now, now + duration, grasps)
        self.future = DryRunFuture(self.world.clock, now + duration)
        return self.future

    def move_async(self, width, speed):
        self.calls.append(("move", width, speed))
        self.world.release(self._tcp())
        self.is_grasped = False
        return self._start(float(width), speed, grasps=False)

    def grasp_async(self, width, speed, force, epsilon_inner=0.005, epsilon_outer=0.005):
        self.calls.append(("grasp", width, speed, force, epsilon_inner, epsilon_outer))
        takes = self.world.between_fingers(self._tcp())
        end = self.world.settings.gripper.grasp_width_m if takes else 0.0
        future = self._start(end, speed, grasps=takes)
        future.result = bool(takes and width - epsilon_inner < end < width + epsilon_outer)
        return future

    def step(self) -> None:
        if self._action is None:
            return
        w0, w1, t0, t1, grasps = self._action
        now = self.world.clock.now()
        s = 1.0 if t1 <= t0 else min(max((now - t0) / (t1 - t0), 0.0), 1.0)
        self.width = w0 + s * (w1 - w0)
        if s >= 1.0:
            self._action = None
            if grasps:
                self.world.attach(self._tcp())
            self.is_grasped = bool(grasps and self.future.result)


def desk_class(world: DryRunWorld, fk, api: str) -> type:
    """A FakeDesk whose pilot delivers a press of the check button whenever the driver waits for one."""

    def poll_buttons(self, timeout=0.0):
        FakeDesk.poll_buttons(self, 0.0)  # a closed session raises, as franky's does
        if timeout is None:  # the driver waits for the operator: the dry run presses the check button
            world.confirmations += 1
            world.say("DRY RUN: the pilot's check button is pressed automatically (fake Desk); the taught pose is "
                      "where the fake world's arm stands (the part seated)")
            return [fk.PilotButtonEvent(fk.PilotButton.CHECK, True)]
        return []

    return type(api, (FakeDesk,), {"poll_buttons": poll_buttons, "instances": [], "events": []})


class DryRunDigit(FakeDigit):
    """``FakeDigit`` whose frames the fake world renders (``world`` is set on the class the dry run makes)."""

    world: DryRunWorld = None
    TEST_ONLY = FakeDigit.TEST_ONLY | {"world"}

    def get_frame(self, transpose=False):
        assert transpose, "the driver must read the sensor's own frame (transpose=True)"
        r = self.world.robot
        T = r._tcp(r.O_T_EE) if r is not None else self.world.T_R_G_start
        return self.world.tactile_raw_bgr(T, self.intensity & 0xF)


class DryRunPipeline(FakePipeline):
    """``FakePipeline`` whose colour frames the fake world renders."""

    TEST_ONLY = FakePipeline.TEST_ONLY | {"world"}

    def __init__(self, world: DryRunWorld):
        super().__init__()
        self.world = world
        self.INTRINSICS = world.intrinsics()

    def try_wait_for_frames(self, timeout_ms=5000):
        r = self.world.robot
        self.frame = self.world.camera_bgr(r._tcp(r.O_T_EE) if r is not None else self.world.T_R_G_start)
        return super().try_wait_for_frames(timeout_ms)


class _FrankyStandIn(types.ModuleType):
    """franky with the dry run's Robot, Gripper, Desk, DeskWebSession and Reaction; the rest is franky's own."""

    def __init__(self, real, overrides: dict):
        super().__init__("franky", "franky for the dry run (drivers/dry_run.py)")
        self._real = real
        self.__dict__.update(overrides)

    def __getattr__(self, name):
        return getattr(self._real, name)


@dataclass(frozen=True)
class DryRunVendors(Vendors):
    """The vendor stand-ins of a dry run and the world behind them."""

    world: DryRunWorld = None


def dry_run_vendors(settings: CellSettings, clock: FakeClock, params: Optional[DryRunParams] = None,
                    say: Callable[[str], None] = note) -> DryRunVendors:
    """Stand-ins of franky, digit_interface and pyrealsense2 over a new fake world of ``settings``' cell;
    ``drivers.hardware.HardwareUnavailable`` when franky-control (whose motion types the dry run uses) is not
    installed."""
    require("franky")
    import franky as fk

    world = DryRunWorld(settings, clock, params, say)

    def Robot(fci_hostname, relative_dynamics_factor=1.0, *args, **kwargs):
        world.robot = DryRunRobot(world, relative_dynamics_factor)
        return world.robot

    def Gripper(fci_hostname, *args, **kwargs):
        world.gripper = DryRunGripper(world)
        return world.gripper

    franky = _FrankyStandIn(fk, {"Robot": Robot, "Gripper": Gripper, "Reaction": make_reaction_factory(fk),
                                 "Desk": desk_class(world, fk, "Desk"),
                                 "DeskWebSession": desk_class(world, fk, "DeskWebSession")})
    digit_interface = types.SimpleNamespace(Digit=type("Digit", (DryRunDigit,), {"world": world}))
    pyrealsense2 = types.SimpleNamespace(pipeline=lambda: DryRunPipeline(world), config=FakeConfig,
                                         stream=types.SimpleNamespace(color="color"),
                                         format=types.SimpleNamespace(bgr8="bgr8"))
    return DryRunVendors(franky, digit_interface, pyrealsense2, world)


class DryRunClock(FakeClock):
    """The dry run's simulated clock; closing it (``Cell.close``) says once more that nothing was measured."""

    def __init__(self, say: Callable[[str], None] = note):
        super().__init__()
        self._say = say
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self._say(f"DRY RUN over after {self.t:.1f} s of simulated time: nothing was connected or moved; the "
                      "numbers of this run come from the fake world and are NOT measurements")


def make_dry_run_cell(cell_file_path: str | Path, params: Optional[DryRunParams] = None,
                      say: Callable[[str], None] = note):
    """The hardware cell of the cell file on the dry run's stand-ins: the same drivers, a fake world, a simulated
    clock; ``say`` gets the dry run's notes (the banner first). The cell's name is the cell file's plus
    ``NAME_SUFFIX`` (so its state file and stores are its own), its ``info`` says it is a dry run and records the
    world's numbers; ``cell.dry_run_world`` is the world."""
    say(BANNER)
    settings = load_cell_file(cell_file_path)
    clock = DryRunClock(say)
    vendors = dry_run_vendors(settings, clock, params, say)
    cell = make_hardware_cell(cell_file_path, vendors=vendors, clock=clock,
                              confirm=vendors.world.confirm, desk_password="dry-run")
    world = vendors.world
    info = {**cell.info, "driver": "hardware (dry run: vendor stand-ins, fake world)", "dry_run": True,
            "config": {"dry_run": dataclasses.asdict(world.params), "T_R_receptacle": world.T_R_rec.tolist()}}
    cell = dataclasses.replace(cell, name=settings.name + NAME_SUFFIX, info=info)
    cell.dry_run_world = world
    p, seat = world.params, world.T_R_rec[:3, 3]
    say(f"DRY RUN: cell {cell.name!r} (its default state folder: recordings/{cell.name}/); fake receptacle with "
        f"the seated TCP at ({seat[0]:.4f}, {seat[1]:.4f}, {seat[2]:.4f}) m in F_R ({p.floor_clearance_m * 1e3:g} mm "
        f"above the workspace floor), {p.depth_m * 1e3:g} mm deep, {p.clearance_m * 1e3:g} mm play; the part "
        f"starts seated and held")
    return cell
