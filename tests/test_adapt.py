"""Adapting a trained policy to a set collected against another target (models/adapt.py): the head takes up the
labels' shift, the checkpoint names the new set and the one it came from."""
import pytest

from models import adapt
from models.checkpoint import load_checkpoint
from models.ship import checkpoint_entry
from recordings import open_dataset
from tests.test_models import align_store, tac_ckpt, write_align_store  # noqa: F401 (fixtures)

#: The labels' shift of the new set: a target re-refined this far along x of F_G (far beyond the tiny net's error).
SHIFT_X_M = 0.02


@pytest.fixture(scope="module")
def shifted_store(tmp_path_factory):
    """The same kind of images as ``align_store``, 16 grasps, each labelled SHIFT_X_M further along x."""
    return write_align_store(tmp_path_factory.mktemp("data") / "align_shifted", grasps=16, seed=5, x_shift_m=SHIFT_X_M)


def test_adapting_takes_up_the_shift_and_records_both_sets(tac_ckpt, align_store, shifted_store, tmp_path):
    out = tmp_path / "adapted.pt"
    report = adapt.adapt_checkpoint(tac_ckpt, shifted_store, out)
    x_before = report["held_out_before"]["x_mm"]["mean"]
    x_after = report["overall"]["x_mm"]["mean"]
    assert x_before > 0.8 * SHIFT_X_M * 1e3 and x_after < 0.5 * x_before
    _, meta = load_checkpoint(out, "tac")
    new, old = open_dataset(shifted_store), open_dataset(align_store)
    assert meta["dataset"]["id"] == new.dataset_id and meta["dataset"]["n_samples"] == 16
    assert meta["dataset"]["n_train"] + meta["dataset"]["n_val"] == 16
    assert meta["adapted_from"]["dataset"]["id"] == old.dataset_id and len(meta["adapted_from"]["sha256"]) == 64
    assert meta["evaluation"] == report["overall"] and "models/adapt.py" in meta["head_refit"]["command"]
    assert out.with_name("adapted.eval.json").stat().st_size > 0
    entry = checkpoint_entry(out, "tac")  # what models/ship.py writes into the manifest
    assert entry["dataset"]["id"] == new.dataset_id and entry["adapted_from"] == meta["adapted_from"]


def test_adapting_to_its_own_set_or_a_bad_share_is_refused(tac_ckpt, align_store, tmp_path):
    with pytest.raises(ValueError, match="head_refit.py"):
        adapt.adapt_checkpoint(tac_ckpt, align_store, tmp_path / "x.pt")
    with pytest.raises(SystemExit):
        adapt.main(["--checkpoint", str(tac_ckpt), "--data", str(align_store), "--out", str(tmp_path / "x.pt")])
    with pytest.raises(SystemExit):
        adapt.main(["--checkpoint", str(tac_ckpt), "--data", str(align_store), "--out", str(tmp_path / "x.pt"),
                    "--val-fraction", "1.5"])
