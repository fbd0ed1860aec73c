"""The run record on the procedures' command lines: ``--run-record DIR`` / ``--no-run-record``, and the recorder
(recordings.run_record) opened around a run, so that every run of a procedure leaves its record by default
(``recordings/runs/<procedure>/<UTC time>-<seed>/``, recordings.run_layout.runs_root).

The record keeps what reruns the run (trees/replay.py ``--rerun-sim``): the procedure, its argv where the procedure
hands it over (else the parsed options), the seed, and the effective parameters as JSON and as the TOML that
``--params`` loads.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
from typing import Iterator, Optional, Sequence

from behaviours.runner import run
from recordings.jsonio import jsonable
from recordings.run_record import RunRecorder, default_run_dir
from trees import params_cli


def add_run_record_args(parser: argparse.ArgumentParser, procedure: str) -> None:
    """--run-record DIR, --no-run-record; the procedure's name for the default folder."""
    parser.set_defaults(procedure=procedure)
    parser.add_argument("--run-record", metavar="DIR", default=None,
                        help="write this run's record (zarr, recordings/README.md) in DIR, a new or empty folder "
                             "(default recordings/runs/<procedure>/<UTC time>-<seed>/; read it with trees/replay.py)")
    parser.add_argument("--no-run-record", action="store_true", help="keep no run record")


def _metadata(args: argparse.Namespace, seed, argv: Optional[Sequence[str]]) -> dict:
    p = getattr(args, params_cli.RESOLVED_PARAMS_ATTR, None)
    options = {k: v for k, v in vars(args).items() if k != params_cli.RESOLVED_PARAMS_ATTR}
    return {"procedure": args.procedure, "seed": seed, "driver": args.driver,
            "argv": list(argv) if argv is not None else None, "options": jsonable(options),
            "params_class": type(p).__name__ if p is not None else None,
            "params": jsonable(p), "params_toml": params_cli.to_toml(p) if p is not None else None,
            "period_s": args.period, "max_ticks": args.max_ticks}


def open_recorder(args: argparse.Namespace, cell, *, seed=None,
                  argv: Optional[Sequence[str]] = None) -> Optional[RunRecorder]:
    """The run's recorder, or None (``--no-run-record``, or a command line without the options). ``seed``: the
    run's seed when the procedure draws it (default ``args.seed``); ``argv``: the arguments main parsed. A
    ``--run-record`` folder that is not empty is bad usage (exit 2), said before anything moves."""
    if getattr(args, "procedure", None) is None or args.no_run_record:
        return None
    seed = args.seed if seed is None else seed
    path = args.run_record or default_run_dir(args.procedure, seed)
    try:
        return RunRecorder(path, cell, _metadata(args, seed, argv))
    except (FileExistsError, NotADirectoryError) as e:
        print(f"error: --run-record {path}: {e}", file=sys.stderr)
        raise SystemExit(2)


def tick_hooks(*hooks):
    """One runner ``on_tick`` calling each of ``hooks`` that is not None, in order (None when none is)."""
    live = [h for h in hooks if h is not None]
    if len(live) <= 1:
        return live[0] if live else None

    def each(ticks, root):
        for h in live:
            h(ticks, root)

    return each


def run_recorded(recorder: Optional[RunRecorder], root, clock, *, on_tick=None, **run_kwargs):
    """``behaviours.runner.run`` with ``recorder`` (None: none) after ``on_tick`` on every tick, its result handed
    to the recorder; the RunResult."""
    result = run(root, clock, on_tick=tick_hooks(on_tick, recorder), **run_kwargs)
    if recorder is not None:
        recorder.set_result(result)
    return result


@contextlib.contextmanager
def recording(args: argparse.Namespace, cell, *, seed=None, argv: Optional[Sequence[str]] = None,
              say=None) -> Iterator[Optional[RunRecorder]]:
    """The recorder of :func:`open_recorder` (or None) for a ``with`` block, closed however the block ends (an
    interruption or an exception is written as the outcome, then goes on); ``say`` is told where the record is."""
    recorder = open_recorder(args, cell, seed=seed, argv=argv)
    try:
        yield recorder
    except BaseException as e:
        if recorder is not None:
            recorder.close(error=e)
        raise
    if recorder is not None:
        recorder.close()
        (say or print)(f"run record: {recorder.path}")
