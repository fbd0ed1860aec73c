"""trees/evaluate.py: a random:3 run (stand-in policies, fake cell) writes a well-formed results file and report,
a set splits and merges, the parameters are execute_insert's. Stand-in numbers test the harness only (the files
mark them policy_results: false). The grasp sets: test_behaviours_grasp_sets.py; the report: test_recordings_report.py."""
import json

import pytest

from trees import evaluate


def test_bad_grasp_spec_is_usage_error():
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--grasps", "random:0", "--driver", "fake", "--policy", "standin"])
    assert e.value.code == 2


def test_no_checkpoints_exit_2(tmp_path, capsys):
    assert evaluate.main(["--grasps", "random:1", "--driver", "fake", "--checkpoints", str(tmp_path)]) == 2
    assert "pi_tac.pt" in capsys.readouterr().err


def test_random_3_writes_a_well_formed_results_file_and_report(tmp_path):
    out = tmp_path / "eval" / "results.json"
    rc = evaluate.main(["--grasps", "random:3", "--seed", "2", "--driver", "fake", "--policy", "standin", "--no-progress",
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


def test_start_and_limit_split_a_set_keeping_each_trials_index_and_grasp(tmp_path):
    runs = {}
    for name, extra in (("whole", []), ("a", ["--limit", "2"]), ("b", ["--start", "2"])):
        out = tmp_path / name / "results.json"
        assert evaluate.main(["--grasps", "random:4", "--seed", "3", "--driver", "fake", "--policy", "standin",
                        "--no-progress", "--out", str(out), *extra]) in (0, 1)
        runs[name] = json.loads(out.read_text())
    assert [t["index"] for t in runs["a"]["trials"]] == [0, 1]
    assert [t["index"] for t in runs["b"]["trials"]] == [2, 3] and runs["b"]["meta"]["trial_indices"] == [2, 3]
    split = runs["a"]["trials"] + runs["b"]["trials"]
    assert [(t["grasp"], t["seed"]) for t in split] == [(t["grasp"], t["seed"]) for t in runs["whole"]["trials"]]
    for bad in ("-1", "4"):
        assert evaluate.main(["--grasps", "random:4", "--driver", "fake", "--policy", "standin", "--start", bad,
                        "--out", str(tmp_path / "x.json")]) == 2
    md = (tmp_path / "b" / "results.md").read_text()
    rows = [ln for ln in md.split("## Trials")[1].splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [int(r.split("|")[1]) for r in rows] == [2, 3]  # the trials' own indices


def test_merge_joins_the_parts_of_a_split_set_in_index_order(tmp_path):
    parts = {}
    for name, extra in (("whole", []), ("a", ["--limit", "2"]), ("b", ["--start", "2"])):
        out = tmp_path / name / "results.json"
        evaluate.main(["--grasps", "random:4", "--seed", "3", "--driver", "fake", "--policy", "standin", "--no-progress",
                 "--out", str(out), *extra])
        parts[name] = out
    merged = tmp_path / "merged.json"
    # part b as its results.json, part a as the jsonl an interrupted run leaves
    assert evaluate.main(["--merge", str(merged), str(parts["b"]), str(parts["a"].with_suffix(".trials.jsonl"))]) == 0
    m, whole = json.loads(merged.read_text()), json.loads(parts["whole"].read_text())
    assert [t["index"] for t in m["trials"]] == [0, 1, 2, 3]
    assert [t["grasp"] for t in m["trials"]] == [t["grasp"] for t in whole["trials"]]
    assert m["summary"]["trials"] == 4 and m["summary"]["successes"] == whole["summary"]["successes"]
    assert evaluate.main(["--merge", str(tmp_path / "dup.json"), str(parts["a"]), str(parts["a"])]) == 2


def test_a_pi_vis_trained_on_another_camera_size_is_a_usage_error_before_anything_runs(tmp_path, capsys):
    pytest.importorskip("torch")
    from trees import _policies

    if not _policies.has_checkpoints():
        pytest.skip("no shipped checkpoints")
    h, w, _ = _policies.load_policies()[1].policy.image_shape
    out = tmp_path / "r.json"
    assert evaluate.main(["--grasps", "random:1", "--sim-camera-px", "64,48", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"trained on {w}x{h} px camera images" in err and f"--sim-camera-px {w},{h}" in err and not out.exists()


def test_paper45_report_shows_the_grid_with_the_trials_not_run(tmp_path):
    out = tmp_path / "results.json"
    assert evaluate.main(["--grasps", "paper45", "--limit", "2", "--driver", "fake", "--policy", "standin",
                          "--no-progress", "--out", str(out)]) in (0, 1)
    md = out.with_suffix(".md").read_text()
    grid = md.split("## Success grid")[1].split("##")[0]
    rows = [ln for ln in grid.splitlines() if ln.startswith("| -0.1571")]
    assert len(rows) == 1 and rows[0].count("-") >= 7 and rows[0].count("S") + rows[0].count("F") == 2
    assert (tmp_path / "evaluate.log").exists()


def test_evaluate_takes_the_parameters_of_execute_insert(tmp_path, capsys):
    from trees import execute_insert

    with pytest.raises(SystemExit):
        execute_insert.main(["--horizon", "9", "--print-params"])
    f = tmp_path / "p.toml"
    f.write_text(capsys.readouterr().out)
    with pytest.raises(SystemExit) as e:
        evaluate.main(["--params", str(f), "--print-params"])
    assert e.value.code == 0 and "horizon = 9" in capsys.readouterr().out
