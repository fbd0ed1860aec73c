"""Tick overhead of the behaviour library: median µs per tick of a 30-node tree on the fake cell.

Run: python benchmarks/bench_ticks.py [--ticks N]. Times ``root.tick_once()`` alone (the fake cell's
``clock.advance`` is outside the timed region) with the arm in a long motion, so every tick walks the
conditions, the guard (one wrench read) and the running motion leaf.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import py_trees  # noqa: E402

from behaviours import (AttemptsBelow, IncrementAttempts, MoveBy, ReadCamera, ReadWrench,  # noqa: E402
                        ResetAttempts, WrenchBelow, WrenchGuard, params)
from drivers import frames  # noqa: E402
from drivers.fake import make_fake_cell  # noqa: E402
from drivers.protocol import WrenchLimit  # noqa: E402

LIMIT = WrenchLimit(force_n=20.0, torque_nm=2.0)
N_GROUPS = 5


def build_30_node_tree(cell, memory: bool):
    """root, ResetAttempts, 5 x [Sequence, ReadWrench, WrenchBelow, IncrementAttempts, AttemptsBelow],
    ReadCamera, WrenchGuard -> MoveBy: 30 nodes."""
    groups = []
    for i in range(N_GROUPS):
        groups.append(py_trees.composites.Sequence(f"Group{i}", memory=memory, children=[
            ReadWrench(f"ReadWrench{i}", cell.arm),
            WrenchBelow(f"WrenchBelow{i}", limits={"|f|": 100.0}),
            IncrementAttempts(f"Inc{i}"),
            AttemptsBelow(f"AttemptsBelow{i}", horizon=10**12),
        ]))
    move = MoveBy("LongMove", cell.arm, LIMIT, offset=frames.translation(z_m=0.01))
    root = py_trees.composites.Sequence("Bench", memory=memory, children=[
        ResetAttempts("Reset"), *groups, ReadCamera("Camera", cell.camera), WrenchGuard("Guard", move, cell.arm, LIMIT)])
    n = sum(1 for _ in root.iterate())
    assert n == 30, n
    return root


def time_ticks(root, clock, ticks: int, warmup: int = 200):
    samples, visited = [], 0
    for k in range(warmup + ticks):
        t0 = time.perf_counter_ns()
        n = 0
        for _ in root.tick():  # what tick_once() does, counting the nodes the tick visits
            n += 1
        dt = time.perf_counter_ns() - t0
        if root.status != py_trees.common.Status.RUNNING:
            raise RuntimeError(f"benchmark tree ended early at tick {k}: {root.status}")
        if k >= warmup:
            samples.append(dt / 1e3)
            visited = n
        clock.advance(params.TICK_PERIOD_S)
    return samples, visited


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=5000)
    args = ap.parse_args(argv)
    rows = []
    for label, memory in (("30 nodes, Sequence(memory=False)", False),
                          ("30 nodes, Sequence(memory=True)", True)):
        py_trees.blackboard.Blackboard.clear()
        cell = make_fake_cell(arm=dict(motion_ticks=10**9), camera=dict(width=64, height=48))
        s, visited = time_ticks(build_30_node_tree(cell, memory), cell.clock, args.ticks)
        q = statistics.quantiles(s, n=10)
        rows.append((label, visited, statistics.median(s), q[0], q[-1]))
    print(f"tick overhead, fake cell, {args.ticks} ticks after warm-up, python {sys.version.split()[0]}, "
          f"py_trees {importlib.metadata.version('py_trees')}")
    print(f"| {'tree':<36} | {'nodes visited/tick':>18} | {'median µs/tick':>14} | {'p10 µs':>8} | {'p90 µs':>8} |")
    print(f"|{'-' * 38}|{'-' * 19}:|{'-' * 15}:|{'-' * 9}:|{'-' * 9}:|")
    for label, visited, med, p10, p90 in rows:
        print(f"| {label:<36} | {visited:>18} | {med:>14.1f} | {p10:>8.1f} | {p90:>8.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
