"""trees/execute_insert.py: the tree follows Algorithm 1 step for step (tick level, fake cell, scripted pi_vis),
faults end in the safe state, the CLI's checkpoint path fails clearly, and (when shipped checkpoints exist)
one full insertion on the sim succeeds."""
import argparse
import json
import math

import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys, params as bp
from behaviours.algorithm1 import Algorithm1Params
from behaviours.guard_check import CHECKED_ATTR, check_guards
from behaviours.insertion import KEY_DESCENTS, KEY_OUTCOME, KEY_Z_MIN
from behaviours.introspect import find_node
from behaviours.policies import ConstantTactilePolicy, gripper_from_goal
from behaviours.runner import run
from drivers import frames
from drivers.fake import make_fake_cell
from drivers.protocol import Frame, MotionStatus, Wrench
from tests.fake_insertion import GRASP, T_R_H, Z_MIN, ScriptedVis, contact_cell, motions
from trees import _policies
from trees import execute_insert


def setup_bb(T_R_h=T_R_H, z_min=Z_MIN):
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T_R_h)
    py_trees.blackboard.Blackboard.set(KEY_Z_MIN, z_min)


def run_tree(cell, vis, params=None, tac=None):
    setup_bb()
    root = execute_insert.build_tree(cell, params or Algorithm1Params(), tac or ConstantTactilePolicy(*GRASP), vis)
    return root, run(root, cell.clock, arm=cell.arm, max_ticks=20_000)


def test_tree_matches_algorithm_1_step_for_step():
    p = Algorithm1Params()
    # plane 4 mm below the alignment pose, 5000 N/m: descents 1, 2 free (3 mm), 3 -> 0.5 mm (2.5 N),
    # 4 -> 2 mm (10 N), 5 -> 3.5 mm (17.5 N > 15 N, below the 20 N descent limit): terminate after 5.
    cell = contact_cell(0.004, stiffness=5000.0)
    eps = p.epsilon_m
    vis = ScriptedVis([
        (0.0010, -0.0005, 0.2),   # L5: norm 1.12 mm > eps -> move (dbeta ignored)
        (0.0004, 0.0004, -0.1),   # L10: norm 0.57 mm > eps -> move
        (eps, 0.0, 0.3),          # L10: norm == eps -> converged (the loop needs > eps)
        (0.0001, 0.0, 0.0),       # L5 (2nd outer iteration): converged at once -> descend
        (0.0, 0.0006, 0.0),       # L5 (3rd): move once more
        (0.0, 0.0, 0.0),          # then converged for good
    ])
    root, result = run_tree(cell, vis)
    assert result.status == Status.SUCCESS, result
    bb = py_trees.blackboard.Blackboard
    # line 2: median of 5 tactile frames, then pi_tac
    assert len(cell.tactile.calls) == 5
    assert bb.get(keys.PI_TAC_GRASP) == pytest.approx(GRASP)
    m = motions(cell)
    # line 3: T~_R_h T_p_G raised by 2 z_min straight up in F_R, under the 15 N limit
    name, T, limit = m[0][0], m[0][1], m[0][2]
    assert name == "move_to"
    expected = frames.translation(z_m=2 * Z_MIN) @ T_R_H @ frames.grasp_offset(*GRASP)
    np.testing.assert_allclose(T, expected, atol=1e-12)
    assert limit == p.move_limit and limit.force_n == 15.0
    # lines 7-11: the servo moves by (dx, dy) in F_R, no rotation, and the descents of d_z along the
    # insertion axis (z of F_h = T~_R_h's z axis, straight down here), in F_R
    kinds, descent_speeds = [], []
    for c in m[1:]:
        _, off, frame, lim = c[0], c[1], c[2], c[3]
        assert frame == Frame.ROBOT
        np.testing.assert_allclose(off[:3, :3], np.eye(3))
        if off[2, 3] == 0.0:
            assert lim == p.move_limit
            kinds.append(("servo", round(off[0, 3] * 1e4), round(off[1, 3] * 1e4)))
        else:
            np.testing.assert_allclose(off[:3, 3], T_R_H[:3, 2] * p.d_z_m)
            np.testing.assert_allclose(off[:3, 3], [0.0, 0.0, -p.d_z_m], atol=1e-15)
            assert lim == p.descent_limit and lim.force_n > p.seat_force_n
            kinds.append(("descend",))
            descent_speeds.append(c[4])
    assert kinds == [("servo", 10, -5), ("servo", 4, 4), ("descend",), ("descend",), ("servo", 0, 6),
                     ("descend",), ("descend",), ("descend",)]
    # (project) the steps that end within z_min + 1 mm = 4 mm of the seated goal (the 2nd and 3rd: 3 and
    # 1.5 mm) run at the receptacle's speed, the ones that start pressing slowest: the 4th (2.5 N), the 5th (10 N)
    assert descent_speeds == ([p.descent_speed_scale] + [p.descent_receptacle_speed_scale] * 2
                              + [p.descent_contact_speed_scale] * 2)
    # line 9: one attempt per servo move; pi_vis queried at the top of each outer iteration and after each move
    assert bb.get(keys.ATTEMPTS) == 3
    assert len(vis.inputs) == 3 + 5  # 3 after the moves, 5 outer iterations
    # pi_vis's input is the gripper's (beta, x, y) relative to its goal: zero at the aligned pose
    assert vis.inputs[0] == pytest.approx(gripper_from_goal(T_R_H, expected, expected))
    assert vis.inputs[0] == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    # line 13: terminated on F_z > 15 N after the 5th descent (the 4th read 10 N and went on)
    assert bb.get(KEY_OUTCOME) == "seating_force"
    assert bb.get(keys.WRENCH).force_n[2] > 15.0
    assert bb.get(KEY_DESCENTS) == 5
    assert cell.arm.calls[-1] == ("stop",)  # L13 HoldHere: hold where it stands, nothing moves after
    assert cell.arm.motion_state().status != MotionStatus.RUNNING


def test_the_descent_slows_near_the_seated_goal_before_any_force():
    """(project) The step that may meet the receptacle's bottom runs slow although nothing presses yet: the
    plane lies 0.5 mm below the seated goal; steps start 6 mm above it (ends 4.5 mm, above z_min + 1 mm = 4 mm:
    free speed), 4.5 and 3 mm (end within 4 mm: the receptacle's speed), then 1.5 mm (it would end 0 mm above
    the goal, within the 0.5 mm margin; F_z 0) and 0 mm (F_z 0, below the goal): the slowest."""
    p = Algorithm1Params()
    cell = contact_cell(2 * Z_MIN + 0.0005, stiffness=20000.0)
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.status == Status.SUCCESS, result
    speeds = [c[4] for c in motions(cell) if c[0] == "move_by" and c[1][2, 3] != 0.0]
    assert speeds[:3] == [p.descent_speed_scale] + [p.descent_receptacle_speed_scale] * 2
    assert speeds[3:] and set(speeds[3:]) == {p.descent_contact_speed_scale}
    assert len({p.descent_speed_scale, p.descent_receptacle_speed_scale, p.descent_contact_speed_scale}) == 3
    assert cell.arm.calls and py_trees.blackboard.Blackboard.get(KEY_OUTCOME) == "seating_force"


def test_a_step_that_starts_pressing_on_the_face_runs_slow_and_the_next_free_one_fast():
    """(project) The force rule alone: the part meets a plane 4 mm above the seated goal in the 2nd step
    (4.5 -> 3 mm, the receptacle's speed), which ends pressing 5 N; the 3rd step starts there and ends 1.5 mm
    above the goal, where neither the bottom rule (0.5 mm) applies nor would the height rule make it slower
    than the receptacle's speed: it runs slowest because it starts pressing. Then the leaf itself: a step
    that starts free and far above the goal after a slow one is fast."""
    p = Algorithm1Params()
    cell = contact_cell(2 * Z_MIN - 0.004, stiffness=5000.0)  # 2 mm below the alignment pose: 4 mm above the goal
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.status == Status.SUCCESS, result
    steps = [c for c in motions(cell) if c[0] == "move_by" and c[1][2, 3] != 0.0]
    speeds = [c[4] for c in steps]
    assert speeds[:2] == [p.descent_speed_scale, p.descent_receptacle_speed_scale]
    assert len(speeds) >= 3 and set(speeds[2:]) == {p.descent_contact_speed_scale}
    leaf = find_node(root, "L11 Descend(d_z)")
    cell2 = contact_cell(1.0)  # no contact anywhere near: free and far above the goal
    leaf.arm = cell2.arm
    leaf.initialise()
    leaf.start_motion()
    assert cell2.arm.calls[-1][4] == p.descent_speed_scale


def test_horizon_H_ends_the_servo_and_the_procedure():
    p = Algorithm1Params(horizon=4)
    cell = contact_cell(0.5)  # the plane is far: F_z never rises
    vis = ScriptedVis([(0.001, 0.0, 0.0)])  # never converges
    root, result = run_tree(cell, vis, p)
    bb = py_trees.blackboard.Blackboard
    m = motions(cell)
    servo = [c for c in m if c[0] == "move_by" and c[2] == Frame.ROBOT and c[1][2, 3] == 0]
    descents = [c for c in m if c[0] == "move_by" and c[2] == Frame.ROBOT and c[1][2, 3] < 0]
    assert len(servo) == 4 and bb.get(keys.ATTEMPTS) == 4  # exactly H servo moves
    assert len(descents) == 1  # attempts >= H: the inner loop ends, one descent, then terminate
    assert bb.get(KEY_OUTCOME) == "horizon"
    assert result.status == Status.FAILURE  # the procedure reports it, and the arm retreated
    assert "L14 SeatingForceReached" in result.failed_node and "horizon" in result.message
    back_off = m[-1]
    assert back_off[0] == "move_by" and back_off[2] == Frame.GRIPPER and back_off[1][2, 3] < 0
    assert back_off[5] == bp.RETREAT_STIFFNESS


def test_epsilon_is_a_strict_bound_and_overridable():
    cell = contact_cell(2 * Z_MIN - 0.001, stiffness=20000.0)  # 1 mm above the seated goal: 4th descent 20 N
    vis = ScriptedVis([(0.0009, 0.0, 0.0), (0.0, 0.0, 0.0)])
    root, result = run_tree(cell, vis, Algorithm1Params(epsilon_m=0.001))  # 0.9 mm <= 1 mm: no move
    assert result.succeeded, result
    assert not [c for c in motions(cell) if c[0] == "move_by" and c[2] == Frame.ROBOT and c[1][2, 3] == 0]
    assert py_trees.blackboard.Blackboard.get(keys.ATTEMPTS) == 0


def test_a_seating_force_above_the_seated_height_is_a_fault_not_an_insertion():
    """(project) A stiff plane 4 mm above the seated goal (a part on the rim, a jam, an obstacle): line 13
    terminates on its force, but the part is not where it seats: L14 AtSeatedHeight? fails and the arm
    retreats; the paper's loop alone (no tolerance) reports the same run as a success."""
    cell = contact_cell(2 * Z_MIN - 0.004, stiffness=40000.0, max_step_m=1e-4)
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.status == Status.FAILURE and "L14 AtSeatedHeight?" in result.failed_node, result
    assert "does not seat" in result.message and py_trees.blackboard.Blackboard.get(KEY_OUTCOME) == "seating_force"
    assert find_node(root, "SafeRetreat").status == Status.SUCCESS and cell.arm.call_names()[-1] == "move_by"
    cell = contact_cell(2 * Z_MIN - 0.004, stiffness=40000.0, max_step_m=1e-4)
    _, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]), Algorithm1Params(seated_height_tolerance_m=None))
    assert result.status == Status.SUCCESS, result


def test_the_step_that_meets_the_seating_force_stops_there():
    """(project) d_z against a stiff seat: the step is stopped at the first reading over 15 N instead of pressing
    on to its end (40 N here, over the descent's 20 N reflex); without the stop (the paper's reading after the
    step) the same step ends on the reflex at a higher force."""
    forces = {}
    for stop in (True, False):
        cell = contact_cell(2 * Z_MIN + 0.0005, stiffness=40000.0, max_step_m=1e-4)
        _, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]), Algorithm1Params(descent_stop_at_seat_force=stop))
        assert result.status == Status.SUCCESS, result
        forces[stop] = float(py_trees.blackboard.Blackboard.get(keys.WRENCH).force_n[2])
    assert 15.0 < forces[True] <= 15.0 + 40000.0 * 1e-4 + 1e-9 < forces[False]


def test_guard_check_passes_and_limits_are_the_named_parameters():
    cell = make_fake_cell()
    root = execute_insert.build_tree(cell)
    assert getattr(root, CHECKED_ATTR) == bp.MAX_GUARD_LIMIT
    check_guards(root, bp.MAX_GUARD_LIMIT)
    p = Algorithm1Params()
    leaves = {n.name: n for n in root.iterate() if getattr(n, "is_motion", False)}
    assert leaves["L3 MoveToAlignment"].limit == p.move_limit
    assert leaves["L8 MoveBy(dx,dy)"].limit == p.move_limit
    assert leaves["L11 Descend(d_z)"].limit == p.descent_limit
    with pytest.raises(ValueError, match="descent_limit"):
        Algorithm1Params(descent_limit=bp.MAX_GUARD_LIMIT.__class__(force_n=15.0))  # F_z > 15 N unreachable
    with pytest.raises(ValueError, match="safe retreat"):
        Algorithm1Params(descent_limit=bp.MAX_GUARD_LIMIT.__class__(force_n=25.0))  # the retreat could not start


def test_wrench_spike_mid_servo_ends_in_the_safe_state_with_the_arm_stopped():
    cell = contact_cell(0.5)
    arm = cell.arm

    def spike(a):
        # 20 N while the 2nd servo move (the 3rd motion: alignment, servo 1, servo 2) is in flight
        if a.motions_started == 3 and a._motion is not None and a._motion[4] >= 1:
            return Wrench([0.0, 0.0, 20.0], np.zeros(3))
        return Wrench.zero()

    arm.wrench_fn = spike
    vis = ScriptedVis([(0.001, 0.0, 0.0)])
    root, result = run_tree(cell, vis)
    assert result.status == Status.FAILURE
    assert "L8" in result.failed_node, result
    names = arm.call_names()
    i_spike = [i for i, c in enumerate(arm.calls) if c[0] == "move_by"][1]  # the 2nd servo move
    assert "stop" in names[i_spike:]  # the arm was stopped after the spike ...
    back_off = motions(cell)[-1]
    assert back_off[2] == Frame.GRIPPER and back_off[1][2, 3] < 0  # ... and backed off along -z of F_G
    assert arm.motion_state().status != MotionStatus.RUNNING  # and holds, stopped
    assert py_trees.blackboard.Blackboard.get(keys.ATTEMPTS) == 1


def test_bad_policy_output_is_a_fault_not_an_exception():
    cell = contact_cell(0.5)
    vis = ScriptedVis([(float("nan"), 0.0, 0.0)])
    root, result = run_tree(cell, vis)
    assert result.status == Status.FAILURE and "L5 QueryPiVis" in result.failed_node
    assert not [c for c in motions(cell) if c[0] == "move_by" and c[2] == Frame.ROBOT]  # nothing after line 3


def test_cli_without_checkpoints_exits_2_with_a_clear_message(tmp_path, capsys):
    rc = execute_insert.main(["--driver", "fake", "--seed", "1", "--checkpoints", str(tmp_path / "none")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "no checkpoint folder" in err and "models/train.py" in err


def test_cli_refuses_a_sim_camera_that_pi_vis_was_not_trained_on(capsys):
    from trees import _policies

    if not _policies.has_checkpoints():
        pytest.skip("no shipped checkpoints")
    h, w, _ = _policies.load_policies()[1].policy.image_shape  # the pose-input network, on the legacy camera
    network = str(_policies.DEFAULT_CHECKPOINT_DIR / _policies.VIS_FILENAME)
    assert execute_insert.main(["--seed", "1", "--grasp", "0,-4,0", "--vis-checkpoint", network,
                                "--sim-camera-px", "64,48"]) == 2
    assert f"the sim camera renders 64x48: pass --sim-camera-px {w},{h}" in capsys.readouterr().err
    # the default pi_vis, the locator, reads the realsense-roi camera's own window: the legacy camera is refused
    assert execute_insert.main(["--seed", "1", "--grasp", "0,-4,0", "--sim-camera", "legacy-128"]) == 2
    assert "trained on the realsense-roi camera" in capsys.readouterr().err


def test_the_sim_camera_follows_pi_vis_unless_the_option_names_a_size():
    from types import SimpleNamespace

    from trees import cli

    pi_vis = SimpleNamespace(policy=SimpleNamespace(image_shape=(200, 256, 3)))
    parser = cli.add_sim_camera_arg(argparse.ArgumentParser())
    parser.add_argument("--driver", default="sim")
    args = parser.parse_args([])
    assert _policies.sim_camera_mismatch(args, pi_vis) is None and args.sim_camera_px == (256, 200)
    assert cli.sim_config(args).camera.width_px == 256 and cli.sim_config(args).camera.height_px == 200
    args = parser.parse_args(["--sim-camera-px", "128"])
    assert "pass --sim-camera-px 256,200" in _policies.sim_camera_mismatch(args, pi_vis)
    args = parser.parse_args(["--driver", "hardware"])
    assert _policies.sim_camera_mismatch(args, pi_vis) is None and args.sim_camera_px is None


def test_on_hardware_a_pi_vis_of_another_image_size_than_the_cell_camera_delivers_is_refused(tmp_path):
    from types import SimpleNamespace

    from behaviours.policies import ProportionalVisualPolicy
    from tests.test_hardware_fakes import EXAMPLE_CELL

    meta = {"camera": {"class": "SimCamera", "model": "realsense-roi"}}
    locator = SimpleNamespace(policy=SimpleNamespace(image_shape=(160, 256, 3), meta=meta))  # the sim's window
    whole_frame = argparse.Namespace(driver="hardware", cell_file=str(EXAMPLE_CELL))  # 640 x 480, no window
    why = _policies.hardware_camera_mismatch(whole_frame, locator)
    assert why and "\n" not in why
    assert "trained on 256x160 px" in why and "realsense-roi" in why and "delivers 640x480 px" in why
    windowed = tmp_path / "cell.toml"
    windowed.write_text(EXAMPLE_CELL.read_text().replace("# window_origin_px = ", "window_origin_px = [200, 160]  # ")
                        .replace("# window_size_px = ", "window_size_px = [256, 160]  # "))
    assert _policies.hardware_camera_mismatch(argparse.Namespace(driver="hardware", cell_file=str(windowed)),
                                              locator) is None
    assert "delivers 256x160 px (its window" in _policies.hardware_camera_mismatch(
        argparse.Namespace(driver="hardware", cell_file=str(windowed)),
        SimpleNamespace(policy=SimpleNamespace(image_shape=(480, 640, 3), meta={})))
    assert _policies.hardware_camera_mismatch(whole_frame, ProportionalVisualPolicy(0.5)) is None  # no checkpoint
    assert _policies.hardware_camera_mismatch(argparse.Namespace(driver="sim", cell_file=None), locator) is None


def test_cli_bad_grasp_is_usage_error():
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--driver", "fake", "--grasp", "1,2"])
    assert e.value.code == 2


def test_cli_dry_run_on_the_fake_cell_writes_the_record(tmp_path, capsys):
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "5", "--grasp", "0,0,0", "--out", str(out)])
    assert rc == 0
    rec = json.loads(out.read_text())
    for k in ("grasp", "predicted_grasp", "success", "paper_criterion", "depth_mm", "lateral_error_mm", "iterations",
              "peak_force_n", "wall_s", "robot_s", "failure_reason", "params"):
        assert k in rec
    assert rec["success"] is True and rec["outcome"] == "seating_force" and "standin" in rec["policy"]
    text = capsys.readouterr().out
    assert "L6 WhileTrue" in text and "seed 5" in text and "outcome: INSERTED" in text


def test_full_insertion_on_the_sim_with_shipped_checkpoints(tmp_path):
    """One insertion with the shipped checkpoints on a fixed seed, from the cell state they were trained
    against (what a fresh calibration computes on this cell: identical on this project's machines; the
    copy saves the minutes of calibration)."""
    pytest.importorskip("pybullet")
    import shutil

    from models import ship

    state = tmp_path / "state"
    state.mkdir()
    shutil.copyfile(_policies.DEFAULT_CHECKPOINT_DIR / ship.CELL_STATE, state / "cell_state.json")
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--seed", "0", "--grasp", "1.5,-4,0.1", "--state", str(state), "--out", str(out)])
    rec = json.loads(out.read_text())
    assert rc == 0 and rec["success"], rec["failure_reason"]
    assert rec["peak_force_outside_seating_check_n"] <= 15.0


def test_a_fault_after_a_go_on_is_reported_at_its_own_node():
    """The exit test's 'go on' (FAILURE of L13 between iterations) must not mask a later fault."""
    cell = contact_cell(0.004)

    def lateral_on_third_descent(a):  # a sideways 22 N during descent 3: over the 20 N limit, F_z ~ 0
        return Wrench([22.0 if a.motions_started == 4 and a._motion is not None else 0.0, 0.0, 0.0], np.zeros(3))

    cell.arm.wrench_fn = lateral_on_third_descent  # motions: alignment, descent 1, 2, 3
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.status == Status.FAILURE
    assert "L11" in result.failed_node and "L13" not in result.failed_node, result
    assert "not the seating force" in result.message


def test_a_step_stopped_by_the_reflex_with_f_z_over_15_n_terminates_on_the_seating_force():
    """The stiff arm adds ~9 N per blocked step and the impact spikes: a step whose reflex (20 N) stops it
    with F_z > 15 N has met line 13's criterion within the step; F_z is the wrench at the stop."""
    cell = contact_cell(0.004, stiffness=12000.0)  # descent 3: 0.5 mm (6 N), descent 4: 2 mm -> 24 N: reflex
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.succeeded, result
    bb = py_trees.blackboard.Blackboard
    assert bb.get(KEY_OUTCOME) == "seating_force" and bb.get(KEY_DESCENTS) == 4
    assert 20.0 < bb.get(keys.WRENCH).force_n[2] <= 24.0 + 1e-9  # the stop wrench, not the relaxed one


@pytest.mark.slow  # ~25-70 s on the 2-core CPU: trains two tiny RegNets
def test_checkpoint_path_runs_the_tree_through_models_inference(tmp_path):
    """The real-policy path end to end on the fake cell: tiny checkpoints (2 training steps on generated
    stores of the fake cell's image shapes) -> _policies.load_policies -> the adapters -> the tree. Checks
    the plumbing only; such checkpoints predict nothing useful."""
    from models import train as train_module
    from recordings import DatasetWriter, align_spec, insert_spec

    cell = make_fake_cell()
    tac_hw, cam_hw = cell.tactile.frame_shape[:2], (cell.camera.intrinsics.height, cell.camera.intrinsics.width)
    rng = np.random.default_rng(0)
    meta = {"cell": "test", "sensor": {"renderer": {"pad_height_m": 0.016, "pad_width_m": 0.0213}}}
    with DatasetWriter(tmp_path / "align", align_spec(tac_hw), meta, kind="align") as w:
        for g in range(8):
            w.append(dict(tactile_rgb=rng.integers(0, 255, (*tac_hw, 3), dtype=np.uint8), x_m=rng.uniform(-3e-3, 3e-3),
                          z_m=rng.uniform(-8e-3, -2e-3), beta_rad=rng.uniform(-0.2, 0.2), T_R_G=np.eye(4),
                          wrench_G=np.zeros(6), grasp_width_m=0.01, grasp_id=g))
    with DatasetWriter(tmp_path / "insert", insert_spec(cam_hw), {"cell": "test"}, kind="insert") as w:
        for g in range(8):
            w.append(dict(camera_rgb=rng.integers(0, 255, (*cam_hw, 3), dtype=np.uint8), T_R_G=np.eye(4),
                          x_h_m=0.001, y_h_m=0.0, z_h_m=-0.001, beta_h_rad=0.0, dx_m=-0.001, dy_m=0.0, dbeta_rad=0.0,
                          grasp_id=g))
    ck = tmp_path / "ck"
    tiny = ["--steps", "2", "--batch-size", "4", "--input-hw", "32,32", "--eval-every-steps", "1", "--val-fraction", "0.25"]
    train_module.main(["tac", "--data", str(tmp_path / "align"), "--out", str(ck / "pi_tac.pt"), *tiny])
    train_module.main(["vis", "--data", str(tmp_path / "insert"), "--out", str(ck / "pi_vis.pt"), *tiny])
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--driver", "fake", "--checkpoints", str(ck), "--seed", "0", "--grasp", "0,-4,0", "--horizon", "3",
                  "--out", str(out)])
    assert rc in (0, 1)
    rec = json.loads(out.read_text())
    assert "checkpoints" in rec["policy"] and str(ck) in rec["policy"]
    assert rec["predicted_grasp"] is not None and all(math.isfinite(v) for v in rec["predicted_grasp"].values())


class ServoOncePerHeight:
    """pi_vis that asks for a 0.6 mm move at the top of each outer iteration (L5) and is converged right
    after a servo move (L10): one servo move per height, when the tree allows it."""

    def __init__(self, cell):
        self.cell = cell

    def __call__(self, image, g):
        m = motions(self.cell)
        after_servo = bool(m) and m[-1][0] == "move_by" and m[-1][1][2, 3] == 0.0
        return (0.0, 0.0, 0.0) if after_servo else (0.0006, 0.0, 0.0)


def _servo_heights(cell):
    """The height of the TCP above the seated goal (mm) before each servo move and the number of descents."""
    seated_z = float((T_R_H @ frames.grasp_offset(*GRASP))[2, 3])
    z, out, descents = 2 * Z_MIN, [], 0
    for c in motions(cell)[1:]:
        if c[1][2, 3] == 0.0:
            out.append(round(z * 1e3, 3))
        else:
            z += c[1][2, 3]
            descents += 1
    assert seated_z < float((frames.translation(z_m=2 * Z_MIN) @ T_R_H @ frames.grasp_offset(*GRASP))[2, 3])
    return out, descents


@pytest.mark.parametrize("margin_m, servo_heights_mm", [(1e-3, [6.0, 4.5, 3.0]), (-1e-3, [6.0, 4.5]), (None, None)])
def test_no_servo_once_the_part_is_inside_the_receptacle(margin_m, servo_heights_mm):
    # the plane (the receptacle's bottom) 0.5 mm below the seated goal: descents go on to F_z > 15 N there
    cell = contact_cell(2 * Z_MIN + 0.0005, stiffness=20000.0)
    p = Algorithm1Params(servo_engaged_margin_m=margin_m)
    root, result = run_tree(cell, ServoOncePerHeight(cell), p)
    assert result.status == Status.SUCCESS, result
    heights, descents = _servo_heights(cell)
    # project rule: servo while the TCP is more than z_min - margin (3 - 1 = 2 mm; 3 + 1 = 4 mm for a margin
    # of -1 mm) above T~_R_h T_p_G; the paper's loop (None) servoes at every height, once per outer
    # iteration, until the force stops it
    assert descents >= 5
    if margin_m is None:
        assert len(heights) == descents and heights[:5] == [6.0, 4.5, 3.0, 1.5, 0.0]
    else:
        assert heights == servo_heights_mm
    below = find_node(root, "L7 PartAboveReceptacle?") if margin_m is not None else None
    if below is not None:
        assert "inside the receptacle" in below.feedback_message


def test_print_params_round_trips_through_a_file(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--print-params"])
    assert e.value.code == 0
    printed = capsys.readouterr().out
    assert "epsilon_m = 0.0005" in printed and "[move_limit]" in printed and "servo_engaged_margin_m = 0.001" in printed
    f = tmp_path / "p.toml"
    f.write_text(printed)
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--params", str(f), "--print-params"])
    assert e.value.code == 0 and capsys.readouterr().out == printed
    # the command line overrides the file, 'none' unsets an optional field
    with pytest.raises(SystemExit):
        execute_insert.main(["--params", str(f), "--horizon", "7", "--servo-engaged-margin-m", "none",
                             "--print-params"])
    out = capsys.readouterr().out
    assert "horizon = 7" in out and 'servo_engaged_margin_m = "none"' in out


def test_a_misspelt_key_in_the_params_file_is_bad_usage_naming_it(tmp_path, capsys):
    f = tmp_path / "p.toml"
    f.write_text("horizon = 5\nepsilon_mm = 0.001\n")
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--params", str(f), "--driver", "fake", "--policy", "standin"])
    assert e.value.code == 2
    assert "epsilon_mm" in capsys.readouterr().err
    f.write_text("[move_limit]\nforce_n = 15.0\ntorque_n = 1.5\n")
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--params", str(f), "--print-params"])
    assert e.value.code == 2 and "move_limit.torque_n" in capsys.readouterr().err


# --- issue 25: bad input refused before anything moves ------------------------------------------------------
def _bad_checkpoints(tmp_path, how: str):
    """A checkpoint folder made bad in one way from the shipped pair."""
    import shutil

    if not _policies.has_checkpoints():
        pytest.skip("no shipped checkpoints")
    tac, vis = _policies.checkpoint_paths()
    d = tmp_path / "ck"
    d.mkdir()
    if how == "swapped":
        shutil.copy(tac, d / "pi_vis.pt")
        shutil.copy(vis, d / "pi_tac.pt")
        return d, "a pi_vis checkpoint, expected pi_tac"
    shutil.copy(tac, d / "pi_tac.pt")
    shutil.copy(vis, d / "pi_vis.pt")
    f = d / "pi_tac.pt"
    data = bytearray(f.read_bytes())
    if how == "flipped":
        data[len(data) // 2] ^= 0xFF
    f.write_bytes(bytes(data[:len(data) // 2]) if how == "truncated" else b"" if how == "empty" else bytes(data))
    return d, str(f)


@pytest.mark.parametrize("how", ["swapped", "flipped", "truncated", "empty"])
def test_cli_a_bad_checkpoint_is_bad_input_exit_2_in_one_line(tmp_path, capsys, how):
    """Item 1: CheckpointError no longer escapes main() with a traceback and exit 1."""
    pytest.importorskip("torch")
    d, says = _bad_checkpoints(tmp_path, how)
    assert execute_insert.main(["--driver", "fake", "--seed", "1", "--checkpoints", str(d)]) == 2
    err = capsys.readouterr().err
    assert says in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize("option, value", [("--period", "0"), ("--period", "nan"), ("--max-ticks", "0"),
                                           ("--seed", "-5"), ("--show-tree", "-1")])
def test_cli_common_options_out_of_bounds_are_bad_usage(capsys, option, value):
    """Item 2: refused by the parser, naming the option, before anything is set up."""
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--driver", "fake", "--policy", "standin", f"{option}={value}"])
    assert e.value.code == 2 and option in capsys.readouterr().err


@pytest.mark.parametrize("option, kind", [("--out", "folder"), ("--out", "under a file"), ("--state", "file"),
                                          ("--render-tree", "folder")])
def test_cli_an_output_or_state_path_that_cannot_be_used_is_refused_before_the_trial(tmp_path, capsys, option, kind):
    """Items 5 and 6: checked before anything moves (the record was lost after the run before)."""
    (tmp_path / "f").write_text("")
    path = {"folder": tmp_path, "under a file": tmp_path / "f" / "r.json", "file": tmp_path / "f"}[kind]
    with pytest.raises(SystemExit) as e:
        execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "1", option, str(path)])
    captured = capsys.readouterr()
    assert e.value.code == 2 and f"{option} {path}" in captured.err and "[insert] seed" not in captured.out


def test_cli_render_tree_renders_the_tree_it_runs(tmp_path, capsys):
    """Item 9: --render-tree was accepted and ignored."""
    assert execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "1", "--grasp", "0,-4,0",
                                "--render-tree", str(tmp_path / "tree.svg")]) == 0
    assert (tmp_path / "tree.svg").exists() or (tmp_path / "tree.dot").exists()
    assert "L6 WhileTrue" in ((tmp_path / "tree.dot").read_text() if (tmp_path / "tree.dot").exists() else
                              (tmp_path / "tree.svg").read_text())


def test_cli_warns_outside_the_trained_distribution(capsys):
    """Item 8: a grasp outside the training ranges, a target noise beyond pi_vis's training: a warning; --help says
    how to write a negative grasp."""
    assert execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "1", "--grasp=5.5,-11,0.3",
                                "--target-noise-mm", "50"]) in (0, 1)
    out = capsys.readouterr().out
    assert "WARNING: the grasp lies outside the training ranges" in out
    assert "x +5.5 mm not in [-3, 3] mm" in out and "z -11 mm not in [-8, -2] mm" in out and "beta" in out
    assert "WARNING: --target-noise-mm 50" in out
    assert execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "1", "--grasp", "1,-4,0.1"]) == 0
    assert "WARNING" not in capsys.readouterr().out
    with pytest.raises(SystemExit):
        execute_insert.main(["--help"])
    assert "--grasp=-1,-4,0" in capsys.readouterr().out.replace("\n", " ").replace("  ", " ")


def test_cli_ctrl_c_is_exit_130_not_a_failed_insertion(tmp_path, capsys, monkeypatch):
    """Item 9: an interrupt exited 1, as "not inserted"; now the trial is stopped, no record, exit 130."""
    from trees import cli

    def ctrl_c(image, pose):
        raise KeyboardInterrupt

    monkeypatch.setattr(_policies, "standin_policies",
                        lambda gain=0.5: (ConstantTactilePolicy(0, 0, 0), ctrl_c, _policies.STANDIN_LABEL))
    out = tmp_path / "r.json"
    rc = cli.main_entry(lambda: execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "1",
                                                     "--out", str(out)]), "execute_insert")
    assert rc == 130 and not out.exists()
    assert "execute_insert: interrupted (SIGINT)" in capsys.readouterr().err


# --- issue 24: --approach (behaviours/approaches.py, the noisy-target ablation of Sec. V-E) -------------------
@pytest.mark.parametrize("approach, root", [("algorithm1", "Algorithm1"), ("tactile-only", "TactileOnly"),
                                            ("vision-only", "VisionOnly"), ("combined", "Combined")])
def test_cli_approach_dry_run_on_the_fake_cell(tmp_path, capsys, approach, root):
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--driver", "fake", "--policy", "standin", "--seed", "5", "--grasp", "0,0,0",
                              "--approach", approach, "--out", str(out)])
    rec = json.loads(out.read_text())
    assert rec["outcome"] == "seating_force" and "standin" in rec["policy"]
    assert rec.get("approach") == (None if approach == "algorithm1" else approach)
    text = capsys.readouterr().out
    assert f"{{-}} {root}" in text
    if approach == "vision-only":
        # the fake cell's plane lies at T~_R_h: a part held at z = 0, outside the trained grasp range, which is
        # where vision-only, without a grasp estimate, expects the part to seat
        assert rc == 1 and not rec["success"] and "L14 AtSeatedHeight?" in rec["failure_reason"]
    else:
        assert rc == 0 and rec["success"] and "outcome: INSERTED" in text
    assert ("L2 QueryPiTac" in text) == (approach != "vision-only")
    assert ("L5 QueryPiVis" in text) == (approach != "tactile-only")


def test_build_tree_default_is_algorithm_1s_unchanged_tree():
    from tests.test_behaviours_approaches import ALGORITHM1_TREE

    assert py_trees.display.unicode_tree(execute_insert.build_tree(make_fake_cell()), show_status=False) == ALGORITHM1_TREE


def test_cli_vision_approaches_without_the_vision_only_pi_vis_exit_2(tmp_path, capsys):
    (tmp_path / "pi_tac.pt").write_bytes(b"")
    for approach in ("vision-only", "combined"):
        rc = execute_insert.main(["--driver", "fake", "--seed", "1", "--approach", approach,
                                  "--checkpoints", str(tmp_path)])
        assert rc == 2
        err = capsys.readouterr().err
        assert "needs the vision-only pi_vis" in err and str(tmp_path / "pi_vis_nopose.pt") in err
    rc = execute_insert.main(["--driver", "fake", "--seed", "1", "--approach", "combined", "--checkpoints",
                              str(tmp_path / "none")])
    assert rc == 2 and "no checkpoint folder" in capsys.readouterr().err


def test_cli_vision_approaches_refuse_a_pi_vis_that_reads_x_y(tmp_path, capsys):
    shipped = _policies.DEFAULT_CHECKPOINT_DIR / _policies.VIS_FILENAME
    if not shipped.is_file():
        pytest.skip("no shipped pi_vis")
    rc = execute_insert.main(["--driver", "fake", "--seed", "1", "--approach", "vision-only", "--vis-checkpoint",
                              str(shipped)])
    assert rc == 2 and "needs the vision-only one" in capsys.readouterr().err


@pytest.mark.slow  # ~15-40 s on the 2-core CPU: trains one tiny RegNet
def test_the_vision_only_checkpoint_runs_the_tree_through_models_inference(tmp_path):
    """A tiny pose-free pi_vis (--vis-pose-inputs beta, 2 steps) -> --vis-checkpoint -> VisAdapter -> QueryPiVis,
    which hands it beta alone. Checks the plumbing only."""
    from models import train as train_module
    from recordings import DatasetWriter, insert_spec

    cell = make_fake_cell()
    cam_hw = (cell.camera.intrinsics.height, cell.camera.intrinsics.width)
    rng = np.random.default_rng(0)
    with DatasetWriter(tmp_path / "insert", insert_spec(cam_hw), {"cell": "test"}, kind="insert") as w:
        for g in range(8):
            w.append(dict(camera_rgb=rng.integers(0, 255, (*cam_hw, 3), dtype=np.uint8), T_R_G=np.eye(4),
                          x_h_m=0.001, y_h_m=0.0, z_h_m=-0.001, beta_h_rad=0.0, dx_m=-0.001, dy_m=0.0, dbeta_rad=0.0,
                          grasp_id=g))
    ck = tmp_path / "pi_vis_nopose.pt"
    train_module.main(["vis", "--data", str(tmp_path / "insert"), "--out", str(ck), "--steps", "2", "--batch-size", "4",
                       "--input-hw", "32,32", "--eval-every-steps", "1", "--val-fraction", "0.25",
                       "--vis-pose-inputs", "beta"])
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--driver", "fake", "--approach", "vision-only", "--checkpoints", str(tmp_path),
                              "--seed", "0", "--grasp", "0,-4,0", "--horizon", "3", "--out", str(out)])
    assert rc in (0, 1)
    rec = json.loads(out.read_text())
    assert rec["approach"] == "vision-only" and rec["policy"] == f"checkpoints {ck}"
    assert rec["predicted_grasp"] is None and rec["outcome"] in ("seating_force", "horizon")


def test_tactile_only_inserts_a_paper45_grasp_on_the_sim_without_noise(tmp_path):
    """Tactile Only (pi_tac aligns, then straight down) with the shipped pi_tac on one paper45 grasp (x 3 mm,
    z -2 mm, beta pi/40), from the cell state the checkpoints were trained against: with an exact target, the
    alignment alone inserts (the paper's Tactile Only fails only under target noise, Table IV). About 8 s."""
    pytest.importorskip("pybullet")
    import shutil

    from behaviours.grasp_sets import paper45
    from models import ship

    grasp = (0.003, -0.002, math.pi / 40)
    assert any(np.allclose(grasp, g) for g in paper45())
    state = tmp_path / "state"
    state.mkdir()
    shutil.copyfile(_policies.DEFAULT_CHECKPOINT_DIR / ship.CELL_STATE, state / "cell_state.json")
    out = tmp_path / "r.json"
    rc = execute_insert.main(["--approach", "tactile-only", "--seed", "0", f"--grasp={3},{-2},{math.pi / 40}",
                              "--state", str(state), "--policy-threads", "1", "--out", str(out)])
    rec = json.loads(out.read_text())
    assert rc == 0 and rec["success"], rec["failure_reason"]
    assert rec["approach"] == "tactile-only" and rec["iterations"] == 0 and rec["pi_vis_queries"] == []
    assert rec["policy"] == f"checkpoints {_policies.DEFAULT_CHECKPOINT_DIR / _policies.TAC_FILENAME}"
    assert rec["peak_force_outside_seating_check_n"] <= 15.0


def test_a_camera_that_repeats_its_frame_while_the_arm_descends_ends_the_procedure():
    """(project) The same wrist image at L5 after a d_z step (1.5 mm of motion) is a stale camera, not an
    observation: the procedure fails naming it and retreats; it never servoes or descends on it."""
    import dataclasses

    from drivers.fake import FakeCamera, pattern_frame

    cell = contact_cell(0.004)
    still = FakeCamera(frames=[pattern_frame((48, 64, 3), 0)])
    cell = dataclasses.replace(cell, camera=still)
    root, result = run_tree(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert result.status == Status.FAILURE and "L5 ReadCamera" in result.failed_node, result
    assert "repeat" in result.message
    assert py_trees.blackboard.Blackboard.get(KEY_DESCENTS) == 1  # the first step, then the stale frame
