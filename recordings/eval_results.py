"""The results files of an evaluation (trees/evaluate.py ``--out results.json``): which files a run writes, the
earlier run in ``--out`` to resume or to refuse, the trials it finished, the per-trial log written as each trial
ends, and the results file itself (written whole, atomically, at the start, as trials end and at the end).

The layout: ``results.json`` (summary, trials without their wrench traces, meta), ``results.trials.jsonl`` (one
line per finished trial, with its trace: recordings/trial_traces.py), the report ``results.md`` and its PNGs
(recordings/report.py).
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Optional, Tuple

from recordings.report import approach_of, summarise
from recordings.trial_traces import read_jsonl, trials_jsonl, without_traces
from recordings.writer import metadata_differences

#: The meta fields that make two runs the same evaluation: --resume keeps the finished trials only when they match.
RUN_IDENTITY = ("grasps", "seed", "driver", "approach", "policy", "target_noise_mm", "set_size", "trial_indices",
                "teach_grasp_sim", "sim_camera", "sim_camera_px", "params")


def run_files(out: Path) -> list:
    """The files a run with ``--out out`` writes (besides its log)."""
    stem = out.with_suffix("")
    return [out, trials_jsonl(out), out.with_suffix(".md"), Path(f"{stem}_tactile_errors.png"),
            Path(f"{stem}_slowest_wrench.png"), Path(f"{stem}_trials_wrench.png")]


def earlier_run(out: Path, resume: bool, overwrite: bool) -> Tuple[Optional[dict], Optional[str]]:
    """(the results of the run in ``out`` to resume, or None; why this run may not start, or None)."""
    jsonl = trials_jsonl(out)
    if resume:
        if not out.is_file():
            return None, (f"--resume: no results file {out} to resume"
                          + (f" ({jsonl} alone does not say how it was run: --merge it, or --overwrite)"
                             if jsonl.exists() else " (check the path)"))
        try:
            prev = json.loads(out.read_text())
            prev["meta"]["trial_indices"]
        except (ValueError, KeyError, TypeError) as e:
            return None, f"--resume: {out} is not a results file of trees/evaluate.py ({type(e).__name__}: {e})"
        return prev, None
    existing = [str(f) for f in (out, jsonl) if f.exists()]
    if existing and not overwrite:
        return None, (f"--out {out}: an earlier run's results exist ({', '.join(existing)}); pass --resume to "
                      "continue it, --overwrite to replace it, or choose another --out")
    return None, None


def identity_differences(prev_meta: dict, meta: dict) -> list:
    """How the earlier run's ``RUN_IDENTITY`` differs from this one's (empty: the same evaluation)."""
    before = {k: prev_meta.get(k) for k in RUN_IDENTITY}
    before["approach"] = approach_of(prev_meta)  # a run from before the approaches ran Algorithm 1
    return metadata_differences(before, {k: meta[k] for k in RUN_IDENTITY})


def finished_trials(out: Path, prev: dict, indices: list) -> dict:
    """index -> record of the trials the run in ``out`` finished (its .trials.jsonl, else its results file),
    those of this run's ``indices``; a line cut short by a kill is dropped."""
    jsonl = trials_jsonl(out)
    found = read_jsonl(jsonl) if jsonl.is_file() else list(prev.get("trials", []))
    wanted = set(indices)
    return {int(t["index"]): t for t in found if isinstance(t, dict) and t.get("index") in wanted}


def start_trial_log(out: Path, trials: list) -> None:
    """The per-trial log of ``out``, holding the ``trials`` kept from an earlier run (none: empty)."""
    trials_jsonl(out).write_text("".join(json.dumps(t, default=float) + "\n" for t in trials))


def log_trial(out: Path, rec: dict) -> None:
    """One finished trial appended to ``out``'s per-trial log (flushed as it ends: a killed run keeps it)."""
    with trials_jsonl(out).open("a") as f:
        f.write(json.dumps(rec, default=float) + "\n")


def write_results(out: Path, trials: list, meta: dict, standin: bool) -> dict:
    """The results file (summary, the trials without their traces, meta), replaced atomically; its content."""
    results = {"summary": summarise(trials, policy_results=not standin), "trials": without_traces(trials),
               "meta": meta}
    tmp = out.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(results, indent=1, default=float) + "\n")
    os.replace(tmp, out)
    return results


def utc() -> str:
    """Now, as the results' meta records it."""
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
