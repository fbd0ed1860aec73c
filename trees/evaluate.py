"""Evaluate Algorithm 1 over a set of grasps (paper Sec. V): results JSON, a Markdown report with plots.

Grasp sets (``--grasps``):

* ``paper45`` -- the paper's test set (Sec. V-A): 5 values of beta in [-pi/20, pi/20] rad x 3 of x in
  [-3, 3] mm x 3 of z in [-6, -2] mm, in F_G relative to the taught grasp; each trial starts with the
  part grasped so and the gripper 2 z_min above the target (Sec. V-B).
* ``random:N`` -- N grasps drawn uniformly over the alignment set's training ranges
  (trees/collect_align.py AlignParams: x in [-3, 3] mm, z in [-8, -2] mm, beta in [-pi/15, pi/15]),
  draw i from ``numpy.random.default_rng([seed, i])``; on the sim the z range is cut to what the sim's
  fingers can hold from the taught grasp (scenario.validate: z >= -12 mm from the reference grasp), and
  the report says so.

Each trial is one fresh sim cell (seed ``seed * 1000 + i``) running ``trees/execute_insert.py``'s tree; the
cell state (T~_R_h, z_min) is computed once and cached as there. ``--target-noise-mm R`` adds uniform +-R
mm on x and y of the target given to the policies (Sec. VI-B).

Writes ``--out results.json``::

    {"summary": {"trials", "successes", "paper_criterion_successes",
                 "tactile_error_mean": {"x_mm", "z_mm", "beta_rad"},   (mean absolute pi_tac error)
                 "peak_force_n_max", "median_wall_s", "median_robot_s", ...},
     "trials": [{grasp, predicted_grasp, success, paper_criterion, depth_mm, lateral_error_mm, iterations,
                 peak_force_n, wall_s, robot_s, failure_reason, ...}]}

and next to it ``results.md`` (the paper's Table II form, a success grid over beta x x x z, the tactile
error histogram and the wrench traces of the two slowest trials as PNGs). Exit 0 when every trial
succeeded, 1 otherwise, 2 on bad usage or input (e.g. no checkpoints).

``--policy standin`` is a DRY RUN / TEST AID: image-blind stand-in policies (behaviours.policies) that
exercise the harness and the tree; their numbers are not policy results, and the files say so in the
summary (``policy_results: false``) and at the top of the report. ``--driver fake`` runs every trial
on the fake cell (no physics, no ground truth): for tests of the harness only.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import List, Optional

if __package__ in (None, ""):  # run as a script: make the project importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from trees import cli
from trees import execute_insert as ei
from behaviours.sampling import draw_uniform

#: paper: the grid of the test set (Sec. V-A).
PAPER45_BETAS = tuple(np.linspace(-math.pi / 20, math.pi / 20, 5))
PAPER45_XS = tuple(np.linspace(-0.003, 0.003, 3))
PAPER45_ZS = tuple(np.linspace(-0.006, -0.002, 3))
#: the sim scenario's holdable grasps (drivers/sim/scenario.py validate): z from the reference grasp >= this.
SIM_MIN_Z_FROM_REFERENCE_M = -0.012
DEFAULT_OUT = "out/eval/results.json"


def paper45() -> List[tuple]:
    """The 45 test grasps (x_m, z_m, beta_rad), beta outermost, then x, then z."""
    return [(float(x), float(z), float(b)) for b in PAPER45_BETAS for x in PAPER45_XS for z in PAPER45_ZS]


def training_ranges():
    from trees.collect_align import AlignParams

    return AlignParams().ranges()


def random_grasps(n: int, seed: int, teach_grasp: Optional[tuple] = None) -> tuple:
    """(grasps, note): n grasps uniform over the training ranges, z cut to what the sim can hold."""
    (xr, zr, br) = training_ranges()
    note = ""
    if teach_grasp is not None:
        lo = SIM_MIN_Z_FROM_REFERENCE_M - float(teach_grasp[1])
        if zr[0] < lo:
            note = (f"z range cut from [{zr[0] * 1e3:g}, {zr[1] * 1e3:g}] mm to [{lo * 1e3:g}, {zr[1] * 1e3:g}] mm: "
                    f"the sim's fingers hold z >= {SIM_MIN_Z_FROM_REFERENCE_M * 1e3:g} mm from the reference grasp "
                    f"and the target was taught at z = {teach_grasp[1] * 1e3:g} mm")
            zr = (lo, zr[1])
    return [tuple(draw_uniform(seed, i, [xr, zr, br])) for i in range(n)], note


def parse_grasps(spec: str) -> tuple:
    """'paper45' or 'random:N' -> (kind, n)."""
    if spec == "paper45":
        return "paper45", 45
    if spec.startswith("random:"):
        try:
            n = int(spec.split(":", 1)[1])
        except ValueError:
            n = 0
        if n >= 1:
            return "random", n
    raise ValueError(f"--grasps: expected 'paper45' or 'random:N' with N >= 1, got {spec!r}")


# --- summary and report ------------------------------------------------------------------------------------
def summarise(trials: list, policy_results: bool) -> dict:
    n = len(trials)
    errs = [t["tactile_error"] for t in trials if t.get("tactile_error")]

    def mean_abs(k):
        return float(np.mean([abs(e[k]) for e in errs])) if errs else None

    def med(k):
        v = [t[k] for t in trials if t.get(k) is not None]
        return float(statistics.median(v)) if v else None

    def mx(k):
        v = [t[k] for t in trials if t.get(k) is not None]
        return float(max(v)) if v else None

    return {
        "trials": n,
        "successes": sum(1 for t in trials if t["success"]),
        "paper_criterion_successes": sum(1 for t in trials if t["paper_criterion"]),
        "tactile_error_mean": {k: mean_abs(k) for k in ("x_mm", "z_mm", "beta_rad")},
        "tactile_error_mean_is": "mean absolute error of pi_tac's prediction against the commanded grasp",
        "peak_force_n_max": mx("peak_force_n"),
        "peak_force_outside_seating_check_n_max": mx("peak_force_outside_seating_check_n"),
        "slip_mm_max": mx("slip_mm"),
        "median_wall_s": med("wall_s"),
        "median_robot_s": med("robot_s"),
        "pi_vis_error_mm": pi_vis_error(trials),
        "policy_results": policy_results,
    }


def pi_vis_error(trials: list) -> dict:
    """pi_vis's error ||(dx, dy) - true|| (mm, sim truth) where the tree used it: at the first query of each
    trial (the start height, 2 z_min), and at later queries above and below z_min over the seated pose."""
    groups = {"first_query": [], "above_z_min": [], "below_z_min": []}
    for t in trials:
        q = t.get("pi_vis_queries") or []
        z_min_mm = t.get("z_min_mm")
        for i, e in enumerate(q):
            key = ("first_query" if i == 0 else None if z_min_mm is None else
                   "above_z_min" if e["height_mm"] >= z_min_mm else "below_z_min")
            if key:
                groups[key].append(e["error_mm"])
    return {k: {"n": len(v), "mean": float(np.mean(v)) if v else None, "median": float(np.median(v)) if v else None}
            for k, v in groups.items()}


def _fmt(v, f="{:.2f}"):
    return "n/a" if v is None else f.format(v)


def write_report(md_path: Path, results: dict, traces: dict) -> List[Path]:
    """The Markdown report and its PNGs next to ``md_path``; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, trials, meta = results["summary"], results["trials"], results["meta"]
    stem = md_path.with_suffix("")
    written = [md_path]
    lines = [f"# Insertion evaluation: {meta['grasps']} ({s['trials']} trials)", ""]
    if not s["policy_results"]:
        lines += ["> **DRY RUN with stand-in policies** (image-blind; `--policy standin`). These numbers test the",
                  "> harness and the tree; they are **not** results of the method and must not be reported as such.", ""]
    lines += [f"Command: `{meta['command']}`  ", f"Policy: {meta['policy']}  ", f"Driver: {meta['driver']}; target noise "
              f"+-{meta['target_noise_mm']:g} mm; seed {meta['seed']}; {meta['utc']}", ""]
    if meta.get("note"):
        lines += [f"Note: {meta['note']}", ""]
    lines += ["## Table II form", "", "| Algorithms | Proposed Approach (this run) |", "|---|---|",
              f"| Success/Total | {s['successes']}/{s['trials']} |",
              f"| Paper criterion (within 5 mm of the target in H iterations) | {s['paper_criterion_successes']}/{s['trials']} |",
              "", "| metric | value |", "|---|---|",
              f"| pi_tac mean abs. error x / z | {_fmt(s['tactile_error_mean']['x_mm'], '{:.3f}')} mm / "
              f"{_fmt(s['tactile_error_mean']['z_mm'], '{:.3f}')} mm |",
              f"| pi_tac mean abs. error beta | {_fmt(s['tactile_error_mean']['beta_rad'], '{:.4f}')} rad |",
              f"| peak measured force (incl. the final seating check) | {_fmt(s['peak_force_n_max'])} N |",
              "| peak measured force outside the final seating check | "
              f"{_fmt(s['peak_force_outside_seating_check_n_max'])} N |",
              f"| max slip of the part in the grasp | {_fmt(s['slip_mm_max'], '{:.3f}')} mm |",
              f"| median wall time per insertion | {_fmt(s['median_wall_s'])} s |",
              f"| median robot (cell) time per insertion | {_fmt(s['median_robot_s'])} s |"]
    for k, label in (("first_query", "at the start height (first query)"), ("above_z_min", "later, above z_min"),
                     ("below_z_min", "below z_min")):
        e = (s.get("pi_vis_error_mm") or {}).get(k) or {}
        lines.append(f"| pi_vis error ||(dx, dy)|| {label} | {_fmt(e.get('mean'), '{:.3f}')} mm mean, "
                     f"{_fmt(e.get('median'), '{:.3f}')} median ({e.get('n', 0)} queries) |")
    lines.append("")
    # success grid over beta x (x, z)
    if meta["grasps"] == "paper45":
        lines += ["## Success grid (rows beta, columns x / z in mm; S success, F failure)", ""]
        hdr = [f"x {x * 1e3:+.0f} / z {z * 1e3:+.0f}" for x in PAPER45_XS for z in PAPER45_ZS]
        lines += ["| beta (rad) | " + " | ".join(hdr) + " |", "|---" * (len(hdr) + 1) + "|"]
        by = {(round(t["grasp"]["beta_rad"], 6), round(t["grasp"]["x_mm"], 3), round(t["grasp"]["z_mm"], 3)): t
              for t in trials}
        for b in PAPER45_BETAS:
            row = []
            for x in PAPER45_XS:
                for z in PAPER45_ZS:
                    t = by.get((round(b, 6), round(x * 1e3, 3), round(z * 1e3, 3)))
                    row.append("-" if t is None else ("S" if t["success"] else "F"))
            lines.append(f"| {b:+.4f} | " + " | ".join(row) + " |")
        lines.append("")
    else:
        lines += ["## Success grid", "", "Only for `--grasps paper45` (random grasps lie off any grid).", ""]
    # tactile error histogram
    errs = [t["tactile_error"] for t in trials if t.get("tactile_error")]
    if errs:
        fig, axes = plt.subplots(1, 3, figsize=(10, 3))
        for ax, (k, unit) in zip(axes, (("x_mm", "mm"), ("z_mm", "mm"), ("beta_rad", "rad"))):
            ax.hist([e[k] for e in errs], bins=15)
            ax.set_xlabel(f"pi_tac error {k.split('_')[0]} ({unit})")
        axes[0].set_ylabel("trials")
        fig.tight_layout()
        p = Path(f"{stem}_tactile_errors.png")
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
        lines += ["## Tactile (pi_tac) errors", "", f"![tactile errors]({p.name})", ""]
    # wrench traces of the two slowest trials
    slow = sorted(range(len(trials)), key=lambda i: trials[i]["wall_s"], reverse=True)[:2]
    if slow:
        fig, axes = plt.subplots(len(slow), 1, figsize=(8, 2.6 * len(slow)), squeeze=False)
        for ax, i in zip(axes[:, 0], slow):
            tr = np.asarray(traces.get(trials[i].get("index", i)) or [(0.0, 0.0, 0.0)])
            ax.plot(tr[:, 0], tr[:, 1], label="F_z (F_G)")
            ax.plot(tr[:, 0], tr[:, 2], label="|f|", alpha=0.7)
            ax.axhline(15.0, color="k", ls="--", lw=0.8)
            t = trials[i]
            ax.set_title(f"trial {t.get('index', i)}: wall {t['wall_s']:.2f} s, robot {t['robot_s']:.2f} s, "
                         f"{'success' if t['success'] else 'failure'}", fontsize=9)
            ax.set_ylabel("N")
            ax.legend(fontsize=7)
        axes[-1, 0].set_xlabel("cell time (s)")
        fig.tight_layout()
        p = Path(f"{stem}_slowest_wrench.png")
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
        lines += ["## Wrench traces of the two slowest trials", "", f"![wrench traces]({p.name})", ""]
    lines += ["## Trials", "", "| # | x mm | z mm | beta rad | pred x | pred z | pred beta | success | paper | depth mm | "
              "lateral mm | iters | peak N | wall s | robot s | failure |", "|---" * 16 + "|"]
    for i, t in enumerate(trials):
        g, pg = t["grasp"], t["predicted_grasp"] or {"x_mm": None, "z_mm": None, "beta_rad": None}
        lines.append(f"| {t.get('index', i)} | {g['x_mm']:+.2f} | {g['z_mm']:+.2f} | {g['beta_rad']:+.4f} | {_fmt(pg['x_mm'], '{:+.2f}')} | "
                     f"{_fmt(pg['z_mm'], '{:+.2f}')} | {_fmt(pg['beta_rad'], '{:+.4f}')} | {t['success']} | "
                     f"{t['paper_criterion']} | {_fmt(t['depth_mm'])} | {_fmt(t['lateral_error_mm'], '{:.3f}')} | "
                     f"{t['iterations']} | {t['peak_force_n']:.1f} | {t['wall_s']:.2f} | {t['robot_s']:.2f} | "
                     f"{(t['failure_reason'] or '').replace('|', '/')[:120]} |")
    md_path.write_text("\n".join(lines) + "\n")
    return written


# --- main -----------------------------------------------------------------------------------------------------
def merge_results(inputs: list, out: Path) -> dict:
    """One results file from parts of a set run in several processes (``--start``/``--limit``): the trials of
    each input (a results.json, or the .trials.jsonl an interrupted run left), in index order, summarised
    again. Refuses a trial index that appears twice."""
    trials, metas = [], []
    for path in map(Path, inputs):
        if path.suffix == ".jsonl":
            trials += [json.loads(ln) for ln in path.read_text().splitlines() if ln.strip()]
        else:
            d = json.loads(path.read_text())
            trials += d["trials"]
            metas.append(d.get("meta", {}))
    trials.sort(key=lambda t: t["index"])
    idx = [t["index"] for t in trials]
    if len(set(idx)) != len(idx):
        raise ValueError(f"--merge: trial indices appear twice: {sorted({i for i in idx if idx.count(i) > 1})}")
    policy_results = all(str(t.get("policy", "")).startswith("checkpoints") for t in trials)
    meta = dict(metas[0] if metas else {}, merged_from=[str(p) for p in inputs], trial_indices=idx,
                command="python trees/evaluate.py --merge " + " ".join([str(out), *map(str, inputs)]))
    results = {"summary": summarise(trials, policy_results=policy_results), "trials": trials, "meta": meta}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1, default=float))
    return results


def main(argv=None) -> int:
    from behaviours import params as bp
    from trees._policies import NoCheckpoints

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
    ei.add_policy_args(parser)
    ei.add_params_args(parser)
    parser.add_argument("--merge", nargs="+", metavar=("OUT.json", "PART"), default=None,
                        help="write OUT.json from the parts of one set run in several processes (results.json or "
                             ".trials.jsonl files), then exit; runs nothing")
    args = parser.parse_args(argv)
    if args.merge is not None:
        if len(args.merge) < 2:
            parser.error("--merge: expected OUT.json and at least one part")
        try:
            s = merge_results(args.merge[1:], Path(args.merge[0]))["summary"]
        except (OSError, ValueError, KeyError) as e:
            print(f"evaluate: --merge: {e}", file=sys.stderr)
            return 2
        print(f"evaluate: merged {s['trials']} trials: {s['successes']} inserted (paper criterion "
              f"{s['paper_criterion_successes']}); wrote {args.merge[0]}")
        return 0
    try:
        kind, n = parse_grasps(args.grasps)
        p = ei.params_from_args(args)
    except ValueError as e:
        parser.error(str(e))
    if args.target_noise_mm < 0 or not math.isfinite(args.target_noise_mm):
        parser.error(f"--target-noise-mm: expected a number >= 0, got {args.target_noise_mm}")
    try:
        pi_tac, pi_vis, policy_desc = ei.get_policies(args)
    except NoCheckpoints as e:
        print(f"evaluate: {e}", file=sys.stderr)
        return 2
    mismatch = ei.sim_camera_mismatch(args, pi_vis)
    if mismatch:
        print(f"evaluate: {mismatch}", file=sys.stderr)
        return 2
    standin = args.policy == "standin"
    if standin:
        print("evaluate: DRY RUN with stand-in policies: the numbers test the harness, they are not policy results")
    from recordings import cell_state as cs

    teach_g, note = None, ""
    if args.driver == "sim":
        try:
            tg = ei.parse_grasp(args.teach_grasp) if args.teach_grasp is not None else None
            st, _ = ei.ensure_sim_state(args.state, teach_grasp=tg, refine_params=(
                ei.calibration_refine_params(args.checkpoints) if args.policy == "checkpoints" else None))
        except (cs.CellStateError, ei.CalibrationFailed, ValueError) as e:
            print(f"evaluate: {e}", file=sys.stderr)
            return 2
        T_R_h, z_min, teach_g = st.refined.T_R_h, st.z_min.z_min_m, ei.teach_grasp_of(st)
        ei.warn_if_state_differs(args, st, print_fn=lambda m: print(m.replace("[insert]", "evaluate:")))
    else:
        _, T_R_h, z_min = ei.fake_setup()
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
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    trials, traces = [], {}
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        tqdm = None
    bar = tqdm(total=len(indexed), desc=f"evaluate {args.grasps}", unit="trial", disable=args.no_progress) \
        if tqdm is not None else None
    t_all = time.perf_counter()
    successes = 0
    # one line per finished trial, flushed as it ends: an interrupted evaluation keeps what it measured
    partial = out.with_suffix(".trials.jsonl")
    partial.write_text("")
    for i, g in indexed:
        seed_i = args.seed * 1000 + i
        if args.driver == "sim":
            from drivers.sim import make_sim_cell

            try:
                cell = make_sim_cell(seed=seed_i, gui=args.gui, config=cli.sim_config(args),
                                     initial_grasp=ei.sim_grasp(g, teach_g),
                                     start_height_m=p.start_height_factor * z_min)
            except ValueError as e:
                print(f"evaluate: trial {i}: cannot set up grasp {g} on the sim: {e}", file=sys.stderr)
                return 2
        else:
            cell, _, _ = ei.fake_setup()
        setup = ei.TrialSetup(T_R_h=T_R_h, z_min_m=z_min, grasp_h=g, seed=seed_i,
                              target_noise_m=args.target_noise_mm * 1e-3, policy=policy_desc, teach_grasp=teach_g)
        try:
            rec, trace = ei.run_trial(cell, setup, p, pi_tac, pi_vis, period_s=args.period, max_ticks=args.max_ticks,
                                      print_fn=lambda s: None, print_tree=False)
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
    import shlex

    results = {
        "summary": summarise(trials, policy_results=not standin),
        "trials": trials,
        "meta": {"grasps": kind if kind == "paper45" else args.grasps, "seed": args.seed, "driver": args.driver,
                 "policy": policy_desc, "target_noise_mm": args.target_noise_mm, "note": note,
                 "trial_indices": [i for i, _ in indexed], "set_size": len(grasps),
                 "teach_grasp_sim": list(teach_g) if teach_g is not None else None,
                 "command": "python trees/evaluate.py " + " ".join(shlex.quote(a) for a in (argv if argv is not None
                                                                                            else sys.argv[1:])),
                 "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "total_wall_s": time.perf_counter() - t_all,
                 "params": ei._jsonable(p)},
    }
    out.write_text(json.dumps(results, indent=1, default=float) + "\n")
    files = write_report(out.with_suffix(".md"), results, traces)
    s = results["summary"]
    print(f"evaluate: {s['successes']}/{s['trials']} inserted (paper criterion {s['paper_criterion_successes']}/"
          f"{s['trials']}); median wall {_fmt(s['median_wall_s'])} s, robot {_fmt(s['median_robot_s'])} s; peak "
          f"{_fmt(s['peak_force_n_max'])} N ({_fmt(s['peak_force_outside_seating_check_n_max'])} N outside the final "
          "seating check)"
          + (" [DRY RUN, stand-in policies]" if standin else ""))
    print(f"evaluate: wrote {out} and " + ", ".join(str(f) for f in files))
    return 0 if s["successes"] == s["trials"] else 1


if __name__ == "__main__":
    sys.exit(main())
