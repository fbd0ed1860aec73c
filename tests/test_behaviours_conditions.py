"""Tick-level tests of WrenchBelow, ActionNormAbove, AttemptsBelow and the attempt counter."""
import numpy as np
import py_trees
import pytest
from py_trees.common import Status

from behaviours import keys, params
from behaviours.conditions import (ActionNormAbove, ActionNormAtMost, AttemptsBelow, GraspWithinBounds, IncrementAttempts,
                                   ResetAttempts, WrenchBelow, grasp_bounds)
from drivers.protocol import Wrench

S, F = Status.SUCCESS, Status.FAILURE


def once(leaf):
    leaf.tick_once()
    return leaf.status


def test_wrench_below_default_is_paper_fz_limit(put):
    leaf = WrenchBelow("Fz")
    assert leaf.limits == {"fz": params.INSERTION_FORCE_LIMIT_N} and params.INSERTION_FORCE_LIMIT_N == 15.0
    put(keys.WRENCH, Wrench([20.0, 0, 14.9], [0, 0, 0]))
    assert once(leaf) == S  # only fz is watched
    put(keys.WRENCH, Wrench([0, 0, 15.1], [0, 0, 0]))
    assert once(leaf) == F and "fz=+15.100" in leaf.feedback_message


def test_wrench_below_axes_norms_and_sign(put):
    leaf = WrenchBelow("Many", limits={"fx": 2.0, "|tau|": 0.5})
    put(keys.WRENCH, Wrench([-2.5, 0, 0], [0, 0, 0]))
    assert once(leaf) == F  # |fx| by default
    put(keys.WRENCH, Wrench([1.0, 0, 0], [0.3, 0.4, 0.1]))
    assert once(leaf) == F and "|tau|" in leaf.feedback_message
    signed = WrenchBelow("Signed", limits={"fz": 15.0}, absolute=False)
    put(keys.WRENCH, Wrench([0, 0, -40.0], [0, 0, 0]))
    assert once(signed) == S  # pulling is not pressing
    with pytest.raises(ValueError, match="unknown axis"):
        WrenchBelow("Bad", limits={"fw": 1.0})


def test_wrench_below_bad_inputs(put):
    leaf = WrenchBelow("Fz")
    assert once(leaf) == F and keys.WRENCH in leaf.feedback_message and "missing" in leaf.feedback_message
    put(keys.WRENCH, Wrench([0, 0, np.nan], [0, 0, 0]))
    assert once(leaf) == F and "NaN" in leaf.feedback_message
    put(keys.WRENCH, (0, 0, 1))
    assert once(leaf) == F and "Wrench" in leaf.feedback_message


def test_action_norm_above_epsilon_is_a_strict_bound(put):
    leaf = ActionNormAbove("NotConverged")
    assert leaf.epsilon_m == params.ACTION_EPSILON_M == 0.0005
    put(keys.PI_VIS_ACTION, (0.0003, 0.0003, 0.5))  # norm 0.000424; rotation ignored
    assert once(leaf) == F and "<= eps" in leaf.feedback_message
    put(keys.PI_VIS_ACTION, (0.0004, 0.0004, 0.0))  # norm 0.000566
    assert once(leaf) == S and "> eps" in leaf.feedback_message
    put(keys.PI_VIS_ACTION, (0.0005, 0.0, 0.0))  # norm == eps: converged (the loop moves only above it)
    assert once(leaf) == F
    put(keys.PI_VIS_ACTION, (np.nan, 0.0, 0.0))
    assert once(leaf) == F and "NaN" in leaf.feedback_message
    put(keys.PI_VIS_ACTION, (0.0, 0.0))
    assert once(leaf) == F and "3 numbers" in leaf.feedback_message
    with pytest.raises(ValueError, match="epsilon_m"):
        ActionNormAbove("Bad", epsilon_m=0.0)


def test_attempts_counter_and_horizon():
    reset, inc = ResetAttempts("Reset"), IncrementAttempts("Inc")
    below = AttemptsBelow("Below", horizon=3)
    assert AttemptsBelow("Default").horizon == params.HORIZON_H == 200
    assert once(below) == F and "missing" in below.feedback_message
    assert once(reset) == S
    results = []
    for _ in range(4):
        results.append(once(below))
        once(inc)
    assert results == [S, S, S, F]
    assert py_trees.blackboard.Blackboard.get(keys.ATTEMPTS) == 4


def test_attempts_bad_value(put):
    put(keys.ATTEMPTS, -1)
    leaf = AttemptsBelow("Below")
    assert once(leaf) == F and "non-negative int" in leaf.feedback_message


@pytest.mark.parametrize("grasp, named", [((0.0051, -0.004, 0.0), "x_m"), ((0.0, 0.0005, 0.0), "z_m"),
                                           ((0.0, -0.004, -0.27), "beta_rad")])
def test_a_grasp_far_outside_the_alignment_set_is_a_fault(put, grasp, named):
    leaf = GraspWithinBounds("L2 in range?")
    put(keys.PI_TAC_GRASP, grasp)
    assert once(leaf) == F and named in leaf.feedback_message and "a fault" in leaf.feedback_message
    put(keys.PI_TAC_GRASP, (0.0049, -0.0099, 0.25))  # the alignment set's range widened by 2 mm and 0.05 rad
    assert once(leaf) == S
    assert grasp_bounds(0.0, 0.0)[0] == (-0.003, 0.003)
    put(keys.PI_TAC_GRASP, (0.0049, -0.0099, 0.25))
    assert once(GraspWithinBounds("tight", bounds=grasp_bounds(0.001, 0.01))) == F
    with pytest.raises(ValueError, match="bounds"):
        GraspWithinBounds("bad", bounds=((0.0, 1.0),))


def test_a_pi_vis_step_over_its_bound_is_a_fault(put):
    leaf = ActionNormAtMost("L5 bound?")
    assert leaf.max_step_m == params.MAX_PI_VIS_STEP_M == 0.010
    put(keys.PI_VIS_ACTION, (0.1, 0.0, 0.0))
    assert once(leaf) == F and "exceeds 10 mm" in leaf.feedback_message and "a fault" in leaf.feedback_message
    put(keys.PI_VIS_ACTION, (0.007, -0.007, 0.0))  # 9.9 mm
    assert once(leaf) == S
    put(keys.PI_VIS_ACTION, (float("nan"), 0.0, 0.0))
    assert once(leaf) == F
    with pytest.raises(ValueError, match="max_step_m"):
        ActionNormAtMost("bad", max_step_m=0.0)

