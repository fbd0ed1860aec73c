"""The vendor fakes (drivers/vendor_fakes.py) cannot drift from the real libraries.

Where a vendor package is installed, every public method of each fake must exist on each vendor class it
stands in for, with the same parameters: names, order, kinds and defaults, read with ``inspect.signature``
or, for pybind11 classes (franky, pyrealsense2), from the signature lines pybind11 writes at the top of
``__doc__`` (one per overload; the fake must match one). The attributes and properties a fake mirrors must
exist on the vendor class (or be set in its ``__init__``). Where a package is missing, its cases are skipped
with the reason. ``test_the_check_catches_*`` show that the check fails on a fake whose signature changed.
"""
from __future__ import annotations

import ast
import importlib
import inspect
import re
import types

import pytest

from drivers import vendor_fakes
from drivers.vendor_fakes import ALL_FAKES, FakeDigit, FakeGripper, FakeRobot

#: (module, PyPI package) of each vendor module the fakes stand in for.
PACKAGES = {"franky": "franky-control", "digit_interface": "digit-interface", "pyrealsense2": "pyrealsense2"}
CASES = [(fake, vendor) for fake in ALL_FAKES for vendor in fake.VENDOR]


def vendor_class(vendor: str) -> type:
    module, _, name = vendor.partition(":")
    try:
        mod = importlib.import_module(module)
    except ImportError as e:  # also pyrealsense2 without the system's libusb-1.0
        pytest.skip(f"{PACKAGES[module]} is not installed or does not load ({e}): pip install -e .[hardware]")
    return getattr(mod, name)


# --- signatures ----------------------------------------------------------------------------------------------
#: One parameter: (name, kind, default); default is ``NO_DEFAULT`` or the default's literal value (or its
#: source text where it is not a literal).
NO_DEFAULT = "<no default>"


def _params_of(sig: inspect.Signature) -> tuple:
    out = []
    for p in list(sig.parameters.values()):
        if p.name == "self":
            continue
        default = NO_DEFAULT if p.default is inspect.Parameter.empty else p.default
        kind = "positional_or_keyword" if p.kind == p.POSITIONAL_OR_KEYWORD else p.kind.name.lower()
        out.append((p.name, kind, default))
    return tuple(out)


def _split_top_level(text: str, sep: str = ",") -> list:
    parts, depth, current = [], 0, ""
    for ch in text:
        depth += ch in "([{"
        depth -= ch in ")]}"
        if ch == sep and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += ch
    if current.strip():
        parts.append(current)
    return [p.strip() for p in parts]


def _default_value(text: str):
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_pybind11_doc(name: str, doc: str) -> list:
    """The parameter tuples of every overload of ``name`` in a pybind11 ``__doc__`` (its signature lines)."""
    sigs = []
    for line in (doc or "").splitlines():
        m = re.match(rf"^\s*(?:\d+\.\s+)?{re.escape(name)}\((.*)\)\s*(?:->.*)?$", line)
        if not m or m.group(1).strip() == "*args, **kwargs":
            continue
        params = []
        for part in _split_top_level(m.group(1)):  # "name: type = default", the "=" outside any brackets
            pieces = _split_top_level(part, "=")
            pname = pieces[0].split(":", 1)[0].strip()
            if pname == "self":
                continue
            default = _default_value("=".join(pieces[1:]).strip()) if len(pieces) > 1 else NO_DEFAULT
            params.append((pname, "positional_or_keyword", default))
        sigs.append(tuple(params))
    return sigs


def vendor_signatures(cls: type, name: str) -> list:
    """Every signature (parameter tuples, self left out) the vendor's ``cls.name`` accepts."""
    member = getattr(cls, name)
    try:
        return [_params_of(inspect.signature(member))]
    except (ValueError, TypeError):  # a pybind11 builtin: no signature object, the signature is in __doc__
        return parse_pybind11_doc(name, member.__doc__)


def _is_property(cls: type, name: str) -> bool:
    return isinstance(inspect.getattr_static(cls, name), property)


def _init_attributes(cls: type) -> set:
    """Attributes a pure-Python class sets on ``self`` in its ``__init__``."""
    try:
        source = inspect.getsource(cls.__init__)
    except (OSError, TypeError):
        return set()
    return set(re.findall(r"self\.(\w+)\s*(?::[^=\n]+)?=", source))


def mismatches(fake: type, vendor: type) -> list:
    """Why ``fake`` does not stand in for ``vendor`` ([] when it does)."""
    problems = []
    test_only = set(fake.TEST_ONLY)
    for name in sorted(dir(fake)):
        if name.startswith("_") or name in test_only or name.isupper():
            continue
        member = inspect.getattr_static(fake, name)
        if isinstance(member, property) or name in fake.VENDOR_ATTRIBUTES:
            if name not in fake.VENDOR_ATTRIBUTES:
                problems.append(f"{name}: a property of the fake that is neither a vendor attribute nor TEST_ONLY")
            continue
        if not inspect.isfunction(member):
            problems.append(f"{name}: a class attribute of the fake that is not declared (VENDOR_ATTRIBUTES/TEST_ONLY)")
            continue
        if not hasattr(vendor, name):
            problems.append(f"{name}: not a method of {vendor.__module__}.{vendor.__qualname__}")
            continue
        mine = _params_of(inspect.signature(member))
        theirs = vendor_signatures(vendor, name)
        if not theirs:
            problems.append(f"{name}: no signature found for the vendor's method")
        elif mine not in theirs:
            problems.append(f"{name}{mine} matches none of the vendor's {theirs}")
    attributes = set(dir(vendor)) | _init_attributes(vendor)
    for name in fake.VENDOR_ATTRIBUTES:
        if name not in attributes:
            problems.append(f"{name}: no such attribute of {vendor.__module__}.{vendor.__qualname__}")
    return problems


@pytest.mark.parametrize("fake, vendor", CASES, ids=[f"{f.__name__}-{v}" for f, v in CASES])
def test_fake_matches_the_vendor_class(fake, vendor):
    assert mismatches(fake, vendor_class(vendor)) == []


@pytest.mark.parametrize("fake", ALL_FAKES, ids=[f.__name__ for f in ALL_FAKES])
def test_fake_documents_the_vendor_source_it_copies(fake):
    doc = inspect.getdoc(fake) or ""
    for vendor in fake.VENDOR:
        assert vendor.split(":")[1] in doc, f"{fake.__name__}'s docstring does not name {vendor}"
    assert re.search(r"[\w/]+\.(py|hpp|cpp|h)\b", doc), f"{fake.__name__} cites no vendor source file"


def test_vendor_modules_are_the_ones_the_fakes_cover():
    assert {v.split(":")[0] for f in ALL_FAKES for v in f.VENDOR} == set(PACKAGES)
    assert set(vendor_fakes.ALL_FAKES) >= {FakeRobot, FakeGripper, FakeDigit}


# --- the check itself fails on a changed fake ----------------------------------------------------------------
def mutated(fake: type, name: str, function) -> type:
    """A copy of ``fake`` whose ``name`` is ``function``."""
    return type(f"Mutated{fake.__name__}", (fake,), {name: function})


@pytest.mark.parametrize("fake, vendor, name, function", [
    (FakeRobot, "franky:Robot", "join_motion", lambda self, timeout=1.0: True),  # changed default
    (FakeRobot, "franky:Robot", "join_motion", lambda self, timeout_s=None: True),  # renamed parameter
    (FakeRobot, "franky:Robot", "move", lambda self, motion, asynchronous=False: None),  # dropped parameters
    (FakeRobot, "franky:Robot", "poll_motion", lambda self, timeout=0.0: True),  # added parameter
    (FakeRobot, "franky:Robot", "wait_motion", lambda self: True),  # a method franky does not have
    (FakeGripper, "franky:Gripper", "grasp_async", lambda self, width, speed, force, epsilon=0.005: None),
    (FakeDigit, "digit_interface:Digit", "set_intensity", lambda self, value: 0),
    (FakeDigit, "digit_interface:Digit", "get_frame", lambda self, transpose=True: None),
], ids=["default", "renamed", "dropped", "added", "invented", "gripper", "digit-name", "digit-default"])
def test_the_check_catches_a_changed_signature(fake, vendor, name, function):
    real = vendor_class(vendor)
    assert mismatches(fake, real) == []
    problems = mismatches(mutated(fake, name, function), real)
    assert len(problems) == 1 and problems[0].startswith(name), problems


def test_the_check_catches_an_undeclared_attribute():
    real = vendor_class("franky:Robot")
    ghost = type("GhostRobot", (FakeRobot,), {"VENDOR_ATTRIBUTES": FakeRobot.VENDOR_ATTRIBUTES + ("speed",)})
    assert mismatches(ghost, real) == ["speed: no such attribute of franky.robot.Robot"]


def test_pybind11_doc_lines_are_parsed_with_overloads_types_and_defaults():
    doc = ("move(*args, **kwargs)\nOverloaded function.\n\n"
           "1. move(self: franky._franky._RobotInternal, motion: franky._franky.BaseCartesianPoseMotion, "
           "asynchronous: bool = False, limit_rate: bool = False, cutoff_frequency: typing.SupportsFloat | "
           "typing.SupportsIndex = 100.0) -> None\n\nExecute the given motion.\n\n"
           "2. move(self: x, motion: y, asynchronous: bool = False) -> None\n")
    P = "positional_or_keyword"
    assert parse_pybind11_doc("move", doc) == [
        (("motion", P, NO_DEFAULT), ("asynchronous", P, False), ("limit_rate", P, False),
         ("cutoff_frequency", P, 100.0)),
        (("motion", P, NO_DEFAULT), ("asynchronous", P, False))]
    doc = ("set_guiding_mode(self: r, guiding_mode: typing.Annotated[collections.abc.Sequence[bool], "
           "\"FixedSize(6)\"], elbow: bool) -> None")
    assert parse_pybind11_doc("set_guiding_mode", doc) == [(("guiding_mode", P, NO_DEFAULT), ("elbow", P, NO_DEFAULT))]
    assert parse_pybind11_doc("get", "get(self: f, timeout: float | None = None) -> bool") == [
        (("timeout", P, None),)]


def test_franky_poll_motion_is_documented_backwards_and_the_fake_follows_the_source():
    """The reason the fakes copy source, not docstrings: franky 2.0.0 documents poll_motion as "still in
    motion" while it returns joinMotion(0 ms), i.e. True once finished (include/franky/robot.hpp:369-378)."""
    fk = pytest.importorskip("franky", reason="franky-control is not installed (pip install -e .[hardware])")
    assert "Whether the robot is still in motion" in fk.Robot.poll_motion.__doc__
    import numpy as np

    robot = FakeRobot(np.eye(4), np.eye(4))
    robot.move(fk.CartesianStopMotion(), asynchronous=True)
    assert robot.poll_motion() is False and robot.join_motion(timeout=0.0) is False  # running
    robot.finish()
    assert robot.poll_motion() is True  # finished


def test_missing_packages_skip_with_the_install_command(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "digit_interface", None)
    with pytest.raises(pytest.skip.Exception, match=r"digit-interface is not installed.*pip install -e \.\[hardware\]"):
        vendor_class("digit_interface:Digit")


def test_fakes_import_no_vendor_package():
    source = inspect.getsource(vendor_fakes)
    top_level = [n for n in ast.parse(source).body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = {a.name.split(".")[0] for n in top_level for a in n.names} | \
            {n.module.split(".")[0] for n in top_level if isinstance(n, ast.ImportFrom) and n.module}
    assert not names & set(PACKAGES), names
    assert isinstance(vendor_fakes, types.ModuleType)
