"""Head refit (models/head_refit.py): the ridge fit, grasp folds, the refit of a trained network and of a
saved checkpoint."""
import numpy as np
import pytest
import torch

from models import head_refit
from models.checkpoint import load_checkpoint
from models.data import LoadedSet, Standardiser
from models.head_refit import grasp_folds, refit_head, ridge
from models.networks import PiTac
from models.normalisation import Normalisation
from recordings import DatasetWriter, align_spec
from tests.test_models import align_store, tac_ckpt  # noqa: F401 (fixtures)


def test_ridge_recovers_a_linear_map_with_an_unpenalised_intercept():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(200, 5))
    W_true, b_true = rng.normal(size=(5, 3)), np.array([10.0, -20.0, 3.0])
    W, b = ridge(X, X @ W_true + b_true, 1e-6)
    assert np.allclose(W, W_true, atol=1e-6) and np.allclose(b, b_true, atol=1e-6)
    W_big, b_big = ridge(X, X @ W_true + b_true, 1e6)  # all shrinkage lands on W, the mean stays in b
    assert np.abs(W_big).max() < 1e-2 and np.allclose(b_big, (X @ W_true + b_true).mean(0), atol=1e-2)


def test_grasp_folds_keep_each_grasp_in_one_fold():
    gid = np.repeat(np.arange(23), 7)
    fold = grasp_folds(gid, 5, seed=1)
    assert set(fold) == set(range(5))
    for g in np.unique(gid):
        assert len(set(fold[gid == g])) == 1
    with pytest.raises(ValueError, match="at least 2"):
        grasp_folds(np.zeros(4, int), 5, 0)


def _tiny_set(n=40, hw=(32, 32), seed=0):
    rng = np.random.default_rng(seed)
    images = torch.from_numpy(rng.integers(0, 255, size=(n, 3, *hw), dtype=np.uint8))
    return LoadedSet(images, np.zeros((n, 0)), rng.normal(size=(n, 3)), np.arange(n), np.full(n, np.nan))


def test_refit_removes_an_offset_of_the_head_and_records_the_choice():
    torch.manual_seed(0)
    model = PiTac("regnet_y_400mf").eval()
    data = _tiny_set()
    norm = Normalisation((32, 32), (0.5,) * 3, (0.25,) * 3, Standardiser.fit(data.poses, False),
                         Standardiser(np.zeros(3), np.ones(3)), None)
    with torch.inference_mode():  # targets the network's own features can reach, plus an offset of its head
        data.targets[:] = model(norm.images(data.images)).double().numpy()
    with torch.no_grad():
        model.head.bias += 5.0
    record = refit_head(model, norm, data, lambdas=(1e-3, 1.0, 1e3), folds=4)
    assert record["lambda"] in (1e-3, 1.0, 1e3) and len(record["cv_mse"]) == 3 and record["folds"] == 4
    assert record["train_mse_before"] > 20 and record["train_mse_after"] < 0.01 * record["train_mse_before"]
    with torch.inference_mode():
        after = model(norm.images(data.images)).double().numpy()
    assert np.abs(after - data.targets).mean() < 0.1


def test_refit_checkpoint_writes_a_loadable_checkpoint_and_refuses_another_dataset(tac_ckpt, align_store, tmp_path):
    out = tmp_path / "refit.pt"
    report = head_refit.refit_checkpoint(tac_ckpt, align_store, out)
    model, meta = load_checkpoint(out, "tac")
    assert meta["head_refit"]["lambda"] in meta["head_refit"]["lambdas"]
    assert "models/head_refit.py --checkpoint" in meta["head_refit"]["command"]
    assert meta["evaluation"] == report["overall"] and "tac" in meta["config"]["head_refit"]
    assert out.with_name("refit.eval.json").stat().st_size > 0
    with DatasetWriter(tmp_path / "fresh", align_spec((24, 32)), {"cell": "test"}, kind="align") as w:
        for g in range(3):
            w.append(dict(tactile_rgb=np.zeros((24, 32, 3), np.uint8), x_m=0.0, z_m=-4e-3, beta_rad=0.0,
                          T_R_G=np.eye(4), wrench_G=np.zeros(6), grasp_width_m=0.01, grasp_id=g))
    with pytest.raises(SystemExit):
        head_refit.main(["--checkpoint", str(tac_ckpt), "--data", str(tmp_path / "fresh"), "--out", str(out)])
    with pytest.raises(ValueError, match="was trained on"):
        head_refit.refit_checkpoint(tac_ckpt, tmp_path / "fresh", out)


def test_design_repeats_pi_vis_rows_under_pose_noise_and_keeps_the_residual_target():
    """pi_vis (baseline -pose): with exact poses the standardised residual target is constant; under pose
    noise each draw adds rows whose target moves with the noise, so the refit sees what the image must say."""
    n = 6
    data = LoadedSet(torch.zeros((n, 3, 4, 4), dtype=torch.uint8), np.zeros((n, 3)), np.zeros((n, 3)),
                     np.arange(n), np.full(n, np.nan))
    data.poses[:, 1:] = np.linspace(-2e-3, 2e-3, n)[:, None]
    data.targets[:, :2] = -data.poses[:, 1:]  # the action back to the goal: minus the pose
    norm = Normalisation((4, 4), (0.5,) * 3, (0.25,) * 3, Standardiser(np.zeros(3), np.full(3, 1e-3)),
                         Standardiser(np.zeros(3), np.full(3, 1e-3)), (1, 2, 0))
    features = np.ones((n, 5))
    X, Y, gid = head_refit.design(features, norm, data, (1, 2), 0.0, 8, seed=0)
    assert X.shape == (n, 8) and np.allclose(Y, 0.0) and np.array_equal(gid, np.arange(n))
    X, Y, gid = head_refit.design(features, norm, data, (1, 2), 1e-3, 4, seed=0)
    assert X.shape == (4 * n, 8) and np.array_equal(gid, np.tile(np.arange(n), 4))
    noise = X[:, 6:8] * 1e-3 - np.tile(data.poses[:, 1:], (4, 1))  # de-standardised pose minus the clean one
    assert np.abs(noise).max() <= 1e-3 and np.allclose(Y[:, :2] * 1e-3, noise)
