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
uniform +-R mm on x and y of the target given to the policies (Sec. V-E (2)).

``--approach tactile-only|vision-only|combined`` runs the noisy-target ablation's approaches instead
(behaviours/approaches.py, Sec. V-E); the meta records the approach (``meta.approach``, also each trial's
``approach`` when it is not Algorithm 1), and with ``--grasps paper45 --target-noise-mm 1`` the report sets the
result beside the paper's Table IV (Tactile Only 21/45, Vision Only (No Rot) 8/45 (11/45 with all data),
Tactile + Vision (No Rot) 40/45). vision-only and combined read the vision-only pi_vis (image and beta):
``--vis-checkpoint FILE`` or ``pi_vis_nopose.pt`` in ``--checkpoints`` (exit 2 when it is missing).

``--approach td3`` runs the TD3 baseline (paper Sec. V-C, Table I; behaviours/td3_tree.py) with the policy of
``--td3-checkpoint FILE`` (default ``td3.pt`` in ``--checkpoints``; trees/train_td3.py trains one): on its fixed,
axis-aligned grasp, as in the paper, so every trial of the set is set up at the grasp the policy was trained on
(its checkpoint's task) and keeps only its index and seed from the set; the meta and the report say so, and with
``--grasps paper45`` and no target noise the report sets the result beside the paper's Table I (TD3 0/45).
``--approach bc`` runs the behaviour-cloning baseline (Table I's IL; behaviours/bc_tree.py) with the policy of
``--bc-checkpoint FILE`` (default ``bc.pt`` in ``--checkpoints``; models/train.py bc trains one on the demonstrations
of trees/demonstrate.py) on the set's grasps, from the trials' start; beside Table I's IL (1/45) likewise.

Writes ``--out results.json``::

    {"summary": {"trials", "successes", "paper_criterion_successes",
                 "tactile_error_mean": {"x_mm", "z_mm", "beta_rad"},   (mean absolute pi_tac error)
                 "peak_force_n_max", "median_wall_s", "median_robot_s", ...},
     "trials": [{grasp, predicted_grasp, success, paper_criterion, depth_mm, lateral_error_mm, iterations,
                 peak_force_n, wall_s, robot_s, failure_reason, ...}]}

and next to it ``results.md`` (the measures of the paper's Tables I and II, a success grid over beta x x x z, the
tactile error histogram and the wrench traces of the two slowest trials as PNGs; recordings/report.py) and the
run's log ``evaluate.log``. ``meta.status`` is ``running`` while the set runs (each finished trial is also a
line of ``results.trials.jsonl`` as it ends, with its wrench trace: recordings/trial_traces.py), then ``complete``
or ``interrupted``. ``--plot-trials 3,17`` adds those trials' wrench traces to the report;
``--plot-trials 3,17 --from-results OUT.json`` writes the report of a finished run again with them, running nothing.

An existing ``--out`` is refused (exit 2, before anything runs) unless ``--overwrite`` (replace it) or
``--resume`` (keep its finished trials and run the rest; refused when the set, seed, policy, target noise or
parameters differ). Ctrl-C or SIGTERM stops the trial in flight (tree and arm stopped) and ends the run:
the finished trials are kept and written, with the report, marked ``interrupted``; the interrupted trial is
not counted, neither as a success nor as a failure; ``--resume`` continues. Exit 0 when every trial
succeeded, 1 otherwise, 2 on bad usage or input (e.g. no checkpoints, an unusable checkpoint, an existing
``--out``), 130 / 143 when interrupted by Ctrl-C / SIGTERM.

``--workers N`` runs the trials on N Ray workers (trees/_workers.py; the ``[scale]`` extra, else exit 2 with its
install command), each trial on a cell of its own as above, so that every record is the one a ``--workers 1`` run
gives with the same seed and ``--policy-threads`` (the wall time aside); the results are in trial order, one progress
bar counts them all, Ctrl-C or SIGTERM kills every worker and keeps the finished trials (the ones in flight are not
counted: ``meta.interrupted.trials_in_flight``). ``--ray-address ADDR`` runs them on a Ray cluster (README.md).
Ray and its workers (each loading the policies) start as soon as the options are checked, while this process loads
and checks the policies and the cell state; Ray that cannot start, or not within ``trees._workers.START_TIMEOUT_S``
(an address that does not answer), is exit 2 before a results file is written.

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
from functools import partial
from pathlib import Path
from typing import Callable, Optional

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from behaviours import params as bp
from behaviours.algorithm1 import Algorithm1Params
from behaviours.approaches import DEFAULT_APPROACH, get_approach
from behaviours.calibration import CalibrationFailed
from behaviours.grasp_sets import (PAPER45_BETAS, PAPER45_XS, PAPER45_ZS, paper45, parse_grasp, parse_grasps,
                                   random_grasps)
from behaviours.runner import Interrupted
from drivers.fake import make_fake_insertion_cell
from recordings import cell_state, eval_results
from recordings.jsonio import jsonable
from recordings.report import approach_of, merge_results, summary_line, trials_in_flight, write_report
from recordings.trial_traces import traces_of, trials_jsonl, with_traces_from
from trees import _policies, _workers, cli, params_cli
from trees._trials import Trial, TrialRunner, TrialSetupError, TrialSpec, worker_runner

#: Default results file: in the project folder, whatever the working directory (as recordings/ and the checkpoints).
DEFAULT_OUT = str(Path(__file__).resolve().parents[1] / "out" / "eval" / "results.json")



def command_line_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", default="paper45", help="'paper45' (default) or 'random:N'")
    parser.add_argument("--seed", type=cli.seed_int, default=0,
                        help="seed of the random grasps and of each trial's cell (0 to 2^31 - 1)")
    parser.add_argument("--out", default=DEFAULT_OUT, metavar="results.json",
                        help="results file (default out/eval/results.json in the project folder); an existing one "
                             "is refused unless --resume or --overwrite")
    parser.add_argument("--resume", action="store_true",
                        help="continue the run in --out (interrupted or killed): keep its finished trials and run the "
                             "rest; refused (exit 2) when its set, seed, policy or parameters differ from this run's")
    parser.add_argument("--overwrite", action="store_true", help="replace the results in --out")
    parser.add_argument("--driver", choices=("sim", "fake"), default="sim",
                        help="sim (default) or fake (harness tests only: no physics, no ground truth)")
    parser.add_argument("--gui", action="store_true", help="pybullet GUI (sim)")
    parser.add_argument("--limit", type=cli.positive_int, default=None, metavar="N", help="run only the first N trials")
    parser.add_argument("--start", type=cli.non_negative_int, default=0, metavar="I",
                        help="begin at trial I (each trial keeps its index, grasp and seed: a set can be split "
                             "over processes, e.g. --limit 100 and --start 100 for random:200; give each "
                             "--policy-threads 1 when they share the cores, and do not time such runs)")
    parser.add_argument("--period", type=cli.positive_float, default=bp.TICK_PERIOD_S,
                        help="tick period on the cell clock, s")
    parser.add_argument("--max-ticks", type=cli.positive_int, default=200_000, help="tick budget per trial (>= 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    _workers.add_worker_args(parser, "trials")
    cli.add_sim_camera_arg(parser)
    _policies.add_policy_args(parser, with_baselines=True)
    params_cli.add_params_options(parser, Algorithm1Params, skip=("safety",),
                                  title="Algorithm 1 (each option says whether its default is the paper's or the project's)")
    parser.add_argument("--merge", nargs="+", metavar=("OUT.json", "PART"), default=None,
                        help="write OUT.json from the parts of one set run in several processes (results.json or "
                             ".trials.jsonl files), then exit; runs nothing")
    parser.add_argument("--plot-trials", type=trial_list, default=(), metavar="I,J,...",
                        help="the report also plots these trials' wrench traces (indices of the set, in this run)")
    parser.add_argument("--from-results", metavar="OUT.json", default=None,
                        help="with --plot-trials: write the report of this finished run again, running nothing")
    return parser


def trial_list(text: str) -> tuple:
    """--plot-trials: comma-separated trial indices (>= 0), e.g. '3,17'."""
    try:
        indices = tuple(int(v) for v in text.split(","))
    except ValueError:
        indices = ()
    if not indices or min(indices) < 0:
        raise argparse.ArgumentTypeError(f"expected trial indices >= 0 separated by commas, e.g. 3,17; got {text!r}")
    return indices


def _not_in(chosen: tuple, indices: list) -> list:
    """The indices of ``chosen`` that are not among ``indices``."""
    return [i for i in chosen if i not in set(indices)]


def _refuse(message: str) -> int:
    """Bad usage or input, before anything ran: one line, exit status 2."""
    print(f"evaluate: {message}", file=sys.stderr)
    return 2


def previous_run(out: Path, args: argparse.Namespace):
    """(the results of the run in ``out`` to resume or None, why this run may not start or None)."""
    why = cli.output_problem(out, folder=False)
    if why:
        return None, f"--out {out}: {why}"
    return eval_results.earlier_run(out, args.resume, args.overwrite)


def main(argv=None, *, answer_pi_vis: Optional[Callable] = None) -> int:
    """``answer_pi_vis``: see behaviours.trial.run_trial (a diagnostic answering pi_vis in the policy's place)."""
    parser = command_line_parser()
    args = parser.parse_args(argv)
    given = argv if argv is not None else sys.argv[1:]
    command = "python trees/evaluate.py " + " ".join(shlex.quote(a) for a in given)
    if args.merge is not None:
        return merge(parser, args)
    if args.from_results is not None:
        return report_again(parser, args)
    try:
        kind, n = parse_grasps(args.grasps)
    except ValueError as e:
        parser.error(str(e))
    run_indices = list(range(n))[args.start:][:args.limit]
    if run_indices and _not_in(args.plot_trials, run_indices):  # (an empty run: --start is refused below)
        return _refuse(f"--plot-trials: trials {_not_in(args.plot_trials, run_indices)} are not in this run "
                       f"(trials {run_indices[0]}..{run_indices[-1]} of {args.grasps})")
    if args.resume and args.overwrite:
        parser.error("--resume and --overwrite exclude each other")
    p = params_cli.resolve(parser, args, Algorithm1Params)
    _policies.check_target_noise(parser, args)
    why = _workers.workers_problem(args) or (
        "the in-process pi_vis diagnostic (answer_pi_vis) does not run with --workers"
        if answer_pi_vis is not None and args.workers > 1 else None)
    if why:
        return _refuse(why)
    out = Path(args.out)
    # the outputs and the state folder are checked before anything calibrates or moves
    prev, why = previous_run(out, args)
    if why is None and args.state:
        problem = cli.output_problem(args.state, folder=True)
        why = f"--state {args.state}: {problem}" if problem else None
    if why:
        return _refuse(why)
    # Ray and its workers (each loading the policies) start now, while this process loads and checks them too
    pool = _workers.RayPool(partial(worker_runner, args), args.workers, args.ray_address) if args.workers > 1 else None
    try:
        return _run(args, p, (kind, n), out, prev, command, pool, answer_pi_vis)
    finally:
        if pool is not None:
            pool.close()


def _run(args: argparse.Namespace, p: Algorithm1Params, grasp_set: tuple, out: Path, prev: Optional[dict],
         command: str, pool, answer_pi_vis: Optional[Callable]) -> int:
    """The checked run of ``grasp_set`` (kind, size): policies, cell state, the trials on ``pool`` (None: in this
    process), the results."""
    kind, n = grasp_set
    log = params_cli.setup_logging("evaluate", out.parent)
    noise_warning = _policies.target_noise_warning(args)
    if noise_warning:
        log.info(f"evaluate: {noise_warning}")
    if args.workers > 1 and args.policy_threads is None:
        log.info(f"evaluate: note: each of the {args.workers} workers' policies takes the default threads; where the "
                 "workers share the cores, --policy-threads 1 runs faster (and a record is the same only at the "
                 "same --policy-threads)")
    own = None
    try:
        if get_approach(args.approach).policy is not None:  # a baseline's own policy (TD3, BC)
            pi_tac = pi_vis = None
            own, policy_desc = _policies.own_policy(args)
        else:
            pi_tac, pi_vis, policy_desc = _policies.get_policies(args)
    except _policies.POLICY_ERRORS as e:
        return _refuse(str(e))
    standin = args.policy == "standin"
    if standin:
        log.info("evaluate: DRY RUN with stand-in policies: the numbers test the harness, they are not policy results")
    teach_g = None
    if args.driver == "sim":
        try:
            tg = parse_grasp(args.teach_grasp, "--teach-grasp") if args.teach_grasp is not None else None
            st, _ = _policies.sim_cell_state(args, tg, log.info)
        except (ValueError, CalibrationFailed) as e:  # a bad --teach-grasp or cell state, a failed calibration
            return _refuse(str(e))
        T_R_h, z_min, teach_g = st.refined.T_R_h, st.z_min.z_min_m, cell_state.teach_grasp_of(st)
        _policies.warn_if_state_differs(args, st, lambda m: log.info(f"evaluate: {m}"), (pi_tac, pi_vis))
    else:
        _, T_R_h, z_min = make_fake_insertion_cell()
    grasps, note = (paper45(), "") if kind == "paper45" else random_grasps(n, args.seed, teach_g)
    if own is not None and args.approach == "td3":  # TD3 runs on its fixed grasp (Sec. V-C): every trial there
        g = tuple(own.task.grasp)
        grasps = [g] * len(grasps)
        note = (f"TD3 on its fixed, axis-aligned grasp, as in the paper (Sec. V-C): every trial at the grasp it was "
                f"trained on, x={g[0] * 1e3:+.1f} mm z={g[1] * 1e3:+.1f} mm beta={g[2]:+.3f} rad; of the "
                f"{args.grasps} set only the trial indices and seeds" + (f"; {note}" if note else ""))
    if args.start >= len(grasps):
        return _refuse(f"--start {args.start}: the set has {len(grasps)} trials (0..{len(grasps) - 1})")
    indexed = list(enumerate(grasps))[args.start:]
    if args.limit is not None:
        indexed = indexed[:args.limit]
    meta = {"grasps": kind if kind == "paper45" else args.grasps, "seed": args.seed, "driver": args.driver,
            "approach": args.approach, "policy": policy_desc, "target_noise_mm": args.target_noise_mm, "note": note,
            "trial_indices": [i for i, _ in indexed], "set_size": len(grasps),
            "teach_grasp_sim": list(teach_g) if teach_g is not None else None,
            "sim_camera": cli.sim_camera_model(args) if args.driver == "sim" else None,
            "sim_camera_px": list(args.sim_camera_px) if args.driver == "sim" and args.sim_camera_px else None,
            "command": command, "params": jsonable(p)}
    if pool is None:
        pool = _workers.InProcess(partial(TrialRunner, pi_tac, pi_vis, answer_pi_vis, own))
    try:  # before a file is written or replaced: a Ray that cannot start is bad input
        pool.wait_started()
    except _workers.PoolStartError as e:
        return _refuse(str(e))
    kept = {}
    if prev is not None:
        differ = eval_results.identity_differences(prev["meta"], meta)
        if differ:
            return _refuse(f"--resume: {out} was run with other settings; differences: " + "; ".join(differ[:6])
                           + (" ..." if len(differ) > 6 else ""))
        kept = eval_results.finished_trials(out, prev, meta["trial_indices"])
        log.info(f"evaluate: resuming {out}: {len(kept)} of {len(indexed)} trials finished earlier and kept")
    elif args.overwrite:
        for f in eval_results.run_files(out):
            f.unlink(missing_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    spec = TrialSpec(driver=args.driver, seed=args.seed, T_R_h=T_R_h, z_min_m=z_min, teach_grasp=teach_g, params=p,
                     approach=args.approach, policy=policy_desc, target_noise_m=args.target_noise_mm * 1e-3,
                     period_s=args.period, max_ticks=args.max_ticks,
                     sim_config=cli.sim_config(args) if args.driver == "sim" else None, gui=args.gui)
    trials, interrupted, t_all = list(kept.values()), None, time.perf_counter()
    # one line per finished trial, flushed as it ends: an interrupted or killed evaluation keeps what it measured
    eval_results.start_trial_log(out, trials)
    eval_results.write_results(out, trials, dict(meta, status="running", utc=eval_results.utc()), standin)
    bar = _progress_bar(len(indexed), len(kept), args)
    successes = sum(bool(t["success"]) for t in trials)
    try:
        for _, rec in pool.map([Trial(spec, i, g) for i, g in indexed if i not in kept]):
            trials.append(rec)
            eval_results.log_trial(out, rec)
            successes += bool(rec["success"])
            if bar is not None:
                bar.set_postfix_str(f"success {successes}/{len(trials)}")
                bar.update(1)
    except TrialSetupError as e:  # (from a worker: a RayTaskError that is also a TrialSetupError, its cause)
        return _refuse(str(getattr(e, "cause", e)))
    except KeyboardInterrupt as e:  # Ctrl-C or SIGTERM: the trials in flight are dropped, never counted as failed
        interrupted = Interrupted.of(e)
    finally:
        done = {t["index"] for t in trials}
        in_flight = sorted(t.index for t in pool.in_flight if t.index not in done)
        pool.close(wait=False)  # every worker stops now; main waits for Ray to end after the results are written
        if bar is not None:
            bar.close()
    trials.sort(key=lambda t: t["index"])
    status = {"status": "complete"} if interrupted is None else {
        "status": "interrupted", "interrupted": {"signal": interrupted.signal_name,
                                                 "at_trial": in_flight[0] if in_flight else None,
                                                 "trials_in_flight": in_flight,
                                                 "trials_finished": len(trials), "trials_planned": len(indexed)}}
    meta.update(status, utc=eval_results.utc(), total_wall_s=time.perf_counter() - t_all,
                resumed_trials=sorted(kept) if prev is not None else None)
    results = eval_results.write_results(out, trials, meta, standin)
    s, files = results["summary"], _report(out, results, trials, kind, args.plot_trials)
    if interrupted is not None:
        log.info(f"evaluate: INTERRUPTED ({interrupted.signal_name}) at {trials_in_flight(meta['interrupted'])}: "
                 f"{len(trials)} of {len(indexed)} trials finished and kept; the interrupted trials are not counted; "
                 "continue with the same command and --resume")
    named = args.approach if args.approach != DEFAULT_APPROACH else None
    log.info(f"evaluate: {summary_line(s, named)}" + (" [DRY RUN, stand-in policies]" if standin else "")
             + (" [INTERRUPTED: partial]" if interrupted is not None else ""))
    log.info(f"evaluate: wrote {out} and " + ", ".join(str(f) for f in files))
    if interrupted is not None:
        return interrupted.exit_code
    return 0 if s["successes"] == s["trials"] else 1


def _progress_bar(total: int, done: int, args: argparse.Namespace):
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, initial=done, desc=f"evaluate {args.grasps}", unit="trial", disable=args.no_progress)


def _report(out: Path, results: dict, trials: list, kind: str, plot_trials: tuple) -> list:
    """The report beside ``out`` (the success grid for paper45, unless the approach ran every trial at its own fixed
    grasp), from the ``trials`` with their traces."""
    own_grasp = get_approach(approach_of(results["meta"])).policy == "td3"
    grid = (PAPER45_BETAS, PAPER45_XS, PAPER45_ZS) if kind == "paper45" and not own_grasp else None
    return write_report(out.with_suffix(".md"), results, traces_of(trials), success_grid=grid, plot_trials=plot_trials)


def report_again(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """--plot-trials I,J --from-results OUT.json: the report of a finished run again, with those trials' wrench
    traces (from its .trials.jsonl); runs nothing."""
    if not args.plot_trials:
        parser.error("--from-results: give the trials to plot with --plot-trials")
    out = Path(args.from_results)
    try:
        results = json.loads(out.read_text())
        trials = with_traces_from(results["trials"], trials_jsonl(out))
    except (OSError, ValueError, KeyError, TypeError) as e:
        return _refuse(f"--from-results {out}: not a results file of trees/evaluate.py ({type(e).__name__}: {e})")
    missing = _not_in(args.plot_trials, [t.get("index") for t in trials])
    if missing:
        return _refuse(f"--plot-trials: trials {missing} are not in {out}")
    kind = "paper45" if results.get("meta", {}).get("grasps") == "paper45" else "random"
    files = _report(out, results, trials, kind, args.plot_trials)
    params_cli.setup_logging("evaluate").info("evaluate: wrote " + ", ".join(str(f) for f in files))
    return 0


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
    sys.exit(cli.main_entry(main, "evaluate"))
