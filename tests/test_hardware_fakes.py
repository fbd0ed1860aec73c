"""Fakes of the vendor objects (franky Robot and Gripper, DIGIT, RealSense pipeline) for the hardware tests."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from drivers import frames

EXAMPLE_CELL = Path(__file__).resolve().parents[1] / "drivers" / "cells" / "example.toml"

#: libfranka's default Franka Hand EE: 0.1034 m out along the flange z, turned -pi/4 about it.
F_T_EE_HAND = frames.translation(0.0, 0.0, 0.1034) @ frames.rot_z(-np.pi / 4)
#: A TCP straight down above the example cell's receptacle, inside its workspace box.
T_R_G_HOME = frames.translation(0.5, 0.0, 0.15) @ frames.rot_x(np.pi)


class FakeRobot:
    """Stands in for ``franky.Robot``: records motions; its state is set by the test."""

    def __init__(self, T_R_G: np.ndarray, T_F_G: np.ndarray, F_T_EE: np.ndarray = F_T_EE_HAND,
                 EE_T_K: np.ndarray = np.eye(4)):
        import franky

        self._fk = franky
        self.T_F_G = T_F_G
        self.F_T_EE = F_T_EE
        self.EE_T_K = EE_T_K
        self.O_F_ext_hat_K = np.zeros(6)
        self.set_tcp_pose(T_R_G)
        self.moves: list = []
        self.has_errors = False
        self.recoveries = 0
        self.is_in_control = False
        self.current_control_signal_type = None
        self.moving = False
        self.poll_error = None
        self.guiding = None

    def set_tcp_pose(self, T_R_G: np.ndarray) -> None:
        self.O_T_EE = T_R_G @ frames.inv(self.T_F_G) @ self.F_T_EE

    @property
    def state(self):
        A = self._fk.Affine
        return SimpleNamespace(O_T_EE=A(self.O_T_EE), F_T_EE=A(self.F_T_EE), EE_T_K=A(self.EE_T_K),
                               O_F_ext_hat_K=self.O_F_ext_hat_K.copy())

    def move(self, motion, asynchronous: bool = False) -> None:
        assert asynchronous, "the driver must start motions asynchronously"
        self.moves.append(motion)
        self.is_in_control = True
        self.moving = True
        torque = isinstance(motion, self._fk.BaseTorqueMotion)
        self.current_control_signal_type = (self._fk.ControlSignalType.Torques if torque
                                            else self._fk.ControlSignalType.CartesianPose)

    def poll_motion(self) -> bool:
        if self.poll_error is not None:
            raise self.poll_error
        return self.moving

    def finish(self) -> None:
        """The running motion ends (the test sets the pose it ended at)."""
        self.moving = False
        self.is_in_control = False
        self.current_control_signal_type = None

    def join_motion(self, timeout=None) -> bool:
        self.finish()
        return True

    def stop(self) -> None:
        self.finish()

    def recover_from_errors(self) -> bool:
        self.recoveries += 1
        self.has_errors = False
        return True

    def set_guiding_mode(self, guiding_mode, elbow) -> None:
        self.guiding = (list(guiding_mode), elbow)


class FakeFuture:
    """Stands in for ``franky.BoolFuture``."""

    def __init__(self, done: bool = False):
        self.done = done

    def wait(self, timeout=None) -> bool:
        return self.done


class FakeGripper:
    """Stands in for ``franky.Gripper``: records the last command."""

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


class FakeDigit:
    """Stands in for a connected ``digit_interface.Digit``; ``raw`` is the image sensor's BGR frame."""

    serial = "D00000"

    def __init__(self, raw_bgr: np.ndarray):
        self.raw = raw_bgr
        self.disconnected = False

    def get_frame(self, transpose: bool = False) -> np.ndarray:
        assert transpose, "the driver must read the sensor's own frame (transpose=True)"
        return self.raw.copy()

    def disconnect(self) -> None:
        self.disconnected = True


class FakeColorFrame:
    def __init__(self, bgr: np.ndarray):
        self.bgr = bgr

    def get_data(self):
        return self.bgr


class FakePipeline:
    """Stands in for a started ``pyrealsense2.pipeline``; ``frame`` None makes every wait time out."""

    def __init__(self, frame_bgr):
        self.frame = frame_bgr
        self.timeouts_ms: list = []
        self.stopped = False

    def try_wait_for_frames(self, timeout_ms: int):
        self.timeouts_ms.append(timeout_ms)
        if self.frame is None:
            return False, None
        return True, SimpleNamespace(get_color_frame=lambda: FakeColorFrame(self.frame))

    def stop(self) -> None:
        self.stopped = True


def raw_digit_frame(seed: int = 0) -> np.ndarray:
    """A random uint8 (240, 320, 3) BGR frame with a distinct marker at row 10, column 300."""
    img = np.random.default_rng(seed).integers(0, 200, (240, 320, 3), dtype=np.uint8)
    img[10, 300] = (255, 0, 0)  # pure blue in BGR
    return img
