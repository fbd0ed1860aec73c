"""How accurate must pi_vis be? Algorithm 1 on the sim cell with pi_vis's (dx, dy) replaced by the true correction
plus Gaussian error, for several error levels; prints successes and forces per level.

python benchmarks/bench_vis_accuracy.py [--sigmas-mm 0,0.15,0.3] [--out-dir DIR] [evaluate.py options ...]
e.g. ``--grasps paper45 --target-noise-mm 1 --state out/ship/state --policy-threads 1``.

DIAGNOSTIC, not a policy result: the sim's ground truth stands in for the wrist image, which is what no policy
may see. The true correction is the move in F_R that puts the TCP over the pose that seats the part (the one
``recordings.trial.PiVisTruthLog`` scores pi_vis against); each axis gets N(0, sigma) added per query.
pi_tac and the shipped pi_vis still run (pi_vis for its dbeta, which Algorithm 1 does not use, and its time).
Every other parameter is evaluate.py's; its results files, kept with --out-dir, are marked as diagnostic.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from recordings.trial import with_pose_inputs  # noqa: E402
from trees import evaluate  # noqa: E402


def truth_wrap(sigma_m: float, rng: np.random.Generator):
    """An ``answer_pi_vis`` for evaluate.main: each query answered with the true (dx, dy) + N(0, sigma_m) per axis."""
    def wrap(log, pi_vis):
        def answered(image, gripper_pose):
            out = np.asarray(pi_vis(image, gripper_pose), dtype=float).reshape(-1).copy()
            true, _ = log.true_correction()
            out[:2] = true + rng.normal(0.0, sigma_m, 2)
            log.record(out)
            return tuple(float(v) for v in out)
        return with_pose_inputs(answered, pi_vis)
    return wrap


def run_level(sigma_mm: float, out: Path, evaluate_args: list, seed: int) -> dict:
    """One evaluate.py run with the truth-answered pi_vis; its summary, marked diagnostic in the file too."""
    rc = evaluate.main([*evaluate_args, "--no-progress", "--overwrite", "--out", str(out)],
                       answer_pi_vis=truth_wrap(sigma_mm * 1e-3, np.random.default_rng(seed)))
    if rc not in (0, 1):
        raise SystemExit(f"evaluate.py exited {rc} at sigma {sigma_mm} mm")
    results = json.loads(out.read_text())
    results["summary"]["policy_results"] = False
    results["summary"]["diagnostic"] = (f"pi_vis (dx, dy) replaced by the sim's true correction + N(0, {sigma_mm} mm) "
                                        "per axis (benchmarks/bench_vis_accuracy.py)")
    out.write_text(json.dumps(results, indent=1))
    report = out.with_suffix(".md")
    report.write_text(f"> **DIAGNOSTIC**: {results['summary']['diagnostic']}; not a policy result.\n\n"
                      + report.read_text())
    return results["summary"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sigmas-mm", default="0,0.15,0.3",
                   help="comma-separated std of the error added to each axis of the true correction, mm")
    p.add_argument("--out-dir", type=Path, default=None, help="keep each level's results here (default: discarded)")
    p.add_argument("--error-seed", type=int, default=0, help="seed of the added error")
    args, evaluate_args = p.parse_known_args(argv)
    flags = {a.split("=")[0] for a in evaluate_args}
    driver = next((b for a, b in zip(evaluate_args, evaluate_args[1:]) if a == "--driver"), None)
    if flags & {"--out", "--merge"} or "--driver=fake" in evaluate_args or driver == "fake":
        p.error("the levels run on the sim cell (its ground truth answers pi_vis) and write their own results: "
                "no --driver fake, --out or --merge")
    try:
        sigmas = [float(s) for s in args.sigmas_mm.split(",")]
    except ValueError:
        p.error(f"--sigmas-mm: expected comma-separated numbers (mm), got {args.sigmas_mm!r}")
    if not sigmas or min(sigmas) < 0:
        p.error(f"--sigmas-mm: expected numbers >= 0 (mm), got {args.sigmas_mm!r}")
    with tempfile.TemporaryDirectory() as tmp:
        root = args.out_dir or Path(tmp)
        rows = []
        for sigma in sigmas:
            s = run_level(sigma, root / f"sigma_{sigma:g}mm" / "results.json", evaluate_args, args.error_seed)
            err = s["pi_vis_error_mm"]["above_z_min"]
            rows.append((sigma, err["mean"], s["successes"], s["trials"], s["peak_force_outside_seating_check_n_max"],
                         s["slip_mm_max"], s["median_wall_s"]))
    print("DIAGNOSTIC: pi_vis answered by ground truth + error (not a policy result); evaluate.py args:",
          " ".join(evaluate_args) or "(defaults)")
    print(f"{'sigma per axis (mm)':>20} {'mean |error| (mm)':>18} {'inserted':>10} {'max F before final (N)':>23} "
          f"{'max slip (mm)':>14} {'median wall (s)':>16}")
    for sigma, err, ok, n, f, slip, wall in rows:
        print(f"{sigma:>20.3f} {err:>18.3f} {f'{ok}/{n}':>10} {f:>23.2f} {slip:>14.3f} {wall:>16.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
