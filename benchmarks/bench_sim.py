"""Benchmark of the simulated cell: prints a table of sim speed and per-call costs on this machine.

    python benchmarks/bench_sim.py [--repeats N]

Rows: sim seconds per wall second in free motion and in contact, ms per wrist render at 96, 128 and
224 px and of the realsense-roi camera model, ms per tactile frame (320x240), ms per 1 kHz control step (controller + physics + sensors).
"""
from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from drivers import frames
from drivers.protocol import Frame, MotionStatus, WrenchLimit
from drivers.sim import make_sim_cell
from drivers.sim.config import SimConfig, with_camera_model

PERIOD_S = 0.01


def _realtime_factor(cell, start_motion) -> float:
    sim0, wall0 = cell.clock.now(), time.perf_counter()
    start_motion()
    while cell.arm.motion_state().status is MotionStatus.RUNNING:
        cell.clock.advance(PERIOD_S)
    return (cell.clock.now() - sim0) / (time.perf_counter() - wall0)


def _ms_per_call(fn, repeats: int) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - t0) / repeats * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=50)
    args = ap.parse_args()
    rows = []
    cell = make_sim_cell(seed=0)
    limit = WrenchLimit(15.0, 2.0)
    rows.append(("sim s per wall s, free motion (10 cm moves)", _realtime_factor(
        cell, lambda: cell.arm.move_by(frames.translation(0.1, 0, 0), Frame.ROBOT, limit, speed_scale=1.0))))
    cell.arm.teach()  # part seated and held: every step below is in contact
    rows.append(("sim s per wall s, in contact (seated, pushing 1 mm sideways)", _realtime_factor(
        cell, lambda: cell.arm.move_by(frames.translation(0.001, 0, 0), Frame.GRIPPER, WrenchLimit(30.0)))))
    world = cell.info["world"]
    rows.append(("ms per 1 kHz control step in contact", _ms_per_call(world.step, args.repeats * 10)))
    rows.append(("ms per tactile frame 320x240 (render + noise)", _ms_per_call(cell.tactile.read, args.repeats)))
    cell.close()
    for px in (96, 128, 224):
        cfg = SimConfig(camera=replace(SimConfig().camera, width_px=px, height_px=px))
        c = make_sim_cell(seed=0, config=cfg)
        rows.append((f"ms per wrist render {px}x{px}", _ms_per_call(c.camera.read, args.repeats)))
        c.close()
    c = make_sim_cell(seed=0, config=with_camera_model(SimConfig(), "realsense-roi"))
    k = c.camera.intrinsics
    rows.append((f"ms per wrist render realsense-roi {k.width}x{k.height} ({c.camera.config.supersampling}x"
                 f"{c.camera.config.supersampling} supersampled, nist board)", _ms_per_call(c.camera.read, args.repeats)))
    c.close()
    width = max(len(r[0]) for r in rows)
    print(f"{'measure'.ljust(width)} | value")
    print(f"{'-' * width}-|-------")
    for name, value in rows:
        print(f"{name.ljust(width)} | {value:8.3f}")


if __name__ == "__main__":
    main()
