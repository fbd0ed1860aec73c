"""Train pi_tac or pi_vis on a dataset store: split by grasp, jitter, Adam + StepLR, MSE; then evaluate.

python models/train.py tac|vis --data recordings/NAME --out FILE [--config default|paper] [--steps N]
[--seed S] [--FIELD VALUE ...]

``python models/train.py bc --data recordings/demos --out FILE`` trains the BC baseline's policy on demonstrations
instead (models/bc_train.py, its own options).

SIGTERM or Ctrl-C stops the training after the current step and still saves, refits and evaluates the
network as it is then; its metadata records the steps done (``steps``) beside those asked for, and the
exit status is 128 + the signal's number, so that a pipeline does not take it for a finished training.

``--init-from CKPT`` continues a training: the network starts from that checkpoint's weights and
normalisation (same policy kind, network, dataset and seed, hence the same held-out grasps); Adam and the
learning-rate schedule start afresh from ``--lr``, and the batches are drawn anew. ``steps_total`` in the
metadata counts the steps of every run in the chain.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime
import signal
import sys
import threading
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python models/train.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch
from tqdm import tqdm

from models.augment import jitter, noisy_pose_columns, pose_noise, shift_grasp
from models.checkpoint import FORMAT_VERSION, file_sha256, load_checkpoint, round_to_float16, save_checkpoint
from models.config import ModelConfig, add_config_args, config_from_args
from models.curve import plot_learning_curve
from models.data import LoadedSet, Standardiser, load_set, split_by_grasp, subset, to_unit, unrotated_index
from models.evaluate import error_report, predict_si, write_report
from models.head_refit import refit_head
from models.kinds import configured_kind, get_kind
from models.networks import build_network
from models.normalisation import Normalisation, pose_baseline
from models.ship import collection_target
from recordings import open_dataset
from recordings.versions import software_versions


def batch_loss(model, norm: Normalisation, data: LoadedSet, index: np.ndarray, cfg: ModelConfig,
               generator: torch.Generator | None, pose_keys: tuple = (), pad_hw_m: tuple = ()) -> torch.Tensor:
    """MSE on standardised targets of the samples at ``index``; when ``generator`` is given (training), images
    jittered, the (x, y) pose inputs among ``pose_keys`` perturbed by ``cfg.pose_xy_noise_m`` and, given the
    tactile pad's ``pad_hw_m``, the images shifted by ``cfg.tactile_shift_m`` with their grasp labels."""
    images01 = to_unit(data.images[torch.from_numpy(index)])
    poses, targets = data.poses[index], data.targets[index]
    if generator is not None:
        if pad_hw_m:
            images01, targets = shift_grasp(images01, targets, cfg.tactile_shift_m, pad_hw_m, generator)
        images01, _, _ = jitter(images01, cfg.jitter_brightness, cfg.jitter_contrast, generator)
        poses = pose_noise(poses, noisy_pose_columns(pose_keys), cfg.pose_xy_noise_m, generator)
    x = norm.normalise(images01)
    y = model(x, norm.poses(poses))
    return torch.nn.functional.mse_loss(y, norm.targets(targets, poses))


def tactile_pad_hw_m(ds, cfg: ModelConfig) -> tuple:
    """(height, width) in m of the pad the tactile images span: the config's, else the dataset's sensor record."""
    if cfg.tactile_pad_hw_m:
        return tuple(cfg.tactile_pad_hw_m)
    renderer = (ds.metadata.get("sensor") or {}).get("renderer") or {}
    if "pad_height_m" in renderer and "pad_width_m" in renderer:
        return float(renderer["pad_height_m"]), float(renderer["pad_width_m"])
    raise ValueError(f"{ds.path}: the sensor metadata gives no pad size for tactile_shift_m "
                     f"{cfg.tactile_shift_m}; pass --tactile-pad-hw-m H_M,W_M or --tactile-shift-m 0")


def camera_of(ds, kind) -> dict | None:
    """The camera pi_vis's images came from, as the insertion set records it (``recordings.collection_metadata.
    camera_record``: class, model, intrinsics, mount); None for pi_tac. A store without a ``model`` (made before the
    sim's camera models) was made with the legacy camera, and the trees read a missing model so."""
    return ds.metadata.get("camera") if kind.name == "vis" else None


def training_samples(data: LoadedSet, kind, cfg, ds) -> LoadedSet:
    """The samples a training uses: all of them, or with ``vis_unrotated_only`` (pi_vis) those without extra gripper
    rotation (``models.data.unrotated_index``); ValueError when that leaves none. ``cfg``: a ModelConfig or its
    dict (a checkpoint's ``meta["config"]``)."""
    only = cfg.get("vis_unrotated_only", False) if isinstance(cfg, dict) else cfg.vis_unrotated_only
    if not (kind.name == "vis" and only):
        return data
    return subset(data, unrotated_index(ds))


def dataset_record(data_path: Path, ds, data: LoadedSet, train_set: LoadedSet, val_set: LoadedSet) -> dict:
    """A checkpoint's ``meta["dataset"]``: the set, its split by grasp, and the target its labels are offsets from
    (the execution compares that with the cell state's)."""
    return {"path": str(data_path), "id": ds.dataset_id, "kind": ds.kind, "n_samples": len(data),
            "n_train": len(train_set), "n_val": len(val_set),
            "n_grasps_train": int(len(np.unique(train_set.grasp_ids))),
            "val_grasp_ids": sorted(int(g) for g in np.unique(val_set.grasp_ids)),
            "collection_target": collection_target(ds.metadata)}


def validation_loss(model, norm: Normalisation, data: LoadedSet, cfg: ModelConfig) -> float:
    """Mean MSE over at most ``cfg.eval_curve_max_samples`` evenly spread validation samples (no jitter)."""
    index = np.unique(np.linspace(0, len(data) - 1, min(len(data), cfg.eval_curve_max_samples)).astype(int))
    model.eval()
    with torch.inference_mode():
        losses = [batch_loss(model, norm, data, index[i:i + cfg.eval_batch_size], cfg, None).item()
                  * len(index[i:i + cfg.eval_batch_size]) for i in range(0, len(index), cfg.eval_batch_size)]
    model.train()
    return float(sum(losses) / len(index))


def fit_normalisation(train_set: LoadedSet, kind, cfg: ModelConfig, seed: int) -> Normalisation:
    """Standardisers fitted on the training split; with a pose baseline, the target one is fitted on the
    residuals the network learns, under one draw of the training pose noise."""
    pose_std = Standardiser.fit(train_set.poses, cfg.standardise_targets)
    targets = train_set.targets
    if kind.baseline_from_pose:
        noisy = pose_noise(train_set.poses, noisy_pose_columns(kind.pose_keys), cfg.pose_xy_noise_m,
                           torch.Generator().manual_seed(seed))
        targets = targets - pose_baseline(noisy, kind.baseline_from_pose)
    return Normalisation(cfg.input_hw, cfg.image_mean, cfg.image_std, pose_std,
                         Standardiser.fit(targets, cfg.standardise_targets), kind.baseline_from_pose or None,
                         image_crop(kind, cfg))


def image_crop(kind, cfg: ModelConfig) -> tuple:
    """The crop of ``kind``'s images: the config's ``vis_crop`` for pi_vis, none for pi_tac."""
    return tuple(cfg.vis_crop) if kind.name == "vis" else ()


#: The config fields that shape the network or its input: a continued training must keep them.
NETWORK_FIELDS = ("backbone", "input_hw", "vis_crop", "vis_pooling", "vis_keypoints", "vis_keypoint_stages")


def initial_network(path: Path, kind_name: str, cfg: ModelConfig, dataset_id: str, seed: int) -> tuple:
    """(network, normalisation, its metadata) of checkpoint ``path`` to continue training from; ValueError
    when it was trained for another kind, network, input, dataset or seed (another split of the grasps)."""
    model, meta = load_checkpoint(path, kind_name)
    old = meta["config"]
    changed = [f"{k} {old.get(k)!r} -> {getattr(cfg, k)!r}" for k in NETWORK_FIELDS
               if tuple(np.atleast_1d(old.get(k, ()))) != tuple(np.atleast_1d(getattr(cfg, k)))]
    if meta["dataset"]["id"] != dataset_id:
        changed.append(f"dataset {meta['dataset']['id']} -> {dataset_id}")
    if meta["seed"] != seed:
        changed.append(f"seed {meta['seed']} -> {seed} (the held-out grasps would change)")
    if changed:
        raise ValueError(f"--init-from {path}: trained with another setting, cannot continue it: " + "; ".join(changed))
    return model.train(), Normalisation.from_json(meta["normalisation"]), meta


@contextlib.contextmanager
def stop_requests():
    """While training: SIGTERM and SIGINT set ``stop["signal"]`` instead of killing the run; restored on exit.
    Only Python's main thread may handle signals: elsewhere (a worker thread) they keep their handlers."""
    stop = {"signal": None}
    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)} if in_main else {}

    def request(signum, _frame):
        stop["signal"] = signal.Signals(signum).name

    for s in previous:
        signal.signal(s, request)
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def train(kind_name: str, data_path: Path, out: Path, cfg: ModelConfig, config_name: str, seed: int,
          init_from: Path | None = None) -> dict:
    """Train (from scratch, or on from checkpoint ``init_from``), save the checkpoint, its learning curve and
    its evaluation; return the evaluation report."""
    kind = configured_kind(get_kind(kind_name), cfg)
    torch.manual_seed(seed)
    ds = open_dataset(data_path)
    data = training_samples(load_set(ds, kind, cfg.input_hw, image_crop(kind, cfg)), kind, cfg, ds)
    train_idx, val_idx = split_by_grasp(data.grasp_ids, cfg.val_fraction, seed)
    train_set, val_set = subset(data, train_idx), subset(data, val_idx)
    steps_before, init = 0, None
    if init_from is None:
        norm = fit_normalisation(train_set, kind, cfg, seed)
        model = build_network(kind.name, cfg.backbone, dataclasses.asdict(cfg)).train()
    else:
        model, norm, old = initial_network(init_from, kind.name, cfg, ds.dataset_id, seed)
        steps_before = int(old.get("steps_total", old["steps"]))
        init = {"path": str(init_from), "sha256": file_sha256(init_from), "steps_total": steps_before}
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    schedule = torch.optim.lr_scheduler.StepLR(optimiser, step_size=cfg.lr_decay_every_steps,
                                               gamma=cfg.lr_decay_gamma)
    pad_hw_m = tactile_pad_hw_m(ds, cfg) if kind.name == "tac" and cfg.tactile_shift_m > 0 else ()
    generator = torch.Generator().manual_seed(seed + steps_before)  # a continuation draws new batches
    curve = {"step": [], "train_loss": [], "val_step": [], "val_loss": []}
    start = time.monotonic()
    bar = tqdm(range(1, cfg.steps + 1), desc=f"pi_{kind.name}", unit="step")
    steps_done = 0
    with stop_requests() as stop:
        for step in bar:
            if stop["signal"]:
                break
            index = torch.randint(len(train_set), (cfg.batch_size,), generator=generator).numpy()
            loss = batch_loss(model, norm, train_set, index, cfg, generator, kind.pose_keys, pad_hw_m)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            schedule.step()
            steps_done = step
            curve["step"].append(step)
            curve["train_loss"].append(loss.item())
            if step % cfg.eval_every_steps == 0 or step == cfg.steps:
                curve["val_step"].append(step)
                curve["val_loss"].append(validation_loss(model, norm, val_set, cfg))
            bar.set_postfix(loss=f"{loss.item():.4f}",
                            val=f"{curve['val_loss'][-1]:.4f}" if curve["val_loss"] else "-",
                            lr=f"{schedule.get_last_lr()[0]:.2e}")
    bar.close()
    if stop["signal"]:
        if steps_done == 0:
            raise KeyboardInterrupt(f"training stopped by {stop['signal']} before its first step; nothing saved")
        print(f"{stop['signal']}: stopped after step {steps_done} of {cfg.steps}; saving the network as it is",
              file=sys.stderr)
        if not curve["val_step"] or curve["val_step"][-1] != steps_done:
            curve["val_step"].append(steps_done)
            curve["val_loss"].append(validation_loss(model, norm, val_set, cfg))
    wall_s = time.monotonic() - start
    model.eval()
    if cfg.checkpoint_float16:
        round_to_float16(model)
    refit = None
    if kind.name in cfg.head_refit:
        refit = refit_head(model, norm, train_set, lambdas=cfg.head_refit_lambdas, folds=cfg.head_refit_folds,
                           pose_columns=noisy_pose_columns(kind.pose_keys), noise_m=cfg.pose_xy_noise_m,
                           batch_size=cfg.eval_batch_size, seed=seed)
        if cfg.checkpoint_float16:
            round_to_float16(model)
    report = error_report(kind.name, predict_si(model, norm, val_set, cfg.eval_batch_size), val_set,
                          cfg.distance_bins_mm)
    meta = {
        "network": {"class": type(model).__name__, "backbone": cfg.backbone, "weights": "none (from scratch)"},
        "config_name": config_name, "config": dataclasses.asdict(cfg), "normalisation": norm.to_json(),
        "image_shape": list(ds.specs[kind.image_key].shape), "pose_keys": list(kind.pose_keys), "pose_sign": kind.pose_sign,
        "target_keys": list(kind.target_keys),
        "dataset": dataset_record(data_path, ds, data, train_set, val_set),
        "camera": camera_of(ds, kind),
        "tactile_pad_hw_m": list(pad_hw_m) or None, "head_refit": refit,
        "steps": steps_done, "steps_planned": cfg.steps, "stopped_by": stop["signal"], "seed": seed,
        "init_from": init, "steps_total": steps_before + steps_done,
        "train_wall_s": wall_s, "final_train_loss": curve["train_loss"][-1],
        "evaluation": report["overall"], "software": software_versions(), "checkpoint_format_version": FORMAT_VERSION,
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }
    save_checkpoint(out, kind.name, model, meta, float16_params=cfg.checkpoint_float16)
    plot_learning_curve(curve, out.with_name(out.stem + ".curve.png"), f"pi_{kind.name} ({cfg.backbone})")
    report["checkpoint"], report["dataset"], report["train_wall_s"] = str(out), str(data_path), wall_s
    report["steps"], report["stopped_by"] = steps_done, stop["signal"]
    write_report(report, out.with_name(out.stem + ".eval"))
    return report


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["bc"]:  # the BC baseline's policy, on demonstrations: its own options (models/bc_train.py)
        from models.bc_train import main as bc_main

        return bc_main(argv[1:])
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("kind", choices=["tac", "vis", "bc"],
                   help="pi_tac (alignment set), pi_vis (insertion set), or the BC baseline's policy (demonstrations, "
                        "trees/demonstrate.py; its options: models/train.py bc --help)")
    p.add_argument("--data", required=True, type=Path, help="dataset store (recordings/NAME)")
    p.add_argument("--out", required=True, type=Path, help="checkpoint file (.pt)")
    p.add_argument("--seed", type=int, default=0, help="seed of the split, the initialisation and the jitter")
    add_config_args(p)
    p.add_argument("--init-from", type=Path, default=None, metavar="CKPT",
                   help="continue from this checkpoint (same kind, network, dataset and seed); Adam restarts at --lr")
    args = p.parse_args(argv)
    try:
        report = train(args.kind, args.data, args.out, config_from_args(args), args.config, args.seed,
                       args.init_from)
    except (ValueError, FileNotFoundError) as e:  # a CheckpointError is a ValueError
        p.error(str(e))
    if report["stopped_by"]:  # saved, but not the training asked for: 128 + the signal, as a shell reports it
        sys.exit(128 + signal.Signals[report["stopped_by"]].value)


if __name__ == "__main__":
    sys.exit(main())
