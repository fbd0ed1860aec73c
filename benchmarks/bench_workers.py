"""What --workers buys on this machine, and what a paper-scale insertion set would cost on more cores.

Run: python benchmarks/bench_workers.py [--eval-grasps N] [--seed S] [--repeats R] [--poses A B]
[--refine MODE]. Times whole commands (``trees/evaluate.py`` and ``trees/collect_insert.py`` on the sim, each in
its own process, as a user runs them), one after the other so that they do not share the cores, and prints:

1. evaluate ``--grasps random:N --policy-threads 1`` with ``--workers 1`` and ``--workers 2``, R pairs with the
   order alternating (a shared machine's speed drifts): each pair's wall times and ratio, the median ratio, and
   whether every trial's outcome and lateral error agree; and what a split of the serial run's own trial loop over
   two workers with nothing else added would give (its fixed part, then half its loop): the floor of the ratio;
2. collect_insert: ``--refine once`` at 1 grasp x A and x B poses (a sample's cost: their difference), ``--refine
   MODE`` at 1 x A and 2 x A (a grasp's setup: re-grasp, refinement, unplug, re-insertion; and the start-up), and
   ``--workers 2`` at 2 x A: wall times, and whether the sharded store holds the serial one's samples and how far its
   labels are from them;
3. the machine's own ceiling: a fixed CPU-bound loop in one process, then in two at once (their wall ratio is what
   two workers can at best give here: 0.5 on two free cores, more where the cores are shared or throttled);
4. from those, the projected wall time of the paper's insertion set (125 grasps x 375 poses, Sec. IV-B-3) on 1, 2,
   16 and 64 cores, a worker per core, grasps dealt round-robin: start-up + ceil(125 / W) x (grasp + 375 x sample).

The cell state must hold a calibration (recordings/sim/cell_state.json: any sim evaluation makes it). Needs the
[scale] extra.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
#: The paper's insertion set (Sec. IV-B-3): 125 grasps (5 x 5 x 5), 375 poses each.
PAPER_GRASPS, PAPER_POSES = 125, 375
PROJECTED_CORES = (1, 2, 16, 64)
#: The insertion set's labels (recordings/specs.py), compared between the serial and the sharded run.
LABELS = ("dx_m", "dy_m", "dbeta_rad", "x_h_m", "y_h_m", "beta_h_rad")


def timed(cmd: list, makes: Path) -> float:
    """Wall time of ``cmd`` (a procedure, run from the repository), which must write ``makes``; raises, with its
    output, when it does not."""
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, *cmd], cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode not in (0, 1) or not makes.exists():
        raise RuntimeError(f"{' '.join(cmd)} exited {done.returncode}:\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return wall


#: The ceiling check's work: a pure-Python loop of this many iterations (a few seconds on one core).
SPIN_ITERATIONS = 30_000_000
SPIN = f"x = 0\nfor i in range({SPIN_ITERATIONS}):\n    x += i * i"


def two_process_ceiling(repeats: int = 3) -> tuple:
    """(one process's wall s, two processes' wall s): the same loop alone and twice at once, best of ``repeats``."""
    def wall(n: int) -> float:
        t0 = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(n)]
        for p in procs:
            p.wait()
        return time.perf_counter() - t0
    return min(wall(1) for _ in range(repeats)), min(wall(2) for _ in range(repeats))


def trial_outcomes(results: Path) -> list:
    return [(t["index"], t["success"], t.get("lateral_error_mm")) for t in json.loads(results.read_text())["trials"]]


def bench_evaluate(tmp: Path, n: int, seed: int, repeats: int) -> dict:
    """``repeats`` pairs of --workers 1 and 2, the order alternating; per pair the walls, and the serial run's
    trial loop (meta.total_wall_s: its trials, from the first start to the last end)."""
    base = ["trees/evaluate.py", "--grasps", f"random:{n}", "--seed", str(seed), "--policy-threads", "1",
            "--no-progress", "--overwrite"]
    pairs, same = [], True
    for r in range(repeats):
        walls = {}
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            walls[w] = timed(base + ["--out", str(tmp / f"eval{w}.json"), "--workers", str(w)], tmp / f"eval{w}.json")
        loop = json.loads((tmp / "eval1.json").read_text())["meta"]["total_wall_s"]
        pairs.append({"walls": walls, "serial_loop_s": loop})
        same = same and trial_outcomes(tmp / "eval1.json") == trial_outcomes(tmp / "eval2.json")
    return {"pairs": pairs, "same": same}


def bench_collect(tmp: Path, poses: tuple, seed: int, refine: str) -> dict:
    """Wall times of the collection runs, and from them the cost of a sample, of a grasp's setup and the start-up."""
    base = ["trees/collect_insert.py", "--seed", str(seed), "--calibration", "state", "--quiet"]
    a, b = poses

    def run(mode: str, g: int, n: int, name: str, *extra: str) -> float:
        return timed(base + ["--refine", mode, "--grasps", str(g), "--poses-per-grasp", str(n), "--out",
                             str(tmp / name), *extra], tmp / name)

    # a sample's cost from two runs that differ in poses only, with the cheap set-up of --refine once (a grasp's
    # refinement varies by more than a few samples cost)
    t = {"once_a": run("once", 1, a, "once_a"), "once_b": run("once", 1, b, "once_b"),
         "one": run(refine, 1, a, "one"), "two": run(refine, 2, a, "two"),
         "w2": run(refine, 2, a, "w2", "--workers", "2")}
    t["labels"] = label_differences(tmp / "two", tmp / "w2")
    sample_s = (t["once_b"] - t["once_a"]) / (b - a)
    per_grasp = t["two"] - t["one"]  # one grasp with its a poses
    return dict(t, sample_s=sample_s, grasp_s=per_grasp - a * sample_s, startup_s=t["one"] - per_grasp)


def label_differences(serial: Path, sharded: Path) -> dict:
    """Whether the two stores hold the same (grasp_order, pose_index) samples, and the largest difference of each
    label between them (m, rad), sample by sample."""
    from recordings.dataset import open_dataset

    def by_key(path: Path) -> dict:
        ds = open_dataset(path)
        cols = {k: ds.read(k) for k in ("grasp_order", "pose_index", "grasp_id", *LABELS)}
        return {(int(cols["grasp_order"][i]), int(cols["pose_index"][i])): {k: cols[k][i] for k in cols}
                for i in range(len(ds))}

    a, b = by_key(serial), by_key(sharded)
    out = {"same_samples": sorted(a) == sorted(b)}
    if out["same_samples"]:
        out.update({k: max(float(abs(a[s][k] - b[s][k])) for s in a) for k in ("grasp_id", *LABELS)})
    return out


def projected(startup_s: float, grasp_s: float, sample_s: float, cores: int) -> float:
    return startup_s + math.ceil(PAPER_GRASPS / cores) * (grasp_s + PAPER_POSES * sample_s)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--eval-grasps", type=int, default=10, help="trials of the evaluation (default 10)")
    parser.add_argument("--seed", type=int, default=11)
    parser.add_argument("--repeats", type=int, default=3, help="pairs of evaluation runs (default 3)")
    parser.add_argument("--poses", type=int, nargs=2, default=(3, 30), metavar=("A", "B"),
                        help="poses per grasp of the collection runs (default 3 30)")
    parser.add_argument("--refine", default="per-grasp", help="the collection's --refine (default per-grasp)")
    parser.add_argument("--skip-collect", action="store_true", help="the evaluation only")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        ev = bench_evaluate(tmp, args.eval_grasps, args.seed, args.repeats)
        print(f"evaluate random:{args.eval_grasps} --seed {args.seed} --policy-threads 1")
        print(f"{'pair':>5s} {'--workers 1 s':>14s} {'--workers 2 s':>14s} {'ratio':>7s} {'floor':>7s}")
        ratios, floors = [], []
        for k, pr in enumerate(ev["pairs"]):
            w1, w2, loop = pr["walls"][1], pr["walls"][2], pr["serial_loop_s"]
            ratios.append(w2 / w1)
            floors.append((w1 - loop / 2) / w1)
            print(f"{k:5d} {w1:14.1f} {w2:14.1f} {ratios[-1]:7.2f} {floors[-1]:7.2f}")
        print(f"  median ratio workers 2 / workers 1: {statistics.median(ratios):.2f} (floor "
              f"{statistics.median(floors):.2f}: the serial run's fixed part, then half its trial loop); per-trial "
              f"outcomes and lateral errors identical: {ev['same']}")
        one, two = two_process_ceiling()
        print(f"  this machine's ceiling: a CPU-bound loop {one:.2f} s alone, {two:.2f} s twice at once "
              f"(ratio {two / (2 * one):.2f} of running them one after the other)")
        if args.skip_collect:
            return 0
        a, b = args.poses
        co = bench_collect(tmp, (a, b), args.seed, args.refine)
    print(f"{f'collect_insert --refine once 1 x {a} --workers 1':58s} {co['once_a']:8.1f}")
    print(f"{f'collect_insert --refine once 1 x {b} --workers 1':58s} {co['once_b']:8.1f}")
    print(f"{f'collect_insert --refine {args.refine} 1 x {a} --workers 1':58s} {co['one']:8.1f}")
    print(f"{f'collect_insert --refine {args.refine} 2 x {a} --workers 1':58s} {co['two']:8.1f}")
    print(f"{f'collect_insert --refine {args.refine} 2 x {a} --workers 2':58s} {co['w2']:8.1f}")
    print(f"  ratio workers 2 / workers 1 at 2 x {a}: {co['w2'] / co['two']:.2f}")
    print(f"  sharded against serial store: {co['labels']}")
    startup_s, grasp_s, sample_s = co["startup_s"], co["grasp_s"], co["sample_s"]
    print(f"  per sample {sample_s:.2f} s; per grasp's setup {grasp_s:.1f} s; start-up {startup_s:.1f} s")
    print(f"\nprojected: the paper's insertion set ({PAPER_GRASPS} grasps x {PAPER_POSES} poses, --refine "
          f"{args.refine}), a worker per core")
    print(f"{'cores':>6s} {'wall h':>8s}")
    for cores in PROJECTED_CORES:
        print(f"{cores:6d} {projected(startup_s, grasp_s, sample_s, cores) / 3600:8.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
