"""The safe-retreat subtree and ``guarded(procedure)``: every procedure ends done or in the safe state.

``safe_retreat``: stop the arm, wait (briefly) for the wrench to fall within the retreat's guard limit,
then back off along the insertion axis (-z of F_G) at low stiffness by ``RetreatParams.distance_m`` (or up
to ``safe_height_m``), under its own WrenchGuard and a cell-clock timeout.

``guarded(procedure)``: Selector(memory) [procedure, OnFailure[NoteFailure, SafeRetreat, ProcedureFailed]].
When the procedure succeeds, so does the root. When it fails (guard trip or any failure), the arm
retreats and the root still reports FAILURE with the procedure's cause, so nobody mistakes a
retreat for success.
"""
from __future__ import annotations

from typing import Optional

import numpy as np
import py_trees
from py_trees.common import Status

from drivers import frames
from drivers.protocol import Frame

from . import params
from .guards import CellTimeout, WrenchGuard
from .introspect import deepest_failure, path_of
from .motion import MoveBy, StopArm
from .sensing import WaitWrenchWithin


def back_off_distance_m(T_R_G: np.ndarray, retreat: params.RetreatParams) -> float:
    """How far to back off along -z of F_G from ``T_R_G``: ``distance_m``, or more to reach ``safe_height_m``."""
    d = retreat.distance_m
    if retreat.safe_height_m is not None:
        up = -T_R_G[2, 2]  # z component (F_R) of -z_G
        if up >= params.RETREAT_MIN_UPWARD_COMPONENT:
            d = max(d, (retreat.safe_height_m - T_R_G[2, 3]) / up)
    return float(d)


def safe_retreat(arm, clock, retreat: params.RetreatParams = params.RetreatParams(),
                 name: str = "SafeRetreat") -> py_trees.behaviour.Behaviour:
    """Stop; wait up to ``relief_wait_s`` for the wrench to fall within the retreat's limit (else FAILURE, the
    arm stopped); then a guarded, compliant back-off along -z of F_G (see ``back_off_distance_m``)."""
    def offset() -> np.ndarray:
        return frames.translation(z_m=-back_off_distance_m(arm.pose(), retreat))

    back_off = MoveBy("BackOff", arm, retreat.limit, offset=offset,
                      frame=Frame.GRIPPER, speed_scale=retreat.speed_scale, stiffness=retreat.stiffness)
    guard = WrenchGuard("RetreatGuard", back_off, arm, retreat.limit)
    timed = CellTimeout("RetreatTimeout", guard, clock, retreat.timeout_s)
    relief = WaitWrenchWithin("WaitWrenchWithinRetreatLimit", arm, clock, limit=retreat.limit,
                              timeout_s=retreat.relief_wait_s)
    return py_trees.composites.Sequence(name, memory=True, children=[StopArm("StopArm", arm), relief, timed])


class _Cause:
    """Shared between NoteFailure and ProcedureFailed: why the procedure failed."""

    def __init__(self):
        self.path: Optional[str] = None
        self.message: str = ""


class NoteFailure(py_trees.behaviour.Behaviour):
    """Record which node made the procedure fail (before the selector clears its statuses); SUCCESS."""

    def __init__(self, name: str, procedure: py_trees.behaviour.Behaviour, cause: _Cause):
        super().__init__(name=name)
        self.procedure, self.cause = procedure, cause

    def update(self) -> Status:
        found = deepest_failure(self.procedure)
        if found is None:
            self.cause.path, self.cause.message = path_of(self.procedure), "procedure did not succeed"
        else:
            node, msg = found
            self.cause.path, self.cause.message = path_of(node), msg
        self.feedback_message = f"cause: {self.cause.path}: {self.cause.message}"
        return Status.SUCCESS


class ProcedureFailed(py_trees.behaviour.Behaviour):
    """Always FAILURE, after the retreat: the root reports that the procedure did not succeed."""

    def __init__(self, name: str, procedure_name: str, cause: _Cause):
        super().__init__(name=name)
        self.procedure_name, self.cause = procedure_name, cause

    @property
    def cause_path(self) -> Optional[str]:
        return self.cause.path

    @property
    def cause_message(self) -> str:
        return self.cause.message

    def update(self) -> Status:
        self.feedback_message = (f"procedure {self.procedure_name} failed at {self.cause.path}: "
                                 f"{self.cause.message}; arm retreated to the safe state")
        return Status.FAILURE


class RetreatFailed(py_trees.behaviour.Behaviour):
    """Always FAILURE, when the safe retreat itself failed: the report names the procedure's cause and the
    retreat's, so the first fault is not hidden behind the second (the arm is stopped and holding)."""

    def __init__(self, name: str, procedure_name: str, retreat: py_trees.behaviour.Behaviour, cause: _Cause):
        super().__init__(name=name)
        self.procedure_name, self.retreat, self.cause = procedure_name, retreat, cause

    @property
    def cause_path(self) -> Optional[str]:
        return self.cause.path

    def update(self) -> Status:
        found = deepest_failure(self.retreat)
        why = f"{path_of(found[0])}: {found[1]}" if found else "did not succeed"
        self.feedback_message = (f"procedure {self.procedure_name} failed at {self.cause.path}: "
                                 f"{self.cause.message}; the safe retreat failed too ({why}); arm stopped")
        return Status.FAILURE


def guarded(procedure: py_trees.behaviour.Behaviour, arm, clock,
            retreat: params.RetreatParams = params.RetreatParams(), name: Optional[str] = None
            ) -> py_trees.composites.Selector:
    """Selector running ``procedure``, and on its failure the safe retreat followed by FAILURE (or, if the
    retreat fails too, a FAILURE that names both causes)."""
    cause = _Cause()
    retreat_tree = safe_retreat(arm, clock, retreat)
    on_failure = py_trees.composites.Sequence("OnFailure", memory=True, children=[
        NoteFailure("NoteFailure", procedure, cause),
        py_trees.composites.Selector("RetreatOrReport", memory=True, children=[
            retreat_tree, RetreatFailed("RetreatFailed", procedure.name, retreat_tree, cause)]),
        ProcedureFailed("ProcedureFailed", procedure.name, cause),
    ])
    return py_trees.composites.Selector(name or f"Guarded{procedure.name}", memory=True,
                                        children=[procedure, on_failure])
