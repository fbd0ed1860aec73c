"""Command-line helpers shared by the trees: common arguments, making the cell, running and reporting."""
from __future__ import annotations

import argparse
import sys
from typing import Callable, Optional

from behaviours import params
from behaviours.runner import RunResult, run


def add_common_args(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """--driver, --cell (alias --cell-file), --seed, --gui, --show-tree [N], --render-tree FILE.svg, --period,
    --max-ticks, --sim-camera-px."""
    parser.add_argument("--driver", choices=("sim", "hardware", "fake"), default="sim",
                        help="which cell: pybullet sim (default), the real cell, or the fake cell (dry run)")
    parser.add_argument("--cell", "--cell-file", dest="cell_file", default=None, metavar="CELL.toml",
                        help="the real cell's description (required with --driver hardware; see drivers/cells/)")
    parser.add_argument("--seed", type=int, default=0, help="scenario seed of the simulated cell")
    parser.add_argument("--gui", action="store_true", help="open the pybullet GUI (sim only)")
    parser.add_argument("--show-tree", type=int, nargs="?", const=10, default=0, metavar="N",
                        help="print the tree with statuses every N ticks (default N=10)")
    parser.add_argument("--render-tree", metavar="FILE.svg", default=None,
                        help="render the tree to SVG (DOT if graphviz is missing) before running")
    parser.add_argument("--period", type=float, default=params.TICK_PERIOD_S,
                        help=f"tick period on the cell clock, s (default {params.TICK_PERIOD_S})")
    parser.add_argument("--max-ticks", type=int, default=100_000, help="tick budget")
    return add_sim_camera_arg(parser)


def _camera_px(text: str) -> tuple:
    """argparse type: 'W,H' or 'N' (square), pixels >= 16."""
    try:
        px = tuple(int(v) for v in text.split(","))
    except ValueError:
        px = ()
    if len(px) == 1:
        px = px * 2
    if len(px) != 2 or min(px) < 16:
        raise argparse.ArgumentTypeError(f"expected W,H or N in pixels (each >= 16), got {text!r}")
    return px


def add_sim_camera_arg(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """--sim-camera-px W,H: the sim's wrist camera resolution (drivers/sim/config.py CameraConfig)."""
    from drivers.sim.config import CameraConfig

    d = CameraConfig()
    parser.add_argument("--sim-camera-px", type=_camera_px, default=None, metavar="W,H",
                        help=f"sim only: the wrist camera's resolution, same field of view (default "
                             f"{d.width_px},{d.height_px}; trees that run pi_vis: the size it was trained on); "
                             "pi_vis must be trained on images of that size")
    return parser


def sim_camera_shape(args: argparse.Namespace) -> tuple:
    """(H, W, 3) of the images the sim's wrist camera renders with ``args``."""
    from drivers.sim.config import CameraConfig

    w, h = getattr(args, "sim_camera_px", None) or (CameraConfig().width_px, CameraConfig().height_px)
    return (h, w, 3)


def sim_config(args: argparse.Namespace):
    """The SimConfig of ``args`` (the defaults, with --sim-camera-px applied)."""
    import dataclasses

    from drivers.sim.config import SimConfig

    config = SimConfig()
    h, w, _ = sim_camera_shape(args)
    return dataclasses.replace(config, camera=dataclasses.replace(config.camera, width_px=w, height_px=h))


def _usage_error(message: str) -> None:
    """Bad usage or input: say why and exit with status 2 (the trees' convention)."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(2)


def make_cell(args: argparse.Namespace, fake_factory: Optional[Callable[[], object]] = None, **sim_overrides):
    """The cell ``args.driver`` names; drivers are imported only here, so trees import without them."""
    if args.driver == "sim":
        from drivers.sim import make_sim_cell  # lazy: pybullet only when asked for

        return make_sim_cell(seed=args.seed, gui=args.gui, config=sim_config(args), **sim_overrides)
    if args.driver == "hardware":
        cell_file = getattr(args, "cell_file", None)
        if not cell_file:
            _usage_error("--driver hardware needs --cell CELL.toml (example: drivers/cells/example.toml)")
        from drivers.cell_file import CellFileError
        from drivers.hardware import HardwareUnavailable, make_hardware_cell

        try:
            return make_hardware_cell(cell_file)
        except (CellFileError, HardwareUnavailable) as e:
            _usage_error(f"--driver hardware: {e}")
        except ConnectionError as e:  # a device did not answer: nothing moved
            print(f"error: --driver hardware: {e}", file=sys.stderr)
            raise SystemExit(1)
    if fake_factory is not None:
        return fake_factory()
    from drivers.fake import make_fake_cell

    return make_fake_cell()


def run_from_args(root, cell, args: argparse.Namespace) -> RunResult:
    """Run ``root`` on ``cell`` with the common options, print the result, close the cell."""
    try:
        result = run(root, cell.clock, period_s=args.period, max_ticks=args.max_ticks, arm=cell.arm,
                     show_tree_every=args.show_tree, render_svg=args.render_tree)
    finally:
        cell.close()
    print(f"{root.name}: {result}")
    return result
