"""Gripper leaves: CloseGripper at a force (the paper's 70 N by default) and OpenGripper to a width."""
from __future__ import annotations

import math

from py_trees.common import Status

from . import params
from .base import Leaf


class _GripperAction(Leaf):
    """Start a gripper action on the first tick, RUNNING while busy, then judge the result."""

    def __init__(self, name: str, gripper):
        super().__init__(name)
        self.gripper = gripper
        self._started = False

    def initialise(self) -> None:
        self._started = False
        self.feedback_message = ""

    def step(self) -> Status:
        if not self._started:
            self.start()
            self._started = True
        if self.gripper.is_busy():
            self.feedback_message = "gripper busy"
            return Status.RUNNING
        return self.finish()


class CloseGripper(_GripperAction):
    """Close until the fingers squeeze with ``force_n``; FAILURE if ``require_object`` and nothing held."""

    def __init__(self, name: str, gripper, *, force_n: float = params.GRASP_FORCE_N, require_object: bool = True):
        super().__init__(name, gripper)
        if not (math.isfinite(force_n) and force_n > 0):
            raise ValueError(f"{name}: force_n must be a positive number, got {force_n!r}")
        self.force_n = float(force_n)
        self.require_object = require_object

    def start(self) -> None:
        self.gripper.grasp(self.force_n)

    def finish(self) -> Status:
        if self.require_object and not self.gripper.is_holding():
            self.feedback_message = f"grasp at {self.force_n:g} N closed on nothing (width {self.gripper.width():.4f} m)"
            return Status.FAILURE
        self.feedback_message = f"grasped at {self.force_n:g} N"
        return Status.SUCCESS


class OpenGripper(_GripperAction):
    """Open the fingers to ``width_m``."""

    def __init__(self, name: str, gripper, *, width_m: float = params.OPEN_WIDTH_M):
        super().__init__(name, gripper)
        if not (math.isfinite(width_m) and width_m > 0):
            raise ValueError(f"{name}: width_m must be a positive number, got {width_m!r}")
        self.width_m = float(width_m)

    def start(self) -> None:
        self.gripper.open(self.width_m)

    def finish(self) -> Status:
        self.feedback_message = f"opened to {self.gripper.width():.4f} m"
        return Status.SUCCESS
