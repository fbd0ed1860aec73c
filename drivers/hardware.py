"""Build the real cell (``--driver hardware``) from a cell file; the vendor libraries load only here."""
from __future__ import annotations

import importlib
import os
from pathlib import Path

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


def open_arm_and_gripper(settings: CellSettings, clock: RealTimeClock):
    """(FrankaArm, FrankaGripper) connected to the cell's robot.

    With ``robot.desk_user`` set, a franky Desk session (the cell's ``robot.desk_api``) is opened first for
    the pilot's check button; it is closed again if the robot or the hand then fails to connect, and the
    arm's ``close`` closes it otherwise.
    """
    require("franky")
    from drivers import franka

    confirm = franka.confirm_by_enter
    desk = None
    if settings.robot.desk_user:
        if DESK_PASSWORD_ENV not in os.environ:
            raise ConnectionError(f"robot.desk_user is set: put the Desk password in ${DESK_PASSWORD_ENV}")
        desk = franka.open_desk(settings.robot, os.environ[DESK_PASSWORD_ENV])
        confirm = franka.confirm_by_pilot(desk)
    try:
        robot = franka.connect_robot(settings.robot)
        gripper = franka.FrankaGripper(franka.connect_gripper(settings.robot), settings.gripper)
    except BaseException:
        franka.close_desk(desk)
        raise
    arm = franka.FrankaArm(robot, settings.robot, settings.workspace, clock, confirm, desk=desk)
    return arm, gripper


def open_tactile(settings: CellSettings):
    """The DIGIT of the cell file, streaming QVGA at 60 fps."""
    require("digit_interface")
    from drivers.digit import open_digit

    return open_digit(settings.digit)


def open_camera(settings: CellSettings):
    """The wrist RealSense of the cell file, streaming colour."""
    require("pyrealsense2")
    from drivers.realsense import open_realsense

    return open_realsense(settings.camera, settings.T_G_C)


def make_hardware_cell(cell_file_path: str | Path) -> Cell:
    """The real cell described by the cell file: arm, gripper, DIGIT, RealSense and a real-time clock."""
    settings = load_cell_file(cell_file_path)
    for module, _ in VENDOR_PACKAGES:
        require(module)
    clock = RealTimeClock()
    opened = []
    try:
        tactile = open_tactile(settings)
        opened.append(tactile)
        camera = open_camera(settings)
        opened.append(camera)
        arm, gripper = open_arm_and_gripper(settings, clock)
    except BaseException:
        for device in opened:
            device.close()
        raise
    return Cell(arm=arm, gripper=gripper, tactile=tactile, camera=camera, clock=clock, name=settings.name,
                info={"driver": "hardware", "cell_file": str(settings.path), "robot_host": settings.robot.host,
                      "digit_serial": settings.digit.serial, "camera_serial": settings.camera.serial})
