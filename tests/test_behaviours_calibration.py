"""behaviours/calibration.py: the first-use sim calibration refines as the shipped cell state was refined."""
import json
import shutil

from behaviours.calibration import SHIPPED_CHECKPOINT_DIR, calibration_refine_params
from models import ship


def test_first_use_calibration_refines_as_the_shipped_cell_state_was(tmp_path):
    """The checkpoints' labels are relative to their cell state's T~_R_h: a fresh sim calibration must refine
    with the same estimate (a state from before centre_estimate existed: the argmin of Eq. (1))."""
    assert calibration_refine_params(str(tmp_path)) is None  # no shipped state: the defaults
    shutil.copyfile(SHIPPED_CHECKPOINT_DIR / ship.CELL_STATE, tmp_path / ship.CELL_STATE)
    shipped = json.loads((tmp_path / ship.CELL_STATE).read_text())
    expected = shipped["T_R_h_refined"]["obtained"]["parameters"].get("centre_estimate", "argmin")
    assert calibration_refine_params(str(tmp_path)).centre_estimate == expected
    shipped["T_R_h_refined"]["obtained"]["parameters"]["centre_estimate"] = "wrench-fit"
    (tmp_path / ship.CELL_STATE).write_text(json.dumps(shipped))
    assert calibration_refine_params(str(tmp_path)).centre_estimate == "wrench-fit"
    shipped["T_R_h_refined"]["obtained"]["parameters"].pop("centre_estimate")
    (tmp_path / ship.CELL_STATE).write_text(json.dumps(shipped))
    assert calibration_refine_params(str(tmp_path)).centre_estimate == "argmin"


def test_the_shipped_checkpoint_folder_is_the_policies_default():
    from trees import _policies

    assert SHIPPED_CHECKPOINT_DIR == _policies.DEFAULT_CHECKPOINT_DIR


def test_ctrl_c_in_the_first_use_calibration_is_an_interruption_not_a_failed_calibration(tmp_path, monkeypatch):
    """Issue 25 item 9: Ctrl-C during the first-run calibration was a CalibrationFailed, which the procedures turn
    into exit 2 ("bad usage"); now it is Interrupted (exit 130 through cli.main_entry), and nothing is saved."""
    import pytest

    from behaviours import calibration
    from behaviours.runner import Interrupted, run

    def ctrl_c_at_tick_3(root, clock, **kw):
        def hook(n, _root):
            if n == 3:
                raise KeyboardInterrupt
        return run(root, clock, on_tick=hook, **kw)

    monkeypatch.setattr(calibration, "run", ctrl_c_at_tick_3)
    with pytest.raises(Interrupted) as e:
        calibration.ensure_sim_state(str(tmp_path / "state"), print_fn=lambda s: None)
    assert not isinstance(e.value, calibration.CalibrationFailed) and e.value.exit_code == 130
    assert not (tmp_path / "state" / "cell_state.json").exists()
