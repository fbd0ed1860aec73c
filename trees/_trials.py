"""One evaluation trial of trees/evaluate.py, on a cell of its own: what each worker of ``--workers N`` runs.

A trial (:class:`Trial`: its index, its grasp and the run's settings, :class:`TrialSpec`) is a pure function of
itself and the policies: a fresh cell seeded ``seed * 1000 + index`` with the part grasped so, the procedure of
``--approach`` on it, the record. So a trial gives the same record in this process, after other trials, or on any
worker; a worker needs only the policies before its first trial, and can load them while the run gets ready.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Callable, NamedTuple, Optional

import numpy as np

from behaviours.algorithm1 import Algorithm1Params
from behaviours.grasp_sets import sim_grasp
from behaviours.trial import TrialSetup, run_trial
from drivers.fake import make_fake_insertion_cell
from recordings.trial_traces import TRACE_KEY, compact


class TrialSetupError(ValueError):
    """A trial's grasp cannot be set up on the sim (bad input: the run exits 2)."""


@dataclass(frozen=True)
class TrialSpec:
    """What every trial of a run shares: the cell, the target and z_min, the parameters, the tree's settings."""

    driver: str  # "sim" or "fake"
    seed: int  # the run's --seed; trial i's cell is seeded seed * 1000 + i
    T_R_h: np.ndarray  # refined target T~_R_h (4x4)
    z_min_m: float
    teach_grasp: Optional[tuple]  # the sim's taught grasp the set's grasps are relative to
    params: Algorithm1Params
    approach: str
    policy: str  # the policies' description, for the records
    target_noise_m: float
    period_s: float
    max_ticks: int
    sim_config: object = None  # drivers.sim SimConfig (sim only)
    gui: bool = False


class Trial(NamedTuple):
    """One trial of a run: what a worker is given."""

    spec: TrialSpec
    index: int
    grasp: tuple


class TrialRunner:
    """Runs a :class:`Trial` with the given policies: ``runner(trial)`` -> the trial's record, with its compacted
    wrench trace under ``TRACE_KEY``. ``own``: the policy of an approach with one of its own (TD3, BC)."""

    def __init__(self, pi_tac, pi_vis, answer_pi_vis: Optional[Callable] = None, own=None):
        self.pi_tac, self.pi_vis, self.answer_pi_vis, self.own = pi_tac, pi_vis, answer_pi_vis, own

    def __call__(self, trial: Trial) -> dict:
        s, i, g = trial
        seed_i = s.seed * 1000 + i
        cell = self._cell(s, i, g, seed_i)
        setup = TrialSetup(T_R_h=s.T_R_h, z_min_m=s.z_min_m, grasp_h=g, seed=seed_i,
                           target_noise_m=s.target_noise_m, policy=s.policy, teach_grasp=s.teach_grasp)
        try:
            rec, trace = run_trial(cell, setup, s.params, self.pi_tac, self.pi_vis, period_s=s.period_s,
                                   max_ticks=s.max_ticks, print_fn=lambda _: None, print_tree=False,
                                   answer_pi_vis=self.answer_pi_vis, approach=s.approach, policy=self.own)
        finally:
            cell.close()
        rec["index"], rec[TRACE_KEY] = i, compact(trace)
        return rec

    @staticmethod
    def _cell(s: TrialSpec, i: int, g: tuple, seed_i: int):
        if s.driver != "sim":
            return make_fake_insertion_cell()[0]
        from drivers.sim import make_sim_cell

        try:
            return make_sim_cell(seed=seed_i, gui=s.gui, config=s.sim_config,
                                 initial_grasp=sim_grasp(g, s.teach_grasp),
                                 start_height_m=s.params.start_height_factor * s.z_min_m)
        except ValueError as e:
            raise TrialSetupError(f"trial {i}: cannot set up grasp {g} on the sim: {e}") from e


def worker_runner(args: argparse.Namespace) -> TrialRunner:
    """A worker's runner: the policies ``args`` name, loaded in the worker (the caller checks that they load)."""
    from behaviours.approaches import get_approach
    from trees import _policies

    if get_approach(args.approach).policy is not None:  # a baseline's own policy (TD3, BC)
        return TrialRunner(None, None, own=_policies.own_policy(args)[0])
    pi_tac, pi_vis, _ = _policies.get_policies(args)
    return TrialRunner(pi_tac, pi_vis)
