"""Closed-form refit of a trained policy's linear head: ridge regression on the frozen backbone's features.

Why (project, not in the paper): Adam's last iterate at a learning rate still near 1e-3 leaves the head
off by a constant. The first shipped pi_tac (548 samples, 1200 steps) was biased by -0.011 rad in beta and
+0.097 mm in x on its own training split, the same on held-out grasps, and its eval-mode BatchNorm
statistics differ from the training batches' as well. Refitting the head by least squares on the
eval-mode features of the un-jittered training split removes that offset. The ridge strength is chosen
by K-fold cross-validation over whole grasps of the training split, so the held-out grasps stay unseen.
pi_vis's pose inputs get the training's pose noise (several draws): with exact poses its residual target
is zero and the refit would discard what the image says.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python models/head_refit.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import torch

from models.augment import noisy_pose_columns, pose_noise
from models.checkpoint import file_sha256, load_checkpoint, round_to_float16, save_checkpoint
from models.config import ModelConfig
from models.data import LoadedSet, load_set, subset, unrotated_index
from models.evaluate import error_report, predict_si, write_report
from models.kinds import configured_kind, kind_for_dataset
from models.normalisation import Normalisation
from recordings import open_dataset


def backbone_features(model, norm, data: LoadedSet, batch_size: int) -> np.ndarray:
    """Eval-mode backbone latents (N, L) of every sample of ``data``, float64."""
    if len(data) == 0:
        raise ValueError("head refit: no training samples")
    model.eval()
    out = []
    with torch.inference_mode():
        for i in range(0, len(data), batch_size):
            out.append(model.backbone(norm.images(data.images[i:i + batch_size])).double().numpy())
    return np.concatenate(out)


def ridge(X: np.ndarray, Y: np.ndarray, lam: float) -> tuple:
    """(W (L, K), b (K,)) minimising |X W + b - Y|^2 + lam |W|^2 (the intercept is not penalised)."""
    x_mean, y_mean = X.mean(axis=0), Y.mean(axis=0)
    Xc, Yc = X - x_mean, Y - y_mean
    W = np.linalg.solve(Xc.T @ Xc + lam * np.eye(X.shape[1]), Xc.T @ Yc)
    return W, y_mean - x_mean @ W


def grasp_folds(grasp_ids: np.ndarray, k: int, seed: int) -> np.ndarray:
    """A fold index in [0, k) per sample; all samples of one grasp share a fold."""
    grasps = np.unique(grasp_ids)
    if len(grasps) < 2:
        raise ValueError(f"head refit: {len(grasps)} training grasp(s); cross-validation needs at least 2")
    fold_of = dict(zip(np.random.default_rng(seed).permutation(grasps), np.arange(len(grasps)) % k))
    return np.array([fold_of[g] for g in grasp_ids])


def design(features: np.ndarray, norm, data: LoadedSet, pose_columns: tuple, noise_m: float, draws: int,
           seed: int) -> tuple:
    """(inputs (N*draws, L+P), standardised targets, grasp ids) of the head: the latent, concatenated with the
    standardised pose inputs under ``draws`` draws of the training's pose noise (one draw without poses)."""
    if data.poses.shape[1] == 0:
        return features, norm.targets(data.targets, data.poses).double().numpy(), data.grasp_ids
    g = torch.Generator().manual_seed(seed)
    X, Y = [], []
    for _ in range(max(1, draws) if noise_m > 0 else 1):
        poses = pose_noise(data.poses, pose_columns, noise_m, g)
        X.append(np.hstack([features, norm.poses(poses).double().numpy()]))
        Y.append(norm.targets(data.targets, poses).double().numpy())
    return np.concatenate(X), np.concatenate(Y), np.tile(data.grasp_ids, len(X))


def refit_head(model, norm, train_set: LoadedSet, *, lambdas: tuple, folds: int, pose_columns: tuple = (),
               noise_m: float = 0.0, noise_draws: int = 8, batch_size: int = 128, seed: int = 0) -> dict:
    """Replace ``model.head``'s weights by the ridge fit with the cross-validated strength; return a record
    of the choice (every strength's CV mean squared error, the training MSE before and after)."""
    if not lambdas or min(lambdas) <= 0:
        raise ValueError(f"head refit lambdas {lambdas!r}: expected positive values")
    X, Y, gid = design(backbone_features(model, norm, train_set, batch_size), norm, train_set, pose_columns,
                       noise_m, noise_draws, seed)
    folds = min(folds, len(np.unique(gid)))  # fewer grasps than folds: leave one grasp out
    fold = grasp_folds(gid, folds, seed)
    W0 = model.head.weight.detach().double().numpy()
    b0 = model.head.bias.detach().double().numpy()
    cv = []
    for lam in lambdas:
        sq = 0.0
        for k in range(folds):
            W, b = ridge(X[fold != k], Y[fold != k], lam)
            sq += float(((X[fold == k] @ W + b - Y[fold == k]) ** 2).sum())
        cv.append(sq / Y.size)
    best = float(lambdas[int(np.argmin(cv))])
    W, b = ridge(X, Y, best)
    with torch.no_grad():
        model.head.weight.copy_(torch.from_numpy(W.T).to(model.head.weight.dtype))
        model.head.bias.copy_(torch.from_numpy(b).to(model.head.bias.dtype))
    return {"lambda": best, "lambdas": [float(v) for v in lambdas], "cv_mse": cv, "folds": folds,
            "rows": int(len(Y)), "train_mse_before": float(((X @ W0.T + b0 - Y) ** 2).mean()),
            "train_mse_after": float(((X @ W + b - Y) ** 2).mean())}


def refit_settings(cfg: dict, lambdas: tuple | None = None, folds: int | None = None) -> tuple:
    """(ridge strengths, folds) of a refit: those given, else a checkpoint config's, else ModelConfig's defaults."""
    default = ModelConfig()
    return (tuple(lambdas or cfg.get("head_refit_lambdas") or default.head_refit_lambdas),
            int(folds or cfg.get("head_refit_folds") or default.head_refit_folds))


def refit_configured(model, norm, kind, cfg: dict, train_set: LoadedSet, *, lambdas: tuple, folds: int,
                     seed: int) -> dict:
    """:func:`refit_head` with a checkpoint config's pose noise and batch size, then its float16 rounding; the
    record."""
    record = refit_head(model, norm, train_set, lambdas=lambdas, folds=folds,
                        pose_columns=noisy_pose_columns(kind.pose_keys), noise_m=cfg.get("pose_xy_noise_m", 0.0),
                        batch_size=cfg["eval_batch_size"], seed=seed)
    if cfg.get("checkpoint_float16"):
        round_to_float16(model)
    return record


def held_out_report(model, norm, kind, cfg: dict, val_set: LoadedSet) -> dict:
    """The error report of ``model`` on ``val_set`` with a checkpoint config's batch size and distance bins."""
    return error_report(kind.name, predict_si(model, norm, val_set, cfg["eval_batch_size"]), val_set,
                        tuple(cfg["distance_bins_mm"]))


def save_refit(out: Path, kind, model, meta: dict, report: dict, data_path: Path, record: dict) -> dict:
    """Save the refit ``model`` with ``meta`` to ``out``, write ``report`` (naming the checkpoint, the set and the
    refit) next to it as ``<stem>.eval``; the report."""
    save_checkpoint(out, kind.name, model, meta, float16_params=bool(meta["config"].get("checkpoint_float16")))
    report["checkpoint"], report["dataset"], report["head_refit"] = str(out), str(data_path), record
    write_report(report, out.with_name(out.stem + ".eval"))
    return report


def refit_checkpoint(checkpoint: Path, data_path: Path, out: Path, lambdas: tuple | None = None,
                     folds: int | None = None) -> dict:
    """Refit the head of a saved checkpoint on the training split of the dataset it was trained on, save it to
    ``out`` with the refit recorded in its metadata, write its held-out evaluation next to it; the report."""
    ds = open_dataset(data_path)
    model, meta = load_checkpoint(checkpoint, kind_for_dataset(ds.kind).name)
    kind = configured_kind(kind_for_dataset(ds.kind), meta["config"])
    if ds.dataset_id != meta["dataset"]["id"]:
        raise ValueError(f"{data_path}: dataset {ds.dataset_id}, but {checkpoint} was trained on "
                         f"{meta['dataset']['id']} ({meta['dataset']['path']}); the refit needs its training split")
    cfg = meta["config"]
    norm = Normalisation.from_json(meta["normalisation"])
    data = load_set(ds, kind, norm.input_hw, norm.crop)
    if kind.name == "vis" and cfg.get("vis_unrotated_only"):  # the samples it was trained on
        data = subset(data, unrotated_index(ds))
    if len(data) != meta["dataset"]["n_samples"]:
        raise ValueError(f"{data_path}: {len(data)} samples now, {meta['dataset']['n_samples']} when {checkpoint} "
                         "was trained; the refit needs the same training split")
    is_val = np.isin(data.grasp_ids, meta["dataset"]["val_grasp_ids"])
    train_set, val_set = subset(data, np.flatnonzero(~is_val)), subset(data, np.flatnonzero(is_val))
    lambdas, folds = refit_settings(cfg, lambdas, folds)
    record = refit_configured(model, norm, kind, cfg, train_set, lambdas=lambdas, folds=folds, seed=meta["seed"])
    report = held_out_report(model, norm, kind, cfg, val_set)
    record["command"] = f"python models/head_refit.py --checkpoint {checkpoint} --data {data_path} --out {out}"
    record["refit_of_sha256"] = file_sha256(checkpoint)
    meta = {**meta, "head_refit": record, "evaluation": report["overall"],
            "config": {**cfg, "head_refit": sorted({*cfg.get("head_refit", ()), kind.name}),
                       "head_refit_lambdas": list(lambdas), "head_refit_folds": folds}}
    return save_refit(out, kind, model, meta, report, data_path, record)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, type=Path, help="trained checkpoint (.pt)")
    p.add_argument("--data", required=True, type=Path, help="the dataset store it was trained on")
    p.add_argument("--out", required=True, type=Path, help="refit checkpoint (.pt); may be --checkpoint")
    p.add_argument("--lambdas", type=lambda s: tuple(float(v) for v in s.split(",")), default=None,
                   help="ridge strengths to cross-validate (default: the checkpoint's config, else 0.1,1,10,100)")
    p.add_argument("--folds", type=int, default=None, help="cross-validation folds over grasps (default 5)")
    args = p.parse_args(argv)
    try:
        refit_checkpoint(args.checkpoint, args.data, args.out, args.lambdas, args.folds)
    except (ValueError, FileNotFoundError) as e:  # CheckpointError is a ValueError
        p.error(str(e))


if __name__ == "__main__":
    main()
