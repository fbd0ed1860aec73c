"""The cell state file: round trip, atomic writes, validation naming the bad field, derived results cleared."""
import json
import math
import os

import numpy as np
import pytest

from drivers import frames
from recordings import cell_state as cs


def _obtained(proc="trees/teach.py", t=1.5):
    return cs.Obtained(procedure=proc, parameters={"n_x": 5, "limit": {"force_n": 25.0, "torque_nm": "inf"}},
                       driver="sim", seed=3, cell_time_s=t, software={"python": "3"})


def _grid(n=4):
    return [{"dx_m": 1e-3 * i, "dy_m": -1e-3, "dgamma_rad": 0.01, "value": 1.0 + i, "force_n": [0.1, 0.2, 0.3],
             "torque_nm": [0.01, 0.02, 0.03], "settled": i != 2} for i in range(n)]


def _full_state():
    st = cs.CellState(cell="sim")
    T = frames.translation(0.5, 0.01, 0.1) @ frames.rot_x(math.pi) @ frames.rot_z(0.02)
    st.set_taught(T, _obtained())
    st.set_refined(frames.translation(1e-4, 0, 0) @ T, T, _grid(), 1, _obtained("trees/refine_target.py", 60.0))
    st.set_z_min(0.012, [{"height_m": 0.011, "f_x_n": 4.1}, {"height_m": 0.012, "f_x_n": 0.2}],
                 _obtained("trees/find_zmin.py", 80.0))
    return st


def test_round_trip(tmp_path):
    st = _full_state()
    path = cs.save_state(st, cs.state_path(tmp_path / "sim"))
    assert path == tmp_path / "sim" / "cell_state.json"
    back = cs.load_state(path)
    assert back.cell == "sim"
    assert np.array_equal(back.taught.T_R_h, st.taught.T_R_h)
    assert np.array_equal(back.refined.T_R_h, st.refined.T_R_h)
    assert np.array_equal(back.refined.T_R_h_aligned, st.refined.T_R_h_aligned)
    assert back.refined.best_index == 1 and len(back.refined.grid) == 4
    assert back.refined.grid[3].dx_m == pytest.approx(3e-3) and back.refined.grid[2].settled is False
    assert back.z_min.z_min_m == 0.012 and back.z_min.steps[1].f_x_n == 0.2
    for e in (back.taught, back.refined, back.z_min):
        assert e.obtained.seed == 3 and e.obtained.driver == "sim" and e.obtained.utc
    assert back.refined.obtained.cell_time_s == 60.0
    assert back.taught.obtained.parameters["limit"]["torque_nm"] == "inf"
    # and again: a loaded state writes the same JSON
    assert back.to_json() == st.to_json()


def test_atomic_write_leaves_no_temp_and_keeps_old_file_on_failure(tmp_path, monkeypatch):
    path = cs.state_path(tmp_path)
    cs.save_state(_full_state(), path)
    before = path.read_text()

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(cs.os, "replace", boom)
    st = _full_state()
    st.set_z_min(0.02, [], _obtained())
    with pytest.raises(OSError, match="disk full"):
        cs.save_state(st, path)
    assert path.read_text() == before  # the old file, whole
    assert sorted(os.listdir(tmp_path)) == ["cell_state.json"]  # no temp file left


def test_default_folder_is_recordings_cell_name():
    assert cs.default_state_dir("sim") == cs.RECORDINGS_ROOT / "sim"
    assert cs.RECORDINGS_ROOT.name == "recordings"
    with pytest.raises(ValueError):
        cs.default_state_dir("../x")


def test_new_teach_clears_derived_results():
    st = _full_state()
    st.set_taught(np.eye(4), _obtained())
    assert st.refined is None and st.z_min is None
    st = _full_state()
    st.set_refined(np.eye(4), np.eye(4), _grid(), 0, _obtained())
    assert st.taught is not None and st.z_min is None


def _write(tmp_path, d):
    path = cs.state_path(tmp_path)
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("format"), "format"),
    (lambda d: d.update(format_version=7), "format_version"),
    (lambda d: d.pop("cell"), "cell"),
    (lambda d: d["T_R_h"].pop("T"), "T_R_h.T"),
    (lambda d: d["T_R_h"].update(T=[[1, 0], [0, 1]]), "T_R_h.T"),
    (lambda d: d["T_R_h"]["T"][0].__setitem__(1, 0.5), "T_R_h.T"),  # not a rotation
    (lambda d: d["T_R_h"]["obtained"].pop("utc"), "T_R_h.obtained.utc"),
    (lambda d: d["T_R_h"]["obtained"].update(utc="yesterday"), "T_R_h.obtained.utc"),
    (lambda d: d["T_R_h"]["obtained"].update(seed="3"), "T_R_h.obtained.seed"),
    (lambda d: d["T_R_h_refined"]["obtained"].pop("cell_time_s"), "T_R_h_refined.obtained.cell_time_s"),
    (lambda d: d["T_R_h_refined"].pop("T_R_h_aligned"), "T_R_h_refined.T_R_h_aligned"),
    (lambda d: d["T_R_h_refined"].update(grid=[]), "T_R_h_refined.grid"),
    (lambda d: d["T_R_h_refined"]["grid"][2].pop("value"), "T_R_h_refined.grid[2].value"),
    (lambda d: d["T_R_h_refined"]["grid"][1].update(force_n=[1, 2]), "T_R_h_refined.grid[1].force_n"),
    (lambda d: d["T_R_h_refined"].update(best_index=9), "T_R_h_refined.best_index"),
    (lambda d: d["z_min"].update(z_min_m=-0.01), "z_min.z_min_m"),
    (lambda d: d["z_min"]["steps"][0].update(f_x_n=None), "z_min.steps[0].f_x_n"),
])
def test_load_names_the_missing_or_malformed_field(tmp_path, mutate, field):
    d = _full_state().to_json()
    mutate(d)
    path = _write(tmp_path, d)
    with pytest.raises(cs.CellStateError) as e:
        cs.load_state(path)
    assert f"'{field}'" in str(e.value) and str(path) in str(e.value)


def test_load_missing_file_and_bad_json(tmp_path):
    with pytest.raises(cs.CellStateError, match="no cell state file"):
        cs.load_state(tmp_path / "nope.json")
    p = tmp_path / "cell_state.json"
    p.write_text("{not json")
    with pytest.raises(cs.CellStateError, match="not valid JSON"):
        cs.load_state(p)


def test_load_or_new(tmp_path):
    path = cs.state_path(tmp_path)
    assert cs.load_or_new(path, "sim").taught is None
    cs.save_state(_full_state(), path)
    assert cs.load_or_new(path, "sim").z_min.z_min_m == 0.012
    with pytest.raises(cs.CellStateError, match="'cell'"):
        cs.load_or_new(path, "lab-franka")


# --- the teach grasp, provenance and the Calibration a procedure takes from the state ------------------------
def test_teach_grasp_of_reads_the_recorded_sim_grasp_else_the_scenario_default():
    pytest.importorskip("pybullet")
    from drivers.sim.scenario import Scenario

    st = _full_state()  # taught by trees/teach.py: no grasp recorded
    assert cs.teach_grasp_of(st) == tuple(Scenario().initial_grasp) == cs.scenario_default_grasp()
    st.taught.obtained.parameters = {"params": {}, "sim_initial_grasp": list(cs.SIM_TEACH_GRASP)}
    assert cs.teach_grasp_of(st) == cs.SIM_TEACH_GRASP != cs.scenario_default_grasp()


def test_obtained_now_records_the_seed_on_the_sim_only():
    o = cs.obtained_now(cs.REFINE_PROCEDURE, {"limit": float("inf"), "n": (1, 2)}, driver="sim", seed=4,
                        cell_time_s=2)
    assert (o.procedure, o.parameters, o.seed, o.cell_time_s) == ("trees/refine_target.py",
                                                                   {"limit": "inf", "n": [1, 2]}, 4, 2.0)
    assert cs.obtained_now("x", {}, driver="hardware", seed=4, cell_time_s=0.0).seed is None


def test_calibration_from_a_complete_state_and_what_it_refuses():
    st = _full_state()
    st.taught.obtained.parameters = {"sim_initial_grasp": [0.0, 0.0, 0.0]}
    c = cs.calibration_from_state(st, driver="sim", sim_initial_grasp=(0.0, 0.0, 0.0))
    assert np.array_equal(c.T_R_h_refined, st.refined.T_R_h) and c.z_min_m == 0.012 and c.source == "state"
    back = cs.Calibration.from_json(json.loads(json.dumps(c.to_json())))
    assert np.array_equal(back.T_R_h, c.T_R_h) and back.z_min_m == c.z_min_m and back.source == "state"
    with pytest.raises(ValueError, match="taught at the sim grasp"):
        cs.calibration_from_state(st, driver="sim", sim_initial_grasp=(0.0, -0.005, 0.0))
    with pytest.raises(ValueError, match="--driver sim, not hardware"):
        cs.calibration_from_state(st, driver="hardware")
    st.set_refined(st.taught.T_R_h, st.taught.T_R_h, _grid(), 0, _obtained())  # clears z_min
    with pytest.raises(ValueError, match="lacks z_min"):
        cs.calibration_from_state(st, driver="sim")
