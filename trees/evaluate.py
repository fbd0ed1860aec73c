"""Evaluate Algorithm 1 over a set of grasps (paper Sec. V): results JSON, a Markdown report with plots.

Grasp sets (``--grasps``, behaviours/grasp_sets.py):

* ``paper45`` -- the paper's test set (Sec. V-A): 5 values of beta in [-pi/20, pi/20] rad x 3 of x in
  [-3, 3] mm x 3 of z in [-6, -2] mm, in F_G relative to the taught grasp; each trial starts with the
  part grasped so and the gripper 2 z_min above the target (Sec. V-B).
* ``random:N`` -- N grasps drawn uniformly over the alignment set's training ranges (Sec. IV-B-2: x in
  [-3, 3] mm, z in [-8, -2] mm, beta in [-pi/15, pi/15]), draw i from ``numpy.random.default_rng([seed, i])``;
  on the sim the z range is cut to what the sim's fingers can hold from the taught grasp (scenario.validate:
  z >= -12 mm from the reference grasp), and the report says so.

Each trial is one fresh sim cell (seed ``seed * 1000 + i``) running the tree of trees/execute_insert.py
(behaviours.algorithm1.insertion_procedure) with the parameters of ``--params FILE.toml`` and the options
below; the cell state (T~_R_h, z_min) is computed once and cached as there. ``--target-noise-mm R`` adds
uniform +-R mm on x and y of the target given to the policies (Sec. VI-B).

Writes ``--out results.json``::

    {"summary": {"trials", "successes", "paper_criterion_successes",
                 "tactile_error_mean": {"x_mm", "z_mm", "beta_rad"},   (mean absolute pi_tac error)
                 "peak_force_n_max", "median_wall_s", "median_robot_s", ...},
     "trials": [{grasp, predicted_grasp, success, paper_criterion, depth_mm, lateral_error_mm, iterations,
                 peak_force_n, wall_s, robot_s, failure_reason, ...}]}

and next to it ``results.md`` (the paper's Table II form, a success grid over beta x x x z, the tactile
error histogram and the wrench traces of the two slowest trials as PNGs; recordings/report.py) and the
run's log ``evaluate.log``. Exit 0 when every trial succeeded, 1 otherwise, 2 on bad usage or input (e.g.
no checkpoints).

``--policy standin`` is a DRY RUN / TEST AID: image-blind stand-in policies (behaviours.policies) that
exercise the harness and the tree; their numbers are not policy results, and the files say so in the
summary (``policy_results: false``) and at the top of the report. ``--driver fake`` runs every trial
on the fake cell (no physics, no ground truth): for tests of the harness only.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Callable, Optional

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from behaviours import params as bp
from behaviours.algorithm1 import Algorithm1Params
from behaviours.calibration import CalibrationFailed
from behaviours.grasp_sets import (PAPER45_BETAS, PAPER45_XS, PAPER45_ZS, paper45, parse_grasp, parse_grasps,
                                   random_grasps, sim_grasp)
from behaviours.trial import TrialSetup, run_trial
from drivers.fake import make_fake_insertion_cell
from recordings import cell_state
from recordings.jsonio import jsonable
from recordings.report import merge_results, summarise, summary_line, write_report
from trees import _policies, cli, params_cli

DEFAULT_OUT = "out/eval/results.json"


def command_line_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", default="paper45", help="'paper45' (default) or 'random:N'")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random grasps and of each trial's cell")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="results.json", help=f"results file (default {DEFAULT_OUT})")
    parser.add_argument("--driver", choices=("sim", "fake"), default="sim",
                        help="sim (default) or fake (harness tests only: no physics, no ground truth)")
    parser.add_argument("--gui", action="store_true", help="pybullet GUI (sim)")
    parser.add_argument("--limit", type=int, default=None, metavar="N", help="run only the first N trials")
    parser.add_argument("--start", type=int, default=0, metavar="I",
                        help="begin at trial I (each trial keeps its index, grasp and seed: a set can be split "
                             "over processes, e.g. --limit 100 and --start 100 for random:200; give each "
                             "--policy-threads 1 when they share the cores, and do not time such runs)")
    parser.add_argument("--period", type=float, default=bp.TICK_PERIOD_S, help="tick period on the cell clock, s")
    parser.add_argument("--max-ticks", type=int, default=200_000, help="tick budget per trial")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    cli.add_sim_camera_arg(parser)
    _policies.add_policy_args(parser)
    params_cli.add_params_options(parser, Algorithm1Params, skip=("safety",),
                                  title="Algorithm 1 (defaults are the paper's unless marked project)")
    parser.add_argument("--merge", nargs="+", metavar=("OUT.json", "PART"), default=None,
                        help="write OUT.json from the parts of one set run in several processes (results.json or "
                             ".trials.jsonl files), then exit; runs nothing")
    return parser


def main(argv=None, *, answer_pi_vis: Optional[Callable] = None) -> int:
    """``answer_pi_vis``: see behaviours.trial.run_trial (a diagnostic answering pi_vis in the policy's place)."""
    parser = command_line_parser()
    args = parser.parse_args(argv)
    given = argv if argv is not None else sys.argv[1:]
    command = "python trees/evaluate.py " + " ".join(shlex.quote(a) for a in given)
    if args.merge is not None:
        return merge(parser, args)
    try:
        kind, n = parse_grasps(args.grasps)
    except ValueError as e:
        parser.error(str(e))
    p = params_cli.resolve(parser, args, Algorithm1Params)
    _policies.check_target_noise(parser, args)
    out = Path(args.out)
    log = params_cli.setup_logging("evaluate", out.parent)
    try:
        pi_tac, pi_vis, policy_desc = _policies.get_policies(args)
    except (_policies.NoCheckpoints, _policies.CameraMismatch) as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 2
    standin = args.policy == "standin"
    if standin:
        log.info("evaluate: DRY RUN with stand-in policies: the numbers test the harness, they are not policy results")
    teach_g = None
    if args.driver == "sim":
        try:
            tg = parse_grasp(args.teach_grasp, "--teach-grasp") if args.teach_grasp is not None else None
            st, _ = _policies.sim_cell_state(args, tg, log.info)
        except (ValueError, CalibrationFailed) as e:  # a bad --teach-grasp or cell state, a failed calibration
            print(f"evaluate: {e}", file=sys.stderr)
            return 2
        T_R_h, z_min, teach_g = st.refined.T_R_h, st.z_min.z_min_m, cell_state.teach_grasp_of(st)
        _policies.warn_if_state_differs(args, st, lambda m: log.info(f"evaluate: {m}"))
    else:
        _, T_R_h, z_min = make_fake_insertion_cell()
    grasps, note = (paper45(), "") if kind == "paper45" else random_grasps(n, args.seed, teach_g)
    if args.start < 0:
        print(f"evaluate: --start: expected a trial index >= 0, got {args.start}", file=sys.stderr)
        return 2
    if args.start >= len(grasps):
        print(f"evaluate: --start {args.start}: the set has {len(grasps)} trials (0..{len(grasps) - 1})", file=sys.stderr)
        return 2
    indexed = list(enumerate(grasps))[args.start:]
    if args.limit is not None:
        indexed = indexed[:max(0, args.limit)]
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    bar = tqdm(total=len(indexed), desc=f"evaluate {args.grasps}", unit="trial", disable=args.no_progress) \
        if tqdm is not None else None
    t_all = time.perf_counter()
    trials, traces, successes = [], {}, 0
    # one line per finished trial, flushed as it ends: an interrupted evaluation keeps what it measured
    partial = out.with_suffix(".trials.jsonl")
    partial.write_text("")
    for i, g in indexed:
        seed_i = args.seed * 1000 + i
        if args.driver == "sim":
            from drivers.sim import make_sim_cell

            try:
                cell = make_sim_cell(seed=seed_i, gui=args.gui, config=cli.sim_config(args),
                                     initial_grasp=sim_grasp(g, teach_g), start_height_m=p.start_height_factor * z_min)
            except ValueError as e:
                print(f"evaluate: trial {i}: cannot set up grasp {g} on the sim: {e}", file=sys.stderr)
                return 2
        else:
            cell, _, _ = make_fake_insertion_cell()
        setup = TrialSetup(T_R_h=T_R_h, z_min_m=z_min, grasp_h=g, seed=seed_i,
                           target_noise_m=args.target_noise_mm * 1e-3, policy=policy_desc, teach_grasp=teach_g)
        try:
            rec, trace = run_trial(cell, setup, p, pi_tac, pi_vis, period_s=args.period, max_ticks=args.max_ticks,
                                   print_fn=lambda s: None, print_tree=False, answer_pi_vis=answer_pi_vis)
        finally:
            cell.close()
        rec["index"] = i
        trials.append(rec)
        with partial.open("a") as f:
            f.write(json.dumps(rec, default=float) + "\n")
        traces[i] = trace
        successes += bool(rec["success"])
        if bar is not None:
            bar.set_postfix_str(f"success {successes}/{len(trials)}")
            bar.update(1)
    if bar is not None:
        bar.close()
    results = {
        "summary": summarise(trials, policy_results=not standin),
        "trials": trials,
        "meta": {"grasps": kind if kind == "paper45" else args.grasps, "seed": args.seed, "driver": args.driver,
                 "policy": policy_desc, "target_noise_mm": args.target_noise_mm, "note": note,
                 "trial_indices": [i for i, _ in indexed], "set_size": len(grasps),
                 "teach_grasp_sim": list(teach_g) if teach_g is not None else None, "command": command,
                 "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "total_wall_s": time.perf_counter() - t_all,
                 "params": jsonable(p)},
    }
    out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    grid = (PAPER45_BETAS, PAPER45_XS, PAPER45_ZS) if kind == "paper45" else None
    files = write_report(out.with_suffix(".md"), results, traces, success_grid=grid)
    s = results["summary"]
    log.info(f"evaluate: {summary_line(s)}" + (" [DRY RUN, stand-in policies]" if standin else ""))
    log.info(f"evaluate: wrote {out} and " + ", ".join(str(f) for f in files))
    return 0 if s["successes"] == s["trials"] else 1


def merge(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """--merge OUT.json PART...: one results file from the parts of a set run in several processes."""
    if len(args.merge) < 2:
        parser.error("--merge: expected OUT.json and at least one part")
    out, parts = Path(args.merge[0]), args.merge[1:]
    try:
        command = "python trees/evaluate.py --merge " + " ".join([str(out), *parts])
        s = merge_results(parts, out, command=command)["summary"]
    except (OSError, ValueError, KeyError) as e:
        print(f"evaluate: --merge: {e}", file=sys.stderr)
        return 2
    params_cli.setup_logging("evaluate").info(
        f"evaluate: merged {s['trials']} trials: {s['successes']} inserted (paper criterion "
        f"{s['paper_criterion_successes']}); wrote {args.merge[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
