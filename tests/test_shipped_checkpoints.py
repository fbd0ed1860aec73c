"""The shipped checkpoints (models/checkpoints/): they load, match their manifest, and pi_tac's error on a
fresh simulated alignment set (a collection seed not used for training) stays within the manifest's
held-out figures with a margin (along x: its scatter, and its shift against the training set's labels)."""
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
#: The shift of this fresh set's x labels against the training collection's (mm), as measured with the shipped
#: pi_tac: the part sits elsewhere in the receptacle's 0.25 mm clearance (models/EXPERIMENTS.md, "The shipped pair").
FRESH_SHIFT_X_MM = -0.11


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


def test_the_receptacle_locator_is_shipped_and_matches_its_manifest():
    from models.locator import load_locator

    path, entry = CK / ship.LOCATOR, manifest()["checkpoints"][ship.LOCATOR]
    assert ship.sha256(path) == entry["sha256"], f"{path} differs from its manifest entry"
    loc = load_locator(path)
    assert loc.meta["dataset"]["dataset_id"] == entry["dataset"]["dataset_id"] and loc.degree == entry["degree"]
    # its labels are relative to the target of the shipped cell state
    assert entry["dataset"]["collection_target_vs_shipped_state"]["mm"] <= ship.STATE_TOLERANCE_M * 1e3


def test_the_td3_policy_is_shipped_and_matches_its_manifest():
    from behaviours.td3_task import Td3TaskParams, task_from_dict
    from models.td3_policy import Td3Actor

    path, entry = CK / _policies.TD3_FILENAME, manifest()["checkpoints"][_policies.TD3_FILENAME]
    assert ship.sha256(path) == entry["sha256"], f"{path} differs from its manifest entry"
    actor = Td3Actor(path)
    assert actor.meta["steps"] == entry["steps"] and actor.meta["counts"] == entry["training_safety_counts"]
    assert task_from_dict(actor.meta["task"]) == Td3TaskParams()  # the default task: the command overrode none


def test_the_policies_run_with_the_threads_asked_for():
    """--policy-threads: each of several processes sharing the cores asks for 1 (models.inference.DEFAULT_THREADS
    otherwise)."""
    import torch

    from models.inference import DEFAULT_THREADS

    before = torch.get_num_threads()
    try:
        _policies.load_policies(None, threads=1)
        assert torch.get_num_threads() == 1
        _policies.load_policies(None)
        assert torch.get_num_threads() == DEFAULT_THREADS
    finally:
        torch.set_num_threads(before)


def test_pi_tac_error_on_a_fresh_sim_set_is_within_the_manifest(tmp_path):
    pytest.importorskip("pybullet")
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
    for key, shipped in tac["evaluation_held_out_grasps"].items():
        total, bias = report["overall"][key]["mean"], report["bias"][key]
        scatter = report["overall_bias_removed"][key]["mean"]
        print(f"pi_tac {key}: fresh mean abs error {total:.4f} (shift {bias:+.4f}, {scatter:.4f} without it), "
              f"manifest (held-out grasps) {shipped['mean']:.4f}")
        if key == "x_mm":
            # The fresh collection seats its part elsewhere in the receptacle's clearance along x than the
            # training collection did, which shifts all its x labels alike: held to the scatter, the shift to
            # the one measured for this seed.
            assert scatter <= MARGIN * shipped["mean"], f"{key}: {scatter:.4f} > {MARGIN} x {shipped['mean']:.4f}"
            assert abs(bias - FRESH_SHIFT_X_MM) <= MARGIN * shipped["mean"], \
                f"{key}: shift {bias:+.4f}, expected {FRESH_SHIFT_X_MM:+.2f} within {MARGIN} x {shipped['mean']:.4f}"
        else:  # z: the part rests on the bottom; beta: no slack either
            assert total <= MARGIN * shipped["mean"], f"{key}: {total:.4f} > {MARGIN} x {shipped['mean']:.4f}"
