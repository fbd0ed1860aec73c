"""Tree introspection shared by the runner, the guard check, the retreat and the trial harness: paths, failure
causes, nodes by name."""
from __future__ import annotations

from typing import Iterator, Optional, Tuple

import py_trees
from py_trees.common import Status


def path_of(node: py_trees.behaviour.Behaviour) -> str:
    """'Root/Child/Leaf': the names from the root down to ``node``."""
    names = []
    while node is not None:
        names.append(node.name)
        node = node.parent
    return "/".join(reversed(names))


def walk(root: py_trees.behaviour.Behaviour) -> Iterator[py_trees.behaviour.Behaviour]:
    """Every node, depth first, parents before children."""
    stack = [root]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(n.children))


def deepest_failure(root: py_trees.behaviour.Behaviour) -> Optional[Tuple[py_trees.behaviour.Behaviour, str]]:
    """The node whose FAILURE explains ``root``'s: follow FAILURE children down; (node, its message)."""
    if root.status != Status.FAILURE:
        return None
    node = root
    while True:
        failed = [c for c in node.children if c.status == Status.FAILURE]
        if not failed:
            return node, node.feedback_message
        node = failed[-1]  # a selector fails through its last child; a sequence has exactly one


def find_node(root: py_trees.behaviour.Behaviour, name: str) -> py_trees.behaviour.Behaviour:
    """The first node named ``name`` under ``root`` (depth first), or KeyError naming it."""
    for n in root.iterate():
        if n.name == name:
            return n
    raise KeyError(name)
