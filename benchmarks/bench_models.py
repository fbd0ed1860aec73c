"""CPU latency per pi_tac / pi_vis query (through the inference wrappers) and seconds per training step; and the
shipped receptacle locator's query (models/locator.py) on its own camera's image size.

python benchmarks/bench_models.py [--configs default,paper] [--queries 30] [--train-steps 3] [--threads N]
                                  [--locator models/checkpoints/pi_vis_locator.npz]
Weights are random (a temporary checkpoint); only the time is measured.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from models.checkpoint import save_checkpoint  # noqa: E402
from models.config import get_config  # noqa: E402
from models.data import LoadedSet, Standardiser  # noqa: E402
from models.inference import DEFAULT_THREADS, TacPolicy, VisPolicy  # noqa: E402
from models.kinds import get_kind  # noqa: E402
from models.networks import build_network  # noqa: E402
from models.normalisation import Normalisation  # noqa: E402
from models.train import batch_loss  # noqa: E402


def _meta(cfg, kind, image_shape) -> tuple:
    """(metadata, normalisation) of an untrained policy, enough for the inference wrapper."""
    pose_dim = len(kind.pose_keys)
    norm = Normalisation(cfg.input_hw, cfg.image_mean, cfg.image_std,
                         Standardiser(np.zeros(pose_dim), np.ones(pose_dim)), Standardiser(np.zeros(3), np.ones(3)))
    meta = {"config": {"backbone": cfg.backbone}, "normalisation": norm.to_json(),
            "image_shape": list(image_shape), "pose_keys": list(kind.pose_keys)}
    return meta, norm


def query_latency_ms(cfg, kind_name, image_shape, queries, threads) -> np.ndarray:
    """Wall time (ms) of each of ``queries`` predictions after 5 warm-up queries."""
    kind = get_kind(kind_name)
    meta, _ = _meta(cfg, kind, image_shape)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.pt"
        save_checkpoint(path, kind_name, build_network(kind_name, cfg.backbone, dataclasses.asdict(cfg)), meta)
        policy = (TacPolicy if kind_name == "tac" else VisPolicy)(path, threads=threads)
    image = np.random.default_rng(0).integers(0, 255, image_shape, dtype=np.uint8)
    pose = () if kind_name == "tac" else (0.05, 1e-3, -1e-3)
    times = []
    for i in range(queries + 5):
        t = time.perf_counter()
        policy.predict(image, *pose)
        if i >= 5:
            times.append((time.perf_counter() - t) * 1e3)
    return np.asarray(times)


def train_step_s(cfg, kind_name, steps) -> float:
    """Median seconds per batch-``cfg.batch_size`` Adam step (jitter, forward, backward) after one warm-up."""
    kind = get_kind(kind_name)
    _, norm = _meta(cfg, kind, (*cfg.input_hw, 3))
    n = cfg.batch_size
    data = LoadedSet(torch.randint(0, 255, (n, 3, *cfg.input_hw), dtype=torch.uint8),
                     np.zeros((n, len(kind.pose_keys))), np.zeros((n, 3)), np.arange(n), np.zeros(n))
    model = build_network(kind_name, cfg.backbone, dataclasses.asdict(cfg)).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(0)
    times = []
    for i in range(steps + 1):
        t = time.perf_counter()
        loss = batch_loss(model, norm, data, np.arange(n), cfg, gen)
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t)
    return float(np.median(times))


def locator_latency_ms(path: Path, queries: int) -> tuple:
    """(ms per query, image shape) of the locator at ``path`` on an image that holds its template (the template
    pasted into noise at the place it was cut from)."""
    from models.locator import load_locator

    loc = load_locator(path)
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, loc.image_shape, dtype=np.uint8)
    t, l, h, w = loc.config.template_box_px
    image[t:t + h, l:l + w] = np.clip(loc.template, 0, 255).astype(np.uint8)[..., None]
    pose = tuple(float(v) for v in loc.feature_mean[2:])
    out = []
    for _ in range(queries):
        t0 = time.perf_counter()
        loc(image, pose)
        out.append((time.perf_counter() - t0) * 1e3)
    return np.array(out), loc.image_shape


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--configs", default="default,paper")
    p.add_argument("--queries", type=int, default=30)
    p.add_argument("--train-steps", type=int, default=3, help="timed training steps (0: skip)")
    p.add_argument("--threads", type=int, default=DEFAULT_THREADS)
    p.add_argument("--tactile-hw", default="240,320", help="tactile frame height,width (px)")
    p.add_argument("--camera-hw", default="480,640", help="camera frame height,width (px)")
    p.add_argument("--locator", type=Path, default=Path(__file__).resolve().parents[1] / "models" / "checkpoints"
                   / "pi_vis_locator.npz", help="receptacle locator to time ('' to skip)")
    args = p.parse_args(argv)
    shapes = {"tac": (*map(int, args.tactile_hw.split(",")), 3), "vis": (*map(int, args.camera_hw.split(",")), 3)}
    print(f"torch {torch.__version__}, {args.threads} threads, {torch.get_num_interop_threads()} interop")
    print("| config | backbone | input (px) | policy | query ms median | query ms p90 | train s/step (batch) |")
    print("|---|---|---|---|---|---|---|")
    for name in args.configs.split(","):
        cfg = get_config(name)
        for kind_name in ("tac", "vis"):
            lat = query_latency_ms(cfg, kind_name, shapes[kind_name], args.queries, args.threads)
            step = f"{train_step_s(cfg, kind_name, args.train_steps):.2f} ({cfg.batch_size})" if args.train_steps else "-"
            print(f"| {name} | {cfg.backbone} | {cfg.input_hw[0]}x{cfg.input_hw[1]} | pi_{kind_name} | "
                  f"{np.median(lat):.1f} | {np.percentile(lat, 90):.1f} | {step} |", flush=True)
    if str(args.locator) and args.locator.is_file():
        lat, image_shape = locator_latency_ms(args.locator, args.queries)
        shape = "x".join(map(str, image_shape[:2]))
        print(f"| locator | NCC + polynomial | {shape} | pi_vis | {np.median(lat):.2f} | {np.percentile(lat, 90):.2f} | "
              "fit: models/fit_locator.py |", flush=True)


if __name__ == "__main__":
    main()
