"""teach -> refine_target -> find_zmin on the simulated cell, scored against the sim's ground truth.

The ground truth (the true seated gripper pose for the current grasp, the shell length) is read only
here, through the scoring interface; the trees never see it. The end-to-end run is done once per
module (it costs minutes of wall time on a shared 2-core machine); the CLI paths run on the fake cell.
Run with -s to see the measured figures.
"""
from __future__ import annotations

import math
import time

import numpy as np
import py_trees
import pytest

from behaviours import keys
from behaviours.refine import RefineKeys
from behaviours.runner import run
from behaviours.zmin import ETA_N, ZminKeys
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

    py_trees.blackboard.Blackboard.clear()
    # Taught at the grasp the collections and the execution's calibration use (the low reference grasp).
    cell = make_sim_cell(seed=seed, initial_grasp=cs.SIM_TEACH_GRASP)
    out = {"seed": seed}
    try:
        r = run(teach.build_tree(cell), cell.clock, arm=cell.arm)
        assert r.succeeded, str(r)
        out["taught"] = py_trees.blackboard.Blackboard.get(keys.TARGET_T_R_H)
        out["truth_at_teach"] = true_seated_pose(cell)

        k = RefineKeys.with_prefix()
        t0, c0 = time.perf_counter(), cell.clock.now()
        r = run(refine_target.build_tree(cell), cell.clock, arm=cell.arm)
        out["refine_wall_s"], out["refine_cell_s"] = time.perf_counter() - t0, cell.clock.now() - c0
        assert r.succeeded, str(r)
        bb = py_trees.blackboard.Blackboard
        out.update(refined=bb.get(k.result), aligned=bb.get(k.aligned), grid=bb.get(k.measurements),
                   best=bb.get(k.best), truth=true_seated_pose(cell), slip_m=cell.scoring.slip_since_grasp_m(),
                   peak_n=cell.scoring.peak_contact_force_n())
        if zmin:
            zk = ZminKeys.with_prefix(start=k.result)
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
    """0.25 mm and 0.3 deg on this module's seed (not on every seed: test_refinement_error_over_five_seeds,
    -m slow, reports them all)."""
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
    assert all(f > ETA_N for f in held[:-1]) and held[-1] <= ETA_N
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
    assert refine_target.main(state + ["--n-x", "2", "--n-y", "2", "--n-gamma", "1", "--fine-pass", "true"]) == 0
    assert find_zmin.main(state) == 0
    out = capsys.readouterr().out
    assert "[teach] result" in out and "[refine] result" in out and "[zmin] result" in out
    st = cs.load_state(cs.state_path(tmp_path))
    assert st.taught and st.refined and st.z_min
    assert [g.stage for g in st.refined.grid] == ["paper grid"] * 4 + ["fine grid"] * 25
    assert st.refined.obtained.parameters["n_x"] == 2
    assert st.refined.obtained.driver == "fake" and st.z_min.z_min_m == pytest.approx(0.001)


def test_cli_bad_usage_exits_2(tmp_path):
    assert refine_target.main(["--driver", "fake", "--state", str(tmp_path)]) == 2  # nothing taught yet
    assert find_zmin.main(["--driver", "fake", "--state", str(tmp_path)]) == 2
    (tmp_path / "cell_state.json").write_text("{}")
    assert refine_target.main(["--driver", "fake", "--state", str(tmp_path)]) == 2  # malformed
    with pytest.raises(SystemExit) as e:
        find_zmin.main(["--eta-n", "-1", "--driver", "fake"])
    assert e.value.code == 2


def test_cli_parameters_from_a_file_and_the_command_line(tmp_path, capsys):
    """--print-params writes the effective parameters as TOML, --params loads them back, options override the
    file, a misspelt key is bad usage naming it; each step logs to <state dir>/<procedure>.log."""
    fake = ["--driver", "fake", "--state", str(tmp_path)]
    with pytest.raises(SystemExit) as e:
        refine_target.main(fake + ["--n-x", "2", "--backoff-stiffness", "none", "--print-params"])
    assert e.value.code == 0
    toml = capsys.readouterr().out
    assert "n_x = 2" in toml and 'backoff_stiffness = "none"' in toml
    (tmp_path / "refine.toml").write_text(toml)
    with pytest.raises(SystemExit) as e:
        refine_target.main(fake + ["--params", str(tmp_path / "refine.toml"), "--print-params"])
    assert e.value.code == 0 and capsys.readouterr().out == toml
    assert teach.main(fake) == 0
    assert refine_target.main(fake + ["--params", str(tmp_path / "refine.toml"), "--n-y", "1", "--n-gamma", "1",
                                      "--centre-estimate", "argmin"]) == 0
    st = cs.load_state(cs.state_path(tmp_path))
    par = st.refined.obtained.parameters
    assert (par["n_x"], par["n_y"], par["n_gamma"], par["backoff_stiffness"]) == (2, 1, 1, None)
    assert par["centre_estimate"] == "argmin" and len(st.refined.grid) == 2
    assert find_zmin.main(fake + ["--probe-both-sides", "false", "--reseat", "false"]) == 0
    assert [s.side for s in cs.load_state(cs.state_path(tmp_path)).z_min.steps] == ["+x"]
    assert "[refine] result" in (tmp_path / "refine_target.log").read_text()
    assert "[zmin] result" in (tmp_path / "find_zmin.log").read_text()
    (tmp_path / "bad.toml").write_text("n_xx = 2\n")
    with pytest.raises(SystemExit) as e:
        refine_target.main(fake + ["--params", str(tmp_path / "bad.toml")])
    assert e.value.code == 2 and "n_xx" in capsys.readouterr().err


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
