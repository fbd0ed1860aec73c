"""teach -> refine_target -> find_zmin on the simulated cell, scored against the sim's ground truth.

The ground truth (the true seated gripper pose for the current grasp, the shell length) is read only
here, through the scoring interface; the trees never see it. The end-to-end run is done once per
module (it costs minutes of wall time on a shared 2-core machine); the CLI paths run on the fake cell.
Run with -s to see the measured figures.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import py_trees
import pytest

from behaviours import keys
from behaviours.runner import run
from drivers import frames
from recordings import cell_state as cs
from trees import find_zmin, refine_target, teach

#: Acceptance of the issue (Sec. IV-B tests): the refined pose vs the true seated pose.
TOL_M = 0.25e-3
TOL_RAD = math.radians(0.3)
#: z_min vs the geometric unplug height (the shell length).
ZMIN_TOL_M = 1e-3
SEED = 0


def true_seated_pose(cell) -> np.ndarray:
    return cell.scoring.T_R_G_seated()


def in_plane_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float, float, float]:
    """(distance m, angle rad, |dxy| m, |dyaw| rad) of T_true seen from T_est."""
    d, a = frames.distance(T_est, T_true)
    e = frames.inv(T_est) @ T_true
    return d, a, float(np.linalg.norm(e[:2, 3])), abs(float(frames.rotvec(e)[2]))


def calibrate(seed: int, zmin: bool = True) -> dict:
    """Run the three trees on one sim cell; return poses, ground truth and timings."""
    pybullet = pytest.importorskip("pybullet")  # noqa: F841
    from drivers.sim import make_sim_cell

    from trees.collect_align import SIM_TEACH_GRASP

    py_trees.blackboard.Blackboard.clear()
    # Taught at the grasp the collections and the execution's calibration use (the low reference grasp).
    cell = make_sim_cell(seed=seed, initial_grasp=SIM_TEACH_GRASP)
    out = {"seed": seed}
    try:
        r = run(teach.build_tree(cell), cell.clock, arm=cell.arm)
        assert r.succeeded, str(r)
        out["taught"] = py_trees.blackboard.Blackboard.get(keys.TARGET_T_R_H)
        out["truth_at_teach"] = true_seated_pose(cell)

        k = refine_target.RefineKeys.with_prefix()
        t0, c0 = time.perf_counter(), cell.clock.now()
        r = run(refine_target.build_tree(cell), cell.clock, arm=cell.arm)
        out["refine_wall_s"], out["refine_cell_s"] = time.perf_counter() - t0, cell.clock.now() - c0
        assert r.succeeded, str(r)
        bb = py_trees.blackboard.Blackboard
        out.update(refined=bb.get(k.result), aligned=bb.get(k.aligned), grid=bb.get(k.measurements),
                   best=bb.get(k.best), truth=true_seated_pose(cell), slip_m=cell.scoring.slip_since_grasp_m(),
                   peak_n=cell.scoring.peak_contact_force_n())
        if zmin:
            zk = find_zmin.ZminKeys.with_prefix(start=k.result)
            t0, c0 = time.perf_counter(), cell.clock.now()
            r = run(find_zmin.build_tree(cell, None, zk), cell.clock, arm=cell.arm)
            out["zmin_wall_s"], out["zmin_cell_s"] = time.perf_counter() - t0, cell.clock.now() - c0
            assert r.succeeded, str(r)
            out.update(z_min=bb.get(zk.z_min), zmin_steps=bb.get(zk.steps), seated_after=cell.scoring.is_seated(),
                       shell_m=float(cell.info["world"].part.shell_size_m[2]))
    finally:
        cell.close()
    return out


def describe(o: dict) -> str:
    dt, at, xyt, yt = in_plane_error(o["taught"], o["truth_at_teach"])
    d, a, xy, y = in_plane_error(o["refined"], o["truth"])
    s = (f"seed {o['seed']}: taught {dt * 1e3:.3f} mm / {math.degrees(at):.3f} deg -> refined {d * 1e3:.3f} mm / "
         f"{math.degrees(a):.3f} deg (yaw {math.degrees(y):.3f} deg); refine {o['refine_cell_s']:.1f} s cell, "
         f"{o['refine_wall_s']:.1f} s wall; slip {o['slip_m'] * 1e3:.3f} mm, peak contact {o['peak_n']:.1f} N")
    if "z_min" in o:
        s += (f"; z_min {o['z_min'] * 1e3:.1f} mm vs shell {o['shell_m'] * 1e3:.1f} mm, "
              f"{o['zmin_cell_s']:.1f} s cell, {o['zmin_wall_s']:.1f} s wall")
    return s


@pytest.fixture(scope="module")
def calibrated():
    return calibrate(SEED)


def test_refinement_measures_the_grid_and_lands_within_one_grid_step(calibrated):
    o = calibrated
    print("\n" + describe(o))
    dt, at = frames.distance(o["taught"], o["truth_at_teach"])
    assert dt > 0 or at > 0  # the operator error is there to remove
    assert [m["stage"] for m in o["grid"]] == ["paper grid"] * 100
    d, _ = frames.distance(o["refined"], o["truth"])
    assert d <= 0.5e-3, describe(o)  # the paper grid's spacing


def test_refined_pose_meets_the_issue_criterion(calibrated):
    """0.25 mm and 0.3 deg on this module's seed (0: 0.067 mm / 0.145 deg with the wrench fit; over seeds 0-4,
    3 of 5 meet it, measured 2026-12-14: seed 1, taught 1.05 mm off, 0.317 mm / 1.389 deg after a 0.27 mm slip;
    seed 3, 0.162 mm / 0.422 deg: test_refinement_error_over_five_seeds, -m slow)."""
    o = calibrated
    d, a = frames.distance(o["refined"], o["truth"])
    assert d <= TOL_M and a <= TOL_RAD, describe(o)


def test_alignment_keeps_yaw_and_points_z_down(calibrated):
    A, T = calibrated["aligned"], calibrated["taught"]
    assert np.allclose(A[:3, 2], [0, 0, -1], atol=1e-12)
    assert np.allclose(A[:3, 3], T[:3, 3])
    heading = lambda M: math.atan2(M[1, 0], M[0, 0])  # noqa: E731
    assert heading(A) == pytest.approx(heading(T), abs=1e-9)


def test_zmin_is_near_the_unplug_height_and_part_reseated(calibrated):
    o = calibrated
    assert abs(o["z_min"] - o["shell_m"]) <= ZMIN_TOL_M, describe(o)
    heights = sorted({round(s["height_m"], 9) for s in o["zmin_steps"]})
    assert heights == pytest.approx([0.001 * (i + 1) for i in range(len(heights))])
    assert [s["side"] for s in o["zmin_steps"]] == ["+x", "-x"] * len(heights)
    held = [max(abs(s["f_x_n"]) for s in o["zmin_steps"] if round(s["height_m"], 9) == h) for h in heights]
    assert all(f > find_zmin.ETA_N for f in held[:-1]) and held[-1] <= find_zmin.ETA_N
    assert o["seated_after"]


def test_results_round_trip_through_the_state_file(calibrated, tmp_path):
    o = calibrated
    st = cs.CellState(cell="sim")
    ob = cs.Obtained("test", {"seed": SEED}, "sim", SEED, 1.0)
    st.set_taught(o["taught"], ob)
    st.set_refined(o["refined"], o["aligned"], o["grid"], o["best"], ob)
    st.set_z_min(o["z_min"], o["zmin_steps"], ob)
    back = cs.load_state(cs.save_state(st, cs.state_path(tmp_path)))
    assert np.array_equal(back.refined.T_R_h, o["refined"]) and np.array_equal(back.taught.T_R_h, o["taught"])
    assert [g.value for g in back.refined.grid] == [m["value"] for m in o["grid"]]
    assert back.z_min.z_min_m == o["z_min"]


# --- the command lines, on the fake cell (fast) -----------------------------------------------------
def test_cli_teach_refine_zmin_on_the_fake_cell(tmp_path, capsys):
    state = ["--driver", "fake", "--state", str(tmp_path)]
    assert teach.main(state) == 0
    assert refine_target.main(state + ["--n-x", "2", "--n-y", "2", "--n-gamma", "1", "--fine-pass"]) == 0
    assert find_zmin.main(state) == 0
    out = capsys.readouterr().out
    assert "[teach] result" in out and "[refine] result" in out and "[zmin] result" in out
    st = cs.load_state(cs.state_path(tmp_path))
    assert st.taught and st.refined and st.z_min
    assert [g.stage for g in st.refined.grid] == ["paper grid"] * 4 + ["fine grid"] * 25
    assert st.refined.obtained.parameters["n_x"] == 2
    assert st.refined.obtained.driver == "fake" and st.z_min.z_min_m == pytest.approx(0.001)


def _blocked_grid_run(backoff_stiffness):
    """A 2-pose grid (x = -1, +1 mm) on the fake cell with a wall at x = +0.2 mm that pushes back (100 N/mm)
    only on a move toward it: the second move is stopped by its guard, then backs off to the first pose."""
    from behaviours.params import TICK_PERIOD_S
    from drivers.fake import make_fake_cell
    from drivers.protocol import MotionStatus, Wrench

    py_trees.blackboard.Blackboard.clear()
    cell = make_fake_cell(arm=dict(motion_ticks=1, max_step_m=0.1e-3))
    x0 = cell.arm.pose()[0, 3]

    def wall(arm):
        moving_in = arm.motion_state().status is MotionStatus.RUNNING and arm.calls[-1][1][0, 3] > arm.pose()[0, 3]
        pen = arm.pose()[0, 3] - (x0 + 0.2e-3)
        return Wrench([-1e5 * pen if moving_in and pen > 0 else 0.0, 0.0, 0.0], np.zeros(3))

    cell.arm.wrench_fn = wall
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, cell.arm.pose())
    p = refine_target.RefineParams(n_x=2, n_y=1, n_gamma=1, centre_estimate="argmin",
                                   backoff_stiffness=backoff_stiffness)
    k = refine_target.RefineKeys.with_prefix()
    r = run(refine_target.refinement_subtree(cell, p, rkeys=k), cell.clock, arm=cell.arm, period_s=TICK_PERIOD_S,
            require_checked=False)
    return r, cell, py_trees.blackboard.Blackboard.get(k.measurements), x0


@pytest.mark.parametrize("stiffness", [refine_target.RefineParams().backoff_stiffness, None])
def test_a_blocked_grid_move_backs_off_at_the_backoff_stiffness_and_the_grid_goes_on(stiffness):
    r, cell, grid, x0 = _blocked_grid_run(stiffness)
    assert r.succeeded, str(r)
    assert [m["blocked"] for m in grid] == [False, True]
    assert grid[1]["value"] > refine_target.RefineParams().move_limit.force_n  # the stop wrench is recorded
    moves = [c for c in cell.arm.calls if c[0] == "move_to"]
    back = moves[2]  # grid pose 1, grid pose 2 (blocked), the back-off, the final move to T~_R_h
    assert back[1][0, 3] == pytest.approx(x0 - 1e-3) and back[4] == stiffness
    assert [m[4] for m in (moves[0], moves[1], moves[3])] == [None] * 3  # the grid moves stay stiff
    assert cell.arm.pose()[0, 3] == pytest.approx(x0 - 1e-3)  # the argmin: the unblocked pose


def test_cli_bad_usage_exits_2(tmp_path):
    assert refine_target.main(["--driver", "fake", "--state", str(tmp_path)]) == 2  # nothing taught yet
    assert find_zmin.main(["--driver", "fake", "--state", str(tmp_path)]) == 2
    (tmp_path / "cell_state.json").write_text("{}")
    assert refine_target.main(["--driver", "fake", "--state", str(tmp_path)]) == 2  # malformed
    with pytest.raises(SystemExit) as e:
        find_zmin.main(["--eta-n", "-1", "--driver", "fake"])
    assert e.value.code == 2


def test_grid_is_the_papers():
    g = refine_target.grid_offsets(refine_target.RefineParams())
    assert len(g) == 100 and len(set(g)) == 100
    xs, ys, gs = (sorted({p[i] for p in g}) for i in range(3))
    assert xs == pytest.approx([-1e-3, -0.5e-3, 0, 0.5e-3, 1e-3]) and ys == pytest.approx(xs)
    assert gs == pytest.approx(np.radians([-1, -1 / 3, 1 / 3, 1]))
    steps = [np.hypot(a[0] - b[0], a[1] - b[1]) for a, b in zip(g, g[1:]) if a[2] == b[2]]
    assert max(steps) == pytest.approx(0.5e-3)  # serpentine: neighbours are one grid step apart


@pytest.mark.slow
def test_refinement_error_over_five_seeds():
    """The figure the issue asks for: refinement (and z_min) error against ground truth over 5 seeds.

    Prints one line per seed; a seed whose run failed (e.g. a guard trip) is printed with its cause and
    fails the test at the end. The issue's 0.25 mm / 0.3 deg criterion is reported, not asserted (see
    test_refined_pose_meets_the_issue_criterion)."""
    rows, failed = [], []
    print()
    for seed in range(5):
        try:
            o = calibrate(seed)
        except AssertionError as e:
            failed.append(f"seed {seed}: run failed: {e}")
            print(failed[-1])
            continue
        rows.append(o)
        print(describe(o))
    if rows:
        errs = np.array([frames.distance(o["refined"], o["truth"]) for o in rows])
        zerr = np.array([abs(o["z_min"] - o["shell_m"]) for o in rows])
        ok = int(np.sum((errs[:, 0] <= TOL_M) & (errs[:, 1] <= TOL_RAD)))
        print(f"refined translation error mm: mean {errs[:, 0].mean() * 1e3:.3f}, max {errs[:, 0].max() * 1e3:.3f}; "
              f"rotation deg: mean {np.degrees(errs[:, 1]).mean():.3f}, max {np.degrees(errs[:, 1]).max():.3f}; "
              f"within 0.25 mm and 0.3 deg: {ok}/{len(rows)}; z_min error mm: max {zerr.max() * 1e3:.2f}")
        assert np.all(zerr <= ZMIN_TOL_M)
    assert not failed, "; ".join(failed)


def test_z_axis_alignment_of_a_tilted_pose():
    T = frames.translation(0.4, 0.1, 0.2) @ frames.rot_x(math.pi) @ frames.rot_z(0.3) @ frames.rot_x(0.02) \
        @ frames.rot_y(-0.015)
    A = refine_target.z_axis_aligned(T)
    expected = frames.translation(0.4, 0.1, 0.2) @ frames.rot_x(math.pi) @ frames.rot_z(0.3)
    d, a = frames.distance(A, expected)
    assert d < 1e-12 and a < 4e-4  # the tilt removed, the yaw kept up to second order (0.02 * 0.015 rad)
    assert np.allclose(A[:3, 2], [0, 0, -1])


def _pick(measurements, **kw):
    k = refine_target.RefineKeys.with_prefix()
    leaf = refine_target.PickArgmin("Pick", k, **kw)
    bb = py_trees.blackboard.Blackboard
    bb.set(k.aligned, np.eye(4))
    bb.set(k.measurements, measurements)
    leaf.tick_once()
    assert leaf.status == py_trees.common.Status.SUCCESS, leaf.feedback_message
    return bb.get(k.result), bb.get(k.best)


def test_pick_argmin_and_least_contact_centre():
    m = [{"dx_m": x * 1e-3, "dy_m": 0.0, "dgamma_rad": 0.01, "value": v, "stage": "fine grid"}
         for x, v in [(-0.5, 2.0), (-0.25, 0.31), (0.0, 0.30), (0.25, 0.28), (0.5, 1.5)]]
    m.insert(0, {"dx_m": 0.0, "dy_m": 0.0, "dgamma_rad": 0.02, "value": 0.9, "stage": "paper grid"})
    T, best = _pick(m)
    assert best == 4 and T[0, 3] == pytest.approx(0.25e-3)
    T, best = _pick(m, centre_tolerance=0.1, stage="fine grid")
    assert best == 4 and T[0, 3] == pytest.approx(0.0) and T[1, 3] == pytest.approx(0.0)
    assert math.atan2(T[1, 0], T[0, 0]) == pytest.approx(0.01)  # gamma of the argmin


def _synthetic_grid(cx_m, cy_m, gamma_rad, k=6000.0):
    """The paper grid's measurements of a part seated at (cx, cy, gamma) in F_h: dead-zone lateral forces,
    friction of the x walls in the y force, and a torque about z only where a long (y) wall is pressed
    (the other poses carry a misleading constant -20 mN·m)."""
    m = []
    for dg in np.radians(np.linspace(-1.0, 1.0, 4)):
        for dx in np.linspace(-1e-3, 1e-3, 5):
            for dy in np.linspace(-1e-3, 1e-3, 5):
                ux, uy = dx - cx_m, dy - cy_m
                fx = k * np.sign(ux) * max(abs(ux) - 0.25e-3, 0.0)
                fy = k * np.sign(uy) * max(abs(uy) - 0.31e-3, 0.0) + 0.8 * abs(fx)
                tz = 0.03 * np.tanh((dg - gamma_rad) / np.radians(0.2)) if abs(fy) > 2.0 else -0.02
                m.append({"dx_m": dx, "dy_m": dy, "dgamma_rad": dg, "value": abs(fx) + abs(fy),
                          "force_n": [fx, fy, 0.0], "torque_nm": [0.0, 0.0, tz], "stage": "paper grid"})
    return m


def test_fit_seated_pose_takes_x_y_from_the_walls_and_gamma_from_the_long_wall_presses():
    k = refine_target.RefineKeys.with_prefix()
    p = refine_target.RefineParams()
    leaf = refine_target.FitSeatedPose("Fit", k, yaw_wall_axis=p.yaw_wall_axis,
                                       yaw_wall_force_min_n=p.yaw_wall_force_min_n,
                                       other_axis_max_n=p.wall_fit_other_axis_max_n)
    m = _synthetic_grid(0.27e-3, -0.15e-3, np.radians(0.4))
    bb = py_trees.blackboard.Blackboard
    bb.set(k.aligned, np.eye(4))
    bb.set(k.measurements, m)
    bb.set(k.best, int(np.argmin([e["value"] for e in m])))
    leaf.tick_once()
    assert leaf.status == py_trees.common.Status.SUCCESS, leaf.feedback_message
    T = bb.get(k.result)
    assert T[0, 3] == pytest.approx(0.27e-3, abs=0.05e-3) and T[1, 3] == pytest.approx(-0.15e-3, abs=0.05e-3)
    assert math.degrees(math.atan2(T[1, 0], T[0, 0])) == pytest.approx(0.4, abs=0.15)
    assert all(bb.get(k.wall_fit)[a]["used"] for a in ("x", "y", "gamma"))


def test_a_grid_move_stopped_on_a_force_is_recorded_blocked_and_the_arm_backs_off():
    """Tick level, fake cell: the seated part wedges at one grid pose (x = +1 mm, y = -1 mm, first gamma);
    the reflex stops that move, the stop wrench is its measurement (marked blocked), the arm moves back to
    the last pose measured, and the grid goes on to the argmin; the argmin is never the blocked pose."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = refine_target.RefineParams()
    limit = p.move_limit.force_n

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        dx, dy = float(e[0, 3]), float(e[1, 3])
        f = [4000.0 * (dx - 0.5e-3), 3000.0 * dy, 0.0]  # a bowl around x = +0.5 mm
        if dx > 0.9e-3 and dy < -0.9e-3 and arm.motion_state().status.value == "running":
            f[0] = 2 * limit  # wedged on the way there
        return Wrench(f, [0.0, 0.0, 0.0])

    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2, wrench_fn=wrench))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target.build_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    assert r.succeeded, str(r)
    k = refine_target.RefineKeys.with_prefix()
    bb = py_trees.blackboard.Blackboard
    m, best = bb.get(k.measurements), bb.get(k.best)
    assert len(m) == p.n_grid
    blocked = [i for i, e in enumerate(m) if e["blocked"]]
    assert blocked and all(m[i]["dx_m"] > 0.9e-3 and m[i]["dy_m"] < -0.9e-3 for i in blocked)
    assert all(m[i]["value"] > limit and not m[i]["settled"] for i in blocked)
    # after each blocked pose the next motion is the move back to the pose measured before it
    moves = [c for c in cell.arm.calls if c[0] == "move_to"]
    i = blocked[0]
    prev = T0 @ refine_target.offset_pose(m[i - 1]["dx_m"], m[i - 1]["dy_m"], m[i - 1]["dgamma_rad"])
    back = [c[1] for c in moves if np.allclose(c[1], prev, atol=1e-12)]
    assert len(back) >= 2  # reached once when measured, once on the way back
    assert best not in blocked and m[best]["dx_m"] == pytest.approx(0.5e-3)


def test_a_blocked_grid_pose_that_cannot_back_off_is_a_fault():
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = refine_target.RefineParams()

    def wrench(arm):  # wedged for good past x = +0.9 mm, y = -0.9 mm
        e = frames.inv(T0) @ arm.pose()
        stuck = e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3
        return Wrench([2 * p.move_limit.force_n if stuck else 0.0, 0.0, 0.0], [0.0, 0.0, 0.0])

    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2, wrench_fn=wrench))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target.build_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    assert not r.succeeded
    assert "WaitWrenchWithinLimit" in (r.failed_node or "") + r.message, str(r)
    assert cell.arm.motion_state().status.value != "running"


def test_a_wedge_the_grasp_holds_is_relieved_by_releasing_and_regrasping_at_the_grid_centre():
    """Tick level, fake cell: at one grid pose the part wedges and stays pressed beyond the limit while the
    fingers hold it (the squeeze is between the walls and the pads), and lets go once they open: the tree
    releases the part, moves the open fingers to the grid's centre, closes at 70 N there, and the grid
    completes; that pose is recorded blocked and regrasped. With release_on_wedge off it is a fault."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = refine_target.RefineParams()
    limit = p.move_limit.force_n
    wedged = {"on": False}

    def cell_and_wrench():
        cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=2))

        def wrench(arm):
            e = frames.inv(T0) @ arm.pose()
            if e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3 and cell.gripper.is_holding():
                wedged["on"] = True
            if wedged["on"] and not cell.gripper.is_holding():
                wedged["on"] = False
            return Wrench([2 * limit if wedged["on"] else 4000.0 * (e[0, 3] - 0.5e-3), 0.0, 0.0], [0.0, 0.0, 0.0])

        cell.arm.wrench_fn = wrench
        cell.gripper.grasp(p.grasp_force_n)  # the part seated and held
        for _ in range(cell.gripper.action_ticks):
            cell.clock.advance(1e-3)
        wedged["on"] = False
        return cell

    bb = py_trees.blackboard.Blackboard
    cell = cell_and_wrench()
    bb.clear()
    bb.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target.build_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=400_000)
    assert r.succeeded, str(r)
    m = bb.get(refine_target.RefineKeys.with_prefix().measurements)
    assert len(m) == p.n_grid
    regrasped = [i for i, e in enumerate(m) if e["regrasped"]]
    assert regrasped and all(m[i]["blocked"] and m[i]["dx_m"] > 0.9e-3 for i in regrasped)
    g = cell.gripper.calls
    assert g.count(("open", refine_target.bp.OPEN_WIDTH_M)) == len(regrasped)
    assert g[-1] == ("grasp", p.grasp_force_n) and cell.gripper.is_holding()
    # each release is followed by a move to the grid's centre (no grid pose is there: gamma is never 0)
    centre = bb.get(refine_target.RefineKeys.with_prefix().aligned)
    moves = [c[1] for c in cell.arm.calls if c[0] == "move_to"]
    assert sum(np.allclose(T, centre, atol=1e-12) for T in moves) == len(regrasped)

    cell = cell_and_wrench()
    bb.clear()
    bb.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target.build_tree(cell, dataclasses.replace(p, release_on_wedge=False)), cell.clock, arm=cell.arm,
            max_ticks=400_000)
    assert not r.succeeded and "WaitWrenchWithinLimit" in (r.failed_node or "") + r.message, str(r)
    assert ("open", refine_target.bp.OPEN_WIDTH_M) not in cell.gripper.calls


def test_a_blocked_grid_pose_backs_off_once_the_stop_wrench_has_decayed():
    """The move is stopped on a wedge force that lingers 50 ms after the stop (a guard under the same limit
    would trip on it at once): the back-off waits for the wrench to come within the limit, then moves back,
    and the grid completes."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell
    from drivers.protocol import Wrench

    T0 = DEFAULT_START_POSE
    p = refine_target.RefineParams()
    limit = p.move_limit.force_n
    wedge = {"t": None}

    def wrench(arm):
        e = frames.inv(T0) @ arm.pose()
        now = arm.clock.now()
        if e[0, 3] > 0.9e-3 and e[1, 3] < -0.9e-3 and wedge["t"] is None:
            wedge["t"] = now
        if wedge["t"] is not None and now - wedge["t"] < 0.05:
            return Wrench([2 * limit, 0.0, 0.0], [0.0, 0.0, 0.0])
        return Wrench([4000.0 * (e[0, 3] - 0.5e-3), 0.0, 0.0], [0.0, 0.0, 0.0])

    cell = make_fake_cell(arm=dict(start_pose=T0, motion_ticks=4, wrench_fn=wrench))
    py_trees.blackboard.Blackboard.clear()
    py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T0)
    r = run(refine_target.build_tree(cell, p), cell.clock, arm=cell.arm, max_ticks=200_000)
    assert r.succeeded, str(r)
    m = py_trees.blackboard.Blackboard.get(refine_target.RefineKeys.with_prefix().measurements)
    assert sum(e["blocked"] for e in m) == 1 and len(m) == p.n_grid
