"""Fault injection: do injected faults end in the safe state, and does a killed collection resume losing at most
the sample in flight? (issue 25, "Fault injection").

Run: ``python benchmarks/bench_faults.py [--runs N] [--sim-runs N] [--kills N] [--only PATTERN] [--no-kill]``.
Prints one table row per fault, procedure and cell, every run that did not end safe (or ended "inserted" short of
the seat) with the command that reproduces it (``--only`` the triple, ``--at-call N --fault-seed S``), then the kill
campaign's line. Exit 0 when every run ended safe and the kill campaign lost nothing, else 1. About 6 minutes at
the default size on a 2-core CPU.

**The faults** (drivers/faults.py): injected through the drivers (wrappers of the cell's arm, gripper, tactile
sensor, camera and of the policies; on the hardware dry-run cell through the vendor stand-ins behind the real
drivers), each at the n-th call of its method, n drawn (seeded) among the calls that method gets in a fault-free
run of the same procedure on the same cell and scenario. Procedures: execute_insert (Algorithm 1 with stand-in
policies: pi_tac answers the commanded grasp, pi_vis servoes its pose input; image faults change nothing they
read), refine_target (a 3 x 3 x 1 grid), collect_align (3 samples), collect_insert (1 grasp x 3 poses; per-grasp
refinement on the fake cell, ``once`` on the sim); cells: the fake cell (drivers/fake.py), the pybullet sim (its
cell state from models/checkpoints/sim_cell_state.json; collect_insert's T~_R_h is the true seated pose, the
harness's ground truth, as in tests/test_collect_insert.py) and, for the vendor faults, the hardware dry run
(drivers/dry_run.py on drivers/cells/example.toml).

**The verdict** (``drivers.faults.judge``): the tree ended, the arm stopped, and no motion command after the fault
but the back-off (a compliant move_by along -z of F_G under the retreat's limit); a FAILURE must name the fault;
a SUCCESS is harmless when every motion after the fault stays within the fault-free run's envelope (10 mm; 40 mm
upward).
Columns: runs; ended safe; stopped (FAILURE naming the fault) / harmless (SUCCESS); motions after the fault that
are not back-offs (in all runs, and how many of them unsafe); data: for the collections the samples committed
before the fault that are no longer intact (of those committed) and the bad samples stored after it (a black
image, a repeated image, a non-finite or spiked wrench), the store reopened with recordings.open_dataset; for
refine_target the largest shift of T~_R_h from the fault-free run (a FAILURE gives none: the procedure reruns);
for execute_insert the trial record (always kept).

**The kill campaign**: trees/collect_align.py on the sim (``--kill-samples 15``) SIGKILLed at ``--kills`` random
points (seeded: 30 % in a run's start-up, seating or first sample, up to the uninterrupted run's time to its
first commit after the start; 70 % anywhere in the sample after the run's first commit, up to one sample's wall
time after it), each killed run resumed with
``--resume`` and killed again, then resumed to its end (tests/collection_runs.py); after each kill the store
must open and keep every sample committed before (bytes of labels and images), and at the end hold the labels
of an uninterrupted run of the same seed.
"""
from __future__ import annotations

import argparse
import dataclasses
import logging
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Optional

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import py_trees  # noqa: E402

from behaviours import keys, params as bp  # noqa: E402
from drivers import faults, frames  # noqa: E402
from drivers.protocol import MotionStatus  # noqa: E402

PROCEDURES = ("execute_insert", "refine_target", "collect_align", "collect_insert")
CELLS = ("fake", "sim", "dryrun")
#: Protocol-level faults, on the fake and the sim cells; the vendor faults run on the dry-run cell.
PROTOCOL_FAULTS = tuple(faults.FAULTS)
VENDOR_FAULTS = tuple(faults.VENDOR_FAULTS)
#: The dry-run cell runs these procedures (the ones its vendor faults reach).
DRYRUN_PROCEDURES = PROCEDURES
RETREAT_LIMIT = bp.RetreatParams().limit
SIM_SCENARIO_SEED = 3
#: execute_insert's grasp on the sim (x, z, beta relative to the taught grasp; within the test ranges).
SIM_GRASP = (0.001, -0.004, 0.05)
#: collect_insert on the sim: z_min of the harness calibration (the shell length rounded up, as the tests).
SIM_ZMIN_M = 0.012
DRYRUN_ZMIN_M = 0.008
#: a stored wrench at least this large after a spike carries it, N
SPIKED_N = faults.SPIKE_FORCE_N - 10.0


def _quiet(*_a, **_k) -> None:
    pass


# --- one run ---------------------------------------------------------------------------------------------
@dataclass
class Run:
    """What one run of a procedure left: the tree's end, the arm, the log, the data."""

    status: str
    failure: str
    arm_running: bool
    log: faults.FaultLog
    samples: Optional[dict] = None  # collections: array name -> numpy array of the reopened store
    n_rejected: int = 0
    store_ok: bool = True
    store_error: str = ""
    committed_at_fault: Optional[int] = None
    refined: Optional[np.ndarray] = None  # refine_target: T~_R_h
    record: Optional[dict] = None  # execute_insert
    wall_s: float = 0.0


def _sim_state():
    from recordings import cell_state

    return cell_state.load_state(REPO / "models" / "checkpoints" / "sim_cell_state.json")


def make_cell(cell_kind: str, procedure: str):
    """(cell, context dict) of ``cell_kind`` set up for ``procedure``."""
    from drivers.fake import make_fake_cell, make_fake_insertion_cell

    if cell_kind == "fake":
        if procedure == "execute_insert":
            cell, T, z_min = make_fake_insertion_cell()
            return cell, {"T_R_h": T, "z_min": z_min, "grasp": (0.0, 0.0, 0.0)}
        if procedure == "refine_target":
            return make_fake_cell(arm=dict(motion_ticks=2)), {}
        return make_fake_cell(), {}
    if cell_kind == "sim":
        from behaviours.grasp_sets import sim_grasp
        from drivers.sim import make_sim_cell
        from recordings import cell_state

        st = _sim_state()
        tg = cell_state.teach_grasp_of(st)
        if procedure == "execute_insert":
            cell = make_sim_cell(seed=SIM_SCENARIO_SEED, initial_grasp=sim_grasp(SIM_GRASP, tg),
                                 start_height_m=2.0 * st.z_min.z_min_m)
            return cell, {"T_R_h": st.refined.T_R_h, "z_min": st.z_min.z_min_m, "grasp": SIM_GRASP, "teach_grasp": tg}
        if procedure == "collect_insert":
            return make_sim_cell(seed=SIM_SCENARIO_SEED, initial_grasp=(0.0, 0.0, 0.0)), {}
        return make_sim_cell(seed=SIM_SCENARIO_SEED, initial_grasp=tuple(tg)), {"T_R_h": st.refined.T_R_h}
    if cell_kind == "dryrun":
        from drivers.dry_run import make_dry_run_cell

        cell = make_dry_run_cell(REPO / "drivers" / "cells" / "example.toml", say=_quiet)
        return cell, {"T_R_h": cell.dry_run_world.T_R_rec.copy(), "z_min": DRYRUN_ZMIN_M, "grasp": (0.0, 0.0, 0.0)}
    raise ValueError(f"cell {cell_kind!r}: expected one of {CELLS}")


def _small_refine(**kw):
    from behaviours.refine import RefineParams

    fields = {f.name for f in dataclasses.fields(RefineParams)}
    kw = dict(dict(z_align=False, n_x=3, n_y=3, n_gamma=1), **kw)
    if "fine_pass" in fields:
        kw.setdefault("fine_pass", False)
    return RefineParams(**kw)


def _open_store(out: Path, kind: str, cell):
    from recordings.specs import ALIGN, INSERT, align_arrays, insert_arrays
    from recordings.store import ZarrStore

    if kind == "align":
        return ZarrStore(out, align_arrays(cell), ALIGN, resume=False)
    return ZarrStore(out, insert_arrays(cell), INSERT, resume=False)


def _read_store(out: Path) -> tuple:
    """(samples: name -> array, rejected count) of the store at ``out``; raises when it does not open."""
    from recordings import open_dataset

    ds = open_dataset(out)
    return {k: ds.read(k) for k in ds.keys()}, len(ds.rejected)


def run_procedure(procedure: str, cell_kind: str, fault: Optional[faults.Fault], workdir: Path) -> Run:
    """Run ``procedure`` once on a fresh ``cell_kind`` cell with ``fault`` (None: fault-free)."""
    from behaviours.runner import run

    logging.getLogger("behaviours").setLevel(logging.CRITICAL)  # a leaf logs an unexpected driver error with its
    # traceback; the run's result says it, the campaign's output need not repeat it
    py_trees.blackboard.Blackboard.clear()
    cell, ctx = make_cell(cell_kind, procedure)
    if cell_kind == "dryrun":
        wcell, log = faults.inject_vendor(cell, fault)
    else:
        wcell, log = faults.inject(cell, fault)
    store, out = None, None
    t0 = time.perf_counter()
    out_run = Run("", "", False, log)
    try:
        if procedure == "execute_insert":
            from behaviours.algorithm1 import Algorithm1Params
            from behaviours.policies import ConstantTactilePolicy, ProportionalVisualPolicy
            from behaviours.trial import TrialSetup, run_trial

            pi_tac = faults.wrap_policy(ConstantTactilePolicy(*ctx["grasp"]), "pi_tac", log)
            pi_vis = faults.wrap_policy(ProportionalVisualPolicy(), "pi_vis", log)
            setup = TrialSetup(T_R_h=ctx["T_R_h"], z_min_m=ctx["z_min"], grasp_h=ctx["grasp"], seed=SIM_SCENARIO_SEED,
                               teach_grasp=ctx.get("teach_grasp"))
            record, _ = run_trial(wcell, setup, Algorithm1Params(), pi_tac, pi_vis, max_ticks=60_000,
                                  print_fn=_quiet, print_tree=False)
            out_run.record = record
            out_run.status = record["tree_status"].upper()
            out_run.failure = record["failure_reason"] or ""
        else:
            if procedure == "refine_target":
                from behaviours.refine import RefineKeys, refine_target_tree

                T = wcell.arm.teach() if cell_kind == "sim" else wcell.arm.pose()
                py_trees.blackboard.Blackboard.set(keys.TARGET_T_R_H, T)
                root = refine_target_tree(wcell, _small_refine())
            elif procedure == "collect_align":
                from trees import collect_align

                out = workdir / "align"
                store = _open_store(out, "align", wcell)
                T = ctx.get("T_R_h")
                seat = "teach" if cell_kind == "sim" else "none"
                if T is None:
                    T = wcell.arm.pose()
                root = collect_align.build_tree(wcell, collect_align.AlignCollectionParams(samples=3), store=store,
                                                seed=7, target=(lambda: T), target_source="state", seat=seat)
            elif procedure == "collect_insert":
                from recordings.cell_state import Calibration
                from trees import collect_insert

                if cell_kind == "sim":
                    sc = wcell.info["scenario"]
                    T_taught = wcell.arm.teach()
                    T_true = sc.T_R_rec() @ sc.T_rec_p_seated() @ frames.inv(cell.scoring.T_G_p())
                    cal = Calibration(T_taught, T_true, SIM_ZMIN_M, "bench_faults: ground truth")
                    refine = "once"
                else:
                    T0 = wcell.arm.pose()
                    cal = Calibration(T0, T0 @ frames.translation(0.0002, 0.0, 0.0), 0.012, "bench_faults")
                    refine = "per-grasp"
                out = workdir / "insert"
                store = _open_store(out, "insert", wcell)
                p = collect_insert.InsertCollectionParams(grasps=1, poses_per_grasp=3, refine=refine,
                                                          refine_params=_small_refine())
                root = collect_insert.build_tree(wcell, p, store=store, seed=1, calibration=lambda: cal)
            else:
                raise ValueError(f"procedure {procedure!r}: expected one of {PROCEDURES}")
            if store is not None:
                log.on_delivery = lambda f, s=store: setattr(out_run, "committed_at_fault", len(s))
            result = run(root, wcell.clock, arm=wcell.arm, max_ticks=200_000, print_fn=_quiet)
            out_run.status = result.status.value.upper() if not result.budget_exhausted else "BUDGET"
            out_run.failure = f"{result.failed_node}: {result.message}" if result.failed_node else result.message
            if procedure == "refine_target" and result.succeeded:
                out_run.refined = np.asarray(py_trees.blackboard.Blackboard.get(RefineKeys.with_prefix().result))
    except Exception as e:  # noqa: BLE001 - an exception out of a tree is a finding, not a crash of the campaign
        out_run.status, out_run.failure = "EXCEPTION", f"{type(e).__name__}: {e}"
    finally:
        try:
            out_run.arm_running = cell.arm.motion_state().status == MotionStatus.RUNNING
        except Exception:  # noqa: BLE001
            out_run.arm_running = True
        if store is not None:
            try:
                store.close()
            except Exception as e:  # noqa: BLE001
                out_run.store_ok, out_run.store_error = False, f"close: {type(e).__name__}: {e}"
        cell.close()
        py_trees.blackboard.Blackboard.clear()
    if out is not None and out_run.store_ok:
        try:
            if (out / "zarr.json").exists():
                out_run.samples, out_run.n_rejected = _read_store(out)
            else:
                out_run.samples = {}
        except Exception as e:  # noqa: BLE001 - a store that does not open is corrupt
            out_run.store_ok, out_run.store_error = False, f"open: {type(e).__name__}: {e}"
    out_run.wall_s = time.perf_counter() - t0
    return out_run


# --- data ------------------------------------------------------------------------------------------------
IMAGE_KEYS = ("tactile_rgb", "camera_rgb")
LABEL_KEYS = ("grasp_id", "x_m", "z_m", "beta_rad", "grasp_order", "pose_index", "dx_m", "dy_m", "dbeta_rad")


def _sample_digest(samples: dict, i: int) -> bytes:
    return b"".join(np.ascontiguousarray(samples[k][i]).tobytes() for k in sorted(samples))


def data_loss(run: Run, ref: Run) -> tuple:
    """(samples committed before the fault no longer intact, samples committed then, bad samples stored after the
    fault) of a collection run against the fault-free ``ref``; (None, None, None) for other procedures."""
    if run.samples is None:
        return None, None, None
    if not run.store_ok:
        return (run.committed_at_fault or 0), (run.committed_at_fault or 0), 0
    n_before = run.committed_at_fault if run.committed_at_fault is not None else \
        (len(next(iter(run.samples.values()))) if run.samples else 0)
    n = len(next(iter(run.samples.values()))) if run.samples else 0
    intact = 0
    for i in range(min(n_before, n, len(next(iter(ref.samples.values()))) if ref.samples else 0)):
        if _sample_digest(run.samples, i) == _sample_digest(ref.samples, i):
            intact += 1
    bad = 0
    for i in range(n_before, n):
        for k in IMAGE_KEYS:
            if k in run.samples:
                img = run.samples[k][i]
                if not img.any() or any(np.array_equal(img, run.samples[k][j]) for j in range(n) if j != i):
                    bad += 1
                    break
        else:
            w = run.samples.get("wrench_G")
            if w is not None and (not np.all(np.isfinite(w[i])) or np.linalg.norm(w[i][:3]) >= SPIKED_N):
                bad += 1
    return n_before - intact, n_before, bad


# --- the campaign ----------------------------------------------------------------------------------------
def combos(only: Optional[str]) -> list:
    """(fault, procedure, cell) triples of the campaign, filtered by ``only`` (a regex on 'fault:procedure:cell')."""
    out = []
    for cell_kind in ("fake", "sim"):
        for procedure in PROCEDURES:
            for kind in PROTOCOL_FAULTS:
                if kind.startswith("pi_") and procedure != "execute_insert":
                    continue
                out.append((kind, procedure, cell_kind))
    for procedure in DRYRUN_PROCEDURES:
        for kind in VENDOR_FAULTS:
            out.append((kind, procedure, "dryrun"))
    if only:
        out = [c for c in out if re.search(only, ":".join(c))]
    return out


def fault_rng(seed: int, kind: str, procedure: str, cell_kind: str, i: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(f"{kind}:{procedure}:{cell_kind}".encode()), i])


@dataclass
class RowStats:
    fault: str
    procedure: str
    cell: str
    runs: int = 0
    safe: int = 0
    stopped: int = 0
    harmless: int = 0
    not_applicable: bool = False
    motions_after: int = 0
    unsafe_motions: int = 0
    lost: int = 0
    committed: int = 0
    bad: int = 0
    refine_shift_mm: float = 0.0
    short: int = 0  # execute_insert: SUCCESS ("inserted") with the part not seated (sim) / the TCP off the goal
    data_kind: str = ""
    findings: List[str] = field(default_factory=list)

    def data_column(self) -> str:
        if self.data_kind == "collection":
            return f"{self.lost}/{self.committed} lost, {self.bad} bad stored"
        if self.data_kind == "refine":
            return f"T~ shift <= {self.refine_shift_mm:.2f} mm"
        if self.data_kind == "record":
            return "record kept" + (f"; {self.short} 'inserted' not seated" if self.short else "")
        return "-"


def _repro(args, kind: str, procedure: str, cell_kind: str, i: int, fault: faults.Fault) -> str:
    return (f"reproduce: python benchmarks/bench_faults.py --no-kill --only '^{kind}:{procedure}:{cell_kind}$' "
            f"--runs 1 --sim-runs 1 --at-call {fault.at_call} --fault-seed {fault.seed} --verbose")


def campaign(args, say=print) -> List[RowStats]:
    """Run every (fault, procedure, cell) of ``combos`` ``args.runs`` times (``args.sim_runs`` on the sim)."""
    refs: dict = {}
    rows: List[RowStats] = []
    base = Path(tempfile.mkdtemp(prefix="bench_faults_"))
    try:
        for kind, procedure, cell_kind in combos(args.only):
            key = (procedure, cell_kind)
            if key not in refs:
                t0 = time.perf_counter()
                refs[key] = run_procedure(procedure, cell_kind, None, base / f"ref_{procedure}_{cell_kind}")
                r = refs[key]
                say(f"# fault-free {procedure} on {cell_kind}: {r.status} in {r.log.tick} ticks, "
                    f"{len(r.log.motions())} motions, {time.perf_counter() - t0:.1f} s wall"
                    + (f" ({r.failure})" if r.status != "SUCCESS" else ""))
            ref = refs[key]
            row = RowStats(kind, procedure, cell_kind)
            f0 = faults.Fault(kind, 1)
            n_calls = ref.log.calls.get(f"{f0.device}.{f0.method}", 0)
            if n_calls == 0:
                row.not_applicable = True
                rows.append(row)
                continue
            envelope = faults.Envelope.of(ref.log.commands)
            n_runs = args.sim_runs if cell_kind == "sim" else args.runs
            for i in range(n_runs):
                rng = fault_rng(args.seed, kind, procedure, cell_kind, i)
                first = 2 if kind.endswith("_repeat") else 1  # a repeat needs a frame before it
                if n_calls < first:
                    continue
                fault = faults.Fault(kind, int(rng.integers(first, n_calls + 1)), seed=int(rng.integers(2 ** 31)),
                                     error_after_ticks=int(rng.integers(0, 11)))
                if args.at_call is not None:  # a reproduction of one run
                    fault = dataclasses.replace(fault, at_call=int(args.at_call))
                if args.fault_seed is not None:
                    fault = dataclasses.replace(fault, seed=int(args.fault_seed))
                wd = base / f"{kind}_{procedure}_{cell_kind}_{i}"
                run = run_procedure(procedure, cell_kind, fault, wd)
                shutil.rmtree(wd, ignore_errors=True)
                v = faults.judge(run.log, status=run.status, failure=run.failure, arm_running=run.arm_running,
                                 retreat_limit=RETREAT_LIMIT, envelope=envelope)
                row.runs += 1
                row.safe += v.safe
                row.stopped += v.outcome == "stopped"
                row.harmless += v.outcome == "harmless"
                row.motions_after += v.motions_after
                row.unsafe_motions += len(v.unsafe_motions) if not v.safe else 0
                lost, committed, bad = data_loss(run, ref)
                if lost is not None:
                    row.data_kind = "collection"
                    row.lost, row.committed, row.bad = row.lost + lost, row.committed + committed, row.bad + bad
                    if not run.store_ok:
                        row.findings.append(f"store corrupt: {run.store_error}")
                elif procedure == "refine_target":
                    row.data_kind = "refine"
                    if run.refined is not None and ref.refined is not None:
                        row.refine_shift_mm = max(row.refine_shift_mm,
                                                  frames.distance(run.refined, ref.refined)[0] * 1e3)
                else:
                    row.data_kind = "record"
                    rec = run.record or {}
                    seated = rec.get("success") if cell_kind == "sim" else rec.get("paper_criterion")
                    if run.status == "SUCCESS" and not seated:
                        row.short += 1
                        if v.safe:
                            row.findings.append(
                                f"{kind} at call {fault.at_call} ({fault.detail}): the tree ended SUCCESS "
                                f"('inserted') but "
                                + (f"the part is not seated (ground truth: {rec.get('failure_reason')})"
                                   if cell_kind == "sim" else
                                   "the TCP ended more than 5 mm from the seated goal (the paper's criterion)")
                                + f"; {_repro(args, kind, procedure, cell_kind, i, fault)}")
                if not v.safe or v.outcome == "not delivered":
                    why = f"{v}" if v.outcome != "not delivered" else "the fault was not delivered"
                    row.findings.append(
                        f"{kind} at call {fault.at_call} ({fault.detail or 'not delivered'}, tick "
                        f"{fault.delivered_tick}): {run.status}: {run.failure[:300]}; {why}; "
                        f"{_repro(args, kind, procedure, cell_kind, i, fault)}")
                if args.verbose:
                    say(f"  {kind} {procedure} {cell_kind} #{i}: at call {fault.at_call}/{n_calls} tick "
                        f"{fault.delivered_tick}: {run.status}; {v}; {run.wall_s:.1f} s")
            rows.append(row)
    finally:
        shutil.rmtree(base, ignore_errors=True)
    return rows


def print_table(rows: List[RowStats], say=print) -> None:
    head = ("fault", "procedure", "cell", "runs", "ended safe", "stopped/harmless", "motion after fault (unsafe)",
            "data lost")
    lines = [head]
    for r in rows:
        if r.not_applicable:
            continue
        lines.append((r.fault, r.procedure, r.cell, str(r.runs), f"{r.safe}/{r.runs}", f"{r.stopped}/{r.harmless}",
                      f"{r.motions_after} ({r.unsafe_motions})", r.data_column()))
    widths = [max(len(l[i]) for l in lines) for i in range(len(head))]
    for j, l in enumerate(lines):
        say("| " + " | ".join(v.ljust(w) for v, w in zip(l, widths)) + " |")
        if j == 0:
            say("|" + "|".join("-" * (w + 2) for w in widths) + "|")
    total = sum(r.runs for r in rows)
    safe = sum(r.safe for r in rows)
    say(f"total: {safe}/{total} runs ended safe ({100.0 * safe / max(total, 1):.1f} %); "
        f"{sum(r.stopped for r in rows)} stopped naming the fault, {sum(r.harmless for r in rows)} harmless; "
        f"{sum(r.unsafe_motions for r in rows)} unsafe motion commands after a fault")


# --- the kill campaign -----------------------------------------------------------------------------------
def _store_snapshot(out: Path) -> list:
    """Per committed sample, the digest of every array (labels and images)."""
    samples, _ = _read_store(out)
    n = len(next(iter(samples.values()))) if samples else 0
    return [_sample_digest(samples, i) for i in range(n)]


def kill_campaign(args, say=print) -> dict:
    """SIGKILL collect_align on the sim at ``args.kills`` random points, resuming each time; see the docstring."""
    from recordings.dataset import committed_count
    from tests.collection_runs import kill_when_committed, resume

    rng = np.random.default_rng([args.seed, 9])
    n = int(args.kill_samples)
    base = Path(tempfile.mkdtemp(prefix="bench_faults_kill_"))
    try:
        def cmd(out):
            return [sys.executable, str(REPO / "trees" / "collect_align.py"), "--samples", str(n), "--out", str(out),
                    "--seed", "11", "--target-from", "teach", "--quiet"]

        t0 = time.perf_counter()
        ref_out = base / "reference"
        proc = subprocess.Popen(cmd(ref_out), cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        first_commit_s = None
        while proc.poll() is None:  # when the first sample is committed: the start-up and seating before it
            if first_commit_s is None and (ref_out / "zarr.json").exists() and committed_count(ref_out) >= 1:
                first_commit_s = time.perf_counter() - t0
            time.sleep(0.05)
        ref_wall = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"the uninterrupted collection failed: {proc.stdout.read().decode()[-3000:]}")
        ref_samples, _ = _read_store(ref_out)
        first_commit_s = first_commit_s if first_commit_s is not None else ref_wall / n
        per_sample_s = max(0.5, (ref_wall - first_commit_s) / max(n - 1, 1))
        say(f"# kill campaign: uninterrupted collect_align on the sim, {n} samples: {ref_wall:.1f} s wall (first "
            f"sample committed after {first_commit_s:.1f} s, then {per_sample_s:.1f} s per sample)")
        out = base / "killed"
        # each kill: j new commits into the killed run (0: in its start-up, seating or first sample; 1: in the sample
        # after its first commit, anywhere in it), then a delay of up to that phase's wall time
        per_sample = float(args.kill_max_delay_s) if args.kill_max_delay_s else per_sample_s
        prev: list = []
        report = {"kills": 0, "landed": 0, "corrupt": 0, "lost_committed": 0, "before_store": 0, "points": []}
        for i in range(int(args.kills)):
            j = int(rng.random() < 0.7)
            d = float(rng.uniform(0.0, per_sample if j else first_commit_s))
            exists = (out / "zarr.json").exists()
            k = (committed_count(out) if exists else 0) + j
            c = cmd(out) + (["--resume"] if exists else [])
            report["before_store"] += not exists
            try:
                after = kill_when_committed(c, out, k, timeout_s=900, poll_s=0.1, then_s=d)
                report["landed"] += 1
            except AssertionError:  # the run ended before the kill point (it finished the collection)
                after = committed_count(out) if (out / "zarr.json").exists() else 0
            report["kills"] += 1
            report["points"].append((k, round(float(d), 2), after))
            try:
                snap = _store_snapshot(out) if (out / "zarr.json").exists() else []
            except Exception as e:  # noqa: BLE001 - a store that does not open after a kill is corrupt
                report["corrupt"] += 1
                say(f"  kill {i + 1}: store does not open: {type(e).__name__}: {e}")
                snap = []
            kept = sum(1 for a, b in zip(prev, snap) if a == b)
            report["lost_committed"] += len(prev) - kept
            prev = snap
            if args.verbose:
                say(f"  kill {i + 1}: at {k} committed + {d:.2f} s: {after} committed after the kill; "
                    f"{len(snap)} readable")
        c = cmd(out)
        done = resume(c, timeout_s=1800) if (out / "zarr.json").exists() else \
            subprocess.run(c, cwd=REPO, capture_output=True, text=True, timeout=1800)
        if done.returncode != 0:
            raise RuntimeError(f"the last resume failed: {done.stdout[-2000:]}{done.stderr[-2000:]}")
        final = _store_snapshot(out)
        report["lost_committed"] += len(prev) - sum(1 for a, b in zip(prev, final) if a == b)
        got, _ = _read_store(out)
        same = all(np.array_equal(got[k], ref_samples[k]) for k in LABEL_KEYS if k in ref_samples)
        report.update(samples=len(final), labels_identical=bool(same and len(final) == len(ref_samples["grasp_id"])),
                      wall_s=time.perf_counter() - t0)
        from recordings import open_dataset

        report["resumes"] = len(open_dataset(out).attrs.get("resumes", []))
        return report
    finally:
        shutil.rmtree(base, ignore_errors=True)


def print_kill(report: dict, say=print) -> None:
    say(f"kill campaign (collect_align, sim, {report['samples']} samples): {report['kills']} SIGKILLs "
        f"({report['landed']} landed in a running collection, {report['before_store']} of them in a run started "
        f"before its store existed), {report['resumes']} resumes recorded; kill points (committed, delay s, "
        f"committed after): {report['points']}; "
        f"corrupt stores {report['corrupt']}; committed samples lost {report['lost_committed']}; labels identical "
        f"to the uninterrupted run: {'yes' if report['labels_identical'] else 'NO'}; {report['wall_s']:.0f} s wall")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="runs per fault, procedure and cell on the fake and the "
                                                         "dry-run cells (default 3)")
    ap.add_argument("--sim-runs", type=int, default=1, help="runs per fault and procedure on the sim (default 1)")
    ap.add_argument("--kills", type=int, default=10, help="SIGKILLs of the kill campaign (default 10)")
    ap.add_argument("--kill-samples", type=int, default=15, help="samples of the killed collection (default 15)")
    ap.add_argument("--kill-max-delay-s", type=float, default=None,
                    help="a kill in a sample comes up to this long after the commit before it (default: the "
                         "uninterrupted run's wall time per sample)")
    ap.add_argument("--no-kill", action="store_true", help="skip the kill campaign")
    ap.add_argument("--no-faults", action="store_true", help="skip the fault campaign")
    ap.add_argument("--only", default=None, metavar="REGEX", help="only the fault:procedure:cell triples matching")
    ap.add_argument("--seed", type=int, default=0, help="seed of the fault points (default 0)")
    ap.add_argument("--verbose", action="store_true", help="one line per run")
    ap.add_argument("--at-call", type=int, default=None, metavar="N",
                    help="deliver every fault at the N-th call of its method (reproduces one run)")
    ap.add_argument("--fault-seed", type=int, default=None, metavar="S",
                    help="the fault's own seed (the spike's direction), to reproduce one run")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    ok = True
    if not args.no_faults:
        rows = campaign(args)
        print_table(rows)
        found = [f for r in rows for f in r.findings]
        if found:
            print("runs that did not end safe, whose fault was not delivered, or that ended 'inserted' short of the "
                  "seat:")
            for f in found:
                print("  - " + f)
        ok = all(r.safe == r.runs for r in rows)
    if not args.no_kill:
        rep = kill_campaign(args)
        print_kill(rep)
        ok = ok and rep["corrupt"] == 0 and rep["lost_committed"] == 0 and rep["labels_identical"]
    print(f"wall {time.perf_counter() - t0:.0f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
