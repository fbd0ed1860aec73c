"""The grasp sets Algorithm 1 is evaluated on (behaviours/grasp_sets.py) and the sim's grasp conversion."""
import math

import pytest

from behaviours import grasp_sets


def test_paper45_is_the_papers_grid():
    g = grasp_sets.paper45()
    assert len(g) == 45 and len(set(g)) == 45
    assert sorted({b for _, _, b in g}) == pytest.approx([-math.pi / 20, -math.pi / 40, 0.0, math.pi / 40, math.pi / 20])
    assert sorted({x for x, _, _ in g}) == pytest.approx([-0.003, 0.0, 0.003])
    assert sorted({z for _, z, _ in g}) == pytest.approx([-0.006, -0.004, -0.002])
    assert g[0] == pytest.approx((-0.003, -0.006, -math.pi / 20)) and g[1][1] == pytest.approx(-0.004)  # z innermost


def test_random_grasps_are_seeded_and_within_the_training_ranges():
    a, _ = grasp_sets.random_grasps(20, 7)
    b, _ = grasp_sets.random_grasps(20, 7)
    assert a == b and grasp_sets.random_grasps(20, 8)[0] != a
    (xr, zr, br) = grasp_sets.training_ranges()
    for x, z, beta in a:
        assert xr[0] <= x <= xr[1] and zr[0] <= z <= zr[1] and br[0] <= beta <= br[1]
    cut, note = grasp_sets.random_grasps(50, 1, teach_grasp=(0.0, -0.005, 0.0))  # taught 5 mm up: z cut to >= -7 mm
    assert note and min(z for _, z, _ in cut) >= -0.007 - 1e-12


def test_grasp_specs_parse_or_name_the_option():
    assert grasp_sets.parse_grasps("paper45") == ("paper45", 45)
    assert grasp_sets.parse_grasps("random:3") == ("random", 3)
    for bad in ("random:0", "random:x", "paper"):
        with pytest.raises(ValueError, match="--grasps"):
            grasp_sets.parse_grasps(bad)
    assert grasp_sets.parse_grasp("1.5,-4,0.1") == pytest.approx((0.0015, -0.004, 0.1))
    for bad in ("1,2", "a,b,c", "1,nan,0"):
        with pytest.raises(ValueError, match="--teach-grasp"):
            grasp_sets.parse_grasp(bad, "--teach-grasp")


def test_a_test_grasp_is_drawn_within_the_test_ranges_and_seeded():
    for seed in range(20):
        x, z, b = grasp_sets.draw_test_grasp(seed)
        assert -0.003 <= x <= 0.003 and -0.006 <= z <= -0.002 and abs(b) <= math.pi / 20
    assert grasp_sets.draw_test_grasp(3) == grasp_sets.draw_test_grasp(3) != grasp_sets.draw_test_grasp(4)


def test_sim_grasp_conversion_round_trips():
    g = (0.002, -0.005, 0.1)
    t = (0.0, -0.005, 0.0)
    assert grasp_sets.grasp_in_h(grasp_sets.sim_grasp(g, t), t) == pytest.approx(g)
    assert grasp_sets.sim_grasp(g, t) == pytest.approx((0.002, -0.010, 0.1))
