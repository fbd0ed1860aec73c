"""Every evaluated trial's wrench trace, kept with its record so that the report can plot any trial afterwards
(trees/evaluate.py ``--plot-trials``), a resumed run's kept trials included.

The trace is the trial record's ``trace``: one ``[cell time s, F_z N (F_G), |f| N]`` per tick
(recordings.trial.TrialProbe), rounded to what a plot shows. It lives in the run's ``.trials.jsonl`` (one record
per line, written as each trial ends); ``results.json`` holds the records without it, to stay small and readable.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, Iterable, List

TRACE_KEY = "trace"
#: project: decimals kept of the cell time (1 ms, under the 10 ms tick) and of the forces (0.01 N)
TIME_DECIMALS = 3
FORCE_DECIMALS = 2


def trials_jsonl(results_path) -> Path:
    """The ``.trials.jsonl`` beside a results file."""
    return Path(results_path).with_suffix(".trials.jsonl")


def compact(trace: Iterable) -> list:
    """A probe's trace, ``(t_s, f_z_n, f_norm_n)`` per tick, as rounded JSON lists."""
    return [[round(float(t), TIME_DECIMALS), round(float(fz), FORCE_DECIMALS), round(float(f), FORCE_DECIMALS)]
            for t, fz, f in trace]


def without_traces(trials: List[dict]) -> List[dict]:
    """The records as ``results.json`` holds them: without their traces."""
    return [{k: v for k, v in t.items() if k != TRACE_KEY} for t in trials]


def traces_of(trials: List[dict]) -> Dict[int, list]:
    """Trial index -> trace, of the records that carry one."""
    return {int(t["index"]): t[TRACE_KEY] for t in trials if t.get(TRACE_KEY)}


def read_jsonl(path) -> List[dict]:
    """The records of a ``.trials.jsonl``; a line cut short by a kill is dropped."""
    found = []
    for line in Path(path).read_text().splitlines():
        try:
            found.append(json.loads(line))
        except ValueError:
            pass  # the line in flight when the run was killed
    return [t for t in found if isinstance(t, dict)]


def with_traces_from(trials: List[dict], jsonl) -> List[dict]:
    """``trials`` (a results file's, without traces) with the traces the ``.trials.jsonl`` beside it holds."""
    if not Path(jsonl).is_file():
        return trials
    traces = traces_of(read_jsonl(jsonl))
    return [dict(t, **{TRACE_KEY: traces[t["index"]]}) if t.get("index") in traces else t for t in trials]
