"""What the run record costs: median wall time of execute_insert on the sim with and without it.

Run: python benchmarks/bench_run_record.py [--episodes N] [--seed S]. Runs ``trees/execute_insert.py``'s main in this
process, alternating --run-record DIR and --no-run-record on the same seed (the same episode, so only the recording
differs), and prints a table: the episode (the runner's loop, the trial record's ``wall_s``: every tick's row, node
changes, policy queries and flushes) and the whole procedure (main, which also opens and closes the record), median
over the episodes, and the overhead in percent. The cell state must be cached already (recordings/sim/).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from trees import execute_insert  # noqa: E402

#: the issue's bar: recording costs at most this share of an episode's wall time
MAX_OVERHEAD = 0.10


def one_episode(seed: int, record_dir) -> tuple:
    """(episode wall s, main wall s) of one execute_insert run, recorded into ``record_dir`` (None: no record)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "r.json")
        argv = ["--seed", str(seed), "--out", out]
        argv += ["--run-record", str(record_dir)] if record_dir else ["--no-run-record"]
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            execute_insert.main(argv)
        total = time.perf_counter() - t0
        with open(out) as f:
            return json.load(f)["wall_s"], total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=5, help="episodes with and without the record (default 5)")
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args(argv)
    rows = {"without": [], "with": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.episodes):
            for label in (("without", "with") if k % 2 == 0 else ("with", "without")):
                rows[label].append(one_episode(args.seed, os.path.join(tmp, f"run{k}") if label == "with" else None))
    med = {label: [statistics.median(v[i] for v in r) for i in range(2)] for label, r in rows.items()}
    print(f"execute_insert --seed {args.seed} on the sim, {args.episodes} episodes each, median wall s")
    print(f"{'':22s} {'no record':>10s} {'record':>10s} {'overhead':>9s}")
    for i, what in enumerate(("episode (runner loop)", "procedure (main)")):
        a, b = med["without"][i], med["with"][i]
        print(f"{what:22s} {a:10.3f} {b:10.3f} {100 * (b - a) / a:8.1f} %")
    overhead = (med["with"][1] - med["without"][1]) / med["without"][0]  # opening and closing included
    print(f"recording's whole cost as a share of the episode: {100 * overhead:.1f} % (bar {100 * MAX_OVERHEAD:.0f} %)")
    return 0 if overhead <= MAX_OVERHEAD else 1


if __name__ == "__main__":
    sys.exit(main())
