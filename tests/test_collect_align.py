"""trees/collect_align.py: the alignment-set collection (Sec. IV-B-2), on the fake and the simulated cell.

Sim tests are small (10 samples end to end, 6 in the kill-and-resume test): each sample costs seconds of
robot and of wall time.
"""
import math
import sys

import numpy as np
import pytest

from behaviours.align_collection import REJECT_BLOCKED, REJECT_NOT_HELD, draw_offset
from behaviours.runner import run
from drivers import frames
from drivers.fake import make_fake_cell
from recordings import cell_state, open_dataset
from recordings.cell_state import SIM_TEACH_GRASP
from recordings.specs import ALIGN, align_arrays
from recordings.store import MemoryStore, ZarrStore
from tests.collection_runs import REPO, kill_when_committed, resume, signal_when_committed
from trees import collect_align
from trees.collect_align import AlignCollectionParams

#: Label error bounds against the sim's ground truth (the grasp actually made, after the close).
LABEL_TOL_M = 0.3e-3
LABEL_TOL_RAD = 0.01


def _in(v, r, eps=1e-12):
    return r[0] - eps <= v <= r[1] + eps


# --- parameters ------------------------------------------------------------------------------------
def test_bad_params_are_refused():
    with pytest.raises(ValueError, match="x_range_m"):
        AlignCollectionParams(x_range_m=(0.003, -0.003)).validated()
    with pytest.raises(ValueError, match="samples"):
        AlignCollectionParams(samples=0).validated()
    with pytest.raises(ValueError, match="seat"):
        collect_align.build_tree(make_fake_cell(), seat="sideways")


# --- fake cell: the tree's logic ----------------------------------------------------------------------
def test_fake_cell_dry_run_stores_samples_with_the_seeded_labels():
    cell = make_fake_cell()
    store = MemoryStore()
    root = collect_align.build_tree(cell, AlignCollectionParams(samples=4), store=store, seed=5)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=5000)
    assert result.succeeded, result
    assert len(store) == 4 and store.n_rejected == 0
    p = AlignCollectionParams()
    for i, s in enumerate(store.samples):
        assert int(s["grasp_id"]) == i
        assert (float(s["x_m"]), float(s["z_m"]), float(s["beta_rad"])) == draw_offset(5, i, p)
        assert s["tactile_rgb"].shape == (240, 320, 3) and s["T_R_G"].shape == (4, 4)
    assert store.metadata["target"]["source"] == "teach"
    assert cell.gripper.count("grasp") == 4 and cell.gripper.calls[-1][0] == "open"  # left open


def test_fake_cell_grasps_on_nothing_are_rejected_and_end_the_run():
    cell = make_fake_cell(gripper=dict(holds_object=False))
    store = MemoryStore()
    p = AlignCollectionParams(samples=4, max_consecutive_rejects=3)
    root = collect_align.build_tree(cell, p, store=store, seed=0)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=5000)
    assert not result.succeeded
    assert "RejectLimit" in (result.failed_node or "")
    assert len(store) == 0 and store.n_rejected == 3
    assert [r["record"]["index"] for r in store.rejected] == [0, 1, 2]
    assert all(r["reason"] == REJECT_NOT_HELD for r in store.rejected)
    assert store.rejected[1]["record"]["x_m"] == draw_offset(0, 1, AlignCollectionParams())[0]


def test_fake_cell_blocked_approach_is_rejected_and_the_collection_goes_on():
    cell = make_fake_cell()
    move_to, calls = cell.arm.move_to, []

    def refuse_sample_1_move_in(T, limit, **kw):  # move_to calls per sample: over, near, in
        calls.append(1)
        if len(calls) == 6:
            cell.arm.refuse_next = True
        move_to(T, limit, **kw)

    cell.arm.move_to = refuse_sample_1_move_in
    store = MemoryStore()
    root = collect_align.build_tree(cell, AlignCollectionParams(samples=3), store=store, seed=2)
    result = run(root, cell.clock, arm=cell.arm, max_ticks=5000)
    assert result.succeeded, result
    assert [int(s["grasp_id"]) for s in store.samples] == [0, 2, 3]
    assert [(r["reason"], r["record"]["index"]) for r in store.rejected] == [(REJECT_BLOCKED, 1)]
    assert "refus" in store.rejected[0]["record"]["detail"]
    assert cell.gripper.count("grasp") == 3  # no grasp at the blocked pose
    assert store.reasons == {REJECT_BLOCKED: 1}


def test_cli_on_the_fake_cell_exit_codes_store_and_resume(tmp_path, capsys):
    out = str(tmp_path / "align")
    common = ["--driver", "fake", "--out", out, "--quiet", "--seed", "3", "--state", str(tmp_path / "no_state")]
    assert collect_align.main(common + ["--samples", "3"]) == 0
    ds = open_dataset(out)
    assert len(ds) == 3 and ds.kind == "align"
    md = ds.metadata
    for k in ("cell", "sensor", "parameters", "seeds", "target", "frames", "units"):
        assert k in md
    assert md["parameters"]["z_range_m"] == [-0.008, -0.002] and md["seeds"]["offsets"] == 3
    assert md["sensor"]["median_frames"] == 5 and "git_commit" in ds.software
    with pytest.raises(SystemExit) as e:  # exists, no --resume: bad usage
        collect_align.main(common + ["--samples", "3"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:  # resume with other parameters: bad usage
        collect_align.main(common + ["--samples", "3", "--resume", "--grasp-force-n", "50"])
    assert e.value.code == 2
    with pytest.raises(SystemExit) as e:
        collect_align.main(common + ["--samples", "0"])
    assert e.value.code == 2
    assert collect_align.main(common + ["--samples", "5", "--resume"]) == 0  # extends, same sequence
    ds = open_dataset(out)
    assert len(ds) == 5 and list(ds.read("grasp_id")) == [0, 1, 2, 3, 4]
    assert [float(v) for v in ds.read("x_m")] == [draw_offset(3, i, AlignCollectionParams())[0] for i in range(5)]
    assert len(ds.attrs["resumes"]) == 1
    assert "5 samples" in capsys.readouterr().out


def test_cli_sigint_stops_the_collection_keeping_its_samples_and_resume_continues(tmp_path):
    """Issue 25 item 3: Ctrl-C mid-collection: exit 130 within seconds, the store readable with every committed
    sample, the interruption no rejected sample; --resume continues the very sequence."""
    import signal

    out = tmp_path / "align"
    cmd = [sys.executable, str(REPO / "trees" / "collect_align.py"), "--driver", "fake", "--out", str(out),
           "--quiet", "--seed", "3", "--samples", "100000"]
    n, rc, text, stop_s = signal_when_committed(cmd, out, 5, signal.SIGINT, timeout_s=120, poll_s=0.02)
    assert rc == 130 and stop_s < 20, text[-2000:]
    assert "interrupted (SIGINT)" in text and "failure:" not in text and "Traceback" not in text
    ds = open_dataset(out)
    assert len(ds) == n >= 5 and list(ds.read("grasp_id")) == list(range(n))
    assert ds.attrs.get("rejected_committed", 0) == 0  # the sample in flight is not logged as a rejected grasp
    done = resume(cmd[:-1] + [str(n + 2)], timeout_s=120)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    assert list(open_dataset(out).read("grasp_id")) == list(range(n + 2))


@pytest.mark.parametrize("case", ["out is a file", "state is a file", "resume without a dataset", "seed"])
def test_cli_bad_paths_and_options_are_refused_before_anything_moves(tmp_path, capsys, case):
    """Issue 25 items 2, 6 and 9: --out FILE seated the part before it opened the store; --resume with a mistyped
    path started a new collection; --seed -5 ended in a numpy traceback."""
    f = tmp_path / "f"
    f.write_text("")
    args = {"out is a file": ["--out", str(f)],
            "state is a file": ["--out", str(tmp_path / "a"), "--target-from", "state", "--state", str(f)],
            "resume without a dataset": ["--out", str(tmp_path / "typo"), "--resume"],
            "seed": ["--out", str(tmp_path / "a"), "--seed=-5"]}[case]
    with pytest.raises(SystemExit) as e:
        collect_align.main(["--driver", "fake", "--quiet", "--samples", "2", *args])
    captured = capsys.readouterr()
    assert e.value.code == 2 and ("--seed" if case == "seed" else args[-1] if case != "resume without a dataset"
                                  else str(tmp_path / "typo")) in captured.err
    assert "collect_align:" not in captured.out and not (tmp_path / "typo").exists()


def test_cli_the_target_defaults_to_the_refined_one_of_the_cell_state(tmp_path, capsys):
    """Issue 25 item 10: run on its own, collect_align took the unrefined taught pose (--target-from teach) while
    execute_insert applies pi_tac's prediction to the refined T~_R_h: now the state's refined target when there is
    one; teach with a refined state warns; a resumed set whose target the state has moved away from warns."""
    out, state_dir = tmp_path / "align", tmp_path / "state"
    common = ["--driver", "fake", "--quiet", "--samples", "2", "--state", str(state_dir)]
    T_taught = frames.translation(0.5, 0.01, 0.2) @ frames.rot_x(math.pi)
    T_ref = T_taught @ frames.translation(0.001, 0.0, 0.0)
    st = cell_state.CellState(cell="fake")
    ob = cell_state.Obtained("test", {}, "fake", None, 0.0)
    st.set_taught(T_taught, ob)
    st.set_refined(T_ref, T_ref, [cell_state.GridPoint(0, 0, 0, 0.1, [0, 0, 0], [0, 0, 0])], 0, ob)
    cell_state.save_state(st, cell_state.state_path(state_dir))
    assert collect_align.main(common + ["--out", str(out)]) == 0
    md = open_dataset(out).metadata["target"]
    assert np.allclose(md["T_R_h"], T_ref) and md["source"].startswith("state")
    assert "refined T~_R_h of the cell state file (auto)" in capsys.readouterr().out
    assert collect_align.main(common + ["--out", str(tmp_path / "taught"), "--target-from", "teach"]) == 0
    assert "WARNING: --target-from teach while the cell state holds a refined target" in capsys.readouterr().out
    st.set_refined(T_ref @ frames.translation(0.0, 0.001, 0.0), T_ref, [cell_state.GridPoint(0, 0, 0, 0.1, [0, 0, 0],
                                                                                             [0, 0, 0])], 0, ob)
    cell_state.save_state(st, cell_state.state_path(state_dir))
    assert collect_align.main(["--driver", "fake", "--quiet", "--samples", "3", "--state", str(state_dir),
                               "--out", str(out), "--resume"]) == 0
    assert f"WARNING: the target stored in {out} is 1.000 mm" in capsys.readouterr().out
    assert np.allclose(open_dataset(out).metadata["target"]["T_R_h"], T_ref)  # one meaning per set


def test_cli_target_from_the_cell_state_file(tmp_path):
    out, state_dir = str(tmp_path / "align"), tmp_path / "state"
    common = ["--driver", "fake", "--out", out, "--quiet", "--samples", "2", "--target-from", "state",
              "--state", str(state_dir)]
    with pytest.raises(SystemExit) as e:  # no state file: bad usage, nothing moved
        collect_align.main(common)
    assert e.value.code == 2
    T_ref = frames.translation(0.5, 0.01, 0.2) @ frames.rot_x(math.pi)
    st = cell_state.CellState(cell="fake")
    ob = cell_state.Obtained("test", {}, "fake", None, 0.0)
    st.set_taught(T_ref, ob)
    with pytest.raises(SystemExit) as e:  # taught but not refined
        cell_state.save_state(st, cell_state.state_path(state_dir))
        collect_align.main(common)
    assert e.value.code == 2
    st.set_refined(T_ref, T_ref, [cell_state.GridPoint(0, 0, 0, 0.1, [0, 0, 0], [0, 0, 0])], 0, ob)
    cell_state.save_state(st, cell_state.state_path(state_dir))
    assert collect_align.main(common) == 0
    ds = open_dataset(out)
    assert np.allclose(ds.metadata["target"]["T_R_h"], T_ref) and ds.metadata["target"]["source"].startswith("state")
    T0 = T_ref @ frames.grasp_offset(*draw_offset(0, 0, AlignCollectionParams()))
    assert np.allclose(ds.read("T_R_G")[0], T0, atol=1e-9)  # the fake arm reaches its targets exactly


# --- simulated cell -----------------------------------------------------------------------------------
class _ProbeStore(ZarrStore):
    """A ZarrStore that also measures, at each append (the part held, tactile read), the true grasp."""

    def __init__(self, path, spec, cell, T_G_p_target):
        super().__init__(path, spec, ALIGN, resume=False)
        self.cell, self.T_G_p_target, self.truth = cell, T_G_p_target, []

    def append(self, sample):
        sc = self.cell.scoring
        self.truth.append((frames.grasp_params(self.T_G_p_target @ frames.inv(sc.T_G_p())),
                           sc.slip_since_grasp_m()))
        return super().append(sample)


def test_sim_end_to_end_labels_match_the_true_grasp(tmp_path):
    from drivers.sim import make_sim_cell

    n, seed = 10, 11
    cell = make_sim_cell(seed=0, initial_grasp=SIM_TEACH_GRASP)  # as the CLI sets up the sim
    try:
        cell.arm.teach()  # the simulated operator seats the held part
        sc = cell.info["scenario"]
        T_G_p_target = cell.scoring.T_G_p()  # the grasp of the target pose
        T_true = sc.T_R_rec() @ sc.T_rec_p_seated() @ frames.inv(T_G_p_target)  # ground truth target
        store = _ProbeStore(tmp_path / "align", align_arrays(cell), cell, T_G_p_target)
        p = AlignCollectionParams(samples=n)
        root = collect_align.build_tree(cell, p, store=store, seed=seed, target=lambda: T_true,
                                        target_source="ground truth")
        cell.scoring.reset_peak()
        result = run(root, cell.clock, arm=cell.arm, max_ticks=3000 * n)
        store.close()
        assert result.succeeded, result
        peak = cell.scoring.peak_contact_force_n()
    finally:
        cell.close()
    ds = open_dataset(tmp_path / "align")
    assert len(ds) == n and ds.rejected == []
    x, z, b = ds.read("x_m"), ds.read("z_m"), ds.read("beta_rad")
    errs = []
    for i in range(n):
        assert int(ds.read("grasp_id")[i]) == i
        assert (x[i], z[i], b[i]) == draw_offset(seed, i, p)
        assert _in(x[i], p.x_range_m) and _in(z[i], p.z_range_m) and _in(b[i], p.beta_range_rad)
        (tx, tz, tb), _slip = store.truth[i]
        errs.append((abs(tx - x[i]), abs(tz - z[i]), abs(tb - b[i])))
    errs = np.array(errs)
    print(f"\nlabel error vs the true grasp over {n} samples: max |dx|={errs[:, 0].max() * 1e3:.3f} mm "
          f"|dz|={errs[:, 1].max() * 1e3:.3f} mm |dbeta|={errs[:, 2].max():.4f} rad; mean "
          f"{errs[:, 0].mean() * 1e3:.3f} / {errs[:, 1].mean() * 1e3:.3f} mm / {errs[:, 2].mean():.4f} rad; "
          f"peak contact force {peak:.1f} N; robot time {result.cell_time_s:.1f} s")
    assert errs[:, :2].max() <= LABEL_TOL_M and errs[:, 2].max() <= LABEL_TOL_RAD
    widths = ds.read("grasp_width_m")
    assert np.all((widths > 0.005) & (widths < 0.0075))  # closed on the 7 mm housing (minus the gel)
    tac = ds.read("tactile_rgb")
    assert tac.shape == (n, 240, 320, 3) and len({t.tobytes() for t in tac}) == n


def test_sim_resume_after_sigkill_loses_at_most_one_and_duplicates_none(tmp_path):
    out, n, seed = tmp_path / "align", 6, 4
    cmd = [sys.executable, str(REPO / "trees" / "collect_align.py"), "--samples", str(n), "--out", str(out),
           "--seed", str(seed), "--quiet"]
    # a kill 1.5 s into the next sample lands mid-sample
    before = kill_when_committed(cmd, out, 2, timeout_s=240, poll_s=0.2, then_s=1.5)
    assert 2 <= before < n
    done = resume(cmd, timeout_s=600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    ds = open_dataset(out)
    assert len(ds) == n and len(ds.attrs["resumes"]) == 1 and ds.attrs["resumes"][0]["committed"] == before
    ids = [int(v) for v in ds.read("grasp_id")]
    rejected = [r["record"]["index"] for r in ds.rejected]
    assert len(set(ids)) == n and not set(ids) & set(rejected)
    assert sorted(ids + rejected) == list(range(n + len(rejected)))  # none skipped, none duplicated
    p = AlignCollectionParams()
    for i, k in enumerate(ids):
        assert (ds.read("x_m")[i], ds.read("z_m")[i], ds.read("beta_rad")[i]) == draw_offset(seed, k, p)
    # every stored sample complete: a real tactile image, a pose, a finite wrench, a width
    tac = ds.read("tactile_rgb")
    assert all(t.std() > 1.0 for t in tac) and len({t.tobytes() for t in tac}) == n
    T = ds.read("T_R_G")
    assert np.allclose(T[:, 3, :], [0, 0, 0, 1]) and np.all(np.isfinite(ds.read("wrench_G")))
    assert np.all(ds.read("grasp_width_m") > 0.005)
