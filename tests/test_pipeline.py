"""trees/pipeline.py: the smoke scale end to end (issue 25 item 0), and how a rerun resumes, replaces or records
an interrupted step (the steps replaced by a recorder)."""
import json
import time

import pytest

from trees import pipeline


def test_the_smoke_pipeline_runs_end_to_end(tmp_path):
    """Every step of `python trees/pipeline.py --scale smoke` (about 3 minutes on a 2-core CPU): it stopped at
    train_vis, whose split of the insertion set's 2 grasps left none to validate on."""
    out = tmp_path / "smoke"
    t0 = time.perf_counter()
    assert pipeline.main(["--scale", "smoke", "--out", str(out)]) == 0
    wall = time.perf_counter() - t0
    m = json.loads((out / "pipeline.json").read_text())
    assert [m["steps"][s]["status"] for s in pipeline.STEPS] == ["done"] * len(pipeline.STEPS)
    results = json.loads((out / "eval" / "results.json").read_text())
    assert results["summary"]["trials"] == 2 and results["meta"]["status"] == "complete"
    for kind in ("tac", "vis"):
        meta = json.loads((out / "checkpoints" / f"pi_{kind}.eval.json").read_text())
        assert meta  # trained, evaluated on its held-out grasps
    print(f"smoke pipeline: {wall:.0f} s wall")


class Recorder:
    """Stands in for the steps' processes: records each command, makes its artefact, exits as told."""

    def __init__(self, out, rcs=None):
        self.out, self.rcs, self.cmds = out, dict(rcs or {}), []

    def __call__(self, cmd, log):
        self.cmds.append(cmd)
        name = next(s for s in pipeline.STEPS if self._is(cmd, s))
        artefact = pipeline.plan("smoke", self.out, 0, (0.0, 0.0, 0.0))[name][1]
        if artefact.suffix:
            artefact.parent.mkdir(parents=True, exist_ok=True)
            artefact.write_text("{}")
        else:
            artefact.mkdir(parents=True, exist_ok=True)
            (artefact / "zarr.json").write_text("{}")
        return self.rcs.pop(name, 0), None

    @staticmethod
    def _is(cmd, step):
        text = " ".join(cmd)
        return {"calibrate": "ensure_sim_state", "collect_align": "collect_align.py",
                "collect_insert": "collect_insert.py", "train_tac": "train.py tac", "train_vis": "train.py vis",
                "evaluate": "evaluate.py"}[step] in text

    def step_cmd(self, step):
        return next(c for c in self.cmds if self._is(c, step))


@pytest.mark.parametrize("rc, sig", [(130, "SIGINT"), (143, "SIGTERM")])
def test_an_interrupted_step_is_recorded_as_such_and_the_rerun_resumes_it(tmp_path, monkeypatch, rc, sig):
    out = tmp_path / "p"
    rec = Recorder(out, {"collect_insert": rc})
    monkeypatch.setattr(pipeline, "run_step", rec)
    assert pipeline.main(["--scale", "smoke", "--out", str(out)]) == rc
    m = json.loads((out / "pipeline.json").read_text())
    assert m["steps"]["collect_insert"]["status"] == "interrupted" and "train_tac" not in m["steps"]
    rec.cmds.clear()
    assert pipeline.main(["--scale", "smoke", "--out", str(out)]) == 0
    assert rec.step_cmd("collect_insert")[-1] == "--resume" and not any("collect_align.py" in " ".join(c)
                                                                        for c in rec.cmds)


def test_evaluate_is_resumed_when_unfinished_and_replaced_when_rerun(tmp_path, monkeypatch):
    """An interrupted evaluation continues with --resume; --from evaluate replaces it (--overwrite): its own check
    refuses an existing --out otherwise."""
    out = tmp_path / "p"
    rec = Recorder(out, {"evaluate": 143})
    monkeypatch.setattr(pipeline, "run_step", rec)
    assert pipeline.main(["--scale", "smoke", "--out", str(out)]) == 143
    assert "--resume" not in rec.step_cmd("evaluate") and "--overwrite" not in rec.step_cmd("evaluate")
    rec.cmds.clear()
    assert pipeline.main(["--scale", "smoke", "--out", str(out)]) == 0
    assert len(rec.cmds) == 1 and rec.step_cmd("evaluate")[-1] == "--resume"
    rec.cmds.clear()
    assert pipeline.main(["--scale", "smoke", "--out", str(out), "--from", "evaluate"]) == 0
    assert rec.step_cmd("evaluate")[-1] == "--overwrite"
    rec.cmds.clear()
    (out / "align" / "stale").write_text("")
    assert pipeline.main(["--scale", "smoke", "--out", str(out), "--only", "collect_align"]) == 0
    assert "--resume" not in rec.step_cmd("collect_align") and not (out / "align" / "stale").exists()  # replaced


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("")
    with pytest.raises(SystemExit) as e:
        pipeline.main(["--scale", "smoke", "--out", str(f)])
    assert e.value.code == 2 and str(f) in capsys.readouterr().err
