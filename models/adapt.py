"""Adapt a trained pi_tac or pi_vis to a set collected against another target: the network and its normalisation
kept, its linear head refit by ridge regression (models/head_refit.py) on the new set's training grasps, evaluated
on its held-out grasps.

Why (project, not in the paper): a policy's labels are offsets from the refined target T~_R_h its set was collected
against. A new calibration (a re-refined target, a changed cell) moves the labels of the same images by a near
constant, which the head carries; the features the backbone learnt from the images stay. A set of a few hundred
samples collected against the new target then adapts the policy in minutes instead of a training of hours. The
held-out figure of the new set says whether that holds; a set it does not fit needs ``models/train.py``.

python models/adapt.py --checkpoint OLD.pt --data NEW_STORE --out NEW.pt [--seed S] [--val-fraction F]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python models/adapt.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.checkpoint import file_sha256, load_checkpoint
from models.data import load_set, split_by_grasp, subset
from models.head_refit import held_out_report, refit_configured, refit_settings, save_refit
from models.kinds import configured_kind, kind_for_dataset
from models.normalisation import Normalisation
from models.train import dataset_record, training_samples
from recordings import open_dataset


def adapt_checkpoint(checkpoint: Path, data_path: Path, out: Path, seed: int | None = None,
                     val_fraction: float | None = None) -> dict:
    """Refit the head of ``checkpoint`` on the training grasps of the set at ``data_path`` (split by grasp with
    ``seed`` and ``val_fraction``, default the checkpoint's), save it to ``out`` with the new set as its dataset and
    the old one under ``adapted_from``, write its held-out evaluation next to it; the report."""
    ds = open_dataset(data_path)
    kind0 = kind_for_dataset(ds.kind)
    model, meta = load_checkpoint(checkpoint, kind0.name)
    cfg = meta["config"]
    kind = configured_kind(kind0, cfg)
    if ds.dataset_id == meta["dataset"]["id"]:
        raise ValueError(f"{data_path}: the set {checkpoint} was trained on; refit its head with models/head_refit.py")
    seed = int(meta["seed"] if seed is None else seed)
    val_fraction = float(cfg["val_fraction"] if val_fraction is None else val_fraction)
    norm = Normalisation.from_json(meta["normalisation"])
    data = training_samples(load_set(ds, kind, norm.input_hw, norm.crop), kind, cfg, ds)
    train_idx, val_idx = split_by_grasp(data.grasp_ids, val_fraction, seed)
    train_set, val_set = subset(data, train_idx), subset(data, val_idx)
    before = held_out_report(model, norm, kind, cfg, val_set)
    lambdas, folds = refit_settings(cfg)
    record = refit_configured(model, norm, kind, cfg, train_set, lambdas=lambdas, folds=folds, seed=seed)
    report = held_out_report(model, norm, kind, cfg, val_set)
    record["command"] = (f"python models/adapt.py --checkpoint {checkpoint} --data {data_path} --out {out} "
                         f"--seed {seed} --val-fraction {val_fraction:g}")
    adapted_from = {"path": str(checkpoint), "sha256": file_sha256(checkpoint),
                    "dataset": meta["dataset"], "evaluation": meta.get("evaluation"),
                    "held_out_before": before["overall"]}
    meta = {**meta, "dataset": dataset_record(data_path, ds, data, train_set, val_set), "seed": seed,
            "config": {**cfg, "val_fraction": val_fraction}, "head_refit": record, "adapted_from": adapted_from,
            "evaluation": report["overall"]}
    report["held_out_before"] = before["overall"]
    return save_refit(out, kind, model, meta, report, data_path, record)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True, type=Path, help="trained pi_tac or pi_vis checkpoint (.pt)")
    p.add_argument("--data", required=True, type=Path, help="a set of the same kind, collected against the new target")
    p.add_argument("--out", required=True, type=Path, help="adapted checkpoint (.pt)")
    p.add_argument("--seed", type=int, default=None, help="seed of the split by grasp (default: the checkpoint's)")
    p.add_argument("--val-fraction", type=float, default=None,
                   help="share of the new set's grasps held out (default: the checkpoint's)")
    args = p.parse_args(argv)
    if args.val_fraction is not None and not 0.0 < args.val_fraction < 1.0:
        p.error(f"--val-fraction: expected a share in (0, 1), got {args.val_fraction}")
    try:
        adapt_checkpoint(args.checkpoint, args.data, args.out, args.seed, args.val_fraction)
    except (ValueError, FileNotFoundError) as e:  # CheckpointError is a ValueError
        p.error(str(e))


if __name__ == "__main__":
    main()
