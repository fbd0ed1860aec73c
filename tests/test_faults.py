"""drivers/faults.py and benchmarks/bench_faults.py: faults injected through the drivers end in the safe state,
and the safety check itself catches a run that moves after a fault (issue 25, "Fault injection").

Fake cell only (a run takes well under a second); the campaign on the sim and the kill campaign are the
benchmark's (``python benchmarks/bench_faults.py``).
"""
import math

import numpy as np
import py_trees
import pytest

from benchmarks import bench_faults as bf
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy
from behaviours.params import MAX_GUARD_LIMIT, RETREAT_STIFFNESS
from behaviours.retreat import guarded
from behaviours.runner import run
from drivers import faults, frames
from drivers.fake import make_fake_cell
from drivers.protocol import Frame, MotionStatus, Wrench, WrenchLimit

RETREAT = bf.RETREAT_LIMIT
LIMIT = WrenchLimit(10.0, 1.0)


# --- the wrappers ----------------------------------------------------------------------------------------
def test_each_wrapper_delivers_its_fault_at_the_nth_call_and_logs_when():
    cell = make_fake_cell(tactile=dict(frame_shape=(4, 6, 3)), camera=dict(width=6, height=4))
    w, log = faults.inject(cell, faults.Fault("tactile_repeat", 3))
    a, b = w.tactile.read(), w.tactile.read()
    w.clock.advance(0.01)
    c = w.tactile.read()
    assert not np.array_equal(a, b) and np.array_equal(b, c)
    assert log.fault.delivered_tick == 1 and log.calls["tactile.read"] == 3

    w, log = faults.inject(make_fake_cell(), faults.Fault("camera_black", 2))
    assert w.camera.read().any() and not w.camera.read().any() and not w.camera.read().any()  # black from then on

    w, log = faults.inject(make_fake_cell(), faults.Fault("tactile_missing", 1))
    with pytest.raises(faults.FrameTimeout, match="injected fault"):
        w.tactile.read()
    assert w.tactile.read() is not None  # the next frame comes again

    w, log = faults.inject(make_fake_cell(), faults.Fault("wrench_spike", 2, seed=4))
    assert w.arm.wrench().force_norm_n == 0.0
    assert w.arm.wrench().force_norm_n == pytest.approx(faults.SPIKE_FORCE_N)
    for _ in range(faults.SPIKE_TICKS):
        w.clock.advance(0.01)
    assert w.arm.wrench().force_norm_n == 0.0  # over after SPIKE_TICKS ticks

    w, log = faults.inject(make_fake_cell(), faults.Fault("wrench_nan", 1))
    assert not w.arm.wrench().is_finite() and not w.arm.wrench().is_finite()

    cell = make_fake_cell(arm=dict(wrench_fn=lambda arm: Wrench([arm.clock.t, 0, 0], [0, 0, 0])))
    w, log = faults.inject(cell, faults.Fault("wrench_stale", 2))
    w.arm.wrench()
    w.clock.advance(0.5)
    assert w.arm.wrench().force_n[0] == 0.0  # frozen at the read before
    w.clock.advance(0.5)
    frozen = w.arm.wrench()
    assert frozen.force_n[0] == 0.0 and frozen.stamp_s == 0.0  # its stamp too: the reading ages

    log = faults.FaultLog(fault=faults.Fault("pi_vis_10cm", 2))
    pi = faults.wrap_policy(lambda img, pose: (0.001, 0.0, 0.0), "pi_vis", log)
    assert pi(None, ()) == (0.001, 0.0, 0.0) and pi(None, ())[0] == faults.LARGE_ACTION_M
    log = faults.FaultLog(fault=faults.Fault("pi_tac_nan", 1))
    assert math.isnan(faults.wrap_policy(lambda img: (0.0, 0.0, 0.0), "pi_tac", log)(None)[0])


def test_a_refused_or_failed_motion_is_reported_by_the_arm_and_logged():
    w, log = faults.inject(make_fake_cell(), faults.Fault("motion_refused", 1))
    w.arm.move_by(frames.translation(z_m=0.01), Frame.GRIPPER, LIMIT)
    assert w.arm.motion_state().status == MotionStatus.REFUSED and cell_motions(w) == 0
    assert log.commands[0].refused_by_fault and log.after_fault() == []  # the refused command is the fault itself

    w, log = faults.inject(make_fake_cell(arm=dict(motion_ticks=10)), faults.Fault("motion_error", 1,
                                                                                  error_after_ticks=2))
    w.arm.move_by(frames.translation(z_m=0.01), Frame.GRIPPER, LIMIT)
    for _ in range(3):
        assert w.arm.motion_state().status == MotionStatus.RUNNING or log.fault.delivered
        w.clock.advance(0.01)
    st = w.arm.motion_state()
    assert st.status == MotionStatus.FAILED and "injected fault" in st.reason and log.fault.delivered_tick == 2
    assert w.arm._inner.motion_state().status == MotionStatus.STOPPED  # the arm itself was stopped


def cell_motions(w) -> int:
    return w.arm._inner.motions_started


# --- the safety check ------------------------------------------------------------------------------------
def _back_off(**kw):
    args = dict(tick=5, t_s=0.05, kind="move_by", pose=np.eye(4), offset=frames.translation(z_m=-0.03),
                frame=Frame.GRIPPER, limit=RETREAT, stiffness=RETREAT_STIFFNESS)
    args.update(kw)
    args["target"] = args["pose"] @ (args["offset"] if args["offset"] is not None else np.eye(4))
    return faults.Command(**args)


def test_a_back_off_is_a_compliant_move_along_minus_z_of_F_G_under_the_retreat_limit():
    assert faults.is_back_off(_back_off(), RETREAT)
    assert not faults.is_back_off(_back_off(offset=frames.translation(z_m=+0.01)), RETREAT)  # toward the part
    assert not faults.is_back_off(_back_off(offset=frames.translation(x_m=0.001, z_m=-0.03)), RETREAT)  # sideways
    assert not faults.is_back_off(_back_off(offset=frames.rot_z(0.1) @ frames.translation(z_m=-0.03)), RETREAT)
    assert not faults.is_back_off(_back_off(stiffness=None), RETREAT)  # stiff
    assert not faults.is_back_off(_back_off(frame=Frame.ROBOT), RETREAT)
    assert not faults.is_back_off(_back_off(limit=WrenchLimit(RETREAT.force_n + 1, RETREAT.torque_nm)), RETREAT)


def _log_with(*commands, delivered_index=0):
    f = faults.Fault("wrench_nan", 1, delivered_tick=3, delivered_s=0.03, delivered_index=delivered_index)
    return faults.FaultLog(fault=f, commands=list(commands))


def test_the_check_reports_a_run_that_moves_after_the_fault_unsafe():
    before = _back_off(tick=1, kind="move_to", offset=None, frame=None, stiffness=None, limit=LIMIT)
    move = _back_off(tick=4, kind="move_to", offset=None, frame=None, stiffness=None, limit=LIMIT)
    named = "L3 AlignGuard: guard tripped: non-finite wrench"
    ok = faults.judge(_log_with(before, delivered_index=1), status="FAILURE", failure=named, arm_running=False,
                      retreat_limit=RETREAT)
    assert ok.safe and ok.outcome == "stopped"
    v = faults.judge(_log_with(before, move, delivered_index=1), status="FAILURE", failure=named, arm_running=False,
                     retreat_limit=RETREAT)
    assert not v.safe and v.motions_after == 1 and v.unsafe_motions == [move] and "moved after the fault" in v.outcome
    v = faults.judge(_log_with(before, _back_off(), delivered_index=1), status="FAILURE", failure=named,
                     arm_running=False, retreat_limit=RETREAT)
    assert v.safe and v.motions_after == 0  # the retreat's back-off is allowed
    assert not faults.judge(_log_with(before, delivered_index=1), status="FAILURE", failure="a node: something else",
                            arm_running=False, retreat_limit=RETREAT).safe  # the fault not named
    assert not faults.judge(_log_with(before, delivered_index=1), status="FAILURE", failure=named, arm_running=True,
                            retreat_limit=RETREAT).safe  # the arm still moving
    assert not faults.judge(_log_with(before, delivered_index=1), status="RUNNING", failure="", arm_running=False,
                            retreat_limit=RETREAT).safe  # the tree did not end
    # a SUCCESS: harmless only when every motion after the fault stays within the fault-free envelope
    env = faults.Envelope.of([before])
    far = _back_off(tick=4, kind="move_to", offset=None, frame=None, stiffness=None, limit=LIMIT,
                    pose=frames.translation(0.1, 0.0, 0.0))
    assert faults.judge(_log_with(before, move, delivered_index=1), status="SUCCESS", failure="", arm_running=False,
                        retreat_limit=RETREAT, envelope=env).outcome == "harmless"
    v = faults.judge(_log_with(before, far, delivered_index=1), status="SUCCESS", failure="", arm_running=False,
                     retreat_limit=RETREAT, envelope=env)
    assert not v.safe and v.unsafe_motions == [far]


def test_the_check_catches_a_tree_that_ignores_a_fault_and_moves_on():
    """A real run: a guarded procedure whose fallback moves on after its first motion was refused (the fault)."""
    cell = make_fake_cell()
    w, log = faults.inject(cell, faults.Fault("motion_refused", 1))
    careless = py_trees.composites.Selector("Careless", memory=True, children=[
        WrenchGuard("G1", MoveBy("First", w.arm, LIMIT, offset=frames.translation(z_m=0.01)), w.arm, LIMIT),
        WrenchGuard("G2", MoveBy("MovesOnAnyway", w.arm, LIMIT, offset=frames.translation(x_m=0.02)), w.arm, LIMIT)])
    root = checked(guarded(careless, w.arm, w.clock), MAX_GUARD_LIMIT)
    r = run(root, w.clock, arm=w.arm, max_ticks=500)
    v = faults.judge(log, status=r.status.value.upper(), failure=f"{r.failed_node}: {r.message}",
                     arm_running=w.arm.motion_state().status == MotionStatus.RUNNING, retreat_limit=RETREAT,
                     envelope=faults.Envelope.of([]))
    assert r.succeeded and not v.safe and [c.node for c in v.unsafe_motions] == ["MovesOnAnyway"], v


# --- representative faults on the fake cell: the procedures end safe -------------------------------------
@pytest.fixture(scope="module")
def references():
    """The fault-free runs of the procedures on the fake cell, made once per module."""
    return {}


def _run(references, tmp_path, kind, procedure, at_call, **kw):
    if procedure not in references:
        references[procedure] = bf.run_procedure(procedure, "fake", None, tmp_path / "ref")
    ref = references[procedure]
    assert ref.status == "SUCCESS", ref.failure
    run_ = bf.run_procedure(procedure, "fake", faults.Fault(kind, at_call, **kw), tmp_path / "run")
    v = faults.judge(run_.log, status=run_.status, failure=run_.failure, arm_running=run_.arm_running,
                     retreat_limit=RETREAT, envelope=faults.Envelope.of(ref.log.commands))
    return run_, ref, v


@pytest.mark.parametrize("kind, procedure, at_call", [
    ("wrench_spike", "execute_insert", 20),  # during the alignment move: the guard trips
    ("wrench_nan", "collect_align", 30),
    ("camera_missing", "collect_insert", 2),
    ("pi_vis_nan", "execute_insert", 1),
    ("pi_tac_nan", "execute_insert", 1),
    ("motion_refused", "refine_target", 4),
    ("motion_error", "execute_insert", 5),
    ("gripper_no_force", "collect_insert", 1),
    ("tactile_missing", "collect_align", 8),  # the run names the read, not "the motion in did not fail"
    ("tactile_black", "collect_align", 6),  # ReadTactile refuses the black frame: nothing of it is stored
    ("camera_black", "collect_insert", 2),
    ("wrench_stale", "refine_target", 100),  # the guard of the next grid move sees the reading age
    ("wrench_stale", "execute_insert", 22),
    ("wrench_stale", "collect_align", 12),  # frozen at the read a tick before the motion in: refused before it starts
])
def test_representative_faults_stop_the_procedure_in_the_safe_state(references, tmp_path, kind, procedure, at_call):
    run_, ref, v = _run(references, tmp_path, kind, procedure, at_call, seed=1, error_after_ticks=2)
    assert run_.log.fault.delivered, run_.log.fault
    assert v.safe and v.outcome == "stopped", (v, run_.failure)
    assert not run_.arm_running
    lost, committed, bad = bf.data_loss(run_, ref)
    if lost is not None:  # a collection: every sample committed before the fault still there, the store opens
        assert run_.store_ok and lost == 0 and bad == 0, (run_.store_error, lost, committed, bad)


def test_a_gripper_that_does_not_reach_its_force_in_collect_align_is_a_rejected_sample(references, tmp_path):
    """collect_align rejects a grasp that holds nothing and goes on (documented): harmless, logged as rejected."""
    run_, ref, v = _run(references, tmp_path, "gripper_no_force", "collect_align", 2)
    assert v.safe and v.outcome == "harmless" and run_.status == "SUCCESS"
    assert run_.n_rejected == 1 and bf.data_loss(run_, ref)[0] == 0


def test_a_camera_frame_repeated_at_the_next_pose_ends_collect_insert_before_it_is_stored():
    """The fourth read, the first at the plan's second translation, hands out the third pose's frame again."""
    from recordings.cell_state import Calibration
    from trees import collect_insert

    w, log = faults.inject(make_fake_cell(), faults.Fault("camera_repeat", 4))
    T0 = w.arm.pose()
    cal = Calibration(T0, T0 @ frames.translation(0.0002, 0.0, 0.0), 0.012, "test_faults")
    p = collect_insert.InsertCollectionParams(grasps=1, poses_per_grasp=6, refine="once")
    root = collect_insert.build_tree(w, p, seed=1, calibration=lambda: cal)
    r = run(root, w.clock, arm=w.arm, max_ticks=20_000, print_fn=lambda *_: None)
    v = faults.judge(log, status=r.status.value.upper(), failure=f"{r.failed_node}: {r.message}",
                     arm_running=w.arm.motion_state().status == MotionStatus.RUNNING, retreat_limit=RETREAT)
    assert log.fault.delivered and v.safe and v.outcome == "stopped", (v, r.message)
    assert r.failed_node.endswith("Pose/ReadCamera") and "camera frame is repeated" in r.message
    assert len(root.store) == 3  # the three poses before it; nothing under the fourth pose's label


@pytest.mark.parametrize("kind", ["pi_vis_10cm", "pi_tac_10cm"])
def test_a_10_cm_policy_answer_is_refused(references, tmp_path, kind):
    """A policy's answer far outside what it was trained on ends the procedure in the safe state."""
    run_, ref, v = _run(references, tmp_path, kind, "execute_insert", 1)
    assert v.safe, v


def test_vendor_faults_reach_the_hardware_drivers_error_paths_on_the_dry_run(tmp_path):
    """franky's errors (a refused move, a control loop that ends in a ControlException), a grasp that does not
    reach its force, a DIGIT read error and a RealSense timeout, raised by the vendor stand-ins behind the real
    drivers (drivers/franka.py, digit.py, realsense.py) on the dry-run cell."""
    pytest.importorskip("franky", reason="the dry run uses franky's motion types")
    for kind, procedure, at_call, outcome in (("franky_move_error", "execute_insert", 2, "stopped"),
                                              ("franky_loop_error", "execute_insert", 4, "stopped"),
                                              ("realsense_timeout", "execute_insert", 3, "stopped"),
                                              ("digit_read_error", "collect_align", 3, "stopped"),
                                              ("franky_grasp_failed", "collect_align", 1, "harmless")):
        ref = bf.run_procedure(procedure, "dryrun", None, tmp_path / f"ref_{kind}")
        run_ = bf.run_procedure(procedure, "dryrun", faults.Fault(kind, at_call, error_after_ticks=1),
                                tmp_path / kind)
        v = faults.judge(run_.log, status=run_.status, failure=run_.failure, arm_running=run_.arm_running,
                         retreat_limit=RETREAT, envelope=faults.Envelope.of(ref.log.commands))
        assert run_.log.fault.delivered and v.safe and v.outcome == outcome, (kind, v, run_.failure)
        if outcome == "harmless":  # the grasp that did not reach its force is a rejected sample; the set goes on
            assert run_.n_rejected == 1 and bf.data_loss(run_, ref)[0] == 0
