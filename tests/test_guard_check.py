"""The static guard check: rejects unguarded or over-limit motions, and passes every tree in trees/."""
import importlib
import inspect
import pkgutil

import py_trees
import pytest

import trees
from behaviours import params
from behaviours.guard_check import CHECKED_ATTR, GuardCheckError, check_guards, checked, problems
from behaviours.guards import CellTimeout, WrenchGuard
from behaviours.motion import MoveBy
from behaviours.retreat import guarded
from behaviours.runner import run
from drivers import frames
from drivers.fake import make_fake_cell
from drivers.protocol import WrenchLimit

MAX = WrenchLimit(force_n=30.0, torque_nm=3.0)
OK = WrenchLimit(force_n=10.0, torque_nm=1.0)


def seq(name, *children):
    return py_trees.composites.Sequence(name, memory=True, children=list(children))


def step_down(name, arm, limit):
    """A motion leaf: 1.5 mm along +z of F_G."""
    return MoveBy(name, arm, limit, offset=frames.translation(z_m=0.0015))


def test_rejects_a_tree_with_one_unguarded_move():
    cell = make_fake_cell()
    good = WrenchGuard("Guard", step_down("Safe", cell.arm, OK), cell.arm, OK)
    bad = MoveBy("Naked", cell.arm, OK, offset=frames.translation(z_m=0.01))
    root = seq("Root", good, seq("Inner", bad))
    with pytest.raises(GuardCheckError) as e:
        check_guards(root, MAX)
    assert "Root/Inner/Naked" in str(e.value) and "no WrenchGuard" in str(e.value)
    assert len(e.value.problems) == 1  # the guarded one is fine


def test_rejects_guard_above_ceiling_and_reflex_above_ceiling():
    cell = make_fake_cell()
    loose = WrenchGuard("Loose", step_down("D1", cell.arm, OK), cell.arm, WrenchLimit(50.0, 1.0))
    reflex = WrenchGuard("G", step_down("D2", cell.arm, WrenchLimit(40.0)), cell.arm, OK)
    found = problems(seq("Root", loose, reflex), MAX)
    assert any("Root/Loose/D1" in p and "exceeds the ceiling" in p for p in found)
    assert any("Root/G/D2" in p and "reflex limit" in p for p in found)


def test_accepts_guard_further_up_through_other_decorators():
    cell = make_fake_cell()
    inner = CellTimeout("T", step_down("D", cell.arm, OK), cell.clock, 1.0)
    root = WrenchGuard("Top", seq("S", inner), cell.arm, OK)
    check_guards(root, MAX)
    # and an inner over-ceiling guard is fine if an outer one is within it
    root2 = WrenchGuard("Top", WrenchGuard("Loose", step_down("D", cell.arm, OK), cell.arm, WrenchLimit(99.0)),
                        cell.arm, OK)
    check_guards(root2, MAX)


def test_guarded_pattern_passes_and_marks_root():
    cell = make_fake_cell()
    proc = seq("Proc", WrenchGuard("G", step_down("D", cell.arm, OK), cell.arm, OK))
    root = checked(guarded(proc, cell.arm, cell.clock), params.MAX_GUARD_LIMIT)
    assert getattr(root, CHECKED_ATTR) == params.MAX_GUARD_LIMIT


def test_runner_refuses_unchecked_or_since_broken_tree():
    cell = make_fake_cell()
    root = seq("Root", WrenchGuard("G", step_down("D", cell.arm, OK), cell.arm, OK))
    with pytest.raises(RuntimeError, match="static guard check"):
        run(root, cell.clock)
    checked(root, MAX)
    root.add_child(step_down("AddedLater", cell.arm, OK))
    with pytest.raises(GuardCheckError, match="Root/AddedLater"):
        run(root, cell.clock)
    assert cell.arm.count("move_by") == 0


def _tree_modules():
    found = []
    for info in pkgutil.iter_modules(trees.__path__):
        mod = importlib.import_module(f"trees.{info.name}")
        if callable(getattr(mod, "build_tree", None)):
            found.append(mod)
    return found


def test_there_are_trees_to_check():
    assert any(m.__name__ == "trees.guarded_descent" for m in _tree_modules())


@pytest.mark.parametrize("mod", _tree_modules(), ids=lambda m: m.__name__)
def test_every_tree_in_trees_passes_the_check_when_built(mod):
    cell = make_fake_cell()
    sig = inspect.signature(mod.build_tree)
    root = mod.build_tree(cell) if len(sig.parameters) == 1 or \
        list(sig.parameters.values())[1].default is not inspect.Parameter.empty else mod.build_tree(cell, None)
    limit = getattr(root, CHECKED_ATTR, None)
    assert limit is not None, f"{mod.__name__}.build_tree did not run the static check (behaviours.guard_check.checked)"
    assert limit.force_n <= params.MAX_GUARD_LIMIT.force_n and limit.torque_nm <= params.MAX_GUARD_LIMIT.torque_nm
    check_guards(root, params.MAX_GUARD_LIMIT)
    assert any(getattr(n, "is_motion", False) for n in root.iterate())
