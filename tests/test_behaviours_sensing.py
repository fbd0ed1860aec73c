"""Tick-level tests of ReadTactile, ReadCamera, ReadWrench, WaitWrenchSettled, SettleOrTimeout, WaitWrenchWithin and
TareWrench."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys, params
from behaviours.frame_checks import REPEAT_MIN_MOVE_M, REPEAT_MIN_TURN_RAD
from behaviours.sensing import (ReadCamera, ReadTactile, ReadWrench, SettleOrTimeout, TareWrench, WaitWrenchSettled,
                                WaitWrenchWithin)
from drivers import frames
from drivers.fake import make_fake_cell, pattern_frame
from drivers.protocol import Frame, MotionStatus, Wrench, WrenchLimit
from behaviours.testing import TEST_PERIOD_S

R, S, F = Status.RUNNING, Status.SUCCESS, Status.FAILURE


def bb_get(key):
    return py_trees.blackboard.Blackboard.get(key)


def test_read_tactile_median_of_five_one_per_tick(tick):
    shape = (6, 8, 3)
    cell = make_fake_cell(tactile=dict(frame_shape=shape))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert leaf.n_frames == params.TACTILE_MEDIAN_FRAMES == 5
    assert tick(leaf, cell.clock, 5) == [R, R, R, R, S]
    assert cell.tactile.reads == 5
    expected = np.median(np.stack([pattern_frame(shape, i) for i in range(5)]), axis=0).astype(np.uint8)
    np.testing.assert_array_equal(bb_get(keys.TACTILE_IMAGE), expected)


def test_read_tactile_median_rejects_an_outlier_frame(tick):
    shape = (2, 2, 3)
    good = pattern_frame(shape, 0)
    spike = good + np.uint8(60)
    cell = make_fake_cell(tactile=dict(frame_shape=shape, frames=[good, spike, good, good, good]))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert tick(leaf, cell.clock, 5)[-1] == S
    np.testing.assert_array_equal(bb_get(keys.TACTILE_IMAGE), good)


@pytest.mark.parametrize("bad, words", [
    (np.zeros((0, 0, 3), np.uint8), "empty"),
    (np.zeros((4, 4, 3), np.uint8), "expected shape (2, 2, 3)"),
    (np.zeros((2, 2), np.uint8), "(H, W, 3)"),
    (np.zeros((2, 2, 3), np.float32), "uint8"),
    (None, "None"),
])
def test_read_tactile_bad_frame_fails_naming_it(tick, bad, words):
    shape = (2, 2, 3)
    good = pattern_frame(shape, 0)
    cell = make_fake_cell(tactile=dict(frame_shape=shape, frames=[good, bad]))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert tick(leaf, cell.clock, 2) == [R, F]
    assert "tactile frame 2/5" in leaf.feedback_message and words in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.TACTILE_IMAGE)


@pytest.mark.parametrize("blank, words", [(np.zeros((6, 8, 3), np.uint8), "is black"),
                                          (np.full((6, 8, 3), 128, np.uint8), "is one grey level")])
def test_read_tactile_refuses_a_blank_frame_naming_the_sensor(tick, blank, words):
    shape = (6, 8, 3)
    cell = make_fake_cell(tactile=dict(frame_shape=shape, frames=[pattern_frame(shape, 0), blank]))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert tick(leaf, cell.clock, 2) == [R, F]
    assert "tactile frame 2/5" in leaf.feedback_message and words in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.TACTILE_IMAGE)


def test_read_tactile_takes_the_same_frame_again_a_still_gel_gives_it(tick):
    """An identical tactile frame is no fault: the gel's image follows the contact, not the arm."""
    shape = (6, 8, 3)
    still = pattern_frame(shape, 3)
    cell = make_fake_cell(tactile=dict(frame_shape=shape, frames=[still]))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert tick(leaf, cell.clock, 5) == [R, R, R, R, S]
    move_arm(cell, frames.translation(x_m=2 * REPEAT_MIN_MOVE_M))
    assert tick(leaf, cell.clock, 5) == [R, R, R, R, S]
    np.testing.assert_array_equal(bb_get(keys.TACTILE_IMAGE), still)


def test_read_tactile_restarts_its_window_on_reentry(tick):
    cell = make_fake_cell(tactile=dict(frame_shape=(2, 2, 3)))
    leaf = ReadTactile("Tactile", cell.tactile, n_frames=3)
    assert tick(leaf, cell.clock, 2) == [R, R]
    leaf.stop(Status.INVALID)
    assert tick(leaf, cell.clock, 3) == [R, R, S]
    assert cell.tactile.reads == 5


def test_read_camera_checks_intrinsics(tick):
    cell = make_fake_cell(camera=dict(width=8, height=4))
    leaf = ReadCamera("Cam", cell.camera)
    assert tick(leaf, cell.clock, 1) == [S]
    assert bb_get(keys.CAMERA_IMAGE).shape == (4, 8, 3)
    cell2 = make_fake_cell(camera=dict(width=8, height=4, frames=[np.zeros((8, 4, 3), np.uint8)]))
    leaf2 = ReadCamera("Cam2", cell2.camera)
    assert tick(leaf2, cell2.clock, 1) == [F]
    assert "camera frame" in leaf2.feedback_message and "(4, 8, 3)" in leaf2.feedback_message


@pytest.mark.parametrize("blank, words", [(np.zeros((4, 8, 3), np.uint8), "camera frame is black"),
                                          (np.full((4, 8, 3), 200, np.uint8), "camera frame is one grey level")])
def test_read_camera_refuses_a_blank_frame_naming_the_sensor(tick, blank, words):
    cell = make_fake_cell(camera=dict(width=8, height=4, frames=[blank]))
    leaf = ReadCamera("Cam", cell.camera)
    assert tick(leaf, cell.clock, 1) == [F]
    assert words in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.CAMERA_IMAGE)


def move_arm(cell, offset, ticks=5):
    cell.arm.move_by(offset, Frame.ROBOT, WrenchLimit(10.0))
    for _ in range(ticks):
        cell.clock.advance(TEST_PERIOD_S)
    assert cell.arm.motion_state().status == MotionStatus.DONE


def test_read_camera_refuses_the_same_frame_again_after_the_tcp_moved(tick):
    shape = (4, 8, 3)
    first, second = pattern_frame(shape, 0), pattern_frame(shape, 1)
    cell = make_fake_cell(camera=dict(width=8, height=4, frames=[first, first, second]))
    leaf = ReadCamera("Cam", cell.camera, arm=cell.arm)
    assert tick(leaf, cell.clock, 1) == [S]
    move_arm(cell, frames.translation(x_m=2 * REPEAT_MIN_MOVE_M))
    assert tick(leaf, cell.clock, 1) == [F]
    assert "camera frame is repeated" in leaf.feedback_message and "moved 2.00 mm" in leaf.feedback_message
    np.testing.assert_array_equal(bb_get(keys.CAMERA_IMAGE), first)  # nothing written
    assert tick(leaf, cell.clock, 1) == [S]  # a new frame again
    np.testing.assert_array_equal(bb_get(keys.CAMERA_IMAGE), second)


def test_read_camera_refuses_the_same_frame_again_after_the_tcp_turned(tick):
    shape = (4, 8, 3)
    cell = make_fake_cell(camera=dict(width=8, height=4, frames=[pattern_frame(shape, 0)]))
    leaf = ReadCamera("Cam", cell.camera, arm=cell.arm)
    assert tick(leaf, cell.clock, 1) == [S]
    move_arm(cell, frames.rot_y(2 * REPEAT_MIN_TURN_RAD))
    assert tick(leaf, cell.clock, 1) == [F] and "turned 2.00 deg" in leaf.feedback_message


def test_read_camera_takes_the_same_frame_while_the_tcp_stands_or_barely_moves(tick):
    shape = (4, 8, 3)
    cell = make_fake_cell(camera=dict(width=8, height=4, frames=[pattern_frame(shape, 0)]))
    leaf = ReadCamera("Cam", cell.camera, arm=cell.arm)
    assert tick(leaf, cell.clock, 2) == [S, S]  # a still camera may see the same frame
    move_arm(cell, frames.translation(x_m=0.5 * REPEAT_MIN_MOVE_M))
    assert tick(leaf, cell.clock, 1) == [S]  # less than about a pixel
    unwatched = ReadCamera("Unwatched", cell.camera)  # without the arm, repeats are not judged
    move_arm(cell, frames.translation(x_m=2 * REPEAT_MIN_MOVE_M))
    assert tick(unwatched, cell.clock, 2) == [S, S]


def test_read_wrench_raw_and_pose():
    w = Wrench([1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    cell = make_fake_cell(arm=dict(wrench_sequence=[w]))
    leaf = ReadWrench("W", cell.arm, pose_key=keys.POSE_T_R_G)
    leaf.tick_once()
    assert leaf.status == S
    np.testing.assert_allclose(bb_get(keys.WRENCH).as_array(), w.as_array())
    np.testing.assert_allclose(bb_get(keys.POSE_T_R_G), cell.arm.pose())


def test_read_wrench_nan_is_failure():
    cell = make_fake_cell(arm=dict(wrench_sequence=[Wrench([np.nan, 0, 0], [0, 0, 0])]))
    leaf = ReadWrench("W", cell.arm)
    leaf.tick_once()
    assert leaf.status == F and "arm wrench" in leaf.feedback_message and "NaN" in leaf.feedback_message


def test_read_wrench_kalman_smooths_noise(tick):
    rng = np.random.default_rng(0)
    seq = [Wrench([0, 0, 5.0 + rng.normal(0, 0.5)], [0, 0, 0]) for _ in range(200)]
    cell = make_fake_cell(arm=dict(wrench_sequence=seq))
    raw, smooth = ReadWrench("Raw", cell.arm, key="/test/raw"), ReadWrench("KF", cell.arm, smooth=True)
    got_raw, got_kf = [], []
    for _ in range(200):
        raw.tick_once()
        smooth.tick_once()
        got_raw.append(bb_get("/test/raw").force_n[2])
        got_kf.append(bb_get(keys.WRENCH).force_n[2])
        cell.clock.advance(0.01)
    err_raw = np.std(np.array(got_raw[50:]) - 5.0)
    err_kf = np.std(np.array(got_kf[50:]) - 5.0)
    assert err_kf < 0.5 * err_raw
    assert abs(np.mean(got_kf[50:]) - 5.0) < 0.2


def test_wait_wrench_settled_after_ramp(tick):
    seq = [Wrench([0, 0, f], [0, 0, 0]) for f in (8.0, 6.0, 4.0, 3.0)] + [Wrench([0, 0, 3.0], [0, 0, 0])] * 50
    cell = make_fake_cell(arm=dict(wrench_sequence=seq))
    settle = params.SettleParams(window_s=0.05, force_tol_n=0.1, torque_tol_nm=0.01, timeout_s=1.0)
    leaf = WaitWrenchSettled("Settle", cell.arm, cell.clock, settle=settle)
    statuses = tick(leaf, cell.clock, 12)
    # constant from tick index 3 (t=0.03); window 0.05 s of constant samples completes at t=0.08 (tick 9)
    assert statuses[:8] == [R] * 8 and statuses[8] == S
    np.testing.assert_allclose(bb_get(keys.WRENCH).force_n, [0, 0, 3.0])


def test_wait_wrench_settled_times_out_on_cell_clock(tick):
    seq = [Wrench([0, 0, 1.0 if i % 2 else -1.0], [0, 0, 0]) for i in range(500)]
    cell = make_fake_cell(arm=dict(wrench_sequence=seq))
    settle = params.SettleParams(window_s=0.05, force_tol_n=0.1, torque_tol_nm=0.01, timeout_s=0.1)
    leaf = WaitWrenchSettled("Settle", cell.arm, cell.clock, settle=settle)
    statuses = tick(leaf, cell.clock, 11)
    assert statuses == [R] * 10 + [F]
    assert "not settled within 0.1 s" in leaf.feedback_message


def test_settle_or_timeout_flags_a_settled_wrench(tick):
    cell = make_fake_cell(arm=dict(wrench_sequence=[Wrench([0, 0, 3.0], [0, 0, 0])]))
    settle = params.SettleParams(window_s=0.05, force_tol_n=0.1, torque_tol_nm=0.01, timeout_s=1.0)
    leaf = SettleOrTimeout("Settle", cell.arm, cell.clock, settle=settle, key="/t/wrench", flag_key="/t/settled")
    statuses = tick(leaf, cell.clock, 6)
    assert statuses == [R] * 5 + [S] and bb_get("/t/settled") is True
    np.testing.assert_allclose(bb_get("/t/wrench").force_n, [0, 0, 3.0])


def test_settle_or_timeout_takes_the_window_mean_at_the_timeout_and_flags_it_unsettled(tick):
    seq = [Wrench([0, 0, 4.0 if i % 2 else 2.0], [0, 0, 0]) for i in range(500)]
    cell = make_fake_cell(arm=dict(wrench_sequence=seq))
    settle = params.SettleParams(window_s=0.05, force_tol_n=0.1, torque_tol_nm=0.01, timeout_s=0.1)
    leaf = SettleOrTimeout("Settle", cell.arm, cell.clock, settle=settle, key="/t/wrench", flag_key="/t/settled")
    statuses = tick(leaf, cell.clock, 11)
    assert statuses == [R] * 10 + [S] and bb_get("/t/settled") is False
    np.testing.assert_allclose(bb_get("/t/wrench").force_n, [0, 0, 3.0])
    assert "not settled at the timeout" in leaf.feedback_message and "window mean taken" in leaf.feedback_message


def test_wait_wrench_settled_nan_fails():
    cell = make_fake_cell(arm=dict(wrench_sequence=[Wrench([0, 0, np.inf], [0, 0, 0])]))
    leaf = WaitWrenchSettled("Settle", cell.arm, cell.clock)
    leaf.tick_once()
    assert leaf.status == F and "NaN or inf" in leaf.feedback_message


def test_tare_wrench_zeroes_reading():
    cell = make_fake_cell(arm=dict(wrench_sequence=[Wrench([0, 0, 2.0], [0, 0, 0])]))
    leaf = TareWrench("Tare", cell.arm)
    leaf.tick_once()
    assert leaf.status == S and cell.arm.count("tare") == 1
    assert cell.arm.wrench().force_norm_n == pytest.approx(0.0)


def test_wait_wrench_within_runs_until_the_wrench_is_within_the_limit(tick):
    seq = [Wrench([40.0, 0.0, 0.0], np.zeros(3))] * 3 + [Wrench([20.0, 0.0, 0.0], np.zeros(3))]
    cell = make_fake_cell(arm=dict(wrench_sequence=seq))
    leaf = WaitWrenchWithin("Within", cell.arm, cell.clock, limit=WrenchLimit(30.0), timeout_s=1.0)
    assert tick(leaf, cell.clock, 5) == [R, R, R, S, S]


def test_wait_wrench_within_fails_at_its_timeout_and_refuses_a_bad_one(tick):
    cell = make_fake_cell(arm=dict(wrench_sequence=[Wrench([40.0, 0.0, 0.0], np.zeros(3))]))
    n = int(round(0.05 / TEST_PERIOD_S))
    leaf = WaitWrenchWithin("Within", cell.arm, cell.clock, limit=WrenchLimit(30.0), timeout_s=0.05)
    out = tick(leaf, cell.clock, n + 1)
    assert out[:n] == [R] * n and out[n] == F and "still beyond" in leaf.feedback_message
    with pytest.raises(ValueError, match="timeout_s"):
        WaitWrenchWithin("Bad", cell.arm, cell.clock, limit=WrenchLimit(30.0), timeout_s=0.0)


@pytest.mark.parametrize("model", ["legacy-128", "realsense-roi"])
def test_the_sims_frames_pass_even_noise_free(tick, model):
    """The pybullet cell with its image noise off (a renderer that repeats itself exactly): a still gel's and a
    still camera's identical frames pass, and the insertion set's smallest step (1.25 mm in height) gives the
    camera another frame."""
    pytest.importorskip("pybullet")
    from dataclasses import replace

    from drivers.sim import make_sim_cell
    from drivers.sim.config import SimConfig, with_camera_model

    quiet = SimConfig(camera=replace(SimConfig().camera, noise_std=0.0), tactile_noise=False)
    cell = make_sim_cell(seed=0, config=with_camera_model(quiet, model))
    try:
        camera, tactile = ReadCamera("Cam", cell.camera, arm=cell.arm), ReadTactile("Tactile", cell.tactile)
        assert tick(camera, cell.clock, 2) == [S, S]
        assert tick(tactile, cell.clock, 5)[-1] == S
        cell.arm.move_by(frames.translation(z_m=0.00125), Frame.ROBOT, WrenchLimit(10.0))
        while cell.arm.motion_state().status == MotionStatus.RUNNING:
            cell.clock.advance(TEST_PERIOD_S)
        assert tick(camera, cell.clock, 1) == [S], camera.feedback_message
        assert tick(tactile, cell.clock, 5)[-1] == S
    finally:
        cell.close()


def test_a_frame_that_stays_the_same_over_small_moves_is_caught_once_they_add_up():
    """Each move under the 1 mm rule, but the frame never changes: the watch keeps the pose of its first read, so
    the third read (1.2 mm from it) is a repeat; a watch shared by two leaves sees both leaves' reads."""
    from behaviours.frame_checks import RepeatWatch

    img = np.full((48, 64, 3), 100, np.uint8)
    img[::2] = 140
    watch = RepeatWatch()
    T0 = np.eye(4)
    assert watch.check(img, T0) is None
    assert watch.check(img, frames.translation(0.0006, 0.0, 0.0) @ T0) is None
    why = watch.check(img, frames.translation(0.0012, 0.0, 0.0) @ T0)
    assert why is not None and "moved 1.20 mm" in why
    fresh = img.copy()
    fresh[0, 0] = 0
    assert watch.check(fresh, frames.translation(0.0012, 0.0, 0.0) @ T0) is None  # a new frame starts over
