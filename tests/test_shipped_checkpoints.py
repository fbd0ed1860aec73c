"""The shipped checkpoints (models/checkpoints/): they load, match their manifest, and pi_tac's error on a
fresh simulated alignment set (a collection seed not used for training) stays within the manifest's
held-out figures with a margin, once the shift of the fresh set's labels (within the clearance) is removed."""
from __future__ import annotations

import json
import shutil

import pytest

from models import ship
from models.checkpoint import load_checkpoint
from trees import _policies

CK = _policies.DEFAULT_CHECKPOINT_DIR
#: The issue's size limit per shipped checkpoint.
MAX_BYTES = 10 * 1024 * 1024
#: Fresh samples for the error check, their collection seed (training used other seeds: see the manifest),
#: and the margin on the manifest's held-out mean absolute error: with 12 samples the mean of an absolute
#: error has a relative standard error of about 0.25, so 2x is about four of them.
FRESH_SAMPLES = 12
FRESH_SEED = 9001
MARGIN = 2.0


def manifest() -> dict:
    return json.loads((CK / ship.MANIFEST).read_text())


def test_the_checkpoints_are_shipped_and_match_their_manifest():
    tac, vis = _policies.checkpoint_paths()  # NoCheckpoints (a failure) when missing
    m = manifest()
    for path, kind in ((tac, "tac"), (vis, "vis")):
        entry = m["checkpoints"][path.name]
        assert path.stat().st_size <= MAX_BYTES
        assert ship.sha256(path) == entry["sha256"], f"{path} differs from its manifest entry"
        _, meta = load_checkpoint(path, kind)
        assert meta["dataset"]["id"] == entry["dataset"]["id"] and meta["steps"] == entry["steps"]
    assert m["commands"], "the manifest must record the commands that made the checkpoints"
    assert (CK / ship.CELL_STATE).is_file()


def test_pi_tac_error_on_a_fresh_sim_set_is_within_the_manifest(tmp_path):
    pytest.importorskip("pybullet")
    from drivers.sim.scenario import Scenario
    from models.evaluate import evaluate_checkpoint
    from trees import collect_align

    m = manifest()
    tac = m["checkpoints"]["pi_tac.pt"]
    assert FRESH_SEED not in (tac["dataset"].get("seeds") or {}).values()
    state = tmp_path / "state"
    state.mkdir()
    shutil.copyfile(CK / ship.CELL_STATE, state / "cell_state.json")
    data = tmp_path / "align_fresh"
    rc = collect_align.main(["--samples", str(FRESH_SAMPLES), "--seed", str(FRESH_SEED), "--out", str(data),
                             "--target-from", "state", "--state", str(state), "--quiet",
                             "--sim-initial-grasp", "0", "0", "0"])
    assert rc == 0
    report = evaluate_checkpoint(CK / "pi_tac.pt", data)
    assert report["n_samples"] == FRESH_SAMPLES
    print()
    # A fresh collection seats the part anew: it may sit elsewhere in the receptacle's clearance than during
    # the training collection, which shifts all its x labels alike (seed 9001: -0.12 mm, for the shipped
    # checkpoint and for the one before it). So the scatter is held to the manifest, and the shift to the
    # clearance along x; along z (the part rests on the bottom) and beta there is no such slack.
    slack = {"x_mm": 1e3 * Scenario().clearance_per_side_m[0]}
    for key, shipped in tac["evaluation_held_out_grasps"].items():
        fresh, bias = report["overall_bias_removed"][key]["mean"], report["bias"][key]
        print(f"pi_tac {key}: fresh mean abs error {report['overall'][key]['mean']:.4f} (shift {bias:+.4f}, "
              f"{fresh:.4f} without it), manifest (held-out grasps) {shipped['mean']:.4f}")
        assert fresh <= MARGIN * shipped["mean"], f"{key}: {fresh:.4f} > {MARGIN} x {shipped['mean']:.4f}"
        bound = slack.get(key, MARGIN * shipped["mean"])
        assert abs(bias) <= bound, f"{key}: shift {bias:+.4f} beyond {bound:.4f}"
