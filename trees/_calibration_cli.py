"""The command line of the calibration steps that build on the cell state file (trees/refine_target.py, trees/find_zmin.py).

Both start and end alike: parse the common, ``--state`` and parameter options, open the cell, load the
state file (exit 2 when it is bad or lacks the result of the step before), report it, re-seat the part
on a fresh sim, run the step, close the cell. One copy keeps their options, messages and exit codes
alike; each step passes in its own parameters and what it does once the cell is ready.
"""
from __future__ import annotations

import argparse
import sys
from typing import Callable

import py_trees


def main(argv, *, description: str, name: str, tag: str, add_params_args: Callable, params_from_args: Callable,
         needs: str, pose: str, made_by: str, step: Callable) -> int:
    """Run a calibration step from the command line; its exit code.

    ``name`` prefixes errors, ``[tag]`` the log lines; ``needs`` is the state file's entry the step starts
    from (``taught``, ``refined``), ``pose`` its name, ``made_by`` the procedure that writes it;
    ``step(cell, args, params, state, path)`` runs the step and gives the exit code (0 done, 1 failed).
    """
    from recordings import cell_state as cs
    from trees import cli
    from trees.teach import add_state_args, fmt_pose, state_file

    parser = cli.add_common_args(argparse.ArgumentParser(description=description))
    add_state_args(parser)
    add_params_args(parser)
    args = parser.parse_args(argv)
    try:
        p = params_from_args(args)
    except ValueError as e:
        parser.error(str(e))
    cell = cli.make_cell(args)
    try:
        path = state_file(args, cell)
        try:
            state = cs.load_state(path)
        except cs.CellStateError as e:
            print(f"{name}: {e}", file=sys.stderr)
            return 2
        entry = getattr(state, needs)
        if entry is None:
            print(f"{name}: {path}: no {needs} {pose} (run {made_by} first)", file=sys.stderr)
            return 2
        print(f"[{tag}] cell {cell.name!r} ({args.driver}); state file {path}")
        print(f"[{tag}] {needs} {pose} {fmt_pose(entry.T_R_h)} ({entry.obtained.utc})")
        reseat_on_fresh_sim(cell, args)
        return step(cell, args, p, state, path)
    finally:
        cell.close()


def reseat_on_fresh_sim(cell, args) -> None:
    """Sim only: a new process starts with the part in hand above the receptacle (no state survives a
    process); the teach tree runs again (tare in free air, the simulated operator seats the part, hold),
    exactly as trees/teach.py did, so the cell continues from where teach left it. On hardware the part
    is still seated where the previous procedure left it, and nothing is done."""
    if args.driver != "sim":
        return
    from behaviours.runner import run
    from trees import teach

    result = run(teach.build_tree(cell), cell.clock, period_s=args.period, arm=cell.arm)
    if not result.succeeded:
        raise RuntimeError(f"re-seating the part on the fresh sim cell failed: {result}")
    py_trees.blackboard.Blackboard.clear()
