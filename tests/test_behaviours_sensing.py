"""Tick-level tests of ReadTactile, ReadCamera, ReadWrench, WaitWrenchSettled, SettleOrTimeout, WaitWrenchWithin and
TareWrench."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys, params
from behaviours.sensing import (ReadCamera, ReadTactile, ReadWrench, SettleOrTimeout, TareWrench, WaitWrenchSettled,
                                WaitWrenchWithin)
from drivers.fake import make_fake_cell, pattern_frame
from drivers.protocol import Wrench, WrenchLimit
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
    good = np.full(shape, 100, np.uint8)
    spike = np.full(shape, 255, np.uint8)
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
    good = np.zeros(shape, np.uint8)
    cell = make_fake_cell(tactile=dict(frame_shape=shape, frames=[good, bad]))
    leaf = ReadTactile("Tactile", cell.tactile)
    assert tick(leaf, cell.clock, 2) == [R, F]
    assert "tactile frame 2/5" in leaf.feedback_message and words in leaf.feedback_message
    assert not py_trees.blackboard.Blackboard.exists(keys.TACTILE_IMAGE)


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
