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


def test_merge_copies_every_sample_in_order_with_each_sources_grasps_kept_apart(tmp_path, capsys):
    from recordings import merge

    meta = {"cell": "sim", "calibration": {"z_min_m": 0.012}}
    with DatasetWriter(tmp_path / "a", align_spec(HW), {**meta, "seeds": {"run": 1}}, kind="align") as w:
        for i in range(3):
            w.append(sample(i))
        w.reject("part not held", {"x_m": 0.0})
    with DatasetWriter(tmp_path / "b", align_spec(HW), {**meta, "seeds": {"run": 2}}, kind="align") as w:
        for i in range(2):
            w.append(sample(10 + i))
    assert merge.main([str(tmp_path / "m"), str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "5 samples of 2 stores" in capsys.readouterr().out
    m, a, b = (open_dataset(tmp_path / n) for n in "mab")
    assert len(m) == 5 and m.kind == "align"
    assert list(m.read("grasp_id")) == [0, 1, 2, 13, 14]  # b's grasps 10, 11 shifted past a's 0..2
    assert np.array_equal(m.read("tactile_rgb"), np.concatenate([a.read("tactile_rgb"), b.read("tactile_rgb")]))
    assert np.array_equal(m.read("x_m")[3:], b.read("x_m"))
    assert m.metadata["calibration"] == meta["calibration"] and "seeds" not in m.metadata
    src = m.metadata["merged_from"]
    assert [s["dataset_id"] for s in src] == [a.dataset_id, b.dataset_id]
    assert [s["grasp_id_offset"] for s in src] == [0, 3] and [s["n_rejected"] for s in src] == [1, 0]
    assert [s["metadata"] for s in src] == [{"seeds": {"run": 1}}, {"seeds": {"run": 2}}]


def test_merge_refuses_other_kinds_other_arrays_a_repeated_source_and_an_existing_output(tmp_path):
    from recordings.merge import merge

    with DatasetWriter(tmp_path / "a", align_spec(HW), {}, kind="align") as w:
        w.append(sample(0))
    with DatasetWriter(tmp_path / "wide", align_spec((6, 10)), {}, kind="align") as w:
        w.append({**sample(0), "tactile_rgb": np.zeros((6, 10, 3), np.uint8)})
    with DatasetWriter(tmp_path / "other", align_spec(HW), {}, kind="calibration") as w:
        w.append(sample(0))
    with pytest.raises(ValueError, match="'calibration' dataset"):
        merge(tmp_path / "m1", [tmp_path / "a", tmp_path / "other"])
    with pytest.raises(ValueError, match=r"arrays \['tactile_rgb'\] differ"):
        merge(tmp_path / "m2", [tmp_path / "a", tmp_path / "wide"])
    with pytest.raises(ValueError, match="more than once"):
        merge(tmp_path / "m3", [tmp_path / "a", tmp_path / "a"])
    with pytest.raises(FileExistsError):
        merge(tmp_path / "a", [tmp_path / "wide"])
    with pytest.raises(FileNotFoundError):
        merge(tmp_path / "m4", [tmp_path / "missing"])
    assert not any((tmp_path / f"m{i}" / "zarr.json").exists() for i in range(1, 5))


# --- the collections' store (recordings.store) ------------------------------------------------------------------
def test_zarr_store_resumes_with_its_stored_resumed_field_and_counts(tmp_path):
    from recordings.specs import ALIGN
    from recordings.store import ZarrStore

    path = tmp_path / "d"
    store = ZarrStore(path, align_spec(HW), ALIGN, resume=False)
    assert store.stored_metadata is None and len(store) == 0 and store.differences({"seed": 9}) == []
    store.open({"seed": 1, "target": {"T_R_h": "first"}})
    store.append(sample(0))
    store.reject("part not held", {"index": 1})
    store.close()
    assert (len(store), store.n_rejected, store.reasons) == (1, 1, {"part not held": 1})
    with pytest.raises(FileExistsError, match="--resume"):
        ZarrStore(path, align_spec(HW), ALIGN, resume=False)
    again = ZarrStore(path, align_spec(HW), ALIGN, resume=True)
    assert (len(again), again.n_rejected) == (1, 1)  # before the writer opens
    assert again.stored_metadata == {"seed": 1, "target": {"T_R_h": "first"}}
    assert again.differences({"seed": 1, "target": {"T_R_h": "second"}}) == []  # the target is the stored one
    assert again.differences({"seed": 2}) == ["seed (stored 1, now 2)"]
    again.open({"seed": 1, "target": {"T_R_h": "second"}})
    again.append(sample(1))
    again.close()
    ds = open_dataset(path)
    check_samples(ds, 2)
    assert ds.metadata["target"] == {"T_R_h": "first"} and len(ds.attrs["resumes"]) == 1


def test_zarr_store_refuses_a_store_of_another_kind(tmp_path):
    from recordings.specs import ALIGN, INSERT
    from recordings.store import ZarrStore

    store = ZarrStore(tmp_path / "d", align_spec(HW), ALIGN, resume=False)
    store.open({})
    store.close()
    with pytest.raises(ValueError, match="a 'align' dataset, not 'insert'"):
        ZarrStore(tmp_path / "d", insert_spec(HW), INSERT, resume=True)


def test_zarr_store_keeps_its_kinds_log_and_summary_across_a_resume(tmp_path):
    import json

    from recordings.specs import ALIGN, INSERT
    from recordings.store import ZarrStore

    path = tmp_path / "d"
    store = ZarrStore(path, align_spec(HW), INSERT, resume=False)
    store.open({"calibration": {"z_min_m": 0.012}})
    store.append_log({"grasp_order": 0, "success": True, "error_m": np.float64(1e-4)})
    store.close({"insertions": {"attempted": np.int64(1)}})
    log = json.loads((path / INSERT.log_file).read_text())
    assert log == {"format": INSERT.log_format, "entries": [{"grasp_order": 0, "success": True, "error_m": 1e-4}]}
    assert zarr.open_group(path, mode="r").attrs["insertions"] == {"attempted": 1}
    again = ZarrStore(path, align_spec(HW), INSERT, resume=True)
    assert again.log_entries == log["entries"]
    upgraded = again.differences({"calibration": None, "margin": 0.0}, upgrade=lambda m: dict(m, margin=0.0))
    assert upgraded == []  # the upgrade reads the stored metadata as this code writes it
    with pytest.raises(ValueError, match="keeps no log"):
        ZarrStore(tmp_path / "a", align_spec(HW), ALIGN, resume=False).append_log({})


def test_memory_store_keeps_copies_and_the_same_counts():
    from recordings.store import MemoryStore

    store = MemoryStore()
    s = sample(2)
    assert store.append(s) == 0 and store.reject("approach blocked", {"index": 1}) == 0
    s["tactile_rgb"][:] = 0  # the store kept a copy
    store.append_log({"success": True})
    store.close({"insertions": {"attempted": 1}})
    assert (len(store), store.n_rejected, store.reasons) == (1, 1, {"approach blocked": 1})
    assert store.samples[0]["tactile_rgb"][0, 0, 0] == 2 and store.log_entries == [{"success": True}]
    assert store.stored_metadata is None and store.differences({"seed": 1}) == []
    assert store.attributes == {"insertions": {"attempted": 1}}


def test_the_insertion_logs_summary_counts_the_successes_before_the_first_failure():
    from types import SimpleNamespace

    from recordings.collection_metadata import insertions_summary

    p = SimpleNamespace(refine="once", grasps=4)
    log = [{"success": True}, {"success": True}, {"success": False, "why": "jammed"}, {"success": True}]
    s = insertions_summary(log, p)
    assert (s["paper_name"], s["successful_before_first_failure"], s["attempted"]) == ("ZAWF", 2, 4)
    assert s["first_failure"]["why"] == "jammed" and not s["complete"]
    assert insertions_summary([{"success": True}] * 4, p)["complete"]
    # a grasp the recovery put back (in, but not at its target) is the ablation's first failure; the run completes
    recovered = [{"success": True}, {"success": True, "reinserted_at_target": False, "first_miss": "rim"},
                 {"success": True, "reinserted_at_target": True}, {"success": True}]
    s = insertions_summary(recovered, p)
    assert s["successful_before_first_failure"] == 1 and s["first_failure"]["first_miss"] == "rim" and s["complete"]


def test_a_resumed_store_gives_back_its_target_or_calibration():
    from types import SimpleNamespace

    from recordings.cell_state import Calibration
    from recordings.collection_metadata import stored_calibration, stored_target

    T = np.eye(4)
    T[0, 3] = 0.5
    cal = Calibration(T, T, 0.012, "state")
    store = SimpleNamespace(stored_metadata={"target": {"T_R_h": T.tolist()}, "calibration": cal.to_json()})
    assert np.array_equal(stored_target(store), T)
    back = stored_calibration(store)
    assert back.source == "stored" and back.z_min_m == 0.012 and np.array_equal(back.T_R_h_refined, T)
    new = SimpleNamespace(stored_metadata=None)
    assert stored_target(new) is None and stored_calibration(new) is None
