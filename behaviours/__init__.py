"""Behaviour library: py_trees leaves and decorators over the drivers.protocol cell, plus guards and runner.

Import the classes from here; the key table is ``behaviours.keys``, the named defaults
``behaviours.params``.
"""
from .base import BadInput, Leaf, MotionLeaf
from .conditions import ActionNormAbove, AttemptsBelow, IncrementAttempts, ResetAttempts, WrenchBelow
from .gripper import CloseGripper, OpenGripper
from .guard_check import GuardCheckError, check_guards, checked
from .guards import CellTimeout, WrenchGuard
from .insertion import InsertionDescent
from .motion import MoveBy, MoveTo, StopArm, action_to_offset
from .policies import (ConstantTactilePolicy, ProportionalVisualPolicy, QueryPiTac, QueryPiVis, TactilePolicy,
                       VisualPolicy)
from .recording import StoreSample
from .retreat import guarded, safe_retreat
from .runner import RunResult, render_tree, run
from .sensing import ReadCamera, ReadTactile, ReadWrench, SettleOrTimeout, TareWrench, WaitWrenchSettled
from .teach import Teach

__all__ = [
    "BadInput", "Leaf", "MotionLeaf", "ActionNormAbove", "AttemptsBelow", "IncrementAttempts", "ResetAttempts",
    "WrenchBelow", "CloseGripper", "OpenGripper", "GuardCheckError", "check_guards", "checked", "CellTimeout",
    "WrenchGuard", "InsertionDescent", "MoveBy", "MoveTo", "StopArm", "action_to_offset", "ConstantTactilePolicy",
    "ProportionalVisualPolicy", "QueryPiTac", "QueryPiVis", "TactilePolicy", "VisualPolicy", "StoreSample",
    "guarded", "safe_retreat", "RunResult", "render_tree", "run",
    "ReadCamera", "ReadTactile", "ReadWrench", "SettleOrTimeout", "TareWrench", "WaitWrenchSettled", "Teach",
]
