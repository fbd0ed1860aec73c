"""Cell-file validation: the example loads; each kind of bad field is refused with its name."""
import math
import re

import numpy as np
import pytest

from drivers import frames
from drivers.cell_file import CellFileError, load_cell_file
from tests.test_hardware_fakes import EXAMPLE_CELL
from trees import check_cell

GOOD = EXAMPLE_CELL.read_text()


def test_example_cell_file_loads():
    s = load_cell_file(EXAMPLE_CELL)
    assert s.name == "franka-usb-cell" and s.robot.host == "172.16.0.2"
    assert s.digit.serial == "D20001" and s.digit.intensity == 15
    assert (s.camera.width, s.camera.height, s.camera.fps) == (640, 480, 30)
    assert s.robot.relative_dynamics_factor == (0.1, 0.1, 0.1)
    assert len(s.robot.collision_torque_thresholds_nm) == 7 and len(s.robot.collision_force_thresholds) == 6
    np.testing.assert_allclose(s.robot.T_flange_tcp[:3, 3], [0.0, 0.0, 0.1034])
    frames.check_pose(s.T_G_C, "T_G_C")
    assert s.workspace.violation(frames.translation(0.5, 0.0, 0.15) @ frames.rot_x(math.pi)) == ""
    assert s.robot.desk_user == ""
    assert s.camera.window_origin_px is None and s.camera.image_size_px == (640, 480)  # the window is optional


def edited(tmp_path, old: str, new: str):
    assert re.search(old, GOOD, flags=re.M), f"the example no longer contains {old!r}"
    path = tmp_path / "cell.toml"
    path.write_text(re.sub(old, new, GOOD, count=1, flags=re.M))
    return path


BAD = [
    # (what, regex in the example, replacement, field the error must name)
    ("missing field", r'^host = .*$', "", "robot.host"),
    ("missing table", r'^\[digit\]$', "[digit_sensor]", "digit.serial"),
    ("out of range", r"^relative_dynamics_factor = .*$", "relative_dynamics_factor = [0.1, 1.5, 0.1]",
     "robot.relative_dynamics_factor"),
    ("zero where positive", r"^max_force_limit_n = .*$", "max_force_limit_n = 0.0", "robot.max_force_limit_n"),
    ("above ceiling", r"^max_force_limit_n = .*$", "max_force_limit_n = 250.0", "robot.max_force_limit_n"),
    ("force cap above the collision thresholds", r"^max_force_limit_n = .*$", "max_force_limit_n = 40.0",
     "robot.max_force_limit_n"),
    ("force cap at a collision threshold", r"^collision_force_thresholds = .*$",
     "collision_force_thresholds = [30.0, 30.0, 25.0, 25.0, 25.0, 25.0]", "robot.max_force_limit_n"),
    ("torque cap above the collision thresholds", r"^max_torque_limit_nm = .*$", "max_torque_limit_nm = 30.0",
     "robot.max_torque_limit_nm"),
    ("wrong type", r"^intensity = .*$", 'intensity = "bright"', "digit.intensity"),
    ("integer out of range", r"^intensity = .*$", "intensity = 16", "digit.intensity"),
    ("bool not number", r"^frame_timeout_s = .*$", "frame_timeout_s = true", "camera.frame_timeout_s"),
    ("unsupported mode", r"^fps = .*$", "fps = 45", "camera.fps"),
    ("wrong length", r"^collision_torque_thresholds_nm = .*$", "collision_torque_thresholds_nm = [20.0, 20.0]",
     "robot.collision_torque_thresholds_nm"),
    ("bad transform", r"^T_flange_tcp = .*$", "T_flange_tcp = { translation_m = [0.0, 0.0], rotvec_rad = [0, 0, 0] }",
     "robot.T_flange_tcp.translation_m"),
    ("transform too long", r"^T_hand_camera = .*$",
     "T_hand_camera = { translation_m = [0.0, 0.0, 2.0], rotvec_rad = [0, 0, 0] }",
     "camera.T_hand_camera.translation_m"),
    ("extra key in transform", r"^T_hand_camera = .*$",
     "T_hand_camera = { translation_m = [0.0, 0.0, 0.0], rotvec_rad = [0, 0, 0], quat = [0, 0, 0, 1] }",
     "camera.T_hand_camera.quat"),
    ("empty box", r"^max_m = .*$", "max_m = [0.55, -0.05, 0.25]", "workspace.max_m"),
    ("tilt out of range", r"^max_tilt_rad = .*$", "max_tilt_rad = 2.0", "workspace.max_tilt_rad"),
    ("empty string", r'^serial = "D20001".*$', 'serial = ""', "digit.serial"),
    ("misspelt key", r"^speed_m_per_s = .*$", "speed_mps = 0.02", "gripper.speed_m_per_s"),
    ("unknown key", r"^name = .*$", 'name = "x"\ncolour = "red"', "colour"),
    ("window origin without its size", r"^# window_origin_px = .*$", "window_origin_px = [200, 160]",
     "camera.window_size_px"),
    ("window size without its origin", r"^# window_size_px = .*$", "window_size_px = [256, 160]",
     "camera.window_origin_px"),
    ("window of non-integers", r"^# window_origin_px = .*$",
     "window_origin_px = [200, 160]\nwindow_size_px = [256.0, 160]", "camera.window_size_px"),
    ("window origin outside the frame", r"^# window_origin_px = .*$",
     "window_origin_px = [-1, 160]\nwindow_size_px = [256, 160]", "camera.window_origin_px"),
    ("empty window", r"^# window_origin_px = .*$",
     "window_origin_px = [200, 160]\nwindow_size_px = [0, 160]", "camera.window_size_px"),
    ("window past the frame's edge", r"^# window_origin_px = .*$",
     "window_origin_px = [400, 160]\nwindow_size_px = [256, 160]", "camera.window_size_px"),
]


#: The cases of BAD refused as fields the format does not know; every other is a known field's value or absence.
UNKNOWN = ("extra key in transform", "unknown key")


@pytest.mark.parametrize("what, old, new, field", BAD, ids=[b[0] for b in BAD])
def test_bad_field_is_refused_naming_it(tmp_path, what, old, new, field):
    path = edited(tmp_path, old, new)
    with pytest.raises(CellFileError) as e:
        load_cell_file(path)
    assert f"'{field}'" in str(e.value) and str(path) in str(e.value)
    assert ("is not a known cell-file field" in str(e.value)) == (what in UNKNOWN), str(e.value)


def test_the_example_window_is_the_sim_realsense_roi_window_and_loads_where_set(tmp_path):
    from drivers.sim.config import REALSENSE_ROI_ORIGIN_PX, REALSENSE_ROI_SIZE_PX

    path = edited(tmp_path, r"^# (window_origin_px = .*)\n# (window_size_px = .*)$", r"\1\n\2")
    c = load_cell_file(path).camera
    assert (c.window_origin_px, c.window_size_px) == (REALSENSE_ROI_ORIGIN_PX, REALSENSE_ROI_SIZE_PX)
    assert c.image_size_px == REALSENSE_ROI_SIZE_PX and (c.width, c.height) == (640, 480)


def test_not_toml_and_missing_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(CellFileError, match="not valid TOML"):
        load_cell_file(path)
    with pytest.raises(CellFileError, match="cannot be read"):
        load_cell_file(tmp_path / "absent.toml")


def test_check_cell_exits_2_naming_the_field_and_connects_to_nothing(tmp_path, capsys, monkeypatch):
    def no_device(*args, **kwargs):
        raise AssertionError("check_cell must not open a device for a malformed cell file")

    for name in ("open_arm_and_gripper", "open_tactile", "open_camera"):
        monkeypatch.setattr(check_cell, name, no_device)
    path = edited(tmp_path, r"^intensity = .*$", "intensity = 99")
    assert check_cell.main(["--cell", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "'digit.intensity'" in capsys.readouterr().err
