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
