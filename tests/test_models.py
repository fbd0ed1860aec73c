"""pi_tac / pi_vis: training on tiny generated stores, jitter factors, grasp split, checkpoints, inference."""
import json

import numpy as np
import pytest
import torch

from models import train as train_module
from models.augment import jitter, sample_factors
from models.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from models.config import CONFIGS, get_config
from models.data import crop_nhwc, resize_uint8, split_by_grasp
from models.evaluate import evaluate_checkpoint
from models.inference import TacPolicy, VisPolicy
from models.networks import PiVis
from models.normalisation import Normalisation
from recordings import DatasetWriter, align_spec, insert_spec, open_dataset

HW = (24, 32)
#: What a tactile store records of its sensor that training reads: the pad size (for models.augment.shift_grasp).
TACTILE_META = {"cell": "test", "sensor": {"renderer": {"pad_height_m": 0.016, "pad_width_m": 0.0213}}}
TINY = ["--steps", "2", "--batch-size", "4", "--input-hw", "32,32", "--eval-every-steps", "1",
        "--val-fraction", "0.25"]


def _image(rng, u, v):
    """A noisy image with a bright spot whose position encodes (u, v) in [-1, 1]."""
    img = rng.integers(0, 40, size=(*HW, 3), dtype=np.uint8)
    r, c = int((u + 1) / 2 * (HW[0] - 1)), int((v + 1) / 2 * (HW[1] - 1))
    img[max(r - 2, 0):r + 3, max(c - 2, 0):c + 3] = 220
    return img


def write_align_store(path, grasps: int, seed: int, x_shift_m: float = 0.0):
    """A tiny alignment store at ``path``: one sample per grasp, its image encoding (x, z), its x label shifted by
    ``x_shift_m`` (a set collected against a moved target)."""
    rng = np.random.default_rng(seed)
    with DatasetWriter(path, align_spec(HW), TACTILE_META, kind="align") as w:
        for g in range(grasps):
            x, z, b = rng.uniform(-3e-3, 3e-3), rng.uniform(-8e-3, -2e-3), rng.uniform(-0.2, 0.2)
            w.append(dict(tactile_rgb=_image(rng, x / 3e-3, (z + 5e-3) / 3e-3), x_m=x + x_shift_m, z_m=z,
                          beta_rad=b, T_R_G=np.eye(4), wrench_G=np.zeros(6), grasp_width_m=0.01, grasp_id=g))
    return path


@pytest.fixture(scope="module")
def align_store(tmp_path_factory):
    return write_align_store(tmp_path_factory.mktemp("data") / "align", grasps=12, seed=0)


@pytest.fixture(scope="module")
def insert_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "insert"
    rng = np.random.default_rng(1)
    with DatasetWriter(path, insert_spec(HW), {"cell": "test"}, kind="insert") as w:
        for g in range(4):
            for _ in range(4):
                x, y, z, b = *rng.uniform(-5e-3, 5e-3, 2), rng.uniform(-5e-3, 0), rng.uniform(-0.2, 0.2)
                w.append(dict(camera_rgb=_image(rng, x / 5e-3, y / 5e-3), T_R_G=np.eye(4), x_h_m=x, y_h_m=y,
                              z_h_m=z, beta_h_rad=b, dx_m=-x, dy_m=-y, dbeta_rad=-b, grasp_id=g))
    return path


@pytest.fixture(scope="module")
def tac_ckpt(align_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "pi_tac.pt"
    train_module.main(["tac", "--data", str(align_store), "--out", str(out), "--seed", "3", *TINY])
    return out


@pytest.fixture(scope="module")
def vis_ckpt(insert_store, tmp_path_factory):
    out = tmp_path_factory.mktemp("ckpt") / "pi_vis.pt"
    train_module.main(["vis", "--data", str(insert_store), "--out", str(out), *TINY])
    return out


def test_training_writes_a_loadable_checkpoint_with_metadata(tac_ckpt, align_store):
    model, meta = load_checkpoint(tac_ckpt, "tac")
    ckpt = torch.load(tac_ckpt, weights_only=True)
    assert ckpt["kind"] == "tac" and ckpt["format_version"] == 1
    ds = open_dataset(align_store)
    assert meta["network"]["backbone"] == "regnet_y_400mf" and meta["config_name"] == "default"
    assert meta["config"]["batch_size"] == 4 and meta["steps"] == 2 and meta["seed"] == 3
    assert meta["normalisation"]["input_hw"] == [32, 32] and len(meta["normalisation"]["target"]["std"]) == 3
    assert meta["dataset"]["id"] == ds.dataset_id and meta["dataset"]["n_samples"] == 12
    assert meta["dataset"]["n_train"] + meta["dataset"]["n_val"] == 12 and meta["dataset"]["n_val"] == 3
    assert "torch" in meta["software"] and meta["image_shape"] == [*HW, 3]
    for suffix in (".curve.png", ".eval.json", ".eval.md"):
        assert tac_ckpt.with_name(tac_ckpt.stem + suffix).stat().st_size > 0
    report = json.loads(tac_ckpt.with_name("pi_tac.eval.json").read_text())
    assert report["n_samples"] == 3 and set(report["overall"]) == {"x_mm", "z_mm", "beta_rad"}
    assert "Mean error" in tac_ckpt.with_name("pi_tac.eval.md").read_text()
    assert tac_ckpt.stat().st_size < 10e6  # float16 parameters
    assert meta["head_refit"]["lambda"] in meta["head_refit"]["lambdas"]  # default config refits pi_tac's head
    assert evaluate_checkpoint(tac_ckpt, align_store)["overall"] == report["overall"]  # same held-out grasps


def test_vis_training_and_binned_report(vis_ckpt):
    _, meta = load_checkpoint(vis_ckpt, "vis")
    assert meta["pose_keys"] == ["dbeta_rad", "dx_m", "dy_m"] and meta["pose_sign"] == -1.0
    assert meta["head_refit"] is None  # not refit by default (models/config.py head_refit)
    report = json.loads(vis_ckpt.with_name("pi_vis.eval.json").read_text())
    assert set(report["overall"]) == {"dxy_mm", "dx_mm", "dy_mm", "dbeta_rad"}
    assert sum(b["n_samples"] for b in report["by_distance"]) == report["n_samples"] == 4


def test_jitter_factors_are_drawn_from_the_configured_range():
    g = torch.Generator().manual_seed(0)
    f = sample_factors(20000, (0.7, 1.3), g)
    assert f.min() >= 0.7 and f.max() <= 1.3 and f.min() < 0.71 and f.max() > 1.29
    assert abs(f.mean().item() - 1.0) < 0.01 and abs(f.std().item() - 0.6 / 12 ** 0.5) < 0.005
    grey = torch.full((500, 3, 4, 4), 0.5)  # contrast leaves a uniform image alone: output = 0.5 * b
    out, b, c = jitter(grey, (0.7, 1.3), (0.7, 1.3), g)
    assert torch.allclose(out[:, 0, 0, 0], 0.5 * b) and not torch.allclose(b, c)
    assert b.min() >= 0.7 and b.max() <= 1.3 and c.min() >= 0.7 and c.max() <= 1.3
    ramp = torch.linspace(0.3, 0.7, 16).view(1, 1, 4, 4).expand(500, 3, 4, 4)
    out, b, c = jitter(ramp, (1.0, 1.0), (0.7, 1.3), g)
    spread = (out[:, 0].amax(dim=(1, 2)) - out[:, 0].amin(dim=(1, 2))) / 0.4
    assert torch.allclose(spread, c, atol=1e-5)


def test_training_batches_are_jittered_with_factors_in_range(align_store, tmp_path, monkeypatch):
    seen = []

    def spy(images, b_range, c_range, generator):
        out, b, c = jitter(images, b_range, c_range, generator)
        seen.append((b, c))
        return out, b, c

    monkeypatch.setattr(train_module, "jitter", spy)
    train_module.main(["tac", "--data", str(align_store), "--out", str(tmp_path / "p.pt"), *TINY,
                       "--jitter-brightness", "0.9,1.1"])
    assert len(seen) == 2 and all(len(b) == 4 for b, _ in seen)
    b, c = torch.cat([s[0] for s in seen]), torch.cat([s[1] for s in seen])
    assert b.min() >= 0.9 and b.max() <= 1.1 and c.min() >= 0.7 and c.max() <= 1.3


def test_pose_noise_perturbs_only_the_named_columns_within_range():
    from models.augment import pose_noise

    g = torch.Generator().manual_seed(0)
    poses = np.tile([0.1, 0.002, -0.001], (5000, 1))
    out = pose_noise(poses, (1, 2), 1e-3, g)
    assert np.array_equal(out[:, 0], poses[:, 0]) and np.array_equal(poses[0], [0.1, 0.002, -0.001])
    d = out[:, 1:] - poses[:, 1:]
    assert np.abs(d).max() <= 1e-3 and d.min() < -0.99e-3 and d.max() > 0.99e-3
    assert abs(np.corrcoef(d[:, 0], d[:, 1])[0, 1]) < 0.05  # independent per column
    assert np.array_equal(pose_noise(poses, (1, 2), 0.0, g), poses)
    with pytest.raises(ValueError, match="pose noise"):
        pose_noise(poses, (1,), -1.0, g)


def test_vis_training_perturbs_x_y_pose_inputs_and_validation_does_not(insert_store, tmp_path, monkeypatch):
    calls = []

    def spy(poses, columns, half_range, generator):
        calls.append((columns, half_range))
        return np.array(poses, dtype=float)

    monkeypatch.setattr(train_module, "pose_noise", spy)
    train_module.main(["vis", "--data", str(insert_store), "--out", str(tmp_path / "v.pt"), *TINY,
                       "--pose-xy-noise-m", "0.002"])
    # (dbeta, dx, dy): x and y; once to fit the residual's standardiser, then the two training steps; no
    # call for validation
    assert calls == [((1, 2), 0.002)] * 3
    assert get_config("paper").pose_xy_noise_m == 0.0 and get_config("default").pose_xy_noise_m == 1e-3


def test_split_never_shares_a_grasp():
    rng = np.random.default_rng(0)
    ids = rng.integers(0, 40, size=1000)
    for seed in range(5):
        tr, va = split_by_grasp(ids, 0.2, seed)
        assert not set(ids[tr]) & set(ids[va]) and len(tr) + len(va) == 1000
        assert len(set(ids[va])) == 8
    with pytest.raises(ValueError, match="1 grasps"):
        split_by_grasp(np.zeros(10, int), 0.2, 0)


@pytest.mark.parametrize("n_grasps, fraction, n_val", [(2, 0.2, 1), (3, 0.2, 1), (5, 0.95, 4), (10, 0.2, 2)])
def test_split_keeps_at_least_one_grasp_on_each_side(n_grasps, fraction, n_val):
    """Issue 25 item 0: 2 grasps at the default 0.2 left none to validate on (round(0.4) = 0) and stopped the smoke
    pipeline at train_vis; the rounded fraction is now kept within [1, n - 1]."""
    ids = np.repeat(np.arange(n_grasps), 6)
    tr, va = split_by_grasp(ids, fraction, 0)
    assert len(set(ids[va])) == n_val and len(set(ids[tr])) == n_grasps - n_val


def test_mismatched_or_tampered_checkpoints_are_refused(tac_ckpt, tmp_path):
    with pytest.raises(CheckpointError, match="a pi_tac checkpoint, expected pi_vis"):
        load_checkpoint(tac_ckpt, "vis")
    ckpt = torch.load(tac_ckpt, weights_only=True)
    ckpt["state_dict"]["head.bias"] += 1e-3
    torch.save(ckpt, tmp_path / "tampered.pt")
    with pytest.raises(CheckpointError, match="hash mismatch.*tampered"):
        load_checkpoint(tmp_path / "tampered.pt", "tac")
    ckpt = torch.load(tac_ckpt, weights_only=True)
    ckpt["meta"]["normalisation"]["target"]["mean"][0] = 1.0
    torch.save(ckpt, tmp_path / "meta.pt")
    with pytest.raises(CheckpointError, match="hash mismatch"):
        load_checkpoint(tmp_path / "meta.pt", "tac")
    ckpt = torch.load(tac_ckpt, weights_only=True)
    ckpt["format_version"] = 99
    torch.save(ckpt, tmp_path / "v99.pt")
    with pytest.raises(CheckpointError, match="format version 99"):
        load_checkpoint(tmp_path / "v99.pt", "tac")
    meta = torch.load(tac_ckpt, weights_only=True)["meta"]
    save_checkpoint(tmp_path / "shape.pt", "tac", PiVis(meta["config"]["backbone"]), meta)
    with pytest.raises(CheckpointError, match=r"tensor 'head.weight' has shape \(3, 443\), expected \(3, 440\)"):
        load_checkpoint(tmp_path / "shape.pt", "tac")
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="cannot be loaded"):
        load_checkpoint(tmp_path / "junk.pt", "tac")


def test_inference_wrappers_return_si_tuples_and_name_bad_inputs(tac_ckpt, vis_ckpt):
    tac = TacPolicy(tac_ckpt, threads=1)
    x_m, z_m, beta_rad = tac.predict(np.zeros((*HW, 3), np.uint8))
    assert all(isinstance(v, float) for v in (x_m, z_m, beta_rad))
    assert abs(x_m) < 0.05 and -0.05 < z_m < 0.05 and abs(beta_rad) < 2.0  # SI (m, rad), not mm
    with pytest.raises(ValueError, match=r"tactile_rgb_uint8: expected a uint8 array of shape \(24, 32, 3\)"):
        tac.predict(np.zeros((240, 320, 3), np.uint8))
    vis = VisPolicy(vis_ckpt, threads=1)
    out = vis.predict(np.zeros((*HW, 3), np.uint8), 0.1, 1e-3, -1e-3)
    assert len(out) == 3 and all(isinstance(v, float) and abs(v) < 2.0 for v in out)
    with pytest.raises(ValueError, match="dx_m: expected a finite number"):
        vis.predict(np.zeros((*HW, 3), np.uint8), 0.1, float("nan"), 0.0)
    with pytest.raises(CheckpointError, match="expected pi_vis"):
        VisPolicy(tac_ckpt)


def test_configs_carry_the_paper_parameters():
    for cfg in CONFIGS.values():
        assert (cfg.batch_size, cfg.lr, cfg.lr_decay_gamma, cfg.lr_decay_every_steps) == (64, 1e-3, 0.99, 100)
        assert cfg.jitter_brightness == cfg.jitter_contrast == (0.7, 1.3)
    assert CONFIGS["paper"].backbone == "regnet_y_3_2gf" and CONFIGS["paper"].head_refit == ()
    with pytest.raises(ValueError, match="head_refit: unknown policy kinds \\['tca'\\]"):
        get_config("default", head_refit=("tca",))
    assert get_config("paper", steps=5).steps == 5
    with pytest.raises(ValueError, match="unknown fields \\['stepz'\\]"):
        get_config("default", stepz=5)
    with pytest.raises(ValueError, match="config 'huge'"):
        get_config("huge")


def test_the_vis_crop_is_a_fraction_of_the_image_and_names_a_bad_one():
    images = np.random.default_rng(0).integers(0, 255, (2, 128, 128, 3), dtype=np.uint8)
    crop = get_config("default").vis_crop
    assert crop_nhwc(images, crop).shape == (2, 48, 64, 3)  # rows 40-88, cols 16-80 of the sim's wrist image
    assert np.array_equal(crop_nhwc(images, crop), images[:, 40:88, 16:80])
    assert torch.equal(resize_uint8(images, (96, 128), crop), resize_uint8(images[:, 40:88, 16:80], (96, 128)))
    assert crop_nhwc(images, ()) is images and CONFIGS["paper"].vis_crop == ()
    with pytest.raises(ValueError, match=r"image crop .* do not fit the 4x4 px images"):
        crop_nhwc(images[:, :4, :4], (0.0, 0.0, 0.1, 0.5))  # rounds to zero rows
    with pytest.raises(ValueError, match="config vis_crop: expected"):
        get_config("default", vis_crop=(0.5, 0.0, 0.6, 0.5))  # runs past the bottom edge
    with pytest.raises(ValueError, match="config vis_crop: expected"):
        get_config("default", vis_crop=(0.1, 0.1, 0.5))


def test_pi_vis_reads_only_its_crop_and_pi_tac_the_whole_image(tac_ckpt, vis_ckpt):
    """The crop travels in the checkpoint: pixels outside it do not change pi_vis's action, inside they do."""
    _, vis_meta = load_checkpoint(vis_ckpt, "vis")
    _, tac_meta = load_checkpoint(tac_ckpt, "tac")
    assert vis_meta["normalisation"]["crop"] == list(get_config("default").vis_crop)
    assert tac_meta["normalisation"]["crop"] == []
    legacy = {k: v for k, v in vis_meta["normalisation"].items() if k != "crop"}
    assert Normalisation.from_json(legacy).crop == ()  # checkpoints saved before the crop existed
    vis = VisPolicy(vis_ckpt, threads=1)
    rng = np.random.default_rng(4)
    image = rng.integers(0, 255, (*HW, 3), dtype=np.uint8)
    outside, inside = image.copy(), image.copy()
    outside[:, :3] = 255 - outside[:, :3]  # cols 0-2: left of the crop's cols 4-20
    inside[8:17, 4:20] = 255 - inside[8:17, 4:20]
    assert vis.predict(outside, 0.0, 0.0, 0.0) == vis.predict(image, 0.0, 0.0, 0.0)
    assert vis.predict(inside, 0.0, 0.0, 0.0) != vis.predict(image, 0.0, 0.0, 0.0)


@pytest.mark.slow
def test_pi_tac_learns_a_position_code(tmp_path):
    """On images whose bright spot encodes (x, z), a short training beats predicting the mean by 2x."""
    rng = np.random.default_rng(5)
    path = tmp_path / "align"
    with DatasetWriter(path, align_spec(HW), TACTILE_META, kind="align") as w:
        for g in range(200):
            x, z = rng.uniform(-3e-3, 3e-3), rng.uniform(-8e-3, -2e-3)
            w.append(dict(tactile_rgb=_image(rng, x / 3e-3, (z + 5e-3) / 3e-3), x_m=x, z_m=z, beta_rad=0.0,
                          T_R_G=np.eye(4), wrench_G=np.zeros(6), grasp_width_m=0.01, grasp_id=g))
    report = train_module.train("tac", path, tmp_path / "p.pt", get_config(
        "default", steps=300, batch_size=16, input_hw=(32, 32), lr_decay_every_steps=10), "default", 0)
    assert report["overall"]["x_mm"]["mean"] < 0.5 * 1.5  # mean |x - mean(x)| of U[-3, 3] mm is 1.5 mm
    assert report["overall"]["z_mm"]["mean"] < 0.5 * 1.5


def _cell_state(tmp_path, dx_m=0.0):
    import math

    from drivers import frames
    from recordings import cell_state as cs

    o = cs.Obtained(procedure="test", parameters={}, driver="sim", seed=0, cell_time_s=1.0, software={})
    T = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(math.pi)
    st = cs.CellState(cell="sim")
    st.set_taught(T, o)
    grid = [{"dx_m": dx_m, "dy_m": 0.0, "dgamma_rad": 0.0, "value": 0.1, "force_n": [0.0] * 3,
             "torque_nm": [0.0] * 3, "settled": True}]
    st.set_refined(frames.translation(dx_m, 0, 0) @ T, T, grid, 0, o)
    st.set_z_min(0.012, [{"height_m": 0.012, "f_x_n": 0.2}], o)
    return st, cs.save_state(st, cs.state_path(tmp_path / f"state{dx_m}"))


def test_ship_copies_checkpoints_with_manifest_and_cell_state(tac_ckpt, vis_ckpt, tmp_path):
    from models import ship

    st, state_file = _cell_state(tmp_path)
    commands = tmp_path / "commands.txt"
    commands.write_text("python trees/collect_align.py --samples 12\n\npython models/train.py tac ...\n")
    to = tmp_path / "shipped"
    assert ship.main(["--tac", str(tac_ckpt), "--vis", str(vis_ckpt), "--state", str(state_file),
                      "--commands", str(commands), "--to", str(to)]) == 0
    m = json.loads((to / ship.MANIFEST).read_text())
    assert m["commands"] == ["python trees/collect_align.py --samples 12", "python models/train.py tac ..."]
    tac = m["checkpoints"]["pi_tac.pt"]
    assert tac["kind"] == "tac" and tac["sha256"] == ship.sha256(to / "pi_tac.pt")
    assert tac["dataset"]["n_samples"] == 12 and tac["seed"] == 3 and tac["steps"] == 2
    assert set(tac["evaluation_held_out_grasps"]) == {"x_mm", "z_mm", "beta_rad"}
    assert (to / "pi_tac.eval.md").is_file() and (to / "pi_vis.curve.png").is_file()
    # the generated fixture set names no target: recorded as unknown, not as 0 mm
    assert tac["dataset"]["collection_target"] is None
    assert tac["dataset"]["collection_target_vs_shipped_state"] is None
    load_checkpoint(to / "pi_vis.pt", "vis")
    assert m["cell_state"]["z_min_m"] == 0.012
    # the execution trees' check: the same target passes, one 0.5 mm off is named
    assert ship.state_mismatch(to, st) is None
    off, _ = _cell_state(tmp_path, dx_m=5e-4)
    why = ship.state_mismatch(to, off)
    assert why is not None and "0.500 mm" in why
    assert ship.state_mismatch(tmp_path / "no-state-here", off) is None


def test_the_manifest_names_each_collection_target_and_its_offset_from_the_shipped_state():
    from drivers import frames
    from models import ship

    T = frames.translation(0.5, 0.0, 0.1)
    align = ship.collection_target({"target": {"T_R_h": T.tolist(), "source": "teach"}})
    assert align == {"T_R_h": T.tolist(), "source": "teach"}  # an alignment set, its source kept
    insert = ship.collection_target({"calibration": {"T_R_h_refined": T.tolist(), "source": "state"}})
    assert insert["T_R_h"] == T.tolist() and "refined" in insert["source"]  # an insertion set
    assert ship.collection_target({"cell": "sim"}) is None
    off = ship.target_offset(T, frames.translation(0.0, 2.5e-4, 0.0) @ T)
    assert off["mm"] == pytest.approx(0.25) and off["deg"] == pytest.approx(0.0)


def test_a_training_set_relative_to_another_target_than_the_cell_states_is_named(tmp_path):
    """Issue 25 item 10: the execution warns when the set a checkpoint was trained on and the cell state it runs
    with disagree (the target is recorded in the checkpoint's metadata by models/train.py)."""
    import math

    from drivers import frames
    from models import ship

    st, _ = _cell_state(tmp_path)
    T = frames.translation(0.5, 0.0, 0.1) @ frames.rot_x(math.pi)
    same = {"dataset": {"path": "gone", "collection_target": {"T_R_h": T.tolist(), "source": "state"}}}
    assert ship.dataset_target_mismatch(same, st) is None
    taught = {"dataset": {"path": "gone", "collection_target": {
        "T_R_h": (frames.translation(-0.0012, 0, 0) @ T).tolist(), "source": "teach"}}}
    why = ship.dataset_target_mismatch(taught, st, "pi_tac")
    assert why is not None and "pi_tac" in why and "1.200 mm" in why and "teach" in why
    assert ship.dataset_target_mismatch({"dataset": {"path": str(tmp_path / "gone")}}, st) is None  # unknown


def test_ship_refuses_a_checkpoint_of_the_wrong_kind(tac_ckpt, tmp_path):
    from models import ship

    _, state_file = _cell_state(tmp_path)
    (tmp_path / "c.txt").write_text("x\n")
    with pytest.raises(SystemExit) as e:
        ship.main(["--tac", str(tac_ckpt), "--vis", str(tac_ckpt), "--state", str(state_file),
                   "--commands", str(tmp_path / "c.txt"), "--to", str(tmp_path / "out")])
    assert e.value.code == 2


def test_a_pose_baseline_makes_the_network_predict_the_residual():
    from models.data import Standardiser

    ident = Standardiser(np.zeros(3), np.ones(3))
    norm = Normalisation((8, 8), (0, 0, 0), (1, 1, 1), ident, ident, baseline_from_pose=(1, 2, 0))
    poses = np.array([[0.1, 0.002, -0.003]])  # (beta, x, y) relative to the goal
    # a network output of zero is the pose baseline: back to the goal
    assert norm.outputs_si(torch.zeros(1, 3), poses) == pytest.approx(np.array([[-0.002, 0.003, -0.1]]))
    # the regression target is the label minus that baseline
    label = np.array([[-0.0025, 0.003, -0.1]])
    assert norm.targets(label, poses).numpy() == pytest.approx(np.array([[-0.0005, 0.0, 0.0]]), abs=1e-9)
    assert Normalisation.from_json(norm.to_json()).baseline_from_pose == (1, 2, 0)


def test_inference_folds_batchnorm_into_the_convolutions_without_changing_the_outputs(tac_ckpt, vis_ckpt):
    import torch

    from models.checkpoint import load_checkpoint
    from models.inference import inference_network

    for path, kind, poses in ((tac_ckpt, "tac", torch.zeros(2, 0)), (vis_ckpt, "vis", torch.randn(2, 3))):
        model, meta = load_checkpoint(path, kind)
        fused = inference_network(model)
        x = torch.randn(2, 3, *Normalisation.from_json(meta["normalisation"]).input_hw)
        with torch.inference_mode():
            torch.testing.assert_close(fused(x, poses), model(x, poses), atol=1e-4, rtol=1e-4)
        assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
        assert any(isinstance(m, torch.nn.BatchNorm2d) for m in model.modules())


def test_pi_vis_evaluation_with_pose_input_noise(vis_ckpt, insert_store, tac_ckpt, align_store):
    clean = evaluate_checkpoint(vis_ckpt, insert_store)
    noisy = evaluate_checkpoint(vis_ckpt, insert_store, pose_noise_m=2e-3)
    assert clean["pose_noise_m"] == 0.0 and noisy["pose_noise_m"] == pytest.approx(2e-3)
    assert noisy["n_samples"] == clean["n_samples"]
    assert noisy["overall"] != clean["overall"]  # the x, y inputs moved, the targets did not
    assert evaluate_checkpoint(vis_ckpt, insert_store, pose_noise_m=2e-3)["overall"] == noisy["overall"]  # seeded
    with pytest.raises(ValueError, match="pose_noise_m"):
        evaluate_checkpoint(tac_ckpt, align_store, pose_noise_m=1e-3)  # pi_tac has no pose inputs


def test_error_report_separates_a_shift_of_the_labels_from_the_scatter():
    """bias = mean signed error per axis; overall_bias_removed = the absolute errors once it is removed."""
    from models.data import LoadedSet
    from models.evaluate import error_report

    targets = np.zeros((4, 3))
    pred = np.array([[1.1e-4, 0.0, 0.001], [0.9e-4, 0.0, -0.001], [1.1e-4, 0.0, 0.001], [0.9e-4, 0.0, -0.001]])
    data = LoadedSet(images=torch.zeros((4, 3, 2, 2), dtype=torch.uint8), poses=np.zeros((4, 0)), targets=targets,
                     grasp_ids=np.arange(4), distance_m=np.full(4, np.nan))
    r = error_report("tac", pred, data, (0.0,))
    assert r["overall"]["x_mm"]["mean"] == pytest.approx(0.1)
    assert r["bias"] == pytest.approx({"x_mm": 0.1, "z_mm": 0.0, "beta_rad": 0.0})
    assert r["overall_bias_removed"]["x_mm"]["mean"] == pytest.approx(0.01)
    assert r["overall_bias_removed"]["beta_rad"]["mean"] == pytest.approx(0.001)


def test_spatial_softmax_keypoints_are_where_the_feature_fires():
    """One channel hot at a pixel: its keypoint is at that pixel's (x, y) in [-1, 1], and a global average
    of the same map would not say where."""
    from models.networks import SpatialSoftmax
    pool = SpatialSoftmax(channels=2, keypoints=1, height=5, width=9)
    with torch.no_grad():
        pool.heat.weight.zero_()
        pool.heat.bias.zero_()
        pool.heat.weight[0, 1] = 50.0  # the keypoint follows channel 1
    maps = torch.zeros(2, 2, 5, 9)
    maps[0, 1, 1, 2] = 1.0  # row 1 of 5, col 2 of 9
    maps[1, 1, 4, 8] = 1.0
    xy = pool(maps)
    assert xy.shape == (2, 2)
    assert torch.allclose(xy[0], torch.tensor([2 / 8 * 2 - 1, 1 / 4 * 2 - 1]), atol=1e-3)
    assert torch.allclose(xy[1], torch.tensor([1.0, 1.0]), atol=1e-3)
    assert torch.equal(maps[0].mean((1, 2)), maps[1].mean((1, 2)))


def test_pi_vis_with_keypoints_trains_saves_and_loads(insert_store, tmp_path):
    from models.networks import SpatialSoftmax
    out = tmp_path / "kp.pt"
    train_module.main(["vis", "--data", str(insert_store), "--out", str(out), *TINY, "--vis-pooling", "keypoints",
                       "--vis-keypoints", "8", "--vis-keypoint-stages", "3"])
    model, meta = load_checkpoint(out, "vis")
    assert meta["config"]["vis_pooling"] == "keypoints" and isinstance(model.backbone.avgpool, SpatialSoftmax)
    assert len(model.backbone.trunk_output) == 3 and model.head.in_features == 2 * 8 + 3
    vis = VisPolicy(out, threads=1)
    image = np.random.default_rng(0).integers(0, 255, (*HW, 3), dtype=np.uint8)
    assert all(np.isfinite(vis.predict(image, 0.0, 1e-3, 0.0)))
    with pytest.raises(ValueError, match="vis_pooling"):
        get_config("default", vis_pooling="max")


def test_a_sigterm_stops_training_and_still_saves_the_network_with_its_steps(insert_store, tmp_path, monkeypatch):
    import os
    import signal
    real_loss, calls = train_module.batch_loss, []

    def loss_then_sigterm(*args, **kwargs):
        calls.append(args[5] is not None)  # a training batch (jitter generator), not a validation one
        if sum(calls) == 2 and calls[-1]:
            os.kill(os.getpid(), signal.SIGTERM)
        return real_loss(*args, **kwargs)

    monkeypatch.setattr(train_module, "batch_loss", loss_then_sigterm)
    before = signal.getsignal(signal.SIGTERM)
    out = tmp_path / "stopped.pt"
    with pytest.raises(SystemExit) as stopped:
        train_module.main(["vis", "--data", str(insert_store), "--out", str(out), *TINY[:1], "50", *TINY[2:]])
    assert stopped.value.code == 128 + signal.SIGTERM  # not a finished training, for a pipeline
    assert sum(calls) == 2 and signal.getsignal(signal.SIGTERM) is before
    _, meta = load_checkpoint(out, "vis")
    assert meta["steps"] == 2 and meta["steps_planned"] == 50 and meta["stopped_by"] == "SIGTERM"
    assert json.loads(out.with_name("stopped.eval.json").read_text())["stopped_by"] == "SIGTERM"


def test_training_in_a_worker_thread_keeps_the_signal_handlers(insert_store, tmp_path):
    import signal
    import threading

    before, errors = signal.getsignal(signal.SIGTERM), []

    def work():
        try:
            train_module.main(["vis", "--data", str(insert_store), "--out", str(tmp_path / "t.pt"), *TINY])
        except BaseException as e:  # noqa: BLE001 - reported below
            errors.append(e)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert not errors and (tmp_path / "t.pt").exists() and signal.getsignal(signal.SIGTERM) is before


def test_a_training_continues_from_a_checkpoint_and_refuses_another_setting(vis_ckpt, insert_store, tmp_path,
                                                                             monkeypatch):
    first, first_meta = load_checkpoint(vis_ckpt, "vis")
    starts = []
    real_loss = train_module.batch_loss

    def record_start(model, *args, **kwargs):
        if not starts:
            starts.append({k: v.detach().clone() for k, v in model.state_dict().items()})
        return real_loss(model, *args, **kwargs)

    monkeypatch.setattr(train_module, "batch_loss", record_start)
    out = tmp_path / "more.pt"
    train_module.main(["vis", "--data", str(insert_store), "--out", str(out), *TINY, "--init-from", str(vis_ckpt)])
    # the first step starts from the checkpoint's weights, not a fresh initialisation
    assert all(torch.equal(starts[0][k].float(), v.float()) for k, v in first.state_dict().items())
    _, meta = load_checkpoint(out, "vis")
    assert meta["init_from"]["path"] == str(vis_ckpt) and meta["init_from"]["steps_total"] == first_meta["steps"]
    assert meta["steps"] == 2 and meta["steps_total"] == first_meta["steps"] + 2
    assert meta["normalisation"] == first_meta["normalisation"]
    assert meta["dataset"]["val_grasp_ids"] == first_meta["dataset"]["val_grasp_ids"]
    for change, named in [(["--seed", "5"], "seed"), (["--input-hw", "24,32"], "input_hw")]:
        with pytest.raises(SystemExit) as refused:
            train_module.main(["vis", "--data", str(insert_store), "--out", str(tmp_path / "no.pt"), *TINY, *change,
                               "--init-from", str(vis_ckpt)])
        assert refused.value.code == 2 and not (tmp_path / "no.pt").exists(), named


# --- the pose-free pi_vis (ModelConfig.vis_pose_inputs; the paper's Vision Only (No Rot) model, Sec. V-E) -------
def _insert_store_with_rotations(path, n_grasps=4, per_grasp=6, seed=2):
    """An insertion set whose image spot encodes the label (dx, dy); every third sample unrotated (offset_cmd's
    rotation 0), the others with an extra rotation, as the collection's poses (behaviours/insert_plan.py)."""
    from recordings.specs import ArraySpec

    spec = dict(insert_spec(HW), offset_cmd=ArraySpec((4,), "float64", "m, m, m, rad", "F_R, F_G", "commanded offset"))
    rng = np.random.default_rng(seed)
    with DatasetWriter(path, spec, {"cell": "test"}, kind="insert") as w:
        for g in range(n_grasps):
            for j in range(per_grasp):
                x, y, z = *rng.uniform(-5e-3, 5e-3, 2), rng.uniform(-5e-3, 0)
                rot = 0.0 if j % 3 == 0 else rng.uniform(-0.2, 0.2)
                w.append(dict(camera_rgb=_image(rng, x / 5e-3, y / 5e-3), T_R_G=np.eye(4), x_h_m=x, y_h_m=y,
                              z_h_m=z, beta_h_rad=rot, dx_m=-x, dy_m=-y, dbeta_rad=-rot, grasp_id=g,
                              offset_cmd=np.array([x, y, -z, rot])))
    return path


def test_a_pose_free_pi_vis_reads_the_image_and_beta_only_and_its_checkpoint_says_so(tmp_path, vis_ckpt):
    from models.kinds import configured_kind, get_kind

    store = _insert_store_with_rotations(tmp_path / "insert")
    out = tmp_path / "pi_vis_nopose.pt"
    train_module.main(["vis", "--data", str(store), "--out", str(out), *TINY, "--vis-pose-inputs", "beta"])
    model, meta = load_checkpoint(out, "vis")
    assert meta["config"]["vis_pose_inputs"] == ["beta"] and meta["pose_keys"] == ["dbeta_rad"]
    # (dx, dy) have no pose baseline (no x, y input): the network answers them from the image; dbeta keeps its own
    assert meta["normalisation"]["baseline_from_pose"] == [None, None, 0]
    assert model.head.in_features == 440 + 1  # the RegNetY-400MF latent and beta
    vis = VisPolicy(out, threads=1)
    assert vis.pose_inputs == ("beta",) and VisPolicy(vis_ckpt, threads=1).pose_inputs == ("beta", "x", "y")
    image = _image(np.random.default_rng(0), 0.3, -0.4)
    out_beta = vis.predict(image, 0.1)
    assert len(out_beta) == 3 and all(isinstance(v, float) and np.isfinite(v) for v in out_beta)
    assert vis.predict_inputs(image, (0.1,)) == out_beta
    with pytest.raises(ValueError, match=r"not read: \['x', 'y'\]"):
        vis.predict(image, 0.1, 1e-3, 0.0)  # a caller that thinks the goal's x, y count
    with pytest.raises(ValueError, match=r"missing \['x', 'y'\]"):
        VisPolicy(vis_ckpt, threads=1).predict(image, 0.1)
    with pytest.raises(ValueError, match="reads the pose inputs"):
        vis.predict_inputs(image, (0.1, 0.0, 0.0))
    # an evaluation with noise on the goal's x, y leaves it as it is: the noise cannot reach it
    assert evaluate_checkpoint(out, store, pose_noise_m=1e-3)["overall"] == evaluate_checkpoint(out, store)["overall"]
    # the kinds: the default reads all three (checkpoints made before the option too), the variant beta only
    assert configured_kind(get_kind("vis"), {}).pose_keys == ("dbeta_rad", "dx_m", "dy_m")
    assert configured_kind(get_kind("vis"), get_config("default", vis_pose_inputs=("beta",))).baseline_from_pose == (
        None, None, 0)
    with pytest.raises(ValueError, match="vis_pose_inputs"):
        get_config("default", vis_pose_inputs=("beta", "z"))
    norm = Normalisation.from_json(meta["normalisation"])
    assert Normalisation.from_json(norm.to_json()).baseline_from_pose == (None, None, 0)


def test_vis_unrotated_only_trains_on_the_samples_without_extra_rotation(tmp_path):
    store = _insert_store_with_rotations(tmp_path / "insert", n_grasps=4, per_grasp=6)
    out = tmp_path / "norot.pt"
    report = train_module.train("vis", store, out, get_config(
        "default", steps=1, batch_size=4, input_hw=(32, 32), val_fraction=0.25, vis_pose_inputs=("beta",),
        vis_unrotated_only=True), "default", 0)
    _, meta = load_checkpoint(out, "vis")
    assert meta["dataset"]["n_samples"] == 4 * 2  # a third of the 24: one in three poses is unrotated
    assert report["n_samples"] == 2 and evaluate_checkpoint(out, store)["n_samples"] == 2  # one held-out grasp
    with pytest.raises(ValueError, match="offset_cmd"):  # a store that cannot tell them apart
        train_module.train("vis", _insert_store_without_offsets(tmp_path / "plain"), tmp_path / "x.pt",
                           get_config("default", steps=1, batch_size=4, input_hw=(32, 32), vis_unrotated_only=True),
                           "default", 0)


def _insert_store_without_offsets(path):
    rng = np.random.default_rng(3)
    with DatasetWriter(path, insert_spec(HW), {"cell": "test"}, kind="insert") as w:
        for g in range(2):
            w.append(dict(camera_rgb=_image(rng, 0.0, 0.0), T_R_G=np.eye(4), x_h_m=0.0, y_h_m=0.0, z_h_m=0.0,
                          beta_h_rad=0.0, dx_m=0.0, dy_m=0.0, dbeta_rad=0.0, grasp_id=g))
    return path


def test_a_pose_free_pi_vis_learns_the_offset_from_the_image(tmp_path):
    """On images whose bright spot encodes the label (dx, dy), and no x, y input to lean on, a short training of
    the pose-free pi_vis on held-out grasps beats predicting the mean by 2x."""
    store = _insert_store_with_rotations(tmp_path / "insert", n_grasps=100, per_grasp=3, seed=7)
    report = train_module.train("vis", store, tmp_path / "p.pt", get_config(
        "default", steps=300, batch_size=16, input_hw=(32, 32), lr_decay_every_steps=10, vis_crop=(),
        vis_pose_inputs=("beta",)), "default", 0)
    assert report["overall"]["dx_mm"]["mean"] < 0.5 * 2.5  # mean |dx - mean(dx)| of U[-5, 5] mm is 2.5 mm
    assert report["overall"]["dy_mm"]["mean"] < 0.5 * 2.5
