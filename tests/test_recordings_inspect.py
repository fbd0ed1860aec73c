"""python -m recordings.inspect: a store's summary and contact sheet, on a fresh alignment collection and a written
insertion store; a path that is no store is refused."""
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import zarr

from recordings import ArraySpec, DatasetWriter, insert_spec, open_dataset
from recordings import contact_sheet as cs
from recordings import inspect as rinspect

REPO = Path(__file__).resolve().parents[1]
HW = (6, 8)
#: the colour of sample i's image (distinct per sample, so that a tile can be traced to its sample)
COLOURS = [(200, 10, 10), (10, 200, 10), (10, 10, 200), (200, 200, 10), (10, 200, 200)]
GRASPS = [5, 5, 2, 2, 2]
ORDERS = [0, 0, 1, 1, 1]


def insert_store(path: Path) -> Path:
    """An insertion store of 5 samples over 2 grasps (run order 5 then 2) and 3 rejections."""
    spec = dict(insert_spec(HW), grasp_order=ArraySpec((), "int64", "1", "-", "place of the grasp in this run"))
    with DatasetWriter(path, spec, {"procedure": "collect_insert", "parameters": {"n_poses": 3}}, kind="insert") as w:
        for i, (g, order) in enumerate(zip(GRASPS, ORDERS)):
            w.append(dict(camera_rgb=np.full((*HW, 3), COLOURS[i], np.uint8), T_R_G=np.eye(4), x_h_m=0.01 * i,
                          y_h_m=0.0, z_h_m=-0.02, beta_h_rad=0.0, dx_m=-1e-3 * i, dy_m=2e-3, dbeta_rad=0.0,
                          grasp_id=g, grasp_order=order))
        w.reject("part not held", {})
        w.reject("part not held", {})
        w.reject("camera frame repeated", {})
    return path


def test_a_fresh_collect_align_store_of_8_samples_is_described_and_its_sheet_written(tmp_path, capsys):
    from trees import collect_align

    store = tmp_path / "align"
    assert collect_align.main(["--driver", "fake", "--samples", "8", "--out", str(store), "--no-run-record",
                               "--quiet"]) == 0
    capsys.readouterr()
    assert rinspect.main([str(store), "--samples", "8"]) == 0
    out = capsys.readouterr().out
    assert "kind align" in out and "samples: 8 committed, 0 rejected" in out
    assert "procedure: collect_align" in out and "grasp_force_n = " in out
    assert "tactile_rgb    (8, 240, 320, 3)" in out and "grasps: 8, samples per grasp min 1" in out
    x = open_dataset(store).read("x_m")
    assert f"*x_m            {x.min():+.6g} {x.max():+.6g} {x.mean():+.6g}  m" in out
    sheet = cv2.imread(str(store / "plots" / "contact_sheet.png"))
    assert sheet is not None and f"contact sheet: {store / 'plots' / 'contact_sheet.png'} (8 samples" in out
    columns = rows = 3  # 8 tiles in rows of ceil(sqrt(8))
    tile_h = (sheet.shape[0] - cs.GAP_PX) // rows - cs.GAP_PX
    assert sheet.shape[1] == columns * (cs.TILE_WIDTH_PX + cs.GAP_PX) + cs.GAP_PX
    assert tile_h > cs.TILE_WIDTH_PX * 240 // 320  # image plus its text band
    assert open_dataset(store).read("grasp_id").tolist() == list(range(8))  # the sheet beside the data harms none


def test_an_insert_store_lists_grasps_in_run_order_rejections_counted_and_labels_marked(tmp_path, capsys):
    store = insert_store(tmp_path / "insert")
    assert rinspect.main([str(store), "--sheet", str(tmp_path / "s.png"), "--samples", "3"]) == 0
    out = capsys.readouterr().out
    assert "samples: 5 committed, 3 rejected" in out
    assert "rejected 2 x part not held" in out and "rejected 1 x camera frame repeated" in out
    assert out.index("order 0: grasp_id 5, 2 samples") < out.index("order 1: grasp_id 2, 3 samples")
    assert "grasps: 2, samples per grasp min 2 mean 2.5 max 3" in out
    dx_line = next(line for line in out.splitlines() if line.startswith(" *dx_m "))
    assert [float(v) for v in dx_line.split()[1:4]] == pytest.approx([-4e-3, 0.0, -2e-3]) and dx_line.endswith(" m")
    assert "  x_h_m" in out and "*x_h_m" not in out  # an input of pi_vis, not a label
    assert "contact sheet: " + str(tmp_path / "s.png") + " (3 samples of camera_rgb)" in out


def test_the_sheets_tiles_show_the_spread_samples_in_order_with_their_labels(tmp_path):
    ds = open_dataset(insert_store(tmp_path / "insert"))
    indices = cs.spread_indices(len(ds), 3)
    assert indices == [0, 2, 4] and cs.spread_indices(3, 16) == [0, 1, 2]
    sheet = cs.contact_sheet(ds, indices)
    image_h = round(HW[0] * cs.TILE_WIDTH_PX / HW[1])
    for k, i in enumerate(indices):  # 3 tiles in rows of 2
        top = cs.GAP_PX + (k // 2) * (sheet.shape[0] - cs.GAP_PX) // 2
        left = cs.GAP_PX + (k % 2) * (cs.TILE_WIDTH_PX + cs.GAP_PX)
        assert tuple(sheet[top + image_h // 2, left + cs.TILE_WIDTH_PX // 2]) == COLOURS[i][::-1]  # BGR
    assert cs.tile_text(ds, 2, cs.label_arrays(ds)) == ["#2  grasp 2", "dx_m=-0.002", "dy_m=+0.002",
                                                        "dbeta_rad=+0"]


@pytest.mark.parametrize("make", ["missing", "empty folder", "other zarr format"])
def test_a_path_that_is_no_store_exits_2_with_one_line_naming_it(tmp_path, capsys, make):
    path = tmp_path / "x"
    if make == "empty folder":
        path.mkdir()
    elif make == "other zarr format":
        zarr.open_group(path, mode="w").attrs["format"] = "vtinsert.run_record"
    assert rinspect.main([str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0]


def test_the_module_runs_with_python_m_and_merge_still_runs_as_a_script(tmp_path):
    store = insert_store(tmp_path / "insert")
    run = subprocess.run([sys.executable, "-m", "recordings.inspect", str(store)], cwd=REPO, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0 and "kind insert" in run.stdout, run.stderr
    # recordings/inspect.py must not hide the stdlib's inspect from a script in recordings/
    merge = subprocess.run([sys.executable, "recordings/merge.py", "--help"], cwd=REPO, capture_output=True,
                           text=True, timeout=60)
    assert merge.returncode == 0, merge.stderr
