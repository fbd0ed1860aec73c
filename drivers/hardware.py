"""Build the real cell (``--driver hardware``) from a cell file; the vendor libraries load only here (or their
stand-ins, for the dry run: ``drivers.dry_run``)."""
from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Optional

from drivers.cell_file import CellSettings, load_cell_file
from drivers.hw_clock import RealTimeClock
from drivers.protocol import Cell

#: (module, PyPI package) of each vendor library the hardware cell needs.
VENDOR_PACKAGES = (("franky", "franky-control"), ("digit_interface", "digit-interface"),
                   ("pyrealsense2", "pyrealsense2"))
#: Environment variable holding the Franka Desk password when ``robot.desk_user`` is set.
DESK_PASSWORD_ENV = "FRANKA_DESK_PASSWORD"


class HardwareUnavailable(ImportError):
    """A vendor library of the hardware cell is not installed (or cannot load)."""


def require(module: str) -> None:
    """Import ``module`` or raise :class:`HardwareUnavailable` naming its package and the install command."""
    package = dict(VENDOR_PACKAGES)[module]
    try:
        importlib.import_module(module)
    except ImportError as e:
        raise HardwareUnavailable(
            f"--driver hardware needs the Python package '{package}' (import {module} failed: {e}). "
            f"Install the hardware extra: pip install -e .[hardware]") from e


def open_arm_and_gripper(settings: CellSettings, clock, *, franky=None, confirm: Optional[Callable[[], None]] = None,
                         desk_password: Optional[str] = None):
    """(FrankaArm, FrankaGripper) connected to the cell's robot.

    With ``robot.desk_user`` set, a franky Desk session (the cell's ``robot.desk_api``) is opened first for
    the pilot's check button; it is closed again if the robot or the hand then fails to connect, and the
    arm's ``close`` closes it otherwise. ``franky``: the module the drivers build on (default the installed
    franky; the dry run hands in its own); ``confirm``: the operator's confirmation where no Desk is used
    (default Enter on the terminal); ``desk_password``: default ``$FRANKA_DESK_PASSWORD``.
    """
    require("franky")
    from drivers import franka

    if franky is None:
        franky = importlib.import_module("franky")
    confirm = franka.confirm_by_enter if confirm is None else confirm
    desk = None
    if settings.robot.desk_user:
        if desk_password is None:
            if DESK_PASSWORD_ENV not in os.environ:
                raise ConnectionError(f"robot.desk_user is set: put the Desk password in ${DESK_PASSWORD_ENV}")
            desk_password = os.environ[DESK_PASSWORD_ENV]
        desk = franka.open_desk(settings.robot, desk_password, franky)
        confirm = franka.confirm_by_pilot(desk)
    try:
        robot = franka.connect_robot(settings.robot, franky)
        gripper = franka.FrankaGripper(franka.connect_gripper(settings.robot, franky), settings.gripper)
    except BaseException:
        franka.close_desk(desk)
        raise
    arm = franka.FrankaArm(robot, settings.robot, settings.workspace, clock, confirm, desk=desk, franky=franky)
    return arm, gripper


def open_tactile(settings: CellSettings, *, digit_interface=None):
    """The DIGIT of the cell file, streaming QVGA at 60 fps (``digit_interface``: default the installed one)."""
    if digit_interface is None:
        require("digit_interface")
    from drivers.digit import open_digit

    return open_digit(settings.digit, digit_interface)


def open_camera(settings: CellSettings, *, pyrealsense2=None):
    """The wrist RealSense of the cell file, streaming colour (``pyrealsense2``: default the installed one)."""
    if pyrealsense2 is None:
        require("pyrealsense2")
    from drivers.realsense import open_realsense

    return open_realsense(settings.camera, settings.T_G_C, pyrealsense2)


@dataclass(frozen=True)
class Vendors:
    """The vendor modules a hardware cell is built on: the installed libraries (``installed_vendors``), or
    stand-ins with the same attributes (the dry run, ``drivers.dry_run``), so that the same drivers run on
    either. ``franky`` must offer franky's motion types; the drivers build every franky object through it."""

    franky: Any
    digit_interface: Any
    pyrealsense2: Any


def installed_vendors() -> Vendors:
    """The installed vendor libraries; :class:`HardwareUnavailable` naming the first that is missing."""
    for module, _ in VENDOR_PACKAGES:
        require(module)
    return Vendors(*(importlib.import_module(module) for module, _ in VENDOR_PACKAGES))


def make_hardware_cell(cell_file_path: str | Path, *, vendors: Optional[Vendors] = None, clock=None,
                       confirm: Optional[Callable[[], None]] = None, desk_password: Optional[str] = None) -> Cell:
    """The real cell described by the cell file: arm, gripper, DIGIT, RealSense and a real-time clock.

    ``vendors`` (default ``installed_vendors()``), ``clock`` (default a ``RealTimeClock``), ``confirm`` and
    ``desk_password`` (see ``open_arm_and_gripper``) are for the dry run (``drivers.dry_run``): the same drivers
    on stand-ins of the vendor libraries.
    """
    settings = load_cell_file(cell_file_path)
    if vendors is None:
        vendors = installed_vendors()
    clock = RealTimeClock() if clock is None else clock
    opened = []
    try:
        tactile = open_tactile(settings, digit_interface=vendors.digit_interface)
        opened.append(tactile)
        camera = open_camera(settings, pyrealsense2=vendors.pyrealsense2)
        opened.append(camera)
        arm, gripper = open_arm_and_gripper(settings, clock, franky=vendors.franky, confirm=confirm,
                                            desk_password=desk_password)
    except BaseException:
        for device in opened:
            device.close()
        raise
    return Cell(arm=arm, gripper=gripper, tactile=tactile, camera=camera, clock=clock, name=settings.name,
                info={"driver": "hardware", "cell_file": str(settings.path), "robot_host": settings.robot.host,
                      "digit_serial": settings.digit.serial, "camera_serial": settings.camera.serial})
