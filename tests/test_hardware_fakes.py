"""Shared pieces of the hardware tests: the example cell, a home pose, a raw DIGIT frame, and the vendor fakes.

The fakes themselves live in ``drivers/vendor_fakes.py`` (copied from the vendors' source, checked against the
real classes by ``tests/test_hardware_vendor_conformance.py``); they are re-exported here for the tests.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from drivers import frames
from drivers.vendor_fakes import (F_T_EE_HAND, FakeColorFrame, FakeConfig, FakeDesk, FakeDigit,
                                  FakeFrameset, FakeFuture, FakeGripper, FakeIntrinsics, FakePipeline,
                                  FakeRobot, FakeRobotState, fake_desk_class)

__all__ = ["EXAMPLE_CELL", "T_R_G_HOME", "raw_digit_frame", "trip_reflex", "F_T_EE_HAND", "FakeColorFrame",
           "FakeConfig", "FakeDesk", "FakeDigit", "FakeFrameset", "FakeFuture", "FakeGripper", "FakeIntrinsics",
           "FakePipeline", "FakeRobot", "FakeRobotState", "fake_desk_class"]

EXAMPLE_CELL = Path(__file__).resolve().parents[1] / "drivers" / "cells" / "example.toml"

#: A TCP straight down above the example cell's receptacle, inside its workspace box.
T_R_G_HOME = frames.translation(0.5, 0.0, 0.15) @ frames.rot_x(np.pi)


def raw_digit_frame(seed: int = 0) -> np.ndarray:
    """A random uint8 (240, 320, 3) BGR frame with a distinct marker at row 10, column 300."""
    img = np.random.default_rng(seed).integers(0, 200, (240, 320, 3), dtype=np.uint8)
    img[10, 300] = (255, 0, 0)  # pure blue in BGR
    return img


def trip_reflex(arm, robot, O_F_ext_hat_K) -> None:
    """The force Reaction of the arm's running motion fires at this wrench: franky switches the loop to the
    reaction's motion (src/motion/motion_generator.cpp:53-57) and then calls the reaction's callback on its
    callback thread (python/bind_reactions.cpp:101-113); here both happen now, in that order."""
    robot.O_F_ext_hat_K = np.asarray(O_F_ext_hat_K, dtype=float)
    state = robot.state
    robot.react(arm._reaction_motion)
    arm._on_reflex(state, 0.0, 0.0)
