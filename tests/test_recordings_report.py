"""The evaluation report (recordings/report.py): the summary, pi_vis's error by where the tree used it, the
success grid of a grid set."""
import pytest

from recordings.report import pi_vis_error, summarise, summary_line, write_report


def trial(index, success, grasp=(0.0, -4.0, 0.0), **kw):
    t = {"index": index, "success": success, "paper_criterion": success,
         "grasp": dict(zip(("x_mm", "z_mm", "beta_rad"), grasp)), "predicted_grasp": None, "tactile_error": None, "depth_mm": None, "lateral_error_mm": None, "iterations": 0,
         "peak_force_n": 10.0 + index, "peak_force_outside_seating_check_n": 5.0, "slip_mm": None, "wall_s": 1.0 + index,
         "robot_s": 2.0, "failure_reason": None if success else "L8: guard tripped"}
    t.update(kw)
    return t


def test_pi_vis_error_is_grouped_by_where_the_tree_used_it():
    def q(h, e):
        return {"height_mm": h, "error_mm": e}

    trials = [{"z_min_mm": 12.0, "pi_vis_queries": [q(24.0, 0.6), q(22.5, 0.4), q(11.0, 0.2)]},
              {"z_min_mm": 12.0, "pi_vis_queries": [q(24.0, 0.8), q(12.0, 0.3)]},
              {"z_min_mm": 12.0, "pi_vis_queries": []}]
    e = pi_vis_error(trials)
    assert e["first_query"]["n"] == 2 and e["first_query"]["mean"] == pytest.approx(0.7)
    assert e["above_z_min"]["n"] == 2 and e["above_z_min"]["mean"] == pytest.approx(0.35)
    assert e["below_z_min"] == {"n": 1, "mean": pytest.approx(0.2), "median": pytest.approx(0.2)}
    assert pi_vis_error([])["first_query"] == {"n": 0, "mean": None, "median": None}


def test_summary_counts_and_extremes():
    trials = [trial(0, True, tactile_error={"x_mm": -0.2, "z_mm": 0.4, "beta_rad": 0.01}), trial(1, False)]
    s = summarise(trials, policy_results=False)
    assert s["trials"] == 2 and s["successes"] == 1 and s["paper_criterion_successes"] == 1
    assert s["tactile_error_mean"] == {"x_mm": pytest.approx(0.2), "z_mm": pytest.approx(0.4),
                                       "beta_rad": pytest.approx(0.01)}
    assert s["peak_force_n_max"] == 11.0 and s["median_wall_s"] == 1.5 and s["slip_mm_max"] is None
    assert summary_line(s).startswith("1/2 inserted (paper criterion 1/2); median wall 1.50 s")


def test_the_success_grid_shows_only_a_grid_set(tmp_path):
    trials = [trial(0, True, grasp=(-3.0, -6.0, -0.1)), trial(1, False, grasp=(3.0, -2.0, 0.1))]
    results = {"summary": summarise(trials, policy_results=True), "trials": trials,
               "meta": {"grasps": "paper45", "command": "x", "policy": "p", "driver": "fake", "target_noise_mm": 0.0,
                        "seed": 0, "utc": "now"}}
    md = tmp_path / "r.md"
    grid = ((-0.1, 0.1), (-0.003, 0.003), (-0.006, -0.002))
    files = write_report(md, results, {0: [(0.0, 1.0, 1.0)]}, success_grid=grid)
    text = md.read_text()
    assert "| -0.1000 | S | - | - | - |" in text and "| +0.1000 | - | - | - | F |" in text
    assert files == [md, tmp_path / "r_slowest_wrench.png"] and "DRY RUN" not in text
    write_report(md, results, {})
    assert "Only for `--grasps paper45`" in md.read_text()


def _results(approach, noise_mm, grasps="paper45", n=45, successes=21):
    trials = [trial(i, i < successes) for i in range(n)]
    meta = {"grasps": grasps, "command": "x", "policy": "p", "driver": "sim", "target_noise_mm": noise_mm, "seed": 5,
            "utc": "now"}
    if approach is not None:
        meta["approach"] = approach
    return {"summary": summarise(trials, policy_results=True), "trials": trials, "meta": meta}


def test_the_report_names_the_approach_and_sets_it_beside_the_papers_table_iv(tmp_path):
    md = tmp_path / "r.md"
    write_report(md, _results("tactile-only", 1.0, successes=19), {})
    text = md.read_text()
    assert "Approach: `tactile-only` (Tactile Only)" in text
    assert "| Success/Total | Tactile Only | Vision Only (No Rot) | Tactile + Vision (No Rot) |" in text
    assert "| Paper (Table IV) | 21/45 | 8/45 (11/45 with all data) | 40/45 |" in text
    assert "| This run (`tactile-only`) | 19/45 | - | - |" in text
    assert "| Algorithms | Tactile Only (this run) |" in text
    write_report(md, _results("combined", 1.0, successes=40), {})
    assert "| This run (`combined`) | - | - | 40/45 |" in md.read_text()
    # Algorithm 1 in the table's setting: its own column beside the paper's three; a file without an approach is it
    for approach in ("algorithm1", None):
        write_report(md, _results(approach, 1.0, successes=17), {})
        text = md.read_text()
        assert "| This run (`algorithm1`) | - | - | - | 17/45 |" in text and "Algorithm 1 (not in Table IV)" in text
        assert "Approach: `algorithm1` (Algorithm 1)" in text and "| Algorithms | Proposed Approach (this run) |" in text
    # another setting: no table, but a Table IV approach says what the paper's figure was measured on
    write_report(md, _results("vision-only", 0.0), {})
    text = md.read_text()
    assert "## Table IV form" not in text and "gives Vision Only (No Rot) 8/45 (11/45 with all data)" in text
    write_report(md, _results("algorithm1", 0.0), {})
    assert "Table IV" not in md.read_text()
    assert summary_line(_results(None, 0.0)["summary"], "tactile-only").startswith("tactile-only: 21/45 inserted")
