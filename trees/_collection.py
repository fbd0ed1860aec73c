"""The command line and run report shared by the two data collections (trees/collect_align.py, trees/collect_insert.py).

Both run a tree for hours into a resumable store: the same options (one per parameter field, the store
folder, ``--resume``, ``--quiet``, the sim's initial grasp), the same progress bar (samples/s, ETA, robot
time) and the same end-of-run summary (samples kept and rejected, the failure, the sim's peak contact
force and slip in the grasp, wall and robot time). One copy keeps the two collections' options and
reports alike; what differs (the bar's figures, extra summary lines) is passed in.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time
from typing import Callable, Optional, Sequence

from behaviours.runner import RunResult, run


# --- the command line ----------------------------------------------------------------------------------
def add_param_args(parser: argparse.ArgumentParser, params_cls, skip: Sequence[str], *,
                   special: Optional[dict] = None, tuple_metavar: Optional[tuple] = None):
    """One option per field of the dataclass ``params_cls`` not in ``skip`` (``--field-name``, default None:
    the dataclass's default applies); tuples take their values in a row (``tuple_metavar`` names them).
    ``special``: field name -> argparse keywords for a field that needs its own. Returns the group."""
    g = parser.add_argument_group(f"parameters ({params_cls.__name__}; defaults are the paper's where it gives them)")
    for f in dataclasses.fields(params_cls):
        if f.name in skip:
            continue
        default = f.default
        opt = "--" + f.name.replace("_", "-")
        if special and f.name in special:
            g.add_argument(opt, default=None, **special[f.name])
        elif isinstance(default, tuple):
            g.add_argument(opt, type=type(default[0]), nargs=len(default), default=None, metavar=tuple_metavar,
                           help=f"default {default}")
        else:
            g.add_argument(opt, type=type(default), default=None, help=f"default {default}")
    return g


def param_values(args: argparse.Namespace, params_cls, skip: Sequence[str]) -> dict:
    """The options of ``add_param_args`` that were given, as keyword arguments of ``params_cls``."""
    kw = {}
    for f in dataclasses.fields(params_cls):
        if f.name in skip:
            continue
        v = getattr(args, f.name, None)
        if v is not None:
            kw[f.name] = tuple(v) if isinstance(v, list) else v
    return kw


def add_store_args(parser: argparse.ArgumentParser, default_out: str) -> None:
    """--out DIR (the dataset store) and --resume."""
    parser.add_argument("--out", default=default_out, help=f"dataset store folder (default {default_out})")
    parser.add_argument("--resume", action="store_true", help="continue the interrupted collection in --out")


def add_run_args(parser: argparse.ArgumentParser, sim_teach_grasp: tuple, why: str = "") -> None:
    """--quiet and --sim-initial-grasp (default ``sim_teach_grasp``; ``why`` follows it in the help)."""
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--sim-initial-grasp", type=float, nargs=3, default=list(sim_teach_grasp),
                        metavar=("X_M", "Z_M", "BETA_RAD"),
                        help="sim only: the grasp the part is held at when taught, relative to the reference "
                             f"grasp (default {sim_teach_grasp}{why})")


def parse(parser: argparse.ArgumentParser, argv, params_from_args: Callable) -> tuple:
    """(args, parameters); a bad parameter is bad usage (exit 2)."""
    args = parser.parse_args(argv)
    try:
        return args, params_from_args(args)
    except (ValueError, TypeError) as e:
        parser.error(str(e))


def make_cell(args: argparse.Namespace):
    """The cell of the common options; on the sim the part is held at ``--sim-initial-grasp``."""
    from trees import cli

    return cli.make_cell(args, **({"initial_grasp": tuple(args.sim_initial_grasp)} if args.driver == "sim" else {}))


def refuse_other_settings(parser: argparse.ArgumentParser, cell, out: str, differences: list) -> None:
    """Bad usage (exit 2, the cell closed) when the store to resume was collected with other settings."""
    if differences:
        cell.close()
        parser.error(f"--resume: {out} was collected with other settings; differences: "
                     + "; ".join(differences[:8]) + (" ..." if len(differences) > 8 else ""))


# --- the run -------------------------------------------------------------------------------------------
class Monitor:
    """Progress bar (samples/s, ETA, robot time) and the sim-only scoring figures, updated every tick.

    ``postfix()`` gives the bar's figures besides the robot time; they are refreshed when a sample is
    stored and, with ``refresh_ticks``, every that many ticks. Creating it starts the sim's peak-force window.
    """

    def __init__(self, cell, store, total: int, *, desc: str, postfix: Callable[[], dict],
                 refresh_ticks: Optional[int] = None, quiet: bool = False):
        from tqdm import tqdm

        if cell.scoring is not None:
            cell.scoring.reset_peak()
        self.cell, self.store, self.total = cell, store, total
        self.postfix, self.refresh_ticks = postfix, refresh_ticks
        self.t0_cell, self.t0_wall = cell.clock.now(), time.monotonic()
        self.start_kept, self.start_rejected = len(store), store.n_rejected
        self.max_slip_m = 0.0
        self.max_slip_rad = 0.0
        self.peak_n: Optional[float] = None
        self.bar = tqdm(total=total, initial=min(len(store), total), unit="sample", desc=desc,
                        disable=quiet, dynamic_ncols=True)
        self._shown = len(store)

    def robot_time_s(self) -> float:
        return self.cell.clock.now() - self.t0_cell

    def wall_time_s(self) -> float:
        return time.monotonic() - self.t0_wall

    def __call__(self, ticks: int, root) -> None:
        sc, g = self.cell.scoring, self.cell.gripper
        if sc is not None and g.is_holding() and not g.is_busy():
            self.max_slip_m = max(self.max_slip_m, sc.slip_since_grasp_m())
            rot = getattr(sc, "rotation_slip_since_grasp_rad", None)
            if callable(rot):
                self.max_slip_rad = max(self.max_slip_rad, rot())
        n = len(self.store)
        if n != self._shown or (self.refresh_ticks and ticks % self.refresh_ticks == 0):
            self.bar.set_postfix(robot=f"{self.robot_time_s():.0f}s", **self.postfix(), refresh=False)
            self.bar.update(n - self._shown)
            self._shown = n

    def close(self) -> None:
        self.bar.close()


def run_monitored(root, cell, args: argparse.Namespace, monitor: Monitor, min_ticks: int) -> RunResult:
    """Run ``root`` with the common options (a tick budget of at least ``min_ticks``), ``monitor`` on every
    tick; then the sim's peak contact force into ``monitor.peak_n``. The caller closes monitor, store, cell."""
    result = run(root, cell.clock, period_s=args.period, max_ticks=max(args.max_ticks, min_ticks),
                 arm=cell.arm, show_tree_every=args.show_tree, render_svg=args.render_tree, on_tick=monitor)
    if cell.scoring is not None:
        monitor.peak_n = cell.scoring.peak_contact_force_n()
    return result


def print_summary(name: str, result: RunResult, out: str, store, monitor: Monitor, *,
                  reasons: Optional[dict] = None, extra: Sequence[str] = (), per: int = 1) -> None:
    """The end-of-run report: the result, the store's counts (``reasons``: rejects by reason), ``extra``
    lines, the failure, the sim's figures, wall and robot time (per sample, or per ``per`` samples)."""
    kept, rejected = len(store) - monitor.start_kept, store.n_rejected - monitor.start_rejected
    robot, wall = result.cell_time_s, monitor.wall_time_s()
    print(f"{name}: {result}")
    print(f"  store {out}: {len(store)} samples ({kept} this run), {store.n_rejected} rejected "
          f"({rejected} this run" + "".join(f"; {n} {r!r}" for r, n in sorted((reasons or {}).items())) + ")")
    for line in extra:
        print(line)
    if not result.succeeded:
        print(f"  failure: {result.failed_node}: {result.message}")
    if monitor.peak_n is not None:
        print(f"  peak part contact force {monitor.peak_n:.2f} N; max part slip in the grasp "
              f"{monitor.max_slip_m * 1e3:.3f} mm, {math.degrees(monitor.max_slip_rad):.3f} deg (sim scoring)")
    if not kept:
        rate = ""
    elif per == 1:
        rate = f" ({wall / kept:.2f} s wall, {robot / kept:.2f} s robot per sample)"
    else:
        rate = f" ({wall / kept * per:.1f} s wall, {robot / kept * per:.1f} s robot per {per} samples)"
    print(f"  wall time {wall:.1f} s, robot time {robot:.1f} s{rate}")
