"""The hardware drivers, built on fakes of the vendor objects, satisfy the same protocol as the sim cell."""
import numpy as np
import pytest

from drivers.cell_file import load_cell_file
from drivers.digit import DigitTactile
from drivers.hw_clock import RealTimeClock
from drivers.protocol import Arm, CameraIntrinsics, Cell, Clock, Gripper, TactileSensor, WristCamera
from drivers.realsense import RealSenseCamera
from tests.test_hardware_fakes import (EXAMPLE_CELL, T_R_G_HOME, FakeDigit, FakeGripper, FakePipeline,
                                       FakeRobot, raw_digit_frame)

PROTOCOLS = {"arm": Arm, "gripper": Gripper, "tactile": TactileSensor, "camera": WristCamera, "clock": Clock}


def hardware_cell_on_fakes() -> Cell:
    pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")
    from drivers.franka import FrankaArm, FrankaGripper

    s = load_cell_file(EXAMPLE_CELL)
    clock = RealTimeClock()
    intrinsics = CameraIntrinsics(640, 480, 615.0, 615.0, 320.0, 240.0)
    return Cell(arm=FrankaArm(FakeRobot(T_R_G_HOME, s.robot.T_flange_tcp), s.robot, s.workspace, clock),
                gripper=FrankaGripper(FakeGripper(), s.gripper),
                tactile=DigitTactile(FakeDigit(raw_bgr=raw_digit_frame()), s.digit.flip_rows, s.digit.flip_cols),
                camera=RealSenseCamera(FakePipeline(np.zeros((480, 640, 3), np.uint8)), intrinsics, s.T_G_C,
                                       s.camera.serial, s.camera.frame_timeout_s),
                clock=clock, name=s.name)


def sim_cell() -> Cell:
    pytest.importorskip("pybullet", reason="pybullet is not installed")
    from drivers.sim import make_sim_cell

    return make_sim_cell(seed=0)


@pytest.mark.parametrize("build", [hardware_cell_on_fakes, sim_cell], ids=["hardware", "sim"])
def test_cell_devices_satisfy_the_protocol(build):
    cell = build()
    try:
        for name, protocol in PROTOCOLS.items():
            assert isinstance(getattr(cell, name), protocol), f"{name} is not a {protocol.__name__}"
        frame = cell.tactile.read()
        assert frame.shape == tuple(cell.tactile.frame_shape) == (240, 320, 3) and frame.dtype == np.uint8
        image = cell.camera.read()
        assert image.shape == (cell.camera.intrinsics.height, cell.camera.intrinsics.width, 3)
        assert np.asarray(cell.arm.pose()).shape == (4, 4)
        assert cell.arm.wrench().is_finite()
        assert cell.arm.motion_state().terminal
    finally:
        cell.close()


def test_tactile_frame_matches_between_hardware_and_sim():
    hw, sim = hardware_cell_on_fakes(), sim_cell()
    try:
        assert tuple(hw.tactile.frame_shape) == tuple(sim.tactile.frame_shape)
        assert hw.tactile.rate_hz == sim.tactile.rate_hz
    finally:
        hw.close()
        sim.close()
