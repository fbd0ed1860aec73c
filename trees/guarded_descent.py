"""Demo procedure: from the current pose, descend along +z of F_G until contact, then back off safely.

Tree (every motion under a WrenchGuard; checked when built):

    GuardedDescent (Sequence)
      GuardedDescentProcedure (Selector: guarded())
        Descent (Sequence): TareWrench, DescentGuard -> DescendUntilContact
        OnFailure: NoteFailure, SafeRetreat, ProcedureFailed
      RetreatAfterContact (the safe retreat)

Contact is detected by the driver's reflex (``contact_limit``); the WrenchGuard (the paper's 15 N)
is the backstop. SUCCESS: contact found and the arm is back at a safe height; FAILURE: no contact
within ``max_travel_m`` or a guard tripped, and the arm retreated.

Run: python trees/guarded_descent.py [--driver fake] [--params FILE.toml] [...]; exit 0 contact found, 1 not.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from typing import Optional

import py_trees

from behaviours import params as bp
from behaviours.guard_check import checked
from behaviours.guards import WrenchGuard
from behaviours.motion import MoveBy
from behaviours.retreat import guarded, safe_retreat
from behaviours.sensing import TareWrench
from drivers import frames
from drivers.protocol import Frame, WrenchLimit


@dataclass(frozen=True)
class DescentParams:
    """Parameters of the guarded descent (project values unless marked)."""

    #: The longest descent before giving up, m (project).
    max_travel_m: float = 0.08
    #: The reflex limit that detects contact with the board (project).
    contact_limit: WrenchLimit = WrenchLimit(force_n=5.0, torque_nm=1.0)
    #: The guard around the descent (paper, Algorithm 1 line 13: 15 N).
    guard_limit: WrenchLimit = WrenchLimit(force_n=bp.INSERTION_FORCE_LIMIT_N, torque_nm=1.5)
    #: Speed scale of the descent, in (0, 1]: a slow approach (project).
    speed_scale: float = 0.05
    safety: bp.SafetyParams = field(default_factory=bp.SafetyParams)


def build_tree(cell, params: Optional[DescentParams] = None) -> py_trees.behaviour.Behaviour:
    """Build the guarded descent for ``cell`` and run the static guard check (raises if unsafe)."""
    p = params or DescentParams()
    arm, clock, retreat = cell.arm, cell.clock, p.safety.retreat
    descend = MoveBy("DescendUntilContact", arm, p.contact_limit, offset=frames.translation(z_m=p.max_travel_m),
                     frame=Frame.GRIPPER, speed_scale=p.speed_scale, until_contact=True)
    procedure = py_trees.composites.Sequence("Descent", memory=True, children=[
        TareWrench("TareWrench", arm),
        WrenchGuard("DescentGuard", descend, arm, p.guard_limit),
    ])
    root = py_trees.composites.Sequence("GuardedDescent", memory=True, children=[
        guarded(procedure, arm, clock, retreat, name="GuardedDescentProcedure"),
        safe_retreat(arm, clock, retreat, name="RetreatAfterContact"),
    ])
    return checked(root, p.safety.max_guard_limit)


def _fake_cell():
    """Dry-run cell: a board 5 cm below the start pose."""
    from drivers.fake import DEFAULT_START_POSE, make_fake_cell

    return make_fake_cell(arm=dict(contact_height_m=float(DEFAULT_START_POSE[2, 3]) - 0.05, max_step_m=0.0005))


def main(argv=None) -> int:
    from trees import cli, params_cli

    parser = cli.add_common_args(argparse.ArgumentParser(description=__doc__.splitlines()[0]), "guarded_descent")
    params_cli.add_params_options(parser, DescentParams, skip=("safety",))
    args = parser.parse_args(argv)
    p = params_cli.resolve(parser, args, DescentParams)
    cell = cli.make_cell(args, fake_factory=_fake_cell)
    root = build_tree(cell, p)
    result = cli.run_from_args(root, cell, args)
    return 0 if result.succeeded else 1


if __name__ == "__main__":
    from trees import cli

    sys.exit(cli.main_entry(main, "guarded_descent"))
