"""The trial harness (behaviours/trial.py, recordings/trial.py): the target noise, the trial record's force bar,
and the injection point that answers pi_vis's queries."""
import numpy as np
import pytest

from behaviours.algorithm1 import Algorithm1Params
from behaviours.policies import ConstantTactilePolicy
from behaviours.trial import TrialSetup, noisy_target, run_trial
from drivers import frames
from drivers.protocol import Wrench
from tests.fake_insertion import GRASP, T_R_H, Z_MIN, ScriptedVis, contact_cell


def _trial(cell, vis, **kw):
    """run_trial's record for one trial on ``cell`` with the scripted pi_tac and ``vis``."""
    setup = TrialSetup(T_R_h=T_R_H, z_min_m=Z_MIN, grasp_h=GRASP, seed=0)
    record, _ = run_trial(cell, setup, Algorithm1Params(), ConstantTactilePolicy(*GRASP), vis,
                          print_fn=lambda *_: None, print_tree=False, **kw)
    return record


def test_the_force_bar_counts_a_servo_move_after_the_last_descent():
    """A servo move after the last d_z descent that trips its guard counts: only the descent whose F_z ended the
    loop is left out."""
    cell = contact_cell(0.5)  # no contact: descent 1 meets nothing, the servo move after it spikes
    spike_n = 17.0

    def spike(a):  # motions: alignment, descent 1, the servo move of 1 mm that meets a wall, the retreat off it
        if a.motions_started == 4 or a.motions_started == 3 and (a._motion is None or a._motion[4] >= 1):
            return Wrench([spike_n, 0.0, 0.0], np.zeros(3))
        return Wrench.zero()

    cell.arm.wrench_fn = spike
    rec = _trial(cell, ScriptedVis([(0.0, 0.0, 0.0), (0.001, 0.0, 0.0), (0.0, 0.0, 0.0)]))
    assert rec["outcome"] == "fault" and "L8" in rec["failure_reason"], rec["failure_reason"]
    assert rec["descents"] == 1
    assert rec["peak_force_outside_seating_check_n"] == pytest.approx(spike_n)


def test_the_force_bar_leaves_out_only_the_final_seating_check():
    """A descent that ends on F_z > 15 N is the seating check: its force is not held to the bar, the others are."""
    cell = contact_cell(0.004)  # the contact plane 4 mm below the alignment pose: the 3rd descent presses
    rec = _trial(cell, ScriptedVis([(0.0, 0.0, 0.0)]))
    assert rec["outcome"] == "seating_force" and rec["final_fz_n"] > 15.0
    assert rec["peak_force_n"] > 15.0
    assert rec["peak_force_outside_seating_check_n"] < 15.0


def test_a_diagnostic_can_answer_pi_vis_in_the_policys_place():
    """``answer_pi_vis`` makes the pi_vis the tree queries (benchmarks/bench_vis_accuracy.py answers from the truth)."""
    asked = []

    def answer(log, pi_vis):
        def answered(image, g):
            asked.append(pi_vis(image, g))
            return (0.0, 0.0, 0.0)
        return answered

    cell = contact_cell(0.004)
    rec = _trial(cell, ScriptedVis([(0.001, 0.0, 0.0)]), answer_pi_vis=answer)  # the policy never converges ...
    assert rec["outcome"] == "seating_force" and rec["iterations"] == 0  # ... but the answers did: no servo move
    assert asked and all(a == (0.001, 0.0, 0.0) for a in asked)
    assert rec["pi_vis_queries"] == []  # the fake cell has no truth to log against


def test_target_noise_is_uniform_within_r_on_x_y_of_f_h_and_seeded():
    offs = []
    for seed in range(40):
        T, (dx, dy) = noisy_target(T_R_H, 0.001, seed)
        assert abs(dx) <= 0.001 and abs(dy) <= 0.001
        np.testing.assert_allclose(T, T_R_H @ frames.translation(dx, dy, 0.0))
        offs.append((dx, dy))
    assert noisy_target(T_R_H, 0.001, 3)[1] == offs[3]  # seeded
    assert max(abs(d) for o in offs for d in o) > 0.0007  # spreads over the range
    T, off = noisy_target(T_R_H, 0.0, 5)
    assert off == (0.0, 0.0) and np.array_equal(T, T_R_H)


def test_a_trial_runs_the_approach_asked_for_and_its_record_names_it():
    """behaviours/approaches.py through the trial harness: the record of an approach other than Algorithm 1 names
    it; Algorithm 1's record is as before (no such field)."""
    from behaviours.policies import ProportionalVisualPolicy

    rec = _trial(contact_cell(0.004), ScriptedVis([(0.0, 0.0, 0.0)]))
    assert "approach" not in rec and rec["outcome"] == "seating_force"
    rec = _trial(contact_cell(0.004), None, approach="tactile-only")
    assert rec["approach"] == "tactile-only" and rec["success"] and rec["outcome"] == "seating_force"
    assert rec["predicted_grasp"]["x_mm"] == pytest.approx(GRASP[0] * 1e3) and rec["pi_vis_queries"] == []
    assert rec["iterations"] == 0 and rec["descents"] >= 1
    free = ProportionalVisualPolicy(pose_inputs=("beta",))
    rec = _trial(contact_cell(0.004), free, approach="vision-only")
    assert rec["approach"] == "vision-only" and rec["predicted_grasp"] is None and rec["tactile_error"] is None
    assert rec["outcome"] == "seating_force"
    rec = _trial(contact_cell(0.004), free, approach="combined")
    assert rec["approach"] == "combined" and rec["predicted_grasp"] is not None and rec["outcome"] == "seating_force"
