"""check_cell: reads every device, saves one tactile and one camera frame (and the camera window where the cell
file sets one), moves only when asked."""
import numpy as np
import pytest

from drivers.protocol import CameraIntrinsics, MotionState, MotionStatus, Wrench
from tests.test_hardware_fakes import EXAMPLE_CELL, T_R_G_HOME
from trees import check_cell, cli


class StubArm:
    def __init__(self):
        self.moves = []
        self.tared = False

    def pose(self):
        return T_R_G_HOME

    def wrench(self):
        return Wrench(np.array([0.0, 0.0, 1.5]), np.zeros(3))

    def tare(self):
        self.tared = True

    def move_by(self, T_offset, frame, limit, *, speed_scale=1.0):
        self.moves.append((T_offset[2, 3], frame, limit, speed_scale))

    def move_to(self, T_R_G, limit, *, speed_scale=1.0):
        self.moves.append(("to", T_R_G.copy(), limit, speed_scale))

    def motion_state(self):
        return MotionState(MotionStatus.DONE)

    def stop(self):
        pass


class StubGripper:
    def width(self):
        return 0.0045

    def is_holding(self):
        return True


class StubSensor:
    def __init__(self, shape):
        self.shape = shape
        self.intrinsics = CameraIntrinsics(shape[1], shape[0], 600.0, 600.0, shape[1] / 2, shape[0] / 2)
        self.closed = False

    def read(self):
        return np.full(self.shape, 90, np.uint8)

    def close(self):
        self.closed = True


def run(monkeypatch, tmp_path, *extra):
    arm, tactile, camera = StubArm(), StubSensor((240, 320, 3)), StubSensor((480, 640, 3))
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: (arm, StubGripper()))
    monkeypatch.setattr(check_cell, "open_tactile", lambda settings: tactile)
    monkeypatch.setattr(check_cell, "open_camera", lambda settings: camera)
    rc = check_cell.main(["--cell", str(EXAMPLE_CELL), "--out", str(tmp_path), *extra])
    return rc, arm, tactile, camera


def test_reads_every_device_saves_frames_and_moves_nothing(monkeypatch, tmp_path, capsys):
    rc, arm, tactile, camera = run(monkeypatch, tmp_path)
    out = capsys.readouterr().out
    assert rc == 0 and arm.moves == [] and not arm.tared
    assert "TCP pose" in out and "+1.50" in out and "4.5 mm" in out and "all devices answered" in out
    assert (tmp_path / "tactile_D20001.png").is_file() and (tmp_path / "camera_123456789012.png").is_file()
    assert not (tmp_path / "camera_123456789012_window.png").exists()  # the example sets no window
    assert tactile.closed and camera.closed


def test_jog_goes_up_and_back_slowly_under_a_low_limit(monkeypatch, tmp_path):
    rc, arm, _, _ = run(monkeypatch, tmp_path, "--jog-up-mm", "5")
    assert rc == 0 and arm.tared
    (up, frame, _, _), (to, T_back, _, _) = arm.moves
    assert round(up, 6) == 0.005 and to == "to" and np.array_equal(T_back, T_R_G_HOME)  # back to the start pose
    assert all(m[2] == check_cell.JOG_LIMIT and m[3] == check_cell.JOG_SPEED_SCALE for m in arm.moves)


def test_a_failing_device_is_named_and_exits_1(monkeypatch, tmp_path, capsys):
    def no_digit(settings):
        raise ConnectionError("DIGIT digit.serial = 'D20001': cannot open")

    monkeypatch.setattr(check_cell, "open_tactile", no_digit)
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: (StubArm(), StubGripper()))
    monkeypatch.setattr(check_cell, "open_camera", lambda settings: StubSensor((480, 640, 3)))
    assert check_cell.main(["--cell", str(EXAMPLE_CELL), "--out", str(tmp_path)]) == 1
    out = capsys.readouterr().out
    assert "FAILED: DIGIT digit.serial = 'D20001'" in out and "failed: digit" in out


class MovingArm(StubArm):
    """A jog that is still moving when Ctrl-C comes; counts the stops."""

    def __init__(self):
        super().__init__()
        self.stops = 0

    def motion_state(self):
        return MotionState(MotionStatus.DONE if self.stops else MotionStatus.RUNNING)

    def stop(self):
        self.stops += 1


def test_an_interrupt_during_the_jog_stops_the_arm_and_exits_130(monkeypatch, tmp_path, capsys):
    arm = MovingArm()
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: (arm, StubGripper()))

    def ctrl_c(self, dt_s):
        raise KeyboardInterrupt

    monkeypatch.setattr(check_cell.RealTimeClock, "advance", ctrl_c)
    rc = cli.main_entry(lambda: check_cell.main(["--cell", str(EXAMPLE_CELL), "--out", str(tmp_path),
                                                 "--jog-up-mm", "5"]), "check_cell")
    assert rc == 130 and arm.stops == 1 and len(arm.moves) == 1  # stopped on the way up; no leg back
    assert "check_cell: interrupted (SIGINT)" in capsys.readouterr().err


def test_a_negative_jog_is_bad_usage_before_anything_opens(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: pytest.fail("opened the arm"))
    with pytest.raises(SystemExit) as e:
        check_cell.main(["--cell", str(EXAMPLE_CELL), "--out", str(tmp_path), "--jog-up-mm", "-5"])
    assert e.value.code == 2 and "--jog-up-mm" in capsys.readouterr().err


def test_a_cell_with_a_camera_window_saves_the_whole_frame_and_the_window_the_policy_reads(monkeypatch, tmp_path):
    import cv2

    (u0, v0), (w, h) = (200, 160), (256, 160)
    text = EXAMPLE_CELL.read_text().replace("# window_origin_px = ", f"window_origin_px = [{u0}, {v0}]  # ", 1)
    cell = tmp_path / "cell.toml"
    cell.write_text(text.replace("# window_size_px = ", f"window_size_px = [{w}, {h}]  # ", 1))
    frame = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    camera, opened = StubSensor((480, 640, 3)), []
    camera.read = lambda: frame
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: (StubArm(), StubGripper()))
    monkeypatch.setattr(check_cell, "open_tactile", lambda settings: StubSensor((240, 320, 3)))
    monkeypatch.setattr(check_cell, "open_camera", lambda settings: opened.append(settings.camera) or camera)
    assert check_cell.main(["--cell", str(cell), "--out", str(tmp_path / "out")]) == 0
    assert opened[0].window_size_px is None  # the camera is read whole; the window is cut from that frame
    whole = cv2.imread(str(tmp_path / "out" / "camera_123456789012.png"))[..., ::-1]
    window = cv2.imread(str(tmp_path / "out" / "camera_123456789012_window.png"))[..., ::-1]
    np.testing.assert_array_equal(whole, frame)
    np.testing.assert_array_equal(window, frame[v0:v0 + h, u0:u0 + w])


class ReflexArm(StubArm):
    """A jog whose leg up the reflex stops partway."""

    def motion_state(self):
        return MotionState(MotionStatus.STOPPED_BY_REFLEX, "force limit")


def test_a_leg_up_stopped_by_the_reflex_does_not_return_by_the_full_distance(monkeypatch, tmp_path, capsys):
    arm = ReflexArm()
    monkeypatch.setattr(check_cell, "open_arm_and_gripper", lambda settings, clock: (arm, StubGripper()))
    monkeypatch.setattr(check_cell, "open_tactile", lambda settings: StubSensor((240, 320, 3)))
    monkeypatch.setattr(check_cell, "open_camera", lambda settings: StubSensor((480, 640, 3)))
    assert check_cell.main(["--cell", str(EXAMPLE_CELL), "--out", str(tmp_path), "--jog-up-mm", "5"]) == 0
    assert len(arm.moves) == 1 and "no return" in capsys.readouterr().out

