"""Dataset store: round trip, validation, resume rules, rejected log, plain-zarr layout, SIGKILL safety."""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zarr

from recordings import ArraySpec, DatasetWriter, align_spec, insert_spec, open_dataset

REPO = Path(__file__).resolve().parents[1]
HW = (6, 8)


def sample(i: int) -> dict:
    """An alignment sample whose every value is derived from ``i``."""
    return dict(tactile_rgb=np.full((*HW, 3), i % 251, np.uint8), x_m=1e-4 * i, z_m=-2e-3 - 1e-5 * i,
                beta_rad=1e-3 * i, T_R_G=np.eye(4) * (1 + i), wrench_G=np.full(6, float(i)),
                grasp_width_m=0.01, grasp_id=i)


def check_samples(ds, n):
    assert len(ds) == n
    assert np.array_equal(ds.read("grasp_id"), np.arange(n))
    for i in range(n):
        s = ds[i]
        assert np.all(s["tactile_rgb"] == i % 251) and s["x_m"] == pytest.approx(1e-4 * i)
        assert np.all(s["wrench_G"] == i) and s["T_R_G"][3, 3] == 1 + i


def test_round_trip_metadata_and_rejected_log(tmp_path):
    meta = {"cell": "sim", "scenario": "usb", "parameters": {"grasp_force_n": 70.0}, "seeds": {"collect": 3}}
    with DatasetWriter(tmp_path / "d", align_spec(HW), meta, kind="align") as w:
        for i in range(5):
            assert w.append(sample(i)) == i
        assert w.reject("part not held", {"x_m": np.float64(0.003)}) == 0
        assert len(w) == 5 and w.n_rejected == 1
    ds = open_dataset(tmp_path / "d")
    check_samples(ds, 5)
    assert ds.kind == "align" and ds.metadata == meta and "zarr" in ds.software
    assert ds.specs["x_m"].unit == "m" and ds.specs["x_m"].frame == "F_G"
    assert ds.specs["tactile_rgb"] == align_spec(HW)["tactile_rgb"]
    assert ds.rejected == [{"reason": "part not held", "record": {"x_m": 0.003}}]
    assert ds.read("x_m", 1, 3).shape == (2,) and ds[-1]["grasp_id"] == 4
    with pytest.raises(IndexError):
        ds[5]
    with pytest.raises(KeyError, match="no array 'nope'"):
        ds.read("nope")


def test_plain_zarr_sees_the_documented_layout(tmp_path):
    with DatasetWriter(tmp_path / "d", align_spec(HW), {}, kind="align") as w:
        for i in range(3):
            w.append(sample(i))
    g = zarr.open_group(tmp_path / "d", mode="r")
    n = g.attrs["committed"]
    assert n == 3 and g["data/x_m"].shape == (3,) and g["data/tactile_rgb"].chunks == (1, *HW, 3)
    assert np.allclose(g["data/x_m"][:n], [0, 1e-4, 2e-4])
    assert g.attrs["arrays"]["T_R_G"]["frame"] == "F_R <- F_G"


def test_invalid_samples_are_refused_by_name(tmp_path):
    w = DatasetWriter(tmp_path / "d", align_spec(HW), {}, kind="align")
    bad = sample(0) | {"tactile_rgb": np.zeros((*HW, 3), np.float32)}
    with pytest.raises(ValueError, match="tactile_rgb.*dtype uint8"):
        w.append(bad)
    with pytest.raises(ValueError, match="T_R_G.*shape"):
        w.append(sample(0) | {"T_R_G": np.eye(3)})
    with pytest.raises(ValueError, match="missing keys \\['x_m'\\]"):
        w.append({k: v for k, v in sample(0).items() if k != "x_m"})
    with pytest.raises(ValueError, match="z_m.*NaN"):
        w.append(sample(0) | {"z_m": np.nan})
    assert len(w) == 0
    w.close()


def test_resume_rules(tmp_path):
    path = tmp_path / "d"
    with DatasetWriter(path, align_spec(HW), {"seed": 1}, kind="align") as w:
        w.append(sample(0))
    with pytest.raises(FileExistsError, match="resume=True"):
        DatasetWriter(path, align_spec(HW), {"seed": 1}, kind="align")
    with pytest.raises(ValueError, match="metadata differ"):
        DatasetWriter(path, align_spec(HW), {"seed": 2}, kind="align", resume=True)
    with pytest.raises(ValueError, match="kind, arrays differ"):
        DatasetWriter(path, insert_spec(HW), {"seed": 1}, kind="insert", resume=True)
    with DatasetWriter(path, align_spec(HW), {"seed": 1}, kind="align", resume=True) as w:
        with pytest.raises(RuntimeError, match="another writer"):
            DatasetWriter(path, align_spec(HW), {"seed": 1}, kind="align", resume=True)
        w.append(sample(1))
    ds = open_dataset(path)
    check_samples(ds, 2)
    assert len(ds.attrs["resumes"]) == 1


def test_spec_round_trips_through_json():
    spec = ArraySpec((2, 3), np.float32, "m", "F_R", "d")
    assert ArraySpec.from_json(spec.to_json()) == spec and spec.dtype == "float32"


CHILD = f"""
import sys, numpy as np
sys.path.insert(0, {str(REPO)!r}); sys.path.insert(0, {str(Path(__file__).parent)!r})
from test_recordings import sample, HW
from recordings import DatasetWriter, align_spec
w = DatasetWriter(sys.argv[1], align_spec(HW), {{"seed": 0}}, kind="align", resume=True, growth_samples=3)
while True:
    i = len(w)
    if i % 4 == 3 and w.n_rejected < i // 4 + 1:
        w.reject("part not held", {{"before": i}})
    w.append(sample(i))
    print(i, flush=True)
"""


def _kill_child(path, when: str, rng) -> list:
    """Start the writer child, SIGKILL it at ``when`` (start, store folder created, mid-run); its output lines."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
    lines = []
    if when == "created":
        while not path.exists() and proc.poll() is None:
            time.sleep(0.001)
    elif when == "mid-run":
        lines.append(proc.stdout.readline())  # blocks until the child has committed a sample
        time.sleep(rng.uniform(0.0, 0.3))
    os.kill(proc.pid, signal.SIGKILL)
    out, _ = proc.communicate()
    return [int(v) for v in lines + out.split() if v.strip()]


def test_sigkill_at_any_moment_then_resume_loses_at_most_one_and_duplicates_none(tmp_path):
    path = tmp_path / "d"
    rng = np.random.default_rng(0)
    reported = -1
    for when in ["start", "created", "mid-run", "mid-run", "mid-run", "mid-run", "mid-run"]:
        lines = _kill_child(path, when, rng)
        if lines:
            reported = lines[-1]
        if not (path / "zarr.json").exists():
            assert reported == -1
            continue
        ds = open_dataset(path)
        # every sample reported durable is there, plus at most the one whose report was cut off
        assert reported + 1 <= len(ds) <= reported + 2
        check_samples(ds, len(ds))
        before = [r["record"]["before"] for r in ds.rejected]
        due = len(range(3, len(ds), 4))
        assert before == list(range(3, 4 * len(before), 4)) and len(before) in (due, due + 1)
        reported = len(ds) - 1
    assert reported >= 5, "the child never got far enough to test a kill mid-run"
    with DatasetWriter(path, align_spec(HW), {"seed": 0}, kind="align", resume=True) as w:
        n = len(w)
        w.append(sample(n))
    ds = open_dataset(path)
    check_samples(ds, n + 1)
    assert zarr.open_group(path, mode="r")["data/x_m"].shape == (n + 1,)
    assert not list(path.rglob("*.partial"))


def test_metadata_differences_name_each_changed_field():
    import numpy as np

    from recordings import metadata_differences

    stored = {"params": {"samples": 10, "force_n": 70.0}, "seed": 1}
    assert metadata_differences(stored, {"params": {"samples": 10, "force_n": np.float64(70.0)}, "seed": 1}) == []
    diff = metadata_differences(stored, {"params": {"samples": 10, "force_n": 60.0}, "seed": 2, "new": True})
    assert diff == ["new (stored None, now True)", "params.force_n (stored 70.0, now 60.0)",
                    "seed (stored 1, now 2)"]
