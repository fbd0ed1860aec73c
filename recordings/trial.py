"""What a trial of Algorithm 1 records besides the tree's result: the wrench trace, the peak forces, pi_vis's
error against the sim's truth and the ground truth at termination.

The scorers read the sim's ground truth only through ``cell.scoring`` (None on other cells: no truth), and
the tree only through the node handles they are given (no import of behaviours or trees).
"""
from __future__ import annotations

from typing import Callable, List, Optional, Sequence

import numpy as np
from py_trees.common import Status


def snapshot_ground_truth(cell) -> dict:
    """Scoring at this instant (sim only; an empty dict elsewhere): seated, depth, lateral error, TCP distance."""
    sc = cell.scoring
    if sc is None:
        return {}
    T_R_G_seated = sc.T_R_G_seated()
    d_tcp = float(np.linalg.norm(T_R_G_seated[:3, 3] - cell.arm.pose()[:3, 3]))
    return {"seated": bool(sc.is_seated()), "depth_mm": sc.insertion_depth_m() * 1e3,
            "lateral_error_mm": sc.lateral_error_m() * 1e3,
            "lateral_offset_mm": [float(v) * 1e3 for v in sc.lateral_offset_m()], "tcp_to_seated_pose_mm": d_tcp * 1e3,
            "slip_mm": sc.slip_since_grasp_m() * 1e3, "peak_contact_force_n": sc.peak_contact_force_n()}


class TrialProbe:
    """Runner hook: wrench trace per tick, the peak before each descent, ground truth at termination.

    ``terminate`` is the node whose SUCCESS ends the loop (L13), ``descend`` the d_z descent (L11);
    ``phase_nodes`` are reported live with ``phase_print`` at each SUCCESS (one line per phase / iteration),
    and ``repeat_node`` (L12) again whenever its message changes.
    """

    def __init__(self, cell, *, terminate, descend, phase_nodes: Sequence = (), repeat_node=None,
                 phase_print: Optional[Callable[[str], None]] = None):
        self.cell = cell
        self.phase_print = phase_print
        self._phase = list(phase_nodes) if phase_print else []
        self._phase_prev = {n.name: n.status for n in self._phase}
        self._repeat_name = repeat_node.name if repeat_node is not None else None
        self.terminate, self.descend = terminate, descend
        self.trace: List[tuple] = []  # (cell time s, F_z N, |f| N)
        self.peak_f_n = 0.0
        self.peak_f_before_last_descent_n = 0.0
        self.peak_contact_before_last_descent_n = 0.0
        self.at_termination: Optional[dict] = None
        self._descend_was_running = False
        self._last_print = {}
        self.t0 = cell.clock.now()

    def __call__(self, ticks, root) -> None:
        w = self.cell.arm.wrench()
        t = self.cell.clock.now() - self.t0
        self.trace.append((t, float(w.force_n[2]), w.force_norm_n))
        running = self.descend.status == Status.RUNNING
        if running and not self._descend_was_running:
            sc = self.cell.scoring
            between_ticks_n = sc.peak_measured_force_n() if sc is not None else 0.0  # the sim: every physics step
            self.peak_f_before_last_descent_n = max(self.peak_f_n, between_ticks_n)  # before this descent's force
            if sc is not None:
                self.peak_contact_before_last_descent_n = sc.peak_contact_force_n()
        self._descend_was_running = running
        self.peak_f_n = max(self.peak_f_n, w.force_norm_n)
        for n in self._phase:
            if n.status == Status.SUCCESS and (self._phase_prev[n.name] != Status.SUCCESS or n.name == self._repeat_name
                                               and n.feedback_message != self._last_print.get(n.name)):
                self.phase_print(f"[insert] t={t:6.2f} s {n.name}: {n.feedback_message}")
                self._last_print[n.name] = n.feedback_message
            self._phase_prev[n.name] = n.status
        if self.at_termination is None and self.terminate.status == Status.SUCCESS:
            self.at_termination = snapshot_ground_truth(self.cell)
            self.at_termination["robot_s"] = t


def with_pose_inputs(wrapper, pi_vis):
    """``wrapper`` (a function standing in for ``pi_vis``) reading the pose inputs ``pi_vis`` reads: its
    ``pose_inputs`` attribute when it has one (behaviours.policies.pose_inputs_of), so that the query leaf
    passes the wrapped policy what it asks for."""
    if hasattr(pi_vis, "pose_inputs"):
        wrapper.pose_inputs = tuple(pi_vis.pose_inputs)
    return wrapper


class PiVisTruthLog:
    """Wraps pi_vis so that each query's (dx, dy) is logged against the true one (sim scoring only): the move
    in F_R that puts the TCP over the pose that seats the part, with the TCP's height above that pose. The
    policy's error where the tree used it; the tree sees only the policy's output."""

    def __init__(self, cell):
        self.cell, self.t0 = cell, cell.clock.now()
        self.queries: List[dict] = []

    def true_correction(self) -> tuple:
        """(true (dx, dy) in F_R, TCP height above the seating pose), both m, from the sim's scoring."""
        T_seated, T = self.cell.scoring.T_R_G_seated(), self.cell.arm.pose()
        return (T_seated[:3, 3] - T[:3, 3])[:2], float(T[2, 3] - T_seated[2, 3])

    def record(self, out) -> None:
        """Log the answer ``out`` (dx, dy, ...) of a query made now against the true correction."""
        true, height_m = self.true_correction()
        pred = np.asarray(out, dtype=float).reshape(-1)[:2]
        self.queries.append({
            "t_s": self.cell.clock.now() - self.t0, "height_mm": height_m * 1e3,
            "pred_mm": [float(v) * 1e3 for v in pred], "true_mm": [float(v) * 1e3 for v in true],
            "error_mm": float(np.linalg.norm(pred - true)) * 1e3})

    def wrap(self, pi_vis, as_move: Optional[Callable] = None):
        """pi_vis whose every answer is logged (on a cell with scoring); the answers are pi_vis's own. ``as_move``:
        for a pi_vis whose answer is not a move (a locator's position, its ``predicts``), the move the query leaf
        makes of it, which is what is logged."""
        def observed(image, g):
            out = pi_vis(image, g)
            if self.cell.scoring is not None:
                self.record(out if as_move is None else as_move(out))
            return out

        if hasattr(pi_vis, "predicts"):
            observed.predicts = pi_vis.predicts
        return with_pose_inputs(observed, pi_vis)
