"""The hardware dry run (drivers/dry_run.py, ``--driver hardware --cell FILE --dry-run``): the hardware drivers on
stand-ins of the vendor modules in a fake world, and every procedure of the hardware sequence walked on it.

The stand-ins need franky-control (its motion types and conditions run in the dry run); without it these tests
are skipped, and the dry run says so (exit 2).
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import py_trees
import pytest

pytest.importorskip("franky", reason="the dry run uses franky's motion types: pip install -e .[hardware]")

from drivers import dry_run, frames  # noqa: E402
from drivers.digit import DigitTactile  # noqa: E402
from drivers.dry_run import DryRunParams, compile_condition, make_dry_run_cell  # noqa: E402
from drivers.franka import FrankaArm  # noqa: E402
from drivers.protocol import Frame, MotionStatus, Stiffness, WrenchLimit  # noqa: E402
from drivers.realsense import RealSenseCamera  # noqa: E402
from tests.test_hardware_fakes import EXAMPLE_CELL  # noqa: E402
from tests.test_hardware_vendor_conformance import mismatches, vendor_class  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
LIMIT = WrenchLimit(force_n=10.0, torque_nm=1.0)


@pytest.fixture
def notes():
    return []


@pytest.fixture
def cell(notes):
    c = make_dry_run_cell(EXAMPLE_CELL, say=notes.append)
    yield c
    c.close()


def cell_file(tmp_path, **replace) -> Path:
    """A copy of the example cell file with lines ``key = value`` replaced."""
    lines = EXAMPLE_CELL.read_text().splitlines()
    for key, value in replace.items():
        lines = [f"{key} = {value}" if line.split("=")[0].strip() == key else line for line in lines]
    path = tmp_path / "cell.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def settle(cell, max_ticks: int = 3000):
    """Tick the clock until the arm's motion is no longer RUNNING; its state."""
    for _ in range(max_ticks):
        state = cell.arm.motion_state()
        if state.status != MotionStatus.RUNNING:
            return state
        cell.clock.advance(0.01)
    raise AssertionError(f"the motion still runs after {max_ticks} ticks")


def wait_gripper(cell):
    while cell.gripper.is_busy():
        cell.clock.advance(0.01)


def lift(cell, m: float = 0.02):
    cell.arm.move_by(frames.translation(z_m=-m), Frame.GRIPPER, LIMIT)
    assert settle(cell).status == MotionStatus.DONE


# --- the cell: the real drivers on the stand-ins --------------------------------------------------------------
def test_the_dry_run_cell_is_the_hardware_drivers_on_vendor_stand_ins(cell, notes):
    assert isinstance(cell.arm, FrankaArm) and isinstance(cell.tactile, DigitTactile)
    assert isinstance(cell.camera, RealSenseCamera)
    assert isinstance(cell.arm._robot, dry_run.DryRunRobot)
    assert cell.name == "franka-usb-cell" + dry_run.NAME_SUFFIX  # its state and stores are not the real cell's
    assert cell.info["dry_run"] is True and cell.info["config"]["dry_run"]["depth_m"] == DryRunParams().depth_m
    assert notes[0] == dry_run.BANNER and "NOT measurements" in notes[0]
    # the cell file's settings reached the stand-ins as they reach the real devices
    robot = cell.arm._robot
    assert robot.collision_behavior[1] == [30.0, 30.0, 30.0, 25.0, 25.0, 25.0]
    assert robot.dynamics == (0.1, 0.1)
    assert cell.tactile._digit.intensity == (15 << 8) | (15 << 4) | 15


def test_the_frames_have_the_protocol_shapes(cell):
    tactile, image = cell.tactile.read(), cell.camera.read()
    assert tactile.shape == (240, 320, 3) and tactile.dtype == np.uint8
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    assert (cell.camera.intrinsics.width, cell.camera.intrinsics.height) == (640, 480)


def test_the_stand_ins_keep_the_vendor_signatures(cell):
    from drivers.cell_file import load_cell_file
    from drivers.fake import FakeClock

    for fake, vendor in [(dry_run.DryRunRobot, "franky:Robot"), (dry_run.DryRunGripper, "franky:Gripper"),
                         (dry_run.DryRunFuture, "franky:BoolFuture"), (dry_run.DryRunDigit, "digit_interface:Digit"),
                         (dry_run.DryRunPipeline, "pyrealsense2:pipeline")]:
        assert mismatches(fake, vendor_class(vendor)) == [], fake.__name__
    vendors = dry_run.dry_run_vendors(load_cell_file(EXAMPLE_CELL), FakeClock())
    for api in ("Desk", "DeskWebSession"):
        assert mismatches(getattr(vendors.franky, api), vendor_class(f"franky:{api}")) == []


def test_the_dry_run_needs_neither_digit_interface_nor_pyrealsense2(monkeypatch):
    monkeypatch.setitem(sys.modules, "digit_interface", None)
    monkeypatch.setitem(sys.modules, "pyrealsense2", None)
    c = make_dry_run_cell(EXAMPLE_CELL, say=lambda m: None)
    assert c.tactile.read().shape == (240, 320, 3)
    c.close()


# --- the fake world's physics -------------------------------------------------------------------------------
def test_motions_reach_their_targets_on_the_cell_clock(cell):
    start = cell.arm.pose()
    t0 = cell.clock.now()
    lift(cell, 0.02)
    np.testing.assert_allclose(cell.arm.pose(), start @ frames.translation(z_m=-0.02), atol=1e-9)
    # 20 mm at 0.1 of Franka's limits take a few tenths of a second of cell time, not one tick
    assert 0.1 < cell.clock.now() - t0 < 2.0
    cell.arm.move_by(frames.translation(z_m=0.005), Frame.GRIPPER, LIMIT, stiffness=Stiffness(500.0, 50.0))
    state = settle(cell)
    assert state.status == MotionStatus.DONE and "keeps holding" in state.reason
    assert cell.arm._robot.is_in_control  # an impedance motion never ends on its own


def test_the_wrench_is_stamped_with_the_cell_clock_as_the_robot_state_streams(cell):
    t0 = cell.clock.now()
    assert cell.arm.wrench().stamp_s == pytest.approx(t0)
    cell.clock.advance(0.01)
    assert cell.arm.wrench().stamp_s == pytest.approx(t0 + 0.01)
    cell.arm.move_by(frames.translation(z_m=-0.02), Frame.GRIPPER, LIMIT)
    cell.clock.advance(0.01)
    assert cell.arm._robot.is_in_control  # in a control loop too
    assert cell.arm.wrench().stamp_s == pytest.approx(t0 + 0.02)
    settle(cell)


def test_tare_takes_off_the_payload_bias_in_base_axes(cell):
    lift(cell)
    assert cell.arm.wrench().force_norm_n == pytest.approx(0.3, abs=0.1)  # DryRunParams.payload_bias_n
    cell.arm.tare()
    assert cell.arm.wrench().force_norm_n < 0.1


def test_a_descent_stops_on_force_at_the_receptacle_bottom(cell):
    seated_z = cell.dry_run_world.T_R_rec[2, 3]
    lift(cell)
    cell.arm.tare()
    cell.arm.move_by(frames.translation(z_m=0.024), Frame.GRIPPER, LIMIT)  # 4 mm into the bottom
    state = settle(cell)
    assert state.status == MotionStatus.STOPPED_BY_REFLEX  # franky's Reaction fired in the fake control loop
    assert cell.arm._robot.reflexes == 1
    f_z = state.wrench_at_stop.force_n[2]
    assert 10.0 <= f_z < 10.5  # pressing down reads +f_z in F_G, just past the limit
    assert cell.arm.pose()[2, 3] == pytest.approx(seated_z - 0.001, abs=1e-4)  # 1 mm into a 10 kN/m spring


def test_a_compliant_hold_after_a_reflex_yields_to_the_contact(cell):
    lift(cell, 0.005)
    cell.arm.tare()
    # 4 mm into the bottom at 1000 N/m against the 10 kN/m bottom: 3.6 N at rest, past the 3 N limit
    cell.arm.move_by(frames.translation(z_m=0.009), Frame.GRIPPER, WrenchLimit(3.0, 1.0),
                     stiffness=Stiffness(1000.0, 50.0))
    state = settle(cell)
    assert state.status == MotionStatus.STOPPED_BY_REFLEX and state.wrench_at_stop.force_n[2] >= 3.0
    for _ in range(5):
        cell.clock.advance(0.01)
    assert cell.arm.wrench().force_norm_n < 0.5  # the 300 N/m hold gives way (drivers/franka.py HOLD_STIFFNESS)


def test_the_walls_push_back_inside_and_the_face_stops_a_missed_opening(cell):
    cell.arm.tare()
    lift(cell, 0.004)  # half way out: still inside
    cell.arm.move_by(frames.translation(x_m=0.001), Frame.GRIPPER, WrenchLimit(20.0, 1.0))
    assert settle(cell).status == MotionStatus.DONE
    f = cell.arm.wrench().force_n
    assert f[0] == pytest.approx(10000.0 * (0.0002 + 0.001 - 0.0003), abs=0.3)  # from +0.2 mm, past the 0.3 mm play
    cell.arm.move_by(frames.translation(x_m=-0.001), Frame.GRIPPER, LIMIT)
    settle(cell)
    lift(cell, 0.006)  # out of the receptacle, then 4 mm to the side and down onto the board
    cell.arm.move_by(frames.translation(x_m=0.004), Frame.GRIPPER, LIMIT)
    settle(cell)
    cell.arm.move_by(frames.translation(z_m=0.010), Frame.GRIPPER, LIMIT)
    state = settle(cell)
    face_z = cell.dry_run_world.T_R_rec[2, 3] + DryRunParams().depth_m
    assert state.status == MotionStatus.STOPPED_BY_REFLEX
    assert cell.arm.pose()[2, 3] == pytest.approx(face_z - 0.001, abs=1e-4)


def test_the_robots_collision_reflex_ends_a_motion_failed(cell):
    robot = cell.arm._robot
    lift(cell)
    cell.arm.tare()
    robot.collision_behavior = (robot.collision_behavior[0], [5.0] * 6)  # below the motion's 10 N Reaction
    cell.arm.move_by(frames.translation(z_m=0.024), Frame.GRIPPER, LIMIT)
    state = settle(cell)
    assert state.status == MotionStatus.FAILED and "cartesian_reflex" in state.reason
    assert robot.has_errors
    cell.arm.move_by(frames.translation(z_m=-0.002), Frame.GRIPPER, LIMIT)  # the driver recovers first
    assert robot.recoveries >= 2


def test_the_gripper_takes_the_part_only_between_its_fingers(cell):
    world, gripper = cell.dry_run_world, cell.gripper
    assert gripper.is_holding() and world.held
    gripper.open(0.08)
    assert gripper.is_busy()
    t0 = cell.clock.now()
    wait_gripper(cell)
    assert gripper.width() == pytest.approx(0.08) and not gripper.is_holding() and not world.held
    assert cell.clock.now() - t0 == pytest.approx((0.08 - 0.0045) / 0.02, abs=0.02)  # the cell file's speed
    gripper.grasp(70.0)
    wait_gripper(cell)
    assert gripper.is_holding() and gripper.width() == pytest.approx(0.0045) and world.held
    gripper.open(0.02)
    wait_gripper(cell)
    lift(cell, 0.04)  # the part stays seated; the fingers close on air
    gripper.grasp(70.0)
    wait_gripper(cell)
    assert not gripper.is_holding() and gripper.width() == pytest.approx(0.0) and not world.held


def _imprint_centroid(img: np.ndarray) -> np.ndarray:
    """(row, column) of the imprint: the pixels much darker in green than the gel around them."""
    from drivers.dry_run import _gel_background

    dark = (_gel_background()[..., 1] - img[..., 1].astype(float)) > 25
    return np.argwhere(dark).mean(axis=0)


def regrasp(cell, x_m: float):
    world, gripper = cell.dry_run_world, cell.gripper
    gripper.open(0.03)
    wait_gripper(cell)
    seat = world.T_R_G_start
    for T in (seat @ frames.translation(z_m=-0.01), seat @ frames.translation(x_m, 0, -0.01),
              seat @ frames.translation(x_m, 0, 0)):
        cell.arm.move_to(T, LIMIT)
        assert settle(cell).status == MotionStatus.DONE
    gripper.grasp(70.0)
    wait_gripper(cell)
    assert gripper.is_holding()


def test_the_imprint_follows_the_grasp_along_x_of_F_G(cell):
    before = _imprint_centroid(cell.tactile.read())
    regrasp(cell, 0.003)  # the gripper 3 mm along +x: the part sits 3 mm along -x of F_G
    after = _imprint_centroid(cell.tactile.read())
    assert after[1] - before[1] == pytest.approx(-0.003 * 320 / 0.020, abs=3.0)
    assert after[0] == pytest.approx(before[0], abs=2.0)


@pytest.mark.parametrize("flips", [{"flip_rows": "true"}, {"flip_cols": "true"}])
def test_the_drivers_flips_undo_the_mount_the_cell_file_describes(tmp_path, flips):
    plain = make_dry_run_cell(EXAMPLE_CELL, say=lambda m: None)
    flipped = make_dry_run_cell(cell_file(tmp_path, **flips), say=lambda m: None)
    np.testing.assert_allclose(_imprint_centroid(flipped.tactile.read()), _imprint_centroid(plain.tactile.read()),
                               atol=1.0)
    plain.close()
    flipped.close()


# --- the operator ---------------------------------------------------------------------------------------------
def test_teach_confirms_automatically_and_says_so(cell, notes):
    T = cell.arm.teach()
    np.testing.assert_allclose(T, cell.dry_run_world.T_R_G_start, atol=1e-9)
    assert cell.dry_run_world.confirmations == 1
    assert any("automatically" in n and "DRY RUN" in n for n in notes)


def test_with_a_desk_user_the_pilot_path_runs_on_the_fake_desk(tmp_path, monkeypatch):
    monkeypatch.delenv("FRANKA_DESK_PASSWORD", raising=False)
    notes = []
    c = make_dry_run_cell(cell_file(tmp_path, desk_user='"operator"'), say=notes.append)
    desk = c.arm._desk
    assert desk is not None and desk.is_open and desk.username == "operator"
    c.arm.teach()
    assert any("check button" in n for n in notes)
    c.close()
    assert not desk.is_open


# --- franky's conditions --------------------------------------------------------------------------------------
def test_franky_conditions_are_read_from_their_expression():
    import franky as fk

    from drivers.franka import force_limit_condition

    m = fk.Measure
    holds = compile_condition(force_limit_condition(10.0, [0.0, 0.0, -0.3]))
    assert holds(np.array([0.0, 0.0, -10.4, 0, 0, 0])) and not holds(np.array([0.0, 0.0, -10.2, 0, 0, 0]))
    both = compile_condition((m.FORCE_X > 1.0) & ~(m.FORCE_Y < -2.0))
    assert both(np.array([2.0, 0.0, 0.0])) and not both(np.array([2.0, -3.0, 0.0]))
    either = compile_condition((m.FORCE_Z != 0.0) | (m.REL_TIME > 2.0))
    assert either(np.zeros(3), rel_time=3.0) and not either(np.zeros(3), rel_time=1.0)


def test_an_unreadable_condition_is_an_error_naming_it():
    class Odd:
        def __repr__(self):
            return "__import__('os').system('true') > 0"

    with pytest.raises(ValueError, match="cannot read the franky condition"):
        compile_condition(Odd())


# --- the procedures, walked on the dry run --------------------------------------------------------------------
def test_dry_run_without_the_hardware_driver_is_bad_usage(capsys):
    from trees import teach

    with pytest.raises(SystemExit) as e:
        teach.main(["--dry-run"])
    assert e.value.code == 2 and "--driver hardware" in capsys.readouterr().err


#: The hardware sequence of README.md ("Running on a real cell", 4. The procedures, in order), kept short.
SEQUENCE = [
    ("teach", []),
    ("refine_target", []),
    ("find_zmin", []),
    ("collect_align", ["--samples", "2", "--quiet", "--out", "{tmp}/align"]),
    ("collect_insert", ["--grasps", "1", "--poses-per-grasp", "2", "--quiet", "--out", "{tmp}/insert"]),
    ("execute_insert", ["--policy", "standin", "--seed", "1", "--out", "{tmp}/insert_result.json"]),
]


@pytest.fixture(scope="module")
def walked(tmp_path_factory):
    """Run the sequence in one state folder, each procedure by its main(); {procedure: (exit code, output)}."""
    import contextlib
    import importlib
    import io
    import logging

    tmp = tmp_path_factory.mktemp("dry_run")
    common = ["--driver", "hardware", "--cell", str(EXAMPLE_CELL), "--dry-run", "--state", str(tmp / "state")]
    done = {}
    for name, extra in SEQUENCE:
        main = importlib.import_module(f"trees.{name}").main
        py_trees.blackboard.Blackboard.clear()
        argv = common + [a.format(tmp=tmp) for a in extra]
        for h in list(logging.getLogger("vtinsert").handlers):  # the last procedure's console, a closed StringIO
            logging.getLogger("vtinsert").removeHandler(h)
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            code = main(argv)
        done[name] = (code, out.getvalue())
    py_trees.blackboard.Blackboard.clear()
    done["_tmp"] = tmp
    return done


@pytest.mark.parametrize("procedure", [name for name, _ in SEQUENCE])
def test_every_procedure_of_the_sequence_runs_on_the_dry_run(walked, procedure):
    code, out = walked[procedure]
    assert code in (0, 1), out[-3000:]  # the bar: an outcome, never a traceback or a usage error
    assert code == 0, out[-3000:]  # and in this fake world each step does what it should
    assert "DRY RUN" in out and "NOT measurements" in out


def test_the_dry_run_state_is_the_dry_run_cells_own(walked):
    from recordings import cell_state

    state = cell_state.load_state(cell_state.state_path(walked["_tmp"] / "state"))
    assert state.cell == "franka-usb-cell-dry-run"
    assert state.refined is not None and state.z_min is not None
    # z_min is found at the fake receptacle's depth (1 mm steps)
    assert state.z_min.z_min_m == pytest.approx(DryRunParams().depth_m, abs=0.0011)


def test_execute_insert_dry_run_from_the_command_line_ends_in_an_outcome(walked):
    state = walked["_tmp"] / "state"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "trees/execute_insert.py", "--driver", "hardware", "--cell",
                           "drivers/cells/example.toml", "--dry-run", "--state", str(state), "--policy", "standin",
                           "--seed", "3"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode in (0, 1), proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "Traceback" not in proc.stdout + proc.stderr
    assert "DRY RUN" in proc.stdout and "outcome:" in proc.stdout


def test_execute_insert_dry_run_refuses_a_pi_vis_of_another_image_size_before_the_cell_opens(capsys, monkeypatch):
    """The shipped pi_vis, the receptacle locator, reads the sim's 256 x 160 window; the example cell's camera
    delivers its whole 640 x 480 frame: exit 2, one line naming both sizes, and nothing opened."""
    from trees import cli, execute_insert
    from trees._policies import has_checkpoints

    if not has_checkpoints():
        pytest.skip("no shipped checkpoints in models/checkpoints")
    monkeypatch.setattr(cli, "make_cell", lambda *a, **k: pytest.fail("the cell was opened"))
    code = execute_insert.main(["--driver", "hardware", "--cell", str(EXAMPLE_CELL), "--dry-run", "--seed", "1",
                                "--policy-threads", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert "trained on 256x160 px" in err and "delivers 640x480 px" in err


def test_execute_insert_dry_run_with_the_shipped_checkpoints_and_the_window_ends_in_an_outcome(walked, capsys):
    """With the sim's window in the cell file the shipped pi_vis gets images of its size; the dry run's frames are
    not the sim's board, so a trial may fail (exit 1), with the reason and the arm retreated, before any real cell
    would be at stake."""
    from trees import execute_insert
    from trees._policies import has_checkpoints

    if not has_checkpoints():
        pytest.skip("no shipped checkpoints in models/checkpoints")
    text = EXAMPLE_CELL.read_text()
    for key in ("window_origin_px", "window_size_px"):
        assert f"# {key} = " in text, f"the example no longer documents {key}"
        text = text.replace(f"# {key} = ", f"{key} = ", 1)
    cell = walked["_tmp"] / "windowed.toml"
    cell.write_text(text)
    py_trees.blackboard.Blackboard.clear()
    code = execute_insert.main(["--driver", "hardware", "--cell", str(cell), "--dry-run", "--state",
                                str(walked["_tmp"] / "state"), "--seed", "1", "--policy-threads", "1"])
    out = capsys.readouterr()
    assert code in (0, 1) and "Traceback" not in out.out + out.err, out.out[-2000:] + out.err[-2000:]
    if code == 1:
        assert "pi_vis" in out.out
