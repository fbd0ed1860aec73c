"""Benchmark of the wrist camera's observability: how much the image changes per 0.1 to 1 mm of gripper motion.

    python benchmarks/bench_camera_observability.py [--cameras legacy-128,realsense-roi] [--heights-mm 24,21,18,15,12]
        [--repeats N] [--seed S] [--noise] [--randomize] [--no-linearity]

Issue 24's measurement, for each camera model: the part seated by the simulated operator at the scenario's grasp,
the gripper (part held) placed in F_R at ``translation(dx, dy, h) @ T_seated`` and the image rendered again, no
physics in between (drivers/sim/camera_probe.py); image noise and domain randomisation off unless asked for.

Rows: camera x height h above the seated pose (default: Algorithm 1's servo heights, every other d_z = 1.5 mm step
from 2 z_min = 24 mm down to z_min = 12 mm on the sim). Columns: for a motion along x and along y of F_R of 0.1,
0.2, 0.5 and 1 mm, ``grey/shift``: the mean absolute grey change (levels, float luma) and the shift that phase
correlation finds between the two images (px, its norm); ``%>1``: the pixels whose grey changed by more than one
level for 0.1 mm; ``px/mm``: the pinhole scale at the receptacle's face centre (focal length over its depth in the
camera); ``ms``: the mean wall time of one ``camera.read()`` (render, supersampling, noise as configured).

A camera is a model name of drivers/sim/config.py ``CAMERA_MODELS`` with optional suffixes: ``+plain`` / ``+nist``
(another board) and ``+ssN`` (another supersampling), e.g. ``legacy-128+nist`` or ``realsense-roi+ss1``.

The second table (off with ``--no-linearity``) is the sub-pixel response: the image sequence over x = 0 to 0.4 mm in
0.025 mm steps at 18 mm, each image's change projected on the 0.4 mm change; 0 is a response linear in the motion,
aliased edges (no supersampling) move in steps and deviate.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from drivers.sim import make_sim_cell
from drivers.sim.camera_probe import CameraProbe, grey, image_change
from drivers.sim.config import BoardConfig, DomainRandomization, SimConfig, with_camera_model

STEPS_MM = (0.1, 0.2, 0.5, 1.0)
DEFAULT_CAMERAS = "legacy-128,realsense-roi"
DEFAULT_HEIGHTS_MM = "24,21,18,15,12"
SWEEP_MM = np.round(np.arange(0.0, 0.4001, 0.025), 3)
SWEEP_HEIGHT_M = 0.018


def camera_config(spec: str, noise: bool, randomize: bool) -> SimConfig:
    """The SimConfig of a camera spec ``MODEL[+plain|+nist][+ssN]``."""
    name, *mods = spec.split("+")
    config = with_camera_model(SimConfig(), name)
    for m in mods:
        if m in ("plain", "nist"):
            config = dataclasses.replace(config, board=BoardConfig(style=m))
        elif m.startswith("ss") and m[2:].isdigit() and int(m[2:]) >= 1:
            config = dataclasses.replace(config, camera=dataclasses.replace(config.camera, supersampling=int(m[2:])))
        else:
            raise ValueError(f"camera {spec!r}: unknown suffix {m!r} (expected plain, nist or ssN)")
    camera = config.camera if noise else dataclasses.replace(config.camera, noise_std=0.0)
    return dataclasses.replace(config, camera=camera, randomization=DomainRandomization(enabled=randomize))


def _ms_per_read(camera, repeats: int) -> float:
    t0 = time.perf_counter()
    for _ in range(repeats):
        camera.read()
    return (time.perf_counter() - t0) / repeats * 1e3


def observability_rows(spec: str, heights_m, *, seed: int, repeats: int, noise: bool, randomize: bool) -> list:
    """One dict per height: the changes for each step along x and y, the 0.1 mm changed fractions, px/mm, ms."""
    cell = make_sim_cell(seed=seed, config=camera_config(spec, noise, randomize))
    try:
        probe = CameraProbe(cell)
        rows = []
        for h in heights_m:
            base = probe.image(0.0, 0.0, h)
            row = {"camera": spec, "height_mm": h * 1e3, "px_per_mm": probe.px_per_mm(h),
                   "ms": _ms_per_read(cell.camera, repeats), "shape": base.shape}
            for axis in "xy":
                for s in STEPS_MM:
                    d = (s * 1e-3, 0.0) if axis == "x" else (0.0, s * 1e-3)
                    row[axis, s] = image_change(base, probe.image(*d, h))
            rows.append(row)
        return rows
    finally:
        cell.close()


def linearity(spec: str, *, seed: int) -> dict:
    """The sub-pixel response of ``spec`` (noise and randomisation off) to x = 0 to 0.4 mm at 18 mm."""
    config = camera_config(spec, noise=False, randomize=False)
    cell = make_sim_cell(seed=seed, config=config)
    try:
        probe = CameraProbe(cell)
        images = [grey(probe.image(s * 1e-3, 0.0, SWEEP_HEIGHT_M)) for s in SWEEP_MM]
        t0 = time.perf_counter()
        cell.camera.read()
        ms = (time.perf_counter() - t0) * 1e3
    finally:
        cell.close()
    d = images[-1] - images[0]
    if (d * d).sum() < 1e-9:  # the sweep changes nothing: no response to be linear
        return {"camera": spec, "supersampling": config.camera.supersampling, "board": config.board.style,
                "max_deviation": None, "ms": ms}
    response = np.array([float(((im - images[0]) * d).sum() / (d * d).sum()) for im in images])
    return {"camera": spec, "supersampling": config.camera.supersampling, "board": config.board.style,
            "max_deviation": float(np.max(np.abs(response - SWEEP_MM / SWEEP_MM[-1]))), "ms": ms}


def print_table(rows: list) -> None:
    head = ["camera", "image", "h mm"] + [f"{a} {s:g} mm" for a in "xy" for s in STEPS_MM] + \
           ["x0.1 %>1", "y0.1 %>1", "px/mm", "ms"]
    lines = []
    for r in rows:
        cells = [r["camera"], f"{r['shape'][1]}x{r['shape'][0]}", f"{r['height_mm']:.1f}"]
        cells += [f"{r[a, s]['mean_abs_grey']:.3f}/{r[a, s]['shift_norm_px']:.2f}" for a in "xy" for s in STEPS_MM]
        cells += [f"{100 * r['x', 0.1]['changed_fraction']:.1f}", f"{100 * r['y', 0.1]['changed_fraction']:.1f}",
                  f"{r['px_per_mm']:.2f}", f"{r['ms']:.1f}"]
        lines.append(cells)
    width = [max(len(h), *(len(c[i]) for c in lines)) for i, h in enumerate(head)]
    print("| " + " | ".join(h.ljust(w) for h, w in zip(head, width)) + " |")
    print("|" + "|".join("-" * (w + 2) for w in width) + "|")
    for c in lines:
        print("| " + " | ".join(v.ljust(w) for v, w in zip(c, width)) + " |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cameras", default=DEFAULT_CAMERAS, help=f"comma-separated camera specs (default {DEFAULT_CAMERAS})")
    ap.add_argument("--heights-mm", default=DEFAULT_HEIGHTS_MM,
                    help=f"heights above the seated pose, mm (default {DEFAULT_HEIGHTS_MM})")
    ap.add_argument("--repeats", type=int, default=5, help="reads per row for the ms column")
    ap.add_argument("--seed", type=int, default=0, help="the sim cell's seed")
    ap.add_argument("--noise", action="store_true", help="keep the camera's image noise")
    ap.add_argument("--randomize", action="store_true", help="domain randomisation on (DomainRandomization)")
    ap.add_argument("--no-linearity", action="store_true", help="skip the sub-pixel response table")
    args = ap.parse_args(argv)
    heights = [float(h) * 1e-3 for h in args.heights_mm.split(",")]
    specs = [c for c in args.cameras.split(",") if c]
    print(f"wrist-image change per gripper motion in F_R above the seated pose (seed {args.seed}; noise "
          f"{'on' if args.noise else 'off'}, domain randomisation {'on' if args.randomize else 'off'}); "
          "cells: mean |grey change| (levels) / phase-correlation shift (px)")
    rows = []
    for spec in specs:
        rows += observability_rows(spec, heights, seed=args.seed, repeats=args.repeats, noise=args.noise,
                                   randomize=args.randomize)
    print_table(rows)
    if not args.no_linearity:
        print(f"\nsub-pixel response to x = 0 to {SWEEP_MM[-1]:g} mm at {SWEEP_HEIGHT_M * 1e3:g} mm (0: linear)")
        print("| camera | board | supersampling | max deviation from linear | ms |")
        print("|---|---|---|---|---|")
        for spec in specs:
            r = linearity(spec, seed=args.seed)
            dev = "no change" if r["max_deviation"] is None else f"{r['max_deviation']:.3f}"
            print(f"| {r['camera']} | {r['board']} | {r['supersampling']} | {dev} | {r['ms']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
