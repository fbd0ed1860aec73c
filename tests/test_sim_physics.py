"""The physical behaviour the paper's procedures rely on, measured on the pybullet cell (issue: simulated cell).

Each test prints what it measured (run with -s to see the figures)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from drivers import frames
from drivers.protocol import Frame, MotionStatus, WrenchLimit
from drivers.sim import make_sim_cell

pytest.importorskip("pybullet")

PERIOD_S = 0.01
LIMIT = WrenchLimit(15.0, 2.0)
ETA_N = 3.5  # the paper's z_min threshold


def run(cell, max_s: float = 5.0):
    """Tick the cell's clock until the arm's motion ends; return the final MotionState."""
    t_end = cell.clock.now() + max_s
    while cell.arm.motion_state().status is MotionStatus.RUNNING:
        assert cell.clock.now() < t_end, "motion did not end"
        cell.clock.advance(PERIOD_S)
    return cell.arm.motion_state()


def seated_pose(cell) -> np.ndarray:
    """Ground-truth gripper pose that seats the part in its current grasp (test-only use of scoring)."""
    sc = cell.info["scenario"]
    return sc.T_R_rec() @ sc.T_rec_p_seated() @ frames.inv(cell.scoring.T_G_p())


def settled_wrench(cell, settle_s=0.3, window_s=0.1):
    cell.clock.advance(settle_s)
    f, t = [], []
    for _ in range(int(window_s / PERIOD_S)):
        cell.clock.advance(PERIOD_S)
        w = cell.arm.wrench()
        f.append(w.force_n)
        t.append(w.torque_nm)
    return np.mean(f, axis=0), np.mean(t, axis=0)


def test_aligned_descent_seats_with_low_force():
    cell = make_sim_cell(seed=1, initial_grasp=(0.0, -0.005, 0.0))
    T_seat = seated_pose(cell)
    cell.arm.move_to(frames.translation(0, 0, 0.005) @ T_seat, LIMIT)  # shell tip 6.5 mm into the opening
    assert run(cell).status is MotionStatus.DONE
    world = cell.info["world"]
    shell_z = world.part.shell_size_m[2]
    before_housing = []
    world.add_monitor(lambda: before_housing.append(float(np.linalg.norm(cell.arm.sensor.true_wrench[:3])))
                      if cell.scoring.insertion_depth_m() < shell_z - 3e-4 else None)
    cell.arm.move_to(frames.translation(0, 0, -0.001) @ T_seat, LIMIT, speed_scale=0.2)
    state = run(cell)
    print(f"\n[1] max |f| before the housing meets the face: {max(before_housing):.3f} N over "
          f"{len(before_housing)} cycles; end: {state.status.value}; depth "
          f"{cell.scoring.insertion_depth_m() * 1e3:.3f} mm; seated {cell.scoring.is_seated()}")
    assert len(before_housing) > 50
    assert max(before_housing) < 2.0
    assert cell.scoring.is_seated()


def test_offset_jams_and_reflex_stops_in_the_crossing_cycle():
    cell = make_sim_cell(seed=2, initial_grasp=(0.0, -0.005, 0.0))
    T_seat = seated_pose(cell)
    T_off = frames.translation(0.0005, 0, 0) @ T_seat  # 0.5 mm along the wide side, clearance 0.25 mm
    cell.arm.move_to(frames.translation(0, 0, 0.0135) @ T_off, LIMIT)  # tip 2 mm above the face
    assert run(cell).status is MotionStatus.DONE
    world = cell.info["world"]
    log = []
    world.add_monitor(lambda: log.append((cell.arm.wrench(), cell.arm.motion_state().status)))
    cell.scoring.reset_peak()
    cell.arm.move_to(frames.translation(0, 0, -0.004) @ T_off, LIMIT, speed_scale=0.1)
    state = run(cell)
    crossing = next(i for i, (w, _) in enumerate(log) if LIMIT.exceeded_by(w))
    stopped = next(i for i, (_, s) in enumerate(log) if s is MotionStatus.STOPPED_BY_REFLEX)
    forces = [w.force_norm_n for w, _ in log]
    print(f"\n[2] jammed at depth {cell.scoring.insertion_depth_m() * 1e3:.3f} mm; |f| rose to "
          f"{forces[crossing]:.2f} N at cycle {crossing} (previous {forces[crossing - 1]:.2f} N); "
          f"reflex stop at cycle {stopped}: {state.reason}")
    assert state.status is MotionStatus.STOPPED_BY_REFLEX
    assert cell.scoring.insertion_depth_m() < 0.002  # it never went in
    assert not cell.scoring.is_seated()
    assert stopped == crossing
    assert forces[crossing - 1] <= LIMIT.force_n < forces[crossing]
    # the scoring's peak of the reading is the largest of every physics step's, the crossing one included
    assert cell.scoring.peak_measured_force_n() == pytest.approx(max(forces), abs=1e-9)
    assert cell.scoring.peak_measured_force_n() > LIMIT.force_n


def pushed_sideways_seated(cell) -> np.ndarray:
    """Seat the part (the simulated operator's teach, the gripper holding it), tare, move 1 mm along x of F_G
    into the receptacle's wall; the settled force (N, F_G)."""
    cell.arm.teach()
    cell.arm.move_to(seated_pose(cell), LIMIT)
    run(cell)
    cell.arm.tare()
    cell.arm.move_by(frames.translation(0.001, 0, 0), Frame.GRIPPER, WrenchLimit(30.0))
    run(cell)
    return settled_wrench(cell)[0]


def test_zmin_signal_lateral_force_seated_vs_clear():
    cell = make_sim_cell(seed=3, initial_grasp=(0.0, -0.005, 0.0))
    f_seated = pushed_sideways_seated(cell)
    cell.arm.move_by(frames.translation(-0.001, 0, 0), Frame.GRIPPER, WrenchLimit(30.0))
    run(cell)
    shell_z = cell.info["world"].part.shell_size_m[2]
    cell.arm.move_by(frames.translation(0, 0, -(shell_z + 0.002)), Frame.GRIPPER, WrenchLimit(30.0))
    run(cell)
    cell.arm.move_by(frames.translation(0.001, 0, 0), Frame.GRIPPER, WrenchLimit(30.0))
    run(cell)
    f_clear, _ = settled_wrench(cell)
    print(f"\n[3] f_x pushed 1 mm sideways: seated {f_seated[0]:+.3f} N, lifted clear {f_clear[0]:+.3f} N")
    assert abs(f_seated[0]) > ETA_N
    assert abs(f_clear[0]) < ETA_N


def test_refinement_signal_wrench_grows_away_from_the_seated_pose():
    cell = make_sim_cell(seed=4, initial_grasp=(0.001, -0.004, 0.02))
    cell.arm.teach()
    T_true = seated_pose(cell)
    cell.arm.move_to(T_true, LIMIT)
    run(cell)
    cell.clock.advance(1.0)  # let the freshly seated part settle in its grasp before taring
    cell.arm.tare()

    def objective(T):
        cell.arm.move_to(T, WrenchLimit(30.0, 3.0))
        run(cell)
        f, t = settled_wrench(cell)
        value = float(np.linalg.norm(f) + np.linalg.norm(t))
        cell.arm.move_to(T_true, WrenchLimit(30.0, 3.0))
        run(cell)
        return value

    at_true = objective(T_true)
    offsets = {
        "x +0.5 mm": frames.translation(0.0005, 0, 0), "x -0.5 mm": frames.translation(-0.0005, 0, 0),
        "y +0.5 mm": frames.translation(0, 0.0005, 0), "y -0.5 mm": frames.translation(0, -0.0005, 0),
        "rot y +1 deg": frames.rot_y(math.radians(1)), "rot x +1 deg": frames.rot_x(math.radians(1)),
    }
    values = {k: objective(T_true @ d) for k, d in offsets.items()}
    print(f"\n[4] |f|+|tau| at the seated pose {at_true:.3f}; " +
          ", ".join(f"{k}: {v:.3f}" for k, v in values.items()))
    for k, v in values.items():
        assert v > at_true + 0.3, k


def test_free_moves_do_not_slip_the_part():
    cell = make_sim_cell(seed=5, initial_grasp=(-0.002, -0.006, -0.1))
    slips = []
    for d in [(0.01, 0, 0), (0, 0.01, 0), (0, 0, -0.01), (-0.01, 0, 0), (0, -0.01, 0), (0, 0, 0.01)]:
        cell.arm.move_by(frames.translation(*d), Frame.ROBOT, LIMIT, speed_scale=1.0)
        assert run(cell).status is MotionStatus.DONE
        slips.append(cell.scoring.slip_since_grasp_m())
    print(f"\n[5] slip after each 10 mm move (mm): {[round(s * 1e3, 4) for s in slips]}")
    assert max(slips) < 5e-5


def _median5(cell):
    return np.median(np.stack([cell.tactile.read() for _ in range(5)]), axis=0)


def _changed_fraction(a, b, levels=8.0):
    """Fraction of pixels whose colour differs by more than ``levels`` (4 noise std) in some channel."""
    return float((np.abs(a - b).max(axis=2) > levels).mean())


@pytest.mark.parametrize("grasp_b", [(0.001, -0.005, 0.0), (0.0, -0.005, math.radians(2))],
                         ids=["1 mm", "2 deg"])
def test_tactile_frames_tell_nearby_grasps_apart(grasp_b):
    a = make_sim_cell(seed=6, initial_grasp=(0.0, -0.005, 0.0))
    b = make_sim_cell(seed=16, initial_grasp=grasp_b)
    ma, mb, ma2 = _median5(a), _median5(b), _median5(a)
    between = _changed_fraction(ma, mb)
    floor = _changed_fraction(ma, ma2)
    print(f"\n[6] pixels changed by > 8 levels (median-of-5 frames): between grasps {between:.4f}, "
          f"same grasp {floor:.4f}")
    assert between > 0.02
    assert between > 5 * floor


def test_median_of_five_tactile_frames_beats_one():
    cell = make_sim_cell(seed=7, initial_grasp=(0.0, -0.004, 0.05))
    clean = cell.tactile.renderer.frame(cell.tactile.boxes_in_pad(), None).astype(float)
    frames5 = np.stack([cell.tactile.read() for _ in range(5)]).astype(float)
    single = np.abs(frames5[0] - clean).mean()
    median = np.abs(np.median(frames5, axis=0) - clean).mean()
    print(f"\n[6] L1 to the noise-free frame: single {single:.3f}, median of 5 {median:.3f}")
    assert median < 0.8 * single


def test_same_seed_same_run():
    def trace(seed):
        cell = make_sim_cell(seed=seed, initial_grasp=(0.001, -0.005, 0.03))
        cell.arm.move_by(frames.translation(0, 0, 0.01), Frame.GRIPPER, LIMIT)
        run(cell)
        return cell.arm.pose(), cell.arm.wrench().as_array(), cell.tactile.read()

    a, b = trace(11), trace(11)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


def test_lead_in_guides_an_offset_within_clearance_plus_chamfer():
    cell = make_sim_cell(seed=8, initial_grasp=(0.0, -0.005, 0.0))
    T_seat = seated_pose(cell)
    T_off = frames.translation(0.0004, 0, 0) @ T_seat  # 0.25 mm clearance + 0.2 mm lead-in > 0.4 mm
    cell.arm.move_to(frames.translation(0, 0, 0.0135) @ T_off, LIMIT)
    assert run(cell).status is MotionStatus.DONE
    cell.arm.move_to(frames.translation(0, 0, -0.001) @ T_off, WrenchLimit(30.0, 3.0), speed_scale=0.1)
    run(cell)
    print(f"\n[lead-in] 0.4 mm off: depth {cell.scoring.insertion_depth_m() * 1e3:.3f} mm, seated "
          f"{cell.scoring.is_seated()}, peak {cell.scoring.peak_contact_force_n():.2f} N")
    assert cell.scoring.insertion_depth_m() > 0.011


@pytest.mark.parametrize("feedforward", [True, False], ids=["feed-forward", "impedance only"])
def test_a_free_move_ends_with_its_trajectory_when_the_acceleration_is_fed_forward(feedforward):
    """A 1.5 mm step (Algorithm 1's d_z) in free air: with the setpoint's acceleration fed forward the TCP
    is within the done tolerance a few cycles after the trajectory ends, as a Franka's tracking is; with
    impedance alone it lags, and the motion waits ~0.1 s to settle."""
    from dataclasses import replace

    from drivers.sim.config import SimConfig

    base = SimConfig()
    cfg = replace(base, controller=replace(base.controller, acceleration_feedforward=feedforward))
    cell = make_sim_cell(seed=5, config=cfg, initial_grasp=(0.0, -0.005, 0.0))
    try:
        from drivers.sim.controller import CartesianTrajectory

        step = frames.translation(0, 0, -1.5e-3)
        T0 = cell.arm.pose()
        duration_s = CartesianTrajectory(T0, step @ T0, cfg.limits, 1.0).duration_s
        t0 = cell.clock.now()
        cell.arm.move_by(step, Frame.ROBOT, LIMIT, speed_scale=1.0)
        state = run(cell)
        assert state.status is MotionStatus.DONE and "reached" in state.reason, state
        wait_s = state.ended_at_s - t0 - duration_s
        print(f"\n[ff={feedforward}] trajectory {duration_s:.3f} s, then {wait_s * 1e3:.0f} ms to the tolerance")
        if feedforward:
            assert wait_s < 0.005
        else:
            assert wait_s > 0.05
    finally:
        cell.close()


def test_a_held_seated_part_rests_in_its_contacts():
    """The arm holding the seated part (the teach pose): the wrench reading is still enough for the settle
    check. With Bullet's default contact slop the contacts chattered at 2.2-2.6 N peak to peak (the
    reading's spread 0.6 N, over the check's 0.3 N); with PhysicsConfig's contact_slop_m 0: about 0.6 N."""
    from behaviours.params import SETTLE_FORCE_TOL_N, SETTLE_TORQUE_TOL_NM

    cell = make_sim_cell(seed=1, initial_grasp=(0.0, 0.0, 0.0))
    try:
        cell.arm.teach()
        world, sensor = cell.info["world"], cell.arm.sensor
        world.advance(1.0)
        true_f, read_f, read_t = [], [], []
        for _ in range(200):
            world.step()
            true_f.append(np.linalg.norm(sensor.true_wrench[:3]))
            w = cell.arm.wrench()
            read_f.append(w.force_n)
            read_t.append(w.torque_nm)
        spread_f, spread_t = np.ptp(read_f, axis=0).max(), np.ptp(read_t, axis=0).max()
        print(f"\n[rest] true |f| {np.mean(true_f):.3f} N, peak to peak {np.ptp(true_f):.3f} N; reading's spread "
              f"{spread_f:.3f} N, {spread_t:.4f} N·m over 0.2 s (largest axis)")
        # what WaitWrenchSettled checks: the largest per-axis spread of force and of torque
        assert spread_f < SETTLE_FORCE_TOL_N and spread_t < SETTLE_TORQUE_TOL_NM
        assert np.ptp(true_f) < 1.0
    finally:
        cell.close()


#: Least indentation of every contact point of a held part into each pad, m.
PAD_INDENTATION_MIN_M = 2e-5


def test_a_held_part_is_pressed_into_both_pads():
    """At the paper's 70 N every contact point of the held part with each pad is pressed in by at least
    PAD_INDENTATION_MIN_M, and the gel's indentation stays well inside the collision box. A rigid flat pad holds
    the part at about zero distance, where the few micrometres a press moves it lift points off the pad and the
    contact can drop out for a step: the ZAWFG refinement's one-step pops of the part through the grasp
    (models/EXPERIMENTS.md, "The grasp's one-step pops")."""
    import pybullet as pb

    cell = make_sim_cell(seed=0, initial_grasp=(0.0, 0.0, 0.0))
    try:
        world = cell.info["world"]
        world.advance(0.3)
        gc = world.config.gripper
        for name, link in (("gel", world.gel_link), ("flat", world.flat_link)):
            d_m = [c[8] for c in pb.getContactPoints(bodyA=world.plug, bodyB=world.robot, linkIndexB=link,
                                                    physicsClientId=world.client)]
            print(f"\n[{name}] {len(d_m)} points, distance {min(d_m) * 1e3:+.4f} to {max(d_m) * 1e3:+.4f} mm")
            assert len(d_m) == 4 and max(d_m) < -PAD_INDENTATION_MIN_M
            assert -min(d_m) < gc.pad_collision_depth_m / 4
    finally:
        cell.close()


def test_pad_collision_boxes_shallower_than_the_pads_are_refused():
    from dataclasses import replace

    from drivers.sim.config import GripperConfig
    from drivers.sim.panda_urdf import write_panda_urdf

    with pytest.raises(ValueError, match="gripper.pad_collision_depth_m"):
        write_panda_urdf(replace(GripperConfig(), pad_collision_depth_m=0.001), np.eye(4), False)


def test_a_part_let_go_of_is_not_felt_at_the_wrist_but_still_scored():
    """The seated part pushed 1 mm sideways into the receptacle's wall, then let go of: while held, its wall
    contact is in the wrist reading; once the fingers are clear it is not (the part still rests in the
    receptacle), and the scoring's peak contact force still counts the part."""
    import pybullet as pb

    cell = make_sim_cell(seed=3, initial_grasp=(0.0, -0.005, 0.0))
    try:
        held_f = pushed_sideways_seated(cell)
        world, sensor = cell.info["world"], cell.arm.sensor
        cell.gripper.open(0.04)
        while cell.gripper.is_busy():
            cell.clock.advance(PERIOD_S)
        cell.clock.advance(0.2)
        part_env = [c for env in world.environment for c in pb.getContactPoints(
            bodyA=world.plug, bodyB=env, physicsClientId=world.client)]
        finger = pb.getContactPoints(bodyA=world.plug, bodyB=world.robot, physicsClientId=world.client)
        tool_env = [c for env in world.environment for c in pb.getContactPoints(
            bodyA=world.robot, bodyB=env, physicsClientId=world.client)]
        print(f"\n[release] held: f_x {held_f[0]:+.3f} N; let go of: true wrench {sensor.true_wrench[:3]} N, "
              f"{len(part_env)} part contacts")
        assert abs(held_f[0]) > ETA_N
        assert part_env and not finger and not tool_env
        assert np.all(sensor.true_wrench == 0.0)
        assert cell.scoring.peak_contact_force_n() > ETA_N
    finally:
        cell.close()


def test_the_sim_leaves_no_urdf_in_the_temp_folder(tmp_path):
    """Issue 25 item 9: the sim's Panda URDF lives in one folder per process, reused by every cell of the
    process and removed when it exits (an evaluation once left one vtinsert_panda_*.urdf per trial)."""
    import os
    import subprocess
    import sys

    code = ("from drivers.sim import make_sim_cell\n"
            "from drivers.sim import panda_urdf\n"
            "import glob, os, tempfile\n"
            "for seed in (0, 1):\n"
            "    make_sim_cell(seed=seed).close()\n"
            "print(len(glob.glob(os.path.join(tempfile.gettempdir(), 'vtinsert_panda_*', '*.urdf'))))\n")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env={**os.environ, "TMPDIR": str(tmp_path)},
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "1"  # two cells, one URDF
    assert not list(tmp_path.glob("vtinsert_panda_*")), "left behind after the process exited"
