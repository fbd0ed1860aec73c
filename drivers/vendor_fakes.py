"""Fakes of the vendor objects under the hardware drivers: franky's Robot, Gripper, BoolFuture, RobotState and
Desk, digit-interface's Digit, pyrealsense2's pipeline and the objects it hands out.

They behave like the vendor's *source*, not its docstrings, and each docstring names the source line a
behaviour is copied from. Sources, as ``pip install -e .[hardware]`` installs them:

* franky-control 2.0.0: github.com/TimSchneider42/franky, tag v2.0.0 (commit e7e63c7c); paths below are in
  that repository ("robot.hpp" is include/franky/robot.hpp).
* digit-interface 0.2.1: site-packages/digit_interface/digit.py.
* pyrealsense2 2.59.1: github.com/IntelRealSense/librealsense, wrappers/python/ (pyrs_pipeline.cpp,
  pyrs_frame.cpp) and the signatures its module prints in ``__doc__``.

Each fake names the classes it stands in for (``VENDOR``, "module:Class"), the attributes and properties it
mirrors (``VENDOR_ATTRIBUTES``) and the members that exist only for tests (``TEST_ONLY``). Every other public
method must exist on each vendor class with the same parameters (names, order, defaults):
``tests/test_hardware_vendor_conformance.py`` checks that wherever the vendor package is installed.

The fakes load no vendor package at import; ``FakeRobot`` needs franky when it is built (it reads franky's
motion types and Affine). Nothing here touches a device.
"""
from __future__ import annotations

import threading
from typing import Callable, Optional

import numpy as np

from drivers import frames

#: libfranka's default Franka Hand EE: 0.1034 m out along the flange z, turned -pi/4 about it.
F_T_EE_HAND = frames.translation(0.0, 0.0, 0.1034) @ frames.rot_z(-np.pi / 4)


# --- franky ---------------------------------------------------------------------------------------

#: libfranka's state period: the robot streams a new state, with a new ``time``, every 1 ms control cycle (s).
STATE_PERIOD_S = 0.001


class FakeRobotState:
    """Stands in for ``franky.RobotState``: the five fields the driver reads (python/bind_robot_state.cpp);
    ``time`` is a ``franky.Duration`` since the robot started, strictly increasing from state to state."""

    VENDOR = ("franky:RobotState",)
    VENDOR_ATTRIBUTES = ("O_T_EE", "F_T_EE", "EE_T_K", "O_F_ext_hat_K", "time")
    TEST_ONLY = frozenset()

    def __init__(self, O_T_EE, F_T_EE, EE_T_K, O_F_ext_hat_K, time):
        self.O_T_EE, self.F_T_EE, self.EE_T_K = O_T_EE, F_T_EE, EE_T_K
        self.O_F_ext_hat_K = O_F_ext_hat_K
        self.time = time


class FakeRobot:
    """Stands in for ``franky.Robot``; the test (or ``polls_per_motion``) says when a motion ends and how.

    Copied from franky v2.0.0:

    * ``join_motion(timeout)`` returns True once the motion has finished and False while it runs; a motion
      that ended in an error re-raises it there, once, then it is cleared (robot.hpp:585-603; the binding,
      python/bind_robot.cpp:290-310). ``poll_motion()`` is ``joinMotion(0 ms)`` (robot.hpp:376-378): True
      once *finished*, whatever its docstring (robot.hpp:369-374) says.
    * ``move``: a motion object runs at most once (MotionReuseException, robot.hpp:614-618); while a motion
      runs, one of another control signal type raises InvalidMotionTypeException (robot.hpp:621-627) and one
      of the same type takes over (robot.hpp:628); otherwise the stored error of the last motion is re-raised
      before the new one starts (robot.hpp:630, via joinMotionUnsafe). The driver must start motions
      asynchronously: a blocking ``move`` raises AssertionError here.
    * A control loop that ends in an error stores it and stops running (robot.hpp:673-677).
    * ``is_in_control`` is whether the loop runs; ``current_control_signal_type`` is None when it does not
      (src/robot.cpp:158-176).
    * A Reaction replaces the running motion inside the loop (src/motion/motion_generator.cpp:49-74, test:
      ``react``); its callbacks run later, on franky's callback thread (python/bind_reactions.cpp:92-117).
    * CartesianImpedanceMotion never ends on its own (include/franky/motion/cartesian_impedance_motion.hpp:
      18-20); TorqueStopMotion (src/motion/stop_motion.cpp:33-38) and the pose motions do.
    * ``stop()`` is libfranka's: it preempts a running loop with a ControlException
      (include/franky/motion/stop_motion.hpp:119-120).

    ``polls_per_motion`` None: a motion runs until the test calls ``finish``/``fail``. A number n: a motion
    that ends on its own reports running for n polls and finishes at the next one, the TCP at its target
    (an impedance motion reaches its target after n polls and keeps running): enough for a dry run.
    """

    VENDOR = ("franky:Robot",)
    VENDOR_ATTRIBUTES = ("state", "has_errors", "is_in_control", "current_control_signal_type")
    TEST_ONLY = frozenset({"set_tcp_pose", "finish", "fail", "react", "motion", "moves", "recoveries",
                           "guiding", "collision_behavior", "T_F_G", "F_T_EE", "EE_T_K", "O_T_EE",
                           "O_F_ext_hat_K", "polls_per_motion", "polls", "time_s"})

    def __init__(self, T_R_G: np.ndarray, T_F_G: np.ndarray, F_T_EE: np.ndarray = F_T_EE_HAND,
                 EE_T_K: np.ndarray = np.eye(4), *, polls_per_motion: Optional[int] = None):
        import franky

        self._fk = franky
        self.T_F_G = T_F_G
        self.F_T_EE = F_T_EE
        self.EE_T_K = EE_T_K
        self.O_F_ext_hat_K = np.zeros(6)
        self.set_tcp_pose(T_R_G)
        self.polls_per_motion = polls_per_motion
        self.moves: list = []  # every motion that was accepted, in order
        self.has_errors = False
        self.recoveries = 0
        self.guiding = None
        self.collision_behavior = None
        self.polls = 0  # join_motion(timeout=0) and poll_motion() calls
        self.time_s = 0.0  # the robot's clock, s: the ``time`` of the last state read
        self._running = False
        self._signal = None
        self._motion = None
        self._polls_left: Optional[int] = None
        self._hold_from = np.eye(4)
        self._stored_error: Optional[BaseException] = None

    # --- what the test sets up and drives ---
    def set_tcp_pose(self, T_R_G: np.ndarray) -> None:
        self.O_T_EE = T_R_G @ frames.inv(self.T_F_G) @ self.F_T_EE

    @property
    def motion(self):
        """The motion the control loop runs now (None when it does not run)."""
        return self._motion if self._running else None

    def finish(self) -> None:
        """The running motion ends normally (robot.hpp:664-670); the test sets the pose it ended at."""
        self._running = False
        self._signal = None

    def fail(self, error: BaseException) -> None:
        """The control loop ends with ``error``, kept for the next join_motion/poll_motion/move (robot.hpp:673-677)."""
        self._stored_error = error
        self._running = False
        self._signal = None

    def react(self, motion) -> None:
        """A Reaction fired: ``motion`` (the reaction's) replaces the running one in the loop
        (motion_generator.cpp:53-57, 73). The reaction's callbacks are the test's to call, as franky's
        callback thread would, later."""
        assert self._running, "a reaction fires only inside a running control loop"
        self._take(motion)

    # --- franky.Robot ---
    @property
    def state(self) -> FakeRobotState:
        A = self._fk.Affine
        return FakeRobotState(A(self.O_T_EE), A(self.F_T_EE), A(self.EE_T_K), self.O_F_ext_hat_K.copy(),
                              self._fk.Duration(int(round(self._next_state_time_s() * 1e3))))

    def _next_state_time_s(self) -> float:
        """The robot time of a state read now: each read is the next state, one control cycle later (franky's
        ``state`` reads a new one, ``readOnce``, outside a control loop: src/robot.cpp, ``Robot::state``)."""
        self.time_s += STATE_PERIOD_S
        return self.time_s

    @property
    def is_in_control(self) -> bool:
        return self._running

    @property
    def current_control_signal_type(self):
        return self._signal if self._running else None

    def move(self, motion, asynchronous=False, limit_rate=False, cutoff_frequency=100.0):
        assert asynchronous, "the driver must start motions asynchronously (a tick may not block)"
        fk = self._fk
        if motion is None:
            raise ValueError("The motion must not be null.")  # std::invalid_argument, robot.hpp:610-612
        if any(m is motion for m in self.moves):
            raise fk.MotionReuseException("This motion object has already been started before. Motions "
                                          "cannot be reused; create a new motion instance instead.")
        signal = self._signal_of(motion)
        if self._running:
            if signal != self._signal:
                raise fk.InvalidMotionTypeException(
                    "The type of motion cannot change during runtime. Please ensure that the previous motion "
                    "finished before using a new type of motion.")
        else:
            self._raise_stored()
            self._running = True
            self._signal = signal
        self._take(motion)
        self.moves.append(motion)

    def join_motion(self, timeout=None):
        poll = timeout is not None and timeout <= 0.0
        self.polls += poll
        if self._running:
            if poll:
                self._advance_one_poll()
            elif self._ends_on_its_own(self._motion):
                self._complete()  # waited long enough: a motion that ends on its own has ended
            elif timeout is None:
                raise AssertionError("join_motion() without a timeout on a motion that never ends blocks forever")
        if self._running:
            return False
        self._raise_stored()
        return True

    def poll_motion(self):
        return self.join_motion(0.0)

    def stop(self):
        if self._running:
            self.fail(self._fk.ControlException("libfranka: motion aborted by Robot::stop()"))

    def recover_from_errors(self):
        self.recoveries += 1
        self.has_errors = False
        return True

    def set_guiding_mode(self, guiding_mode, elbow):
        self.guiding = (list(guiding_mode), elbow)

    def set_collision_behavior(self, torque_thresholds, force_thresholds):
        self.collision_behavior = (list(torque_thresholds), list(force_thresholds))

    # --- inside ---
    def _signal_of(self, motion):
        fk = self._fk
        for base, signal in ((fk.BaseTorqueMotion, fk.ControlSignalType.Torques),
                             (fk.BaseCartesianPoseMotion, fk.ControlSignalType.CartesianPose),
                             (fk.BaseCartesianVelocityMotion, fk.ControlSignalType.CartesianVelocities),
                             (fk.BaseJointPositionMotion, fk.ControlSignalType.JointPositions),
                             (fk.BaseJointVelocityMotion, fk.ControlSignalType.JointVelocities)):
            if isinstance(motion, base):
                return signal
        raise TypeError(f"not a franky motion: {motion!r}")

    def _ends_on_its_own(self, motion) -> bool:
        return not isinstance(motion, (self._fk.CartesianImpedanceMotion, self._fk.CartesianImpedanceTrackingMotion,
                                       self._fk.JointImpedanceMotion, self._fk.JointImpedanceTrackingMotion))

    def _take(self, motion) -> None:
        self._motion = motion
        self._polls_left = self.polls_per_motion
        if isinstance(motion, self._fk.CartesianImpedanceMotion) and \
                motion.params.target_type == self._fk.ReferenceType.Relative:
            self._hold_from = self.O_T_EE.copy()  # the target is resolved against O_T_EE at its start

    def _advance_one_poll(self) -> None:
        if self._polls_left is None:
            return
        if self._polls_left > 0:
            self._polls_left -= 1
            return
        self._move_to_target(self._motion)
        if self._ends_on_its_own(self._motion):
            self._complete()
        else:
            self._polls_left = None  # an impedance motion holds its target from here on

    def _complete(self) -> None:
        self._move_to_target(self._motion)
        self.finish()

    def _move_to_target(self, motion) -> None:
        """Where the motion leaves the EE: a CartesianMotion's absolute target (the pose of its ee_frame), an
        impedance motion's target; a stop motion stays where it is."""
        if self.polls_per_motion is None:
            return  # the test sets the pose
        fk = self._fk
        if isinstance(motion, fk.CartesianMotion) and motion.reference_type == fk.ReferenceType.Absolute:
            T = np.array(motion.target.pose.end_effector_pose.matrix) @ frames.inv(np.array(motion.ee_frame.matrix))
            self.O_T_EE = T
        elif isinstance(motion, fk.CartesianImpedanceMotion):
            T = np.array(motion.target.matrix)
            if motion.params.target_type == fk.ReferenceType.Relative:
                T = self._hold_from @ T
            self.O_T_EE = T

    def _raise_stored(self) -> None:
        error, self._stored_error = self._stored_error, None
        if error is not None:
            raise error


class FakeFuture:
    """Stands in for ``franky.BoolFuture``: ``wait(timeout)`` is True once the result is there
    (python/bind_misc.cpp:86-97)."""

    VENDOR = ("franky:BoolFuture",)
    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"done", "result"})

    def __init__(self, done: bool = False, result: bool = True):
        self.done = done
        self.result = result

    def wait(self, timeout=None):
        return self.done

    def get(self):
        assert self.done, "BoolFuture.get() blocks until the result is there (bind_misc.cpp:98-105)"
        return self.result


class FakeGripper:
    """Stands in for ``franky.Gripper`` (python/bind_robot.cpp:95-149): records the commands it gets."""

    VENDOR = ("franky:Gripper",)
    VENDOR_ATTRIBUTES = ("max_width", "width", "is_grasped")
    TEST_ONLY = frozenset({"calls", "future"})

    max_width = 0.08

    def __init__(self):
        self.width = 0.08
        self.is_grasped = False
        self.calls: list = []
        self.future = FakeFuture()

    def move_async(self, width, speed):
        self.calls.append(("move", width, speed))
        return self.future

    def grasp_async(self, width, speed, force, epsilon_inner=0.005, epsilon_outer=0.005):
        self.calls.append(("grasp", width, speed, force, epsilon_inner, epsilon_outer))
        return self.future


class FakeDesk:
    """Stands in for ``franky.Desk`` (System 5 API) and ``franky.DeskWebSession`` (the legacy one).

    Copied from franky v2.0.0 franky/desk.py: a failed ``open`` leaves the session closed (Desk.open,
    desk.py:1073-1081; DeskWebSession.open, desk.py:898-912, both through ``_abort_open``, desk.py:754-759);
    ``close`` on a closed session raises RuntimeError (desk.py:411-414), so does ``poll_buttons``
    (desk.py:589-592); ``poll_buttons(timeout)`` returns the buffered button events, waiting up to
    ``timeout`` for the first (None: until one comes, desk.py:575-612).

    Configure it in a subclass (``fake_desk_class``): ``open_error`` (raised by ``open``), ``events``
    (lists of franky.PilotButtonEvent, one list per ``poll_buttons`` call); ``instances`` collects every
    session built.
    """

    VENDOR = ("franky:Desk", "franky:DeskWebSession")
    VENDOR_ATTRIBUTES = ("is_open", "hostname", "username")
    TEST_ONLY = frozenset({"open_error", "events", "instances", "closes", "password"})

    open_error: Optional[BaseException] = None
    events: list = []
    instances: list = []

    def __init__(self, hostname, username, password, token_storage=False):
        self.hostname, self.username, self.password = hostname, username, password
        self.is_open = False
        self.closes = 0
        self.events = [list(e) for e in type(self).events]
        type(self).instances.append(self)

    def open(self, timeout=30.0):
        if self.is_open:
            raise RuntimeError("Session is already open.")
        if self.open_error is not None:
            raise self.open_error
        self.is_open = True

    def close(self):
        if not self.is_open:
            raise RuntimeError("Session is not open.")
        self.is_open = False
        self.closes += 1

    def poll_buttons(self, timeout=0.0):
        if not self.is_open:
            raise RuntimeError("Session is not open. Call open() or use a context manager first.")
        if self.events:
            return self.events.pop(0)
        assert timeout is not None, "poll_buttons(timeout=None) with no event to come blocks forever"
        return []


def fake_desk_class(open_error: Optional[BaseException] = None, events=()) -> type:
    """A FakeDesk subclass with its own ``instances``, whose sessions fail to open with ``open_error`` or
    deliver ``events``."""
    return type("ConfiguredFakeDesk", (FakeDesk,), {"open_error": open_error, "events": list(events),
                                                    "instances": []})


# --- digit-interface --------------------------------------------------------------------------------

class FakeDigit:
    """Stands in for ``digit_interface.Digit``; ``raw`` is the image sensor's BGR frame.

    Copied from digit-interface 0.2.1 digit_interface/digit.py: ``STREAMS`` (digit.py:17-28);
    ``set_intensity`` divides by 17 on firmware revisions below 200 (digit.py:104-119, scaler digit.py:34)
    and goes through ``set_intensity_rgb``, which packs R, G, B (0..15 each) as ``r << 8 | g << 4 | b``
    (digit.py:121-142); ``get_frame(transpose=False)`` returns the sensor frame transposed and flipped unless
    ``transpose`` (digit.py:144-161; the driver must ask for the sensor's own frame).

    ``REVISION`` (class attribute) is the firmware revision the device reports (digit.py:238, from udev).
    """

    VENDOR = ("digit_interface:Digit",)
    VENDOR_ATTRIBUTES = ("STREAMS", "serial", "revision", "intensity", "resolution", "fps")
    TEST_ONLY = frozenset({"raw", "disconnected", "connected", "REVISION", "RAW_BGR"})

    STREAMS = {
        "VGA": {"resolution": {"width": 640, "height": 480}, "fps": {"30fps": 30, "15fps": 15}},
        "QVGA": {"resolution": {"width": 320, "height": 240}, "fps": {"60fps": 60, "30fps": 30}},
    }
    REVISION = 200
    RAW_BGR: Optional[np.ndarray] = None
    _LIGHTING_SCALER = 17

    def __init__(self, serial=None, name=None, *, raw_bgr: Optional[np.ndarray] = None):
        self.serial = "D00000" if serial is None else serial
        self.name = name
        self.revision = type(self).REVISION
        self.raw = raw_bgr if raw_bgr is not None else type(self).RAW_BGR
        self.resolution: dict = {}
        self.fps = 0
        self.intensity = 0
        self.connected = False
        self.disconnected = False

    def connect(self):
        self.connected = True
        self.set_resolution(self.STREAMS["QVGA"])  # digit.py:73-77: connect() sets QVGA, 60 fps, 15
        self.set_fps(self.STREAMS["QVGA"]["fps"]["60fps"])
        self.set_intensity(15)

    def set_resolution(self, resolution):
        self.resolution = resolution["resolution"]

    def set_fps(self, fps):
        self.fps = fps

    def set_intensity(self, intensity):
        if self.revision < 200:
            intensity = int(intensity / self._LIGHTING_SCALER)
        self.intensity = self.set_intensity_rgb(intensity, intensity, intensity)
        return self.intensity

    def set_intensity_rgb(self, intensity_r, intensity_g, intensity_b):
        if not all(x in range(0, 16) for x in (intensity_r, intensity_g, intensity_b)):
            raise ValueError("RGB values must be between 0 and 15.")
        self.intensity = (intensity_r << 8) | (intensity_g << 4) | intensity_b
        return self.intensity

    def get_frame(self, transpose=False):
        assert transpose, "the driver must read the sensor's own frame (transpose=True)"
        return self.raw.copy()

    def disconnect(self):
        self.disconnected = True


# --- pyrealsense2 -------------------------------------------------------------------------------------

class FakeIntrinsics:
    """Stands in for ``pyrealsense2.intrinsics``: ``model`` is a ``pyrealsense2.distortion`` (or anything
    with its ``name``), ``coeffs`` its five coefficients (librealsense include/librealsense2/h/rs_types.h,
    rs2_intrinsics)."""

    VENDOR = ("pyrealsense2:intrinsics",)
    VENDOR_ATTRIBUTES = ("width", "height", "fx", "fy", "ppx", "ppy", "model", "coeffs")
    TEST_ONLY = frozenset()

    def __init__(self, width, height, fx, fy, ppx, ppy, model="none", coeffs=(0.0, 0.0, 0.0, 0.0, 0.0)):
        self.width, self.height, self.fx, self.fy, self.ppx, self.ppy = width, height, fx, fy, ppx, ppy
        self.model = _DistortionName(model) if isinstance(model, str) else model
        self.coeffs = list(coeffs)


class _DistortionName:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return f"distortion.{self.name}"


class _BgrFrame:
    """A frame holding a BGR image or none: falsy when empty, like ``frame.__bool__`` ("check if internal
    frame handle is valid", librealsense wrappers/python/pyrs_frame.cpp)."""

    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"bgr"})

    def __init__(self, bgr: Optional[np.ndarray]):
        self.bgr = bgr

    def __bool__(self) -> bool:
        return self.bgr is not None


class FakeColorFrame(_BgrFrame):
    """Stands in for ``pyrealsense2.video_frame`` (wrappers/python/pyrs_frame.cpp)."""

    VENDOR = ("pyrealsense2:video_frame",)

    def get_data(self):
        return self.bgr


class FakeFrameset(_BgrFrame):
    """Stands in for ``pyrealsense2.composite_frame``; ``get_color_frame`` returns an empty frame when there
    is none (librealsense wrappers/python/pyrs_frame.cpp, ``frameset.get_color_frame``: "If one still can't
    be found, return an empty frame instance")."""

    VENDOR = ("pyrealsense2:composite_frame",)

    def get_color_frame(self, index=0):
        return FakeColorFrame(self.bgr)


class FakeVideoStreamProfile:
    """Stands in for the ``pyrealsense2.video_stream_profile`` of the colour stream (a ``stream_profile``,
    which ``as_video_stream_profile`` returns as itself here; librealsense wrappers/python/pyrs_frame.cpp)."""

    VENDOR = ("pyrealsense2:video_stream_profile",)
    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"intrinsics"})

    def __init__(self, intrinsics):
        self.intrinsics = intrinsics

    def as_video_stream_profile(self):
        return self

    def get_intrinsics(self):
        return self.intrinsics


class FakePipelineProfile:
    """Stands in for ``pyrealsense2.pipeline_profile``: ``get_stream`` gives the colour stream's profile
    (librealsense wrappers/python/pyrs_pipeline.cpp)."""

    VENDOR = ("pyrealsense2:pipeline_profile",)
    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"stream"})

    def __init__(self, intrinsics):
        self.stream = FakeVideoStreamProfile(intrinsics)

    def get_stream(self, stream_type, stream_index=-1):
        return self.stream


class FakeConfig:
    """Stands in for ``pyrealsense2.config``: records what is enabled (librealsense
    wrappers/python/pyrs_pipeline.cpp; ``enable_stream`` is its overload with width, height, format, rate)."""

    VENDOR = ("pyrealsense2:config",)
    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"device", "streams"})

    def __init__(self):
        self.device = None
        self.streams: list = []

    def enable_device(self, serial):
        self.device = serial

    def enable_stream(self, stream_type, width, height, format, framerate):
        self.streams.append((stream_type, width, height, format, framerate))


class FakePipeline:
    """Stands in for a ``pyrealsense2.pipeline``; ``frame`` None makes every wait time out.

    ``try_wait_for_frames(timeout_ms)`` returns ``(success, frameset)``, the frameset empty on a timeout
    (librealsense wrappers/python/pyrs_pipeline.cpp, ``try_wait_for_frames``: ``rs2::frameset fs; auto
    success = self.try_wait_for_frames(&fs, timeout_ms); return std::make_tuple(success, fs);``).
    ``start(config)`` returns the profile whose colour stream has ``INTRINSICS`` (class attribute; set in
    a subclass) or raises ``START_ERROR``.
    """

    VENDOR = ("pyrealsense2:pipeline",)
    VENDOR_ATTRIBUTES = ()
    TEST_ONLY = frozenset({"frame", "timeouts_ms", "stopped", "config", "INTRINSICS", "START_ERROR", "FRAME"})

    INTRINSICS = None
    START_ERROR: Optional[BaseException] = None
    FRAME: Optional[np.ndarray] = None

    def __init__(self, frame_bgr=None):
        self.frame = frame_bgr if frame_bgr is not None else type(self).FRAME
        self.timeouts_ms: list = []
        self.stopped = False
        self.config = None

    def start(self, config):
        if self.START_ERROR is not None:
            raise self.START_ERROR
        self.config = config
        return FakePipelineProfile(self.INTRINSICS)

    def try_wait_for_frames(self, timeout_ms=5000):
        self.timeouts_ms.append(timeout_ms)
        frames = FakeFrameset(self.frame)
        return bool(frames), frames

    def stop(self):
        self.stopped = True


ALL_FAKES = (FakeRobotState, FakeRobot, FakeFuture, FakeGripper, FakeDesk, FakeDigit, FakeIntrinsics,
             FakeColorFrame, FakeFrameset, FakeVideoStreamProfile, FakePipelineProfile, FakeConfig, FakePipeline)


def deliver_later(callback: Callable, *args, delay_s: float = 0.01) -> threading.Thread:
    """Call ``callback(*args)`` from another thread after ``delay_s``, as franky's callback thread does."""
    t = threading.Timer(delay_s, callback, args)
    t.start()
    return t
