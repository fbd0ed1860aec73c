"""trees/collect_insert.py: the insertion-set collection (Sec. IV-B-3), on the fake and the simulated cell.

The sim tests are small (2 grasps x 9 poses with a 3 x 3 x 1 per-grasp refinement grid); each still costs
minutes of wall time.
"""
import dataclasses
import json
import math
import sys

import numpy as np
import pytest

from behaviours.insert_collection import KEY_REFINE_PREFIX, REFINE_MODES, REJECT_REINSERTION
from behaviours.insert_plan import PlannedPose, grasp_grid, grasp_order, label_action
from behaviours.policies import gripper_in_h
from behaviours.refine import RefineParams
from behaviours.runner import run
from drivers import frames
from drivers.fake import make_fake_cell
from recordings import metadata_differences, open_dataset
from recordings.cell_state import Calibration
from recordings.collection_metadata import insert_metadata, insert_metadata_as_current, insertions_summary
from recordings.specs import INSERT, insert_arrays
from recordings.store import MemoryStore, ZarrStore
from tests.collection_runs import REPO, kill_when_committed, resume, signal_when_committed
from trees import collect_insert
from trees.collect_insert import InsertCollectionParams

#: The per-grasp and the in-tree calibration's refinement grids at 2 x 2 x 1 (the paper's is 5 x 5 x 4).
CALIBRATION_GRID_2X2X1 = ["--calibration-refine-n-x", "2", "--calibration-refine-n-y", "2",
                          "--calibration-refine-n-gamma", "1"]
GRID_2X2X1 = ["--refine-params-n-x", "2", "--refine-params-n-y", "2", "--refine-params-n-gamma", "1",
              *CALIBRATION_GRID_2X2X1]
#: The sim's seed for the ablation test: its simulated operator errs by several times the receptacle's
#: clearance, so that the z-axis-aligned taught pose (ZA) misses the receptacle.
SIM_SEED = 7
#: z_min the tests hand the collection on the sim: the 11.5 mm shell rounded up to find_zmin's 1 mm steps.
SIM_ZMIN_M = 0.012


def small_refine(**kw) -> RefineParams:
    """A 5 x 5 x 1 refinement grid (the paper's x, y grid, one gamma of its 4), without the project's fine pass if it
    has one: a coarser grid cannot place a grasp held high (z -8 mm) within the receptacle's clearance."""
    fields = {f.name for f in dataclasses.fields(RefineParams)}
    kw = dict(dict(z_align=False, n_x=5, n_y=5, n_gamma=1), **kw)
    if "fine_pass" in fields:
        kw.setdefault("fine_pass", False)
    return RefineParams(**kw)


# --- parameters and metadata ---------------------------------------------------------------------------
def test_bad_params_are_refused():
    with pytest.raises(ValueError, match="refine"):
        InsertCollectionParams(refine="twice").validated()
    with pytest.raises(ValueError, match="grasps"):
        InsertCollectionParams(grasps=126).validated()
    with pytest.raises(ValueError, match="height_range_m"):
        InsertCollectionParams(height_range_m=(-0.001, 0.005)).validated()
    for bad in (-0.001, 0.02, True):  # negative, mm typed as m, a bool
        with pytest.raises(ValueError, match="unplug_margin_m"):
            InsertCollectionParams(unplug_margin_m=bad).validated()


def test_a_store_from_before_the_unplug_margin_resumes_as_margin_zero():
    """Its metadata lacks unplug_margin_m and describes T_unplug as z_min only: it matches margin 0, not 1 mm."""
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    now = insert_metadata(cell, dataclasses.replace(_fake_params(), unplug_margin_m=0.0), seed=5,
                                 calibration=cal)
    old = json.loads(json.dumps(now))
    del old["parameters"]["unplug_margin_m"]
    old["frames"]["T_R_unplug"] = "T~_R_h(g) translated by +z_min along z of F_R"
    assert metadata_differences(insert_metadata_as_current(old), now) == []
    margin = insert_metadata(cell, _fake_params(), seed=5, calibration=cal)
    assert [d.split(" ")[0] for d in metadata_differences(insert_metadata_as_current(old), margin)] == \
        ["parameters.unplug_margin_m"]


# --- fake cell: the tree's logic -----------------------------------------------------------------------
def _fake_params(**kw):
    return InsertCollectionParams(**dict(dict(grasps=2, poses_per_grasp=5, refine_params=small_refine(n_x=2, n_y=2),
                                       calibration_refine=small_refine(z_align=True, n_x=2, n_y=2)), **kw))


def _fake_calibration(cell):
    T = cell.arm.pose()
    return Calibration(T, T @ frames.translation(0.0002, 0.0, 0.0), 0.012, "test")


@pytest.mark.parametrize("mode", REFINE_MODES)
def test_fake_cell_dry_run_stores_every_pose_with_consistent_labels(mode):
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    p = _fake_params(refine=mode)
    root = collect_insert.build_tree(cell, p, store=store, seed=5, calibration=lambda: cal)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000)
    assert result.succeeded, result
    assert len(store) == 10 and [e["success"] for e in store.log_entries] == [True, True]
    order = grasp_order(5, p)
    for i, s in enumerate(store.samples):
        k, j = divmod(i, 5)
        assert int(s["grasp_order"]) == k and int(s["grasp_id"]) == order[k] and int(s["pose_index"]) == j
        assert tuple(s["grasp_xzb"]) == grasp_grid(p)[order[k]]
        assert (float(s["dx_m"]), float(s["dy_m"]), float(s["dbeta_rad"])) == \
            label_action(cal.T_R_h_refined, s["T_R_G"], s["T_R_unplug"])
        assert (float(s["beta_h_rad"]), float(s["x_h_m"]), float(s["y_h_m"])) == gripper_in_h(cal.T_R_h_refined,
                                                                                              s["T_R_G"])
        assert s["camera_rgb"].ndim == 3
    assert cell.gripper.count("grasp") == 2 and cell.gripper.calls[-1][0] == "open"


@pytest.mark.parametrize("margin_m", [0.0, 0.001])
def test_t_unplug_is_the_grasp_target_raised_by_z_min_and_the_margin(margin_m):
    """ZAWF: T_unplug(g) = Trans_R(z = z_min + unplug_margin_m) @ T~_R_h @ grasp_offset(g), for every sample."""
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    p = dataclasses.replace(_fake_params(refine="once"), unplug_margin_m=margin_m)
    root = collect_insert.build_tree(cell, p, store=store, seed=5, calibration=lambda: cal)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000)
    assert result.succeeded, result
    assert len(store) == 10
    for s in store.samples:
        T_expected = (frames.translation(z_m=cal.z_min_m + margin_m) @ cal.T_R_h_refined
                      @ frames.grasp_offset(*s["grasp_xzb"]))
        assert np.allclose(s["T_R_unplug"], T_expected, atol=1e-12)


def test_per_grasp_grid_moves_the_part_in_f_h_with_the_gripper_at_the_grasp():
    """refine_grid_frame F_h: every grid move is T~_R_h @ T_delta @ grasp_offset(g) (x, y, gamma in F_h)."""
    import py_trees
    from behaviours.refine import offset_pose

    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    p = _fake_params(grasps=1, poses_per_grasp=1)
    root = collect_insert.build_tree(cell, p, store=store, seed=1, calibration=lambda: cal)
    assert run(root, cell.clock, arm=cell.arm, max_ticks=50000).succeeded
    gid = grasp_order(1, p)[0]
    G = frames.grasp_offset(*grasp_grid(p)[gid])
    m = py_trees.blackboard.Blackboard.get(f"{KEY_REFINE_PREFIX}/measurements")
    targets = [c[1] for c in cell.arm.calls if c[0] == "move_to"]
    assert len(m) >= 4
    for e in m:
        want = cal.T_R_h_refined @ offset_pose(e["dx_m"], e["dy_m"], e["dgamma_rad"]) @ G
        assert any(np.allclose(T, want, atol=1e-12) for T in targets)
    s0 = store.samples[0]
    best = m[py_trees.blackboard.Blackboard.get(f"{KEY_REFINE_PREFIX}/best_index")]
    T_target = cal.T_R_h_refined @ offset_pose(best["dx_m"], best["dy_m"], best["dgamma_rad"]) @ G
    assert np.allclose(s0["T_R_unplug"], frames.translation(z_m=0.012 + p.unplug_margin_m) @ T_target, atol=1e-12)


def test_fake_cell_default_tree_calibrates_first():
    cell = make_fake_cell()
    store = MemoryStore()
    root = collect_insert.build_tree(cell, _fake_params(grasps=1, poses_per_grasp=2), store=store)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000)
    assert result.succeeded, result
    assert store.metadata["calibration"]["source"] == "calibrated in this run" and len(store) == 2
    assert cell.arm.count("teach") == 1


def _reflex_on(cell, names):
    """A runner hook: the fake arm's reflex trips every motion after 2 ticks while a node in ``names`` runs."""
    def arm_reflex(ticks, root):
        tip = root.tip()
        cell.arm.reflex_after_ticks = 2 if tip is not None and tip.name in names else None
    return arm_reflex


def test_failed_reinsertion_is_logged_and_ends_the_run():
    # the paper's protocol (stop): the first missed re-insertion ends the run
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    root = collect_insert.build_tree(cell, _fake_params(refine="once", on_missed_reinsertion="stop"), store=store,
                                     seed=0, calibration=lambda: cal)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000, on_tick=_reflex_on(cell, {"DescendToTarget"}))
    assert not result.succeeded and "RecordFailedReinsertion" in (result.failed_node or "")
    assert len(store) == 5 and store.n_rejected == 1 and store.rejected[0]["reason"] == REJECT_REINSERTION
    assert store.rejected[0]["record"]["grasp_order"] == 0
    summary = insertions_summary(store.log_entries, _fake_params())
    assert summary["successful_before_first_failure"] == 0 and summary["first_failure"]["grasp_order"] == 0


def test_a_missed_reinsertion_is_recovered_at_the_held_pose_and_the_collection_goes_on():
    """(project, the default) The re-insertion at T~_R_h(g) misses (the reflex stops it): the part is lifted to
    T_unplug(g) and put back at the pose the grasp held it seated at; every grasp is collected, and the log keeps
    the miss, which the ablation's figure counts as the first failure."""
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    p = _fake_params(refine="once")
    root = collect_insert.build_tree(cell, p, store=store, seed=0, calibration=lambda: cal)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000, on_tick=_reflex_on(cell, {"DescendToTarget"}))
    assert result.succeeded, result
    assert len(store) == p.total_samples and store.n_rejected == p.grasps  # each grasp's miss, in the rejected log
    first = store.log_entries[0]
    assert first["success"] and not first["reinserted_at_target"] and "from T~_R_h(g)" in first["first_miss"]
    summary = insertions_summary(store.log_entries, p)
    assert summary["successful_before_first_failure"] == 0 and summary["complete"]
    assert summary["first_failure"]["grasp_order"] == 0
    assert store.rejected[0]["record"]["recovered_at"] == "T_R_G_held"


def test_a_recovery_that_fails_too_ends_the_run_saying_both():
    cell = make_fake_cell()
    cal = _fake_calibration(cell)
    store = MemoryStore()
    root = collect_insert.build_tree(cell, _fake_params(refine="once"), store=store, seed=0, calibration=lambda: cal)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=50000,
                 on_tick=_reflex_on(cell, {"DescendToTarget", "DescendToHeld"}))
    assert not result.succeeded and "RecordFailedReinsertion" in (result.failed_node or "")
    assert "the recovery at the held pose failed too" in result.message and "T_R_G_held" in result.message
    assert not store.log_entries[-1]["success"] and not insertions_summary(store.log_entries, _fake_params())["complete"]


def test_resume_redoes_the_grasp_setup_and_continues_at_the_next_pose(tmp_path):
    p = _fake_params(refine="once", grasps=2, poses_per_grasp=5)
    out = tmp_path / "insert"

    def session(max_ticks, resume):
        cell = make_fake_cell()
        cal = _fake_calibration(cell)
        store = ZarrStore(out, insert_arrays(cell), INSERT, resume=resume)
        root = collect_insert.build_tree(cell, p, store=store, seed=2, calibration=lambda: cal)
        result = run(root, cell.clock, arm=cell.arm, max_ticks=max_ticks)
        store.close({"insertions": insertions_summary(store.log_entries, p)})
        return result, cell, store
    # stop mid-way through grasp 1 (the tick budget runs out: an interruption)
    full, _, _ = session(50000, False)
    n_ticks = full.ticks
    import shutil
    shutil.rmtree(out)
    r1, _, s1 = session(int(n_ticks * 0.7), False)
    assert not r1.succeeded and 5 < len(s1) < 10
    stopped_at = len(s1)
    r2, cell2, s2 = session(50000, True)
    assert r2.succeeded, r2
    ds = open_dataset(out)
    assert len(ds) == 10 and len(ds.attrs["resumes"]) == 1 and ds.attrs["resumes"][0]["committed"] == stopped_at
    assert [int(v) for v in ds.read("grasp_order")] == [0] * 5 + [1] * 5
    assert [int(v) for v in ds.read("pose_index")] == list(range(5)) * 2  # none skipped, none duplicated
    assert cell2.gripper.count("grasp") == 1  # grasp 1 was set up again before its remaining poses
    assert ds.attrs["insertions"]["successful_before_first_failure"] == 2
    log = json.loads((out / INSERT.log_file).read_text())["entries"]
    assert [e["grasp_order"] for e in log] == [0, 1]


def test_cli_on_the_fake_cell_exit_codes_store_and_metadata(tmp_path, capsys):
    out, state = str(tmp_path / "insert"), str(tmp_path / "state")
    common = ["--driver", "fake", "--out", out, "--quiet", "--seed", "3", "--state", state, *GRID_2X2X1]
    one_grasp = ["--grasps", "1", "--poses-per-grasp", "3"]
    assert collect_insert.main(common + ["--calibration", "state", *one_grasp]) == 2  # no state file
    assert collect_insert.main(common + one_grasp) == 0  # auto: calibrates, writes the state
    ds = open_dataset(out)
    assert len(ds) == 3 and ds.kind == "insert"
    md = ds.metadata
    for k in ("cell", "camera", "parameters", "seeds", "calibration", "frames", "units"):
        assert k in md
    assert md["parameters"]["x_range_m"] == [-0.005, 0.005] and md["paper_name"] == "ZAWFG"
    assert ds.attrs["insertions"]["successful_before_first_failure"] == 1
    for name in ("camera_rgb", "T_R_G", "dx_m", "dy_m", "dbeta_rad", "x_h_m", "y_h_m", "beta_h_rad", "grasp_id"):
        assert name in ds.specs
    with pytest.raises(SystemExit) as e:  # exists, no --resume
        collect_insert.main(common + ["--grasps", "1", "--poses-per-grasp", "3"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:  # resume with other settings
        collect_insert.main(common + ["--grasps", "2", "--poses-per-grasp", "3", "--resume",
                                      "--grasp-force-n", "50"])
    assert e.value.code == 2
    assert collect_insert.main(common + ["--grasps", "2", "--poses-per-grasp", "3", "--resume"]) == 0  # one more grasp
    ds = open_dataset(out)
    assert len(ds) == 6 and [int(v) for v in ds.read("grasp_order")] == [0, 0, 0, 1, 1, 1]
    assert "2 successful re-insertions" in capsys.readouterr().out
    other = str(tmp_path / "insert2")  # the state file written by the first run is used now
    assert collect_insert.main(["--driver", "fake", "--out", other, "--quiet", "--seed", "3", "--state", state,
                                "--calibration", "state", "--grasps", "1", "--poses-per-grasp", "2"]) == 0
    assert open_dataset(other).metadata["calibration"]["source"] == "state"


def test_cli_resume_after_sigkill_loses_at_most_one_and_duplicates_none(tmp_path):
    """SIGKILL a fake-cell collection mid-grasp, resume: every (grasp, pose) once, in order, all complete."""
    out, n_grasps, n_poses = tmp_path / "insert", 2, 60
    cmd = [sys.executable, str(REPO / "trees" / "collect_insert.py"), "--driver", "fake", "--grasps", str(n_grasps),
           "--poses-per-grasp", str(n_poses), "--refine", "once", "--out", str(out), "--state", str(tmp_path / "s"),
           *CALIBRATION_GRID_2X2X1, "--seed", "4", "--quiet"]
    before = kill_when_committed(cmd, out, n_poses + 10, timeout_s=120, poll_s=0.02)
    assert n_poses < before < 2 * n_poses
    done = resume(cmd, timeout_s=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert "grasp 1 from pose" in done.stdout
    ds = open_dataset(out)
    assert len(ds) == n_grasps * n_poses and ds.attrs["resumes"][0]["committed"] == before
    pairs = list(zip((int(v) for v in ds.read("grasp_order")), (int(v) for v in ds.read("pose_index"))))
    assert pairs == [(k, j) for k in range(n_grasps) for j in range(n_poses)]
    assert np.allclose(ds.read("T_R_G")[:, 3, :], [0, 0, 0, 1]) and np.all(np.isfinite(ds.read("dx_m")))
    assert ds.attrs["insertions"]["successful_before_first_failure"] == n_grasps
    p = InsertCollectionParams(grasps=n_grasps, poses_per_grasp=n_poses)
    order = grasp_order(4, p)
    assert [int(v) for v in ds.read("grasp_id")] == [order[0]] * n_poses + [order[1]] * n_poses


def test_cli_sigterm_stops_the_collection_keeping_its_samples_and_resume_completes_it(tmp_path):
    """Issue 25 item 3: SIGTERM mid-grasp: exit 143, no failed re-insertion logged, every committed sample kept;
    --resume then completes the set with every (grasp, pose) once."""
    import signal

    out, n_grasps, n_poses = tmp_path / "insert", 2, 60
    cmd = [sys.executable, str(REPO / "trees" / "collect_insert.py"), "--driver", "fake", "--grasps", str(n_grasps),
           "--poses-per-grasp", str(n_poses), "--refine", "once", "--out", str(out), "--state", str(tmp_path / "s"),
           *CALIBRATION_GRID_2X2X1, "--seed", "4", "--quiet"]
    n, rc, text, stop_s = signal_when_committed(cmd, out, n_poses + 10, signal.SIGTERM, timeout_s=120, poll_s=0.02)
    assert rc == 143 and stop_s < 20, text[-2000:]
    assert "interrupted (SIGTERM)" in text and "failure:" not in text and "Traceback" not in text
    ds = open_dataset(out)
    assert n_poses + 10 <= len(ds) == n < n_grasps * n_poses
    log = json.loads((out / INSERT.log_file).read_text())["entries"]
    assert [e["success"] for e in log] == [True]  # grasp 0's re-insertion; nothing recorded as failed
    done = resume(cmd, timeout_s=300)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    ds = open_dataset(out)
    pairs = list(zip((int(v) for v in ds.read("grasp_order")), (int(v) for v in ds.read("pose_index"))))
    assert pairs == [(k, j) for k in range(n_grasps) for j in range(n_poses)]


def test_cli_resume_with_a_mistyped_out_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        collect_insert.main(["--driver", "fake", "--out", str(tmp_path / "typo"), "--quiet", "--resume",
                             "--state", str(tmp_path / "s")])
    assert e.value.code == 2 and "no dataset in" in capsys.readouterr().err


# --- simulated cell ------------------------------------------------------------------------------------
#: Further parameters of the sim tests' collection: none, the per-grasp refinement is small_refine() (3 x 3 x 1
#: over +-1 mm, far cheaper than the paper's 5 x 5 x 4) in the default grid frame (F_h).
SIM_REFINE: dict = {}


def _sim_run(tmp_path, mode, grasps, poses, name):
    """One small collection on the sim (the operator seats the part at the reference grasp, with the
    seed's teach error); T~_R_h is the true seated pose (ground truth, test only) and z_min the shell
    length rounded up to 1 mm. Returns (result, store path, summary, truth)."""
    from drivers.sim import make_sim_cell

    cell = make_sim_cell(seed=SIM_SEED, initial_grasp=(0.0, 0.0, 0.0))
    try:
        sc = cell.info["scenario"]
        T_taught = cell.arm.teach()
        T_true = sc.T_R_rec() @ sc.T_rec_p_seated() @ frames.inv(cell.scoring.T_G_p())
        cal = Calibration(T_taught, T_true, SIM_ZMIN_M, "test: ground truth")
        p = InsertCollectionParams(grasps=grasps, poses_per_grasp=poses, refine=mode, refine_params=small_refine(),
                                   on_missed_reinsertion="stop", **SIM_REFINE)  # the ablation's protocol
        out = tmp_path / name
        store = ZarrStore(out, insert_arrays(cell), INSERT, resume=False)
        root = collect_insert.build_tree(cell, p, store=store, seed=1, calibration=lambda: cal)
        cell.scoring.reset_peak()
        result = run(root, cell.clock, arm=cell.arm, max_ticks=100000)
        summary = insertions_summary(store.log_entries, p)
        store.close(summary)
        truth = {"peak_n": cell.scoring.peak_contact_force_n(), "seated_at_end": cell.scoring.is_seated(),
                 "T_true": T_true, "cell_time_s": result.cell_time_s}
    finally:
        cell.close()
    return result, out, summary, truth


def test_sim_za_fails_its_first_reinsertion(tmp_path):
    """ZA at small scale (Sec. V-E (1)): the z-axis-aligned taught pose misses the receptacle by the teach error."""
    r_za, out_za, s_za, t_za = _sim_run(tmp_path, "none", 2, 3, "za")
    print(f"\nZA: {s_za['successful_before_first_failure']}/2 before the first failure "
          f"({s_za['first_failure']['why'] if s_za['first_failure'] else 'none'}); robot {t_za['cell_time_s']:.1f} s, "
          f"peak {t_za['peak_n']:.1f} N")
    assert not r_za.succeeded and s_za["successful_before_first_failure"] == 0, r_za
    assert "RecordFailedReinsertion" in (r_za.failed_node or ""), r_za
    assert open_dataset(out_za).rejected[0]["reason"] == REJECT_REINSERTION


def test_sim_per_grasp_refinement_keeps_inserting_and_labels_match(tmp_path):
    """ZAWFG at small scale, same teach error as the ZA test: both grasps re-inserted; the store holds 2 x 9
    samples whose labels are the action from the recorded T_R_G back to T_unplug(g)."""
    r_fg, out_fg, s_fg, t_fg = _sim_run(tmp_path, "per-grasp", 2, 9, "zawfg")
    print(f"\nZAWFG: {s_fg['successful_before_first_failure']}/2 ({s_fg['first_failure']}); robot "
          f"{t_fg['cell_time_s']:.1f} s, peak {t_fg['peak_n']:.1f} N")
    assert r_fg.succeeded, r_fg
    assert s_fg["successful_before_first_failure"] == 2 and t_fg["seated_at_end"]

    ds = open_dataset(out_fg)
    assert len(ds) == 18 and ds.rejected == []
    assert ds.read("camera_rgb").shape == (18, 128, 128, 3) and ds.read("T_R_G").shape == (18, 4, 4)
    assert [int(v) for v in ds.read("grasp_order")] == [0] * 9 + [1] * 9
    order = grasp_order(1, InsertCollectionParams())
    assert [int(v) for v in ds.read("grasp_id")] == [order[0]] * 9 + [order[1]] * 9
    T_h = np.asarray(ds.metadata["calibration"]["T_R_h_refined"])
    T, U = ds.read("T_R_G"), ds.read("T_R_unplug")
    dx, dy, db = ds.read("dx_m"), ds.read("dy_m"), ds.read("dbeta_rad")
    cmd = ds.read("offset_cmd")
    for i in range(18):
        assert (dx[i], dy[i], db[i]) == pytest.approx(label_action(T_h, T[i], U[i]), abs=1e-12)
        # the measured pose is the commanded one (sub-mm tracking): the label is the commanded offset back
        q = PlannedPose(0, 0, *cmd[i])
        assert np.allclose(T[i][:3, 3], q.T_R_G(U[i])[:3, 3], atol=3e-4)
        assert dx[i] == pytest.approx(-cmd[i][0], abs=3e-4) and dy[i] == pytest.approx(-cmd[i][1], abs=3e-4)
        assert db[i] == pytest.approx(-cmd[i][3], abs=0.01)
    imgs = ds.read("camera_rgb")
    assert len({im.tobytes() for im in imgs}) >= 12  # distinct views (repeats: the unrotated lowest layer)
