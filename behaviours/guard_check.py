"""Static guard check: prove every motion leaf sits under a WrenchGuard whose limit is within the ceiling.

A motion leaf is any node with ``is_motion = True`` (see ``behaviours.base.MotionLeaf``). The check
passes when each one has a WrenchGuard ancestor with ``limit.force_n <= max.force_n`` and
``limit.torque_nm <= max.torque_nm``, and its own reflex limit (handed to the driver) is also within
the ceiling. Trees in ``trees/`` call :func:`checked` when built; the runner refuses unchecked trees.
"""
from __future__ import annotations

from typing import List

import py_trees

from drivers.protocol import WrenchLimit

from .guards import WrenchGuard
from .introspect import path_of, walk

#: Attribute set on a root that passed the check (the ceiling it passed under).
CHECKED_ATTR = "guard_checked_limit"


class GuardCheckError(RuntimeError):
    """A tree has a motion leaf without an adequate WrenchGuard above it."""

    def __init__(self, problems: List[str]):
        self.problems = problems
        super().__init__("guard check failed:\n  " + "\n  ".join(problems))


def within(limit: WrenchLimit, ceiling: WrenchLimit) -> bool:
    return limit.force_n <= ceiling.force_n and limit.torque_nm <= ceiling.torque_nm


def is_motion_leaf(node: py_trees.behaviour.Behaviour) -> bool:
    return bool(getattr(node, "is_motion", False))


def problems(root: py_trees.behaviour.Behaviour, max_limit: WrenchLimit) -> List[str]:
    """One line per offending motion leaf (empty when the tree is safe)."""
    out = []
    for node in walk(root):
        if not is_motion_leaf(node):
            continue
        guards = []
        p = node.parent
        while p is not None:
            if isinstance(p, WrenchGuard):
                guards.append(p)
            p = p.parent
        ok = [g for g in guards if within(g.limit, max_limit)]
        if not guards:
            out.append(f"{path_of(node)}: motion leaf has no WrenchGuard ancestor")
        elif not ok:
            lims = ", ".join(f"{g.name} ({g.limit})" for g in guards)
            out.append(f"{path_of(node)}: every WrenchGuard above it exceeds the ceiling {max_limit}: {lims}")
        reflex = getattr(node, "limit", None)
        if not isinstance(reflex, WrenchLimit):
            out.append(f"{path_of(node)}: motion leaf has no reflex WrenchLimit")
        elif not within(reflex, max_limit):
            out.append(f"{path_of(node)}: its reflex limit ({reflex}) exceeds the ceiling {max_limit}")
    return out


def check_guards(root: py_trees.behaviour.Behaviour, max_limit: WrenchLimit) -> None:
    """Raise GuardCheckError naming each offending leaf path; return None when the tree is safe."""
    found = problems(root, max_limit)
    if found:
        raise GuardCheckError(found)


def checked(root: py_trees.behaviour.Behaviour, max_limit: WrenchLimit) -> py_trees.behaviour.Behaviour:
    """Run the check and mark ``root`` as checked (the runner refuses unmarked trees); return ``root``."""
    check_guards(root, max_limit)
    setattr(root, CHECKED_ATTR, max_limit)
    return root
