"""trees/evaluate.py: the grasp sets, and a random:3 run (stand-in policies, fake cell) writes a well-formed
results file and report. Stand-in numbers test the harness only (the files mark them policy_results: false)."""
import json
import math

import pytest

from trees import evaluate as ev


def test_paper45_is_the_papers_grid():
    g = ev.paper45()
    assert len(g) == 45 and len(set(g)) == 45
    assert sorted({b for _, _, b in g}) == pytest.approx([-math.pi / 20, -math.pi / 40, 0.0, math.pi / 40, math.pi / 20])
    assert sorted({x for x, _, _ in g}) == pytest.approx([-0.003, 0.0, 0.003])
    assert sorted({z for _, z, _ in g}) == pytest.approx([-0.006, -0.004, -0.002])


def test_random_grasps_are_seeded_and_within_the_training_ranges():
    a, _ = ev.random_grasps(20, 7)
    b, _ = ev.random_grasps(20, 7)
    assert a == b and ev.random_grasps(20, 8)[0] != a
    (xr, zr, br) = ev.training_ranges()
    for x, z, beta in a:
        assert xr[0] <= x <= xr[1] and zr[0] <= z <= zr[1] and br[0] <= beta <= br[1]
    cut, note = ev.random_grasps(50, 1, teach_grasp=(0.0, -0.005, 0.0))  # taught 5 mm up: z cut to >= -7 mm
    assert note and min(z for _, z, _ in cut) >= -0.007 - 1e-12


def test_bad_grasp_spec_is_usage_error():
    with pytest.raises(SystemExit) as e:
        ev.main(["--grasps", "random:0", "--driver", "fake", "--policy", "standin"])
    assert e.value.code == 2


def test_no_checkpoints_exit_2(tmp_path, capsys):
    assert ev.main(["--grasps", "random:1", "--driver", "fake", "--checkpoints", str(tmp_path)]) == 2
    assert "pi_tac.pt" in capsys.readouterr().err


def test_random_3_writes_a_well_formed_results_file_and_report(tmp_path):
    out = tmp_path / "eval" / "results.json"
    rc = ev.main(["--grasps", "random:3", "--seed", "2", "--driver", "fake", "--policy", "standin", "--no-progress",
                  "--out", str(out)])
    assert rc in (0, 1)
    d = json.loads(out.read_text())
    s = d["summary"]
    for k in ("trials", "successes", "paper_criterion_successes", "tactile_error_mean", "peak_force_n_max",
              "median_wall_s", "median_robot_s"):
        assert k in s, k
    assert set(s["tactile_error_mean"]) == {"x_mm", "z_mm", "beta_rad"}
    assert s["trials"] == 3 and len(d["trials"]) == 3 and s["policy_results"] is False
    # each trial was also written as it finished (an interrupted run keeps them)
    lines = out.with_suffix(".trials.jsonl").read_text().splitlines()
    assert [json.loads(ln)["index"] for ln in lines] == [0, 1, 2]
    for t in d["trials"]:
        for k in ("grasp", "predicted_grasp", "success", "paper_criterion", "depth_mm", "lateral_error_mm", "iterations",
                  "peak_force_n", "wall_s", "robot_s", "failure_reason"):
            assert k in t, k
        assert set(t["grasp"]) == {"x_mm", "z_mm", "beta_rad"}
    md = out.with_suffix(".md").read_text()
    assert "DRY RUN" in md and "Success/Total" in md
    rows = [ln for ln in md.split("## Trials")[1].splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert len(rows) == 3
    for png in ("results_tactile_errors.png", "results_slowest_wrench.png"):
        f = out.parent / png
        assert f.exists() and f.read_bytes()[:4] == b"\x89PNG" and png in md


def test_pipeline_plan_names_every_step_and_artefact(tmp_path, capsys):
    from trees import pipeline

    assert pipeline.main(["--scale", "smoke", "--out", str(tmp_path / "p"), "--dry-run"]) == 0
    text = capsys.readouterr().out
    for step in pipeline.STEPS:
        assert f"[{step}] $ " in text
    assert "collect_align.py --samples 16" in text and "evaluate.py --grasps random:2" in text
    assert not (tmp_path / "p" / "pipeline.json").exists()


def test_pi_vis_error_is_grouped_by_where_the_tree_used_it():
    def q(h, e):
        return {"height_mm": h, "error_mm": e}

    trials = [{"z_min_mm": 12.0, "pi_vis_queries": [q(24.0, 0.6), q(22.5, 0.4), q(11.0, 0.2)]},
              {"z_min_mm": 12.0, "pi_vis_queries": [q(24.0, 0.8), q(12.0, 0.3)]},
              {"z_min_mm": 12.0, "pi_vis_queries": []}]
    e = ev.pi_vis_error(trials)
    assert e["first_query"]["n"] == 2 and e["first_query"]["mean"] == pytest.approx(0.7)
    assert e["above_z_min"]["n"] == 2 and e["above_z_min"]["mean"] == pytest.approx(0.35)
    assert e["below_z_min"] == {"n": 1, "mean": pytest.approx(0.2), "median": pytest.approx(0.2)}
    assert ev.pi_vis_error([])["first_query"] == {"n": 0, "mean": None, "median": None}


def test_start_and_limit_split_a_set_keeping_each_trials_index_and_grasp(tmp_path):
    runs = {}
    for name, extra in (("whole", []), ("a", ["--limit", "2"]), ("b", ["--start", "2"])):
        out = tmp_path / name / "results.json"
        assert ev.main(["--grasps", "random:4", "--seed", "3", "--driver", "fake", "--policy", "standin",
                        "--no-progress", "--out", str(out), *extra]) in (0, 1)
        runs[name] = json.loads(out.read_text())
    assert [t["index"] for t in runs["a"]["trials"]] == [0, 1]
    assert [t["index"] for t in runs["b"]["trials"]] == [2, 3] and runs["b"]["meta"]["trial_indices"] == [2, 3]
    split = runs["a"]["trials"] + runs["b"]["trials"]
    assert [(t["grasp"], t["seed"]) for t in split] == [(t["grasp"], t["seed"]) for t in runs["whole"]["trials"]]
    for bad in ("-1", "4"):
        assert ev.main(["--grasps", "random:4", "--driver", "fake", "--policy", "standin", "--start", bad,
                        "--out", str(tmp_path / "x.json")]) == 2
    md = (tmp_path / "b" / "results.md").read_text()
    rows = [ln for ln in md.split("## Trials")[1].splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [int(r.split("|")[1]) for r in rows] == [2, 3]  # the trials' own indices


def test_merge_joins_the_parts_of_a_split_set_in_index_order(tmp_path):
    parts = {}
    for name, extra in (("whole", []), ("a", ["--limit", "2"]), ("b", ["--start", "2"])):
        out = tmp_path / name / "results.json"
        ev.main(["--grasps", "random:4", "--seed", "3", "--driver", "fake", "--policy", "standin", "--no-progress",
                 "--out", str(out), *extra])
        parts[name] = out
    merged = tmp_path / "merged.json"
    # part b as its results.json, part a as the jsonl an interrupted run leaves
    assert ev.main(["--merge", str(merged), str(parts["b"]), str(parts["a"].with_suffix(".trials.jsonl"))]) == 0
    m, whole = json.loads(merged.read_text()), json.loads(parts["whole"].read_text())
    assert [t["index"] for t in m["trials"]] == [0, 1, 2, 3]
    assert [t["grasp"] for t in m["trials"]] == [t["grasp"] for t in whole["trials"]]
    assert m["summary"]["trials"] == 4 and m["summary"]["successes"] == whole["summary"]["successes"]
    assert ev.main(["--merge", str(tmp_path / "dup.json"), str(parts["a"]), str(parts["a"])]) == 2


def test_a_pi_vis_trained_on_another_camera_size_is_a_usage_error_before_anything_runs(tmp_path, capsys):
    pytest.importorskip("torch")
    from trees import _policies

    if not _policies.has_checkpoints():
        pytest.skip("no shipped checkpoints")
    h, w, _ = _policies.load_policies()[1].policy.image_shape
    out = tmp_path / "r.json"
    assert ev.main(["--grasps", "random:1", "--sim-camera-px", "64,48", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"trained on {w}x{h} px camera images" in err and f"--sim-camera-px {w},{h}" in err and not out.exists()
