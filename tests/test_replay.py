"""trees/replay.py on run records of execute_insert: the timeline and its node filter, the plots, and --rerun-sim
finding no divergence on the same run and the right tick when a parameter changed; one recorded insertion on the
sim, with its ground truth apart and a rerun that agrees tick for tick."""
import shutil

import pytest
import zarr

from recordings.run_reader import open_run
from trees import _policies, execute_insert, replay

FAKE = ["--driver", "fake", "--policy", "standin", "--seed", "5", "--grasp", "0,0,0"]
PNG_MAGIC = b"\x89PNG"


@pytest.fixture
def fake_run(tmp_path):
    path = tmp_path / "run"
    assert execute_insert.main([*FAKE, "--run-record", str(path)]) == 0
    return path


def test_the_timeline_has_one_line_per_node_change_and_filters_by_node(fake_run, capsys):
    log = open_run(fake_run)
    lines = replay.timeline(log)
    assert len(lines) == sum(len(c) for c in log.changes())
    assert lines[0].split()[0] == "1" and "ExecuteInsert: RUNNING" in " ".join(lines[:10])
    only = replay.timeline(log, "L13 Terminate?")
    assert only and all("L13 Terminate?" in line for line in only)
    assert "terminate (seating_force)" in only[-1]
    assert replay.main([str(fake_run), "--node", "L13 Terminate?", "--plots", str(fake_run.parent / "p")]) == 0
    out = capsys.readouterr().out
    assert "finished, tree SUCCESS" in out and "L12 MeasureFz" not in out


def test_the_plots_are_written_as_png(fake_run):
    assert replay.main([str(fake_run)]) == 0
    for name in ("wrench.png", "pose.png", "fz_depth.png"):
        assert (fake_run / "plots" / name).read_bytes()[:4] == PNG_MAGIC


def test_rerun_sim_reports_no_divergence_for_the_same_run(fake_run, capsys):
    assert replay.main([str(fake_run), "--rerun-sim"]) == 0
    assert "no divergence" in capsys.readouterr().out


def test_rerun_sim_reports_the_first_tick_at_which_a_changed_parameter_shows(fake_run, tmp_path, capsys):
    changed = tmp_path / "changed"
    assert execute_insert.main([*FAKE, "--d-z-m", "0.001", "--run-record", str(changed)]) == 0
    a, b = open_run(fake_run).changes(), open_run(changed).changes()
    expected = next(i for i, (x, y) in enumerate(zip(a, b), start=1)
                    if sorted((c.path, c.status) for c in x) != sorted((c.path, c.status) for c in y))
    assert replay.main([str(fake_run), "--rerun-sim", "--", "--d-z-m", "0.001"]) == 1
    out = capsys.readouterr().out
    assert f"first divergence at tick {expected} " in out and "L11 Descend(d_z)" in out


def test_rerun_sim_says_what_it_does_not_support(fake_run, tmp_path, capsys):
    from drivers.fake import make_fake_cell
    from recordings.run_record import RunRecorder

    RunRecorder(tmp_path / "other", make_fake_cell(), {"procedure": "find_zmin", "argv": None}).close()
    assert replay.main([str(tmp_path / "other"), "--rerun-sim"]) == 2
    assert "not supported for find_zmin" in capsys.readouterr().err
    assert replay.main([str(tmp_path / "nothing")]) == 2


def test_an_insertion_on_the_sim_is_recorded_with_its_ground_truth_and_reruns_identically(tmp_path, capsys):
    pytest.importorskip("pybullet")
    from models import ship

    state = tmp_path / "state"
    state.mkdir()
    shutil.copyfile(_policies.DEFAULT_CHECKPOINT_DIR / ship.CELL_STATE, state / "cell_state.json")
    run = tmp_path / "run"
    assert execute_insert.main(["--seed", "5", "--state", str(state), "--run-record", str(run)]) == 0
    log = open_run(run)
    assert log.ended_cleanly and log.metadata["driver"] == "sim"
    assert log.ground_truth("depth_m")[-1] > log.ground_truth("depth_m")[0]
    assert log.ground_truth("lateral_error_m").shape == (log.n_ticks,)
    assert zarr.open_group(run, mode="r")["ground_truth"].attrs["at_end"]["seated"] is True
    assert log.attrs["summary"]["success"] is True
    peak = log.ticks("peak_force_n")
    assert peak[-1] >= abs(log.ticks("wrench_G")[:, 2]).max() - 1e-9  # the sim's peak over every control cycle
    assert {q["policy"] for q in log.queries()} == {"pi_tac", "pi_vis"}
    capsys.readouterr()
    assert replay.main([str(run), "--rerun-sim"]) == 0
    assert "no divergence" in capsys.readouterr().out
