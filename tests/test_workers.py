"""trees/_workers.py and `trees/evaluate.py --workers N`: the refusals before anything runs (no Ray, --gui, an
address without workers), the same trial records on 2 Ray workers as in one process, and a signal that stops
every worker and keeps the finished trials. The Ray cases need the [scale] extra and skip without it."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from trees import _workers, evaluate

FAKE = ["--driver", "fake", "--policy", "standin", "--no-progress"]
REPO = Path(__file__).resolve().parents[1]


def _without_wall_time(trials: list) -> list:
    return [{k: v for k, v in t.items() if k != "wall_s"} for t in trials]


def test_workers_without_ray_exit_2_with_the_install_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    out = tmp_path / "r.json"
    assert evaluate.main(FAKE + ["--grasps", "random:2", "--out", str(out), "--workers", "2"]) == 2
    err = capsys.readouterr().err
    assert _workers.INSTALL_SCALE in err and "--workers 2" in err and not out.exists()


@pytest.mark.parametrize("extra, says", [(["--ray-address", "auto"], "--ray-address auto: give --workers"),
                                         (["--workers", "2", "--gui"], "--gui shows one cell")])
def test_worker_options_that_cannot_run_exit_2_before_anything_runs(tmp_path, capsys, extra, says):
    out = tmp_path / "r.json"
    assert evaluate.main(FAKE + ["--grasps", "random:2", "--out", str(out), *extra]) == 2
    assert says in capsys.readouterr().err and not out.exists()


def test_in_process_pool_runs_the_jobs_in_order_and_says_which_is_in_flight():
    """A job that raises (an interruption) is in flight; one whose result the caller holds stays listed until the
    caller asks for the next (an interruption while it stores the result must not lose the job)."""
    def run(job):
        if job == 2:
            raise KeyboardInterrupt
        return job * 10

    pool = _workers.InProcess(lambda: run)
    seen = []
    with pytest.raises(KeyboardInterrupt):
        for job, result in pool.map([3, 1, 2, 4]):
            seen.append((job, result, list(pool.in_flight)))
    assert seen == [(3, 30, [3]), (1, 10, [1])] and pool.in_flight == [2]


def _tenfold():
    return lambda job: job * 10


def test_ray_pool_keeps_a_job_in_flight_until_the_caller_asks_for_the_next():
    """The job whose result was just handed over is still listed (the caller has not stored it yet), and so is the
    one started in its worker's place: at the first result of three jobs on two workers, all three."""
    pytest.importorskip("ray")
    pool = _workers.RayPool(_tenfold, 2)
    try:
        seen = [(job, result, sorted(pool.in_flight)) for job, result in pool.map([1, 2, 3])]
    finally:
        pool.close()
    assert sorted((j, r) for j, r, _ in seen) == [(1, 10), (2, 20), (3, 30)] and pool.in_flight == []
    assert seen[0][2] == [1, 2, 3] and all(j in listed for j, _, listed in seen)


def test_two_ray_workers_give_the_trial_records_of_one_process(tmp_path):
    pytest.importorskip("ray")
    run = FAKE + ["--grasps", "random:6", "--seed", "3"]
    assert evaluate.main(run + ["--out", str(tmp_path / "w1.json")]) in (0, 1)
    assert evaluate.main(run + ["--out", str(tmp_path / "w2.json"), "--workers", "2"]) in (0, 1)
    one, two = (json.loads((tmp_path / f).read_text()) for f in ("w1.json", "w2.json"))
    assert [t["index"] for t in two["trials"]] == list(range(6))  # in trial order, whatever order they ended in
    assert _without_wall_time(two["trials"]) == _without_wall_time(one["trials"])
    assert two["summary"]["successes"] == one["summary"]["successes"] and two["meta"]["status"] == "complete"


@pytest.mark.parametrize("sig, code", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_signal_stops_every_worker_and_keeps_the_finished_trials(tmp_path, sig, code):
    pytest.importorskip("ray")
    out = tmp_path / "results.json"
    jsonl = out.with_suffix(".trials.jsonl")
    proc = subprocess.Popen([sys.executable, "trees/evaluate.py", *FAKE, "--grasps", "random:20000", "--out", str(out),
                             "--workers", "2"], cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 180
        while (not jsonl.exists() or len(jsonl.read_text().splitlines()) < 5) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stdout.read().decode()[-2000:]
            time.sleep(0.05)
        proc.send_signal(getattr(signal, sig))
        rc = proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
    text = proc.stdout.read().decode()
    assert rc == code, text[-2000:]
    d = json.loads(out.read_text())
    stop = d["meta"]["interrupted"]
    assert d["meta"]["status"] == "interrupted" and stop["signal"] == sig
    kept = [t["index"] for t in d["trials"]]
    assert 5 <= len(kept) < 20000 and sorted(kept) == kept
    assert sorted(kept) == sorted(json.loads(ln)["index"] for ln in jsonl.read_text().splitlines())
    assert not set(stop["trials_in_flight"]) & set(kept) and "Traceback" not in text


def test_a_ray_cluster_that_is_not_there_exits_2_before_a_results_file_is_written(tmp_path, capsys, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "r.json"
    assert evaluate.main(FAKE + ["--grasps", "random:2", "--out", str(out), "--workers", "2",
                                 "--ray-address", "auto"]) == 2
    assert "Ray could not start at --ray-address auto" in capsys.readouterr().err
    assert sorted(f.name for f in tmp_path.iterdir()) == ["evaluate.log"]  # the run's log, no results


def test_a_signal_while_ray_is_still_starting_ends_the_run(tmp_path):
    """An address that does not answer keeps Ray's start retrying: SIGTERM then ends the run (143), and no file
    is written."""
    pytest.importorskip("ray")
    out = tmp_path / "r.json"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    proc = subprocess.Popen([sys.executable, "trees/evaluate.py", *FAKE, "--grasps", "random:2", "--out", str(out),
                             "--workers", "2", "--ray-address", "127.0.0.1:1"], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        seen = ""
        for line in proc.stdout:  # the policies are loaded: the run waits for Ray now
            seen += line
            if "DRY RUN" in line:
                break
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 143, seen + proc.stdout.read()[-2000:]
    assert not out.exists() and not out.with_suffix(".trials.jsonl").exists()
