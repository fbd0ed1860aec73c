"""Ship trained checkpoints: copy them, their reports and the cell state they are evaluated and executed with
into ``models/checkpoints/`` and write ``manifest.json`` (commands, seeds, dataset sizes, evaluation figures).

python models/ship.py --tac CK --vis CK --state CELL_STATE.json --commands FILE [--execution RESULTS.json ...]
                      [--to models/checkpoints]
python models/ship.py --locator FILE.npz --commands FILE [--execution RESULTS.json ...] [--to models/checkpoints]
python models/ship.py --td3 FILE.pt --commands FILE [--execution RESULTS.json ...] [--to models/checkpoints]
python models/ship.py --bc FILE.pt --commands FILE [--execution RESULTS.json ...] [--to models/checkpoints]

The second form adds the receptacle locator (models/locator.py, the vision approaches' pi_vis) to a folder that
already ships the pair: its entry, its commands and its evaluations join the manifest, the rest is kept. The third
adds the TD3 baseline's policy (trees/train_td3.py --out) so, with its training's summary and episodes (the
safety counts: ``td3.summary.json``, ``td3.episodes.jsonl``); the fourth the BC baseline's policy (models/train.py bc
--out) with its evaluation (``bc.eval.json``: the held-out demonstrations' loss).

The policies' predictions are relative to the refined target T~_R_h, so the checkpoints are evaluated with
one calibration of the cell: that cell state travels with them (``sim_cell_state.json``, what a first-use
sim calibration reproduces) and the execution tree compares the cell's state against it
(:func:`state_mismatch`). The labels of each dataset are relative to the target of the calibration its
collection used (in its metadata); the manifest records how far that one is from the shipped state.
``--commands`` is the text file of the exact commands that made the artefacts (kept verbatim in the
manifest); ``--execution`` adds the summaries of ``trees/evaluate.py`` result files.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: python models/ship.py
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from drivers import frames

#: The manifest's and the shipped cell state's file names inside the checkpoint folder.
MANIFEST = "manifest.json"
CELL_STATE = "sim_cell_state.json"
#: Files shipped next to each checkpoint ``NAME.pt`` (written by models/train.py).
COMPANIONS = (".eval.json", ".eval.md", ".curve.png")
#: The receptacle locator's file name in the folder (trees/_policies.py looks for it) and its companion.
LOCATOR = "pi_vis_locator.npz"
LOCATOR_COMPANIONS = (".eval.json",)
#: A cell state whose T~_R_h is farther than this from the shipped one is reported (m, rad): the
#: policies' labels would be off by the difference.
STATE_TOLERANCE_M = 1e-4
STATE_TOLERANCE_RAD = 2e-3


def sha256(path: Path) -> str:
    from models.checkpoint import file_sha256  # torch only when a checkpoint is hashed

    return file_sha256(path)


def checkpoint_entry(path: Path, kind: str) -> dict:
    """What the manifest says of one pi_``kind`` checkpoint: file, size, hash, its metadata's key facts."""
    from models.checkpoint import load_checkpoint
    from recordings import open_dataset

    _, meta = load_checkpoint(path, kind)  # refuses a checkpoint of the other kind

    ds_path = Path(meta["dataset"]["path"])
    dataset = dict(meta["dataset"])
    if ds_path.exists():
        ds = open_dataset(ds_path)
        dataset.update({"rejected": len(ds.rejected), "seeds": ds.metadata.get("seeds"),
                        "collection_software": ds.software})
        dataset["collection_target"] = collection_target(ds.metadata)
    return {"file": path.name, "kind": kind, "bytes": path.stat().st_size, "sha256": sha256(path),
            "backbone": meta["config"]["backbone"], "config_name": meta["config_name"],
            "input_hw": meta["config"]["input_hw"], "steps": meta["steps"], "seed": meta["seed"],
            "train_wall_s": meta["train_wall_s"], "dataset": dataset,
            "tactile_shift_m": meta["config"].get("tactile_shift_m", 0.0) if kind == "tac" else None,
            "head_refit": meta.get("head_refit"), "adapted_from": meta.get("adapted_from"),
            "evaluation_held_out_grasps": meta["evaluation"], "software": meta["software"]}


def locator_entry(path: Path) -> dict:
    """What the manifest says of the receptacle locator at ``path``: file, size, hash, fit and held-out figures."""
    from models.locator import load_locator

    loc = load_locator(path)  # ValueError naming the file when it is not one
    m = loc.meta
    return {"file": path.name, "kind": "vis (receptacle locator)", "bytes": path.stat().st_size, "sha256": sha256(path),
            "degree": loc.degree, "ridge_lambda": m.get("ridge_lambda"),
            "template_box_px": list(loc.config.template_box_px), "reference_sample": m.get("reference_sample"),
            "seed": m.get("seed"), "command": m.get("command"),
            "dataset": {**m.get("dataset", {}), "collection_target": collection_target(m)},
            "evaluation_held_out": m.get("heldout")}


def collection_target(metadata: dict):
    """The target a collection's labels are relative to, ``{"T_R_h": nested list, "source": ...}`` (alignment
    sets: ``target``, refined or taught as its source says; insertion sets: ``calibration``'s refined
    target); None when the metadata names none."""
    t = metadata.get("target")
    if isinstance(t, dict) and "T_R_h" in t:
        return {"T_R_h": t["T_R_h"], "source": t.get("source")}
    c = metadata.get("calibration")
    if isinstance(c, dict) and "T_R_h_refined" in c:
        return {"T_R_h": c["T_R_h_refined"], "source": f"calibration {c.get('source')} (refined T~_R_h)"}
    return None


def target_offset(T_a, T_b) -> dict:
    """The distance between two targets, in mm and deg (the manifest's unit for it)."""
    d_m, a_rad = frames.distance(np.asarray(T_a, dtype=float), np.asarray(T_b, dtype=float))
    return {"mm": d_m * 1e3, "deg": float(np.degrees(a_rad))}


def state_summary(state) -> dict:
    """T~_R_h and z_min of a recordings.cell_state.CellState (the manifest's record of the target)."""
    if state.refined is None or state.z_min is None:
        raise ValueError("--state: the cell state needs the refined target and z_min (refine_target.py, find_zmin.py)")
    return {"T_R_h_refined": np.asarray(state.refined.T_R_h).tolist(), "z_min_m": float(state.z_min.z_min_m)}


def state_mismatch(checkpoint_dir: Path, state) -> str | None:
    """None when ``state`` (a recordings.cell_state.CellState) has the target the checkpoints in
    ``checkpoint_dir`` are shipped with (or the folder ships no cell state), else what differs."""
    from recordings import cell_state as cs

    shipped = Path(checkpoint_dir) / CELL_STATE
    if not shipped.is_file() or state.refined is None:
        return None
    ref = cs.load_state(shipped).refined.T_R_h
    d_m, a_rad = frames.distance(np.asarray(ref), np.asarray(state.refined.T_R_h))
    if d_m <= STATE_TOLERANCE_M and a_rad <= STATE_TOLERANCE_RAD:
        return None
    return (f"the cell state's refined target T~_R_h is {d_m * 1e3:.3f} mm and {np.degrees(a_rad):.3f} deg from "
            f"the one the checkpoints are shipped and were evaluated with ({shipped}); their predictions are "
            f"relative to the target, so they carry the difference")


def dataset_target_mismatch(meta: dict, state, name: str = "policy") -> str | None:
    """None when the target a checkpoint's training set is relative to (its metadata's ``dataset.collection_target``,
    recorded by models/train.py; else read from the dataset when it is still there) is the refined target of
    ``state`` (a recordings.cell_state.CellState), or when neither is known; else what differs."""
    if state.refined is None:
        return None
    dataset = meta.get("dataset") or {}
    target = dataset.get("collection_target")
    if target is None and dataset.get("path") and (Path(dataset["path"]) / "zarr.json").is_file():
        from recordings import open_dataset

        target = collection_target(open_dataset(dataset["path"]).metadata)
    if target is None:
        return None
    d_m, a_rad = frames.distance(np.asarray(target["T_R_h"], dtype=float), np.asarray(state.refined.T_R_h))
    if d_m <= STATE_TOLERANCE_M and a_rad <= STATE_TOLERANCE_RAD:
        return None
    return (f"the training set of this {name} ({dataset.get('path')}) has its labels relative to a "
            f"target ({target.get('source')}) {d_m * 1e3:.3f} mm and {np.degrees(a_rad):.3f} deg from the cell state's "
            "refined T~_R_h, to which the execution applies the predictions: the set and the state disagree, and "
            "the predictions carry the difference")


def ship(tac: Path, vis: Path, state: Path, commands: Path, to: Path, execution: list) -> dict:
    to.mkdir(parents=True, exist_ok=True)
    entries = {}
    for src, kind in ((tac, "tac"), (vis, "vis")):
        name = f"pi_{kind}"
        if not src.is_file():
            raise FileNotFoundError(f"--{kind}: no checkpoint {src}")
        dst = to / f"{name}.pt"
        if src.resolve() != dst.resolve():
            shutil.copyfile(src, dst)
        for suffix in COMPANIONS:
            comp = src.with_name(src.stem + suffix)
            if comp.is_file() and comp.resolve() != (to / f"{name}{suffix}").resolve():
                shutil.copyfile(comp, to / f"{name}{suffix}")
        entries[dst.name] = checkpoint_entry(dst, kind)
    from recordings import cell_state as cs

    st = cs.load_state(state)  # CellStateError (a ValueError) names the file and the field
    summary = state_summary(st)  # refuses a state without the refined target or z_min before writing it
    cs.save_state(st, to / CELL_STATE)
    for e in entries.values():
        target = e["dataset"].get("collection_target")
        e["dataset"]["collection_target_vs_shipped_state"] = (
            None if target is None else target_offset(target["T_R_h"], st.refined.T_R_h))
    manifest = {
        "what": "pi_tac and pi_vis trained on the simulated cell by the project's own collection and training "
                "commands (below); trees/execute_insert.py uses this folder by default",
        "checkpoints": entries,
        "cell_state": {"file": CELL_STATE, **summary},
        "commands": [ln for ln in Path(commands).read_text().splitlines() if ln.strip()],
        "execution_evaluations": [{"file": str(p), **json.loads(Path(p).read_text())["summary"]} for p in execution],
    }
    (to / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def add_locator(locator: Path, commands: Path, to: Path, execution: list) -> dict:
    """Add the locator to the manifest in ``to`` (which must ship the pair and its cell state): copy it (and its
    companions) as :data:`LOCATOR`, add its entry, its target's distance from the shipped state, the commands
    and the evaluations not already there."""
    from recordings import cell_state as cs

    manifest_path = to / MANIFEST
    if not manifest_path.is_file() or not (to / CELL_STATE).is_file():
        raise FileNotFoundError(f"--to {to}: no {MANIFEST} and {CELL_STATE} (ship the pair first)")
    if not locator.is_file():
        raise FileNotFoundError(f"--locator: no file {locator}")
    manifest = json.loads(manifest_path.read_text())
    dst = copy_with_companions(locator, to / LOCATOR, LOCATOR_COMPANIONS)
    entry = locator_entry(dst)
    target = entry["dataset"]["collection_target"]
    entry["dataset"]["collection_target_vs_shipped_state"] = (
        None if target is None else target_offset(target["T_R_h"], cs.load_state(to / CELL_STATE).refined.T_R_h))
    manifest["checkpoints"][dst.name] = entry
    return write_manifest(manifest_path, manifest, commands, execution)


#: The TD3 policy's file name in the folder (trees/_policies.py looks for it), and the training's files shipped beside it.
TD3 = "td3.pt"
TD3_COMPANIONS = (".summary.json", ".episodes.jsonl")


def add_td3(policy: Path, commands: Path, to: Path, execution: list) -> dict:
    """Add the TD3 policy to the manifest in ``to``: copy it (and its training's summary and episodes) as :data:`TD3`,
    add its entry (steps, seed, command, the training's safety counts and times), the commands and the evaluations."""
    manifest_path = to / MANIFEST
    if not manifest_path.is_file():
        raise FileNotFoundError(f"--to {to}: no {MANIFEST} (ship the pair first)")
    summary_path = policy.with_suffix(TD3_COMPANIONS[0])
    if not policy.is_file() or not summary_path.is_file():
        raise FileNotFoundError(f"--td3: no policy {policy} with its training summary {summary_path}")
    summary = json.loads(summary_path.read_text())
    dst = copy_with_companions(policy, to / TD3, TD3_COMPANIONS)
    manifest = json.loads(manifest_path.read_text())
    manifest["checkpoints"][TD3] = {
        "file": TD3, "kind": "td3 policy (the actor)", "bytes": dst.stat().st_size, "sha256": sha256(dst),
        "steps": summary["steps"], "seed": summary["seed"], "command": summary["command"],
        "status": summary["status"], "library": summary["library"], "train_wall_s": summary["wall_s"],
        "training_safety_counts": summary["counts"], "human_reset_reasons": summary["human_reset_reasons"],
        "task": summary["task"],
        "training_files": [dst.with_suffix(x).name for x in TD3_COMPANIONS if dst.with_suffix(x).is_file()]}
    return write_manifest(manifest_path, manifest, commands, execution)


#: The BC policy's file name in the folder (trees/_policies.py looks for it), and its evaluation shipped beside it.
BC = "bc.pt"
BC_COMPANIONS = (".eval.json",)


def add_bc(policy: Path, commands: Path, to: Path, execution: list) -> dict:
    """Add the BC policy to the manifest in ``to``: copy it (and its evaluation) as :data:`BC`, add its entry (steps,
    seed, the demonstrations it learnt from, the held-out and training losses), the commands and the evaluations."""
    from models.bc import load_network

    manifest_path = to / MANIFEST
    if not manifest_path.is_file():
        raise FileNotFoundError(f"--to {to}: no {MANIFEST} (ship the pair first)")
    if not policy.is_file():
        raise FileNotFoundError(f"--bc: no policy {policy}")
    _, meta = load_network(policy)
    dst = copy_with_companions(policy, to / BC, BC_COMPANIONS)
    manifest = json.loads(manifest_path.read_text())
    manifest["checkpoints"][BC] = {
        "file": BC, "kind": "bc policy (behaviour cloning of demonstrations)", "bytes": dst.stat().st_size,
        "sha256": sha256(dst), "steps": meta["steps_total"], "seed": meta["seed"], "config": meta["config"],
        "dataset": meta["dataset"], "evaluation": meta["evaluation"], "train_wall_s": meta["train_wall_s"],
        "task": meta["task"], "camera_shape": meta["camera_shape"], "tactile_shape": meta["tactile_shape"],
        "training_files": [dst.with_suffix(x).name for x in BC_COMPANIONS if dst.with_suffix(x).is_file()]}
    return write_manifest(manifest_path, manifest, commands, execution)


def copy_with_companions(src: Path, dst: Path, suffixes: tuple) -> Path:
    """``dst``, a copy of ``src`` with the files beside it of the same stem and these ``suffixes`` that exist (none
    when ``src`` is ``dst`` already)."""
    if src.resolve() != dst.resolve():
        shutil.copyfile(src, dst)
        for suffix in suffixes:
            if src.with_suffix(suffix).is_file():
                shutil.copyfile(src.with_suffix(suffix), dst.with_suffix(suffix))
    return dst


def write_manifest(path: Path, manifest: dict, commands: Path, execution: list) -> dict:
    """Write ``manifest`` to ``path`` with the lines of ``commands`` it does not hold yet and the summaries of the
    ``execution`` evaluations (results files) added; the manifest."""
    manifest["commands"] += [ln for ln in Path(commands).read_text().splitlines()
                             if ln.strip() and ln not in manifest["commands"]]
    manifest["execution_evaluations"] += [{"file": str(p), **json.loads(Path(p).read_text())["summary"]}
                                          for p in execution]
    path.write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--tac", type=Path, help="pi_tac checkpoint (models/train.py tac --out)")
    p.add_argument("--vis", type=Path, help="pi_vis checkpoint (models/train.py vis --out)")
    p.add_argument("--state", type=Path, help="the cell state file the checkpoints are evaluated and executed with")
    p.add_argument("--locator", type=Path, help="alone (without --tac, --vis, --state): add this receptacle locator "
                   "(models/fit_locator.py --out) to the folder's manifest")
    p.add_argument("--td3", type=Path, help="alone: add this TD3 policy (trees/train_td3.py --out) to the folder's manifest")
    p.add_argument("--bc", type=Path,
                   help="alone: add this BC policy (models/train.py bc --out) to the folder's manifest")
    p.add_argument("--commands", required=True, type=Path, help="text file of the exact commands run")
    p.add_argument("--execution", type=Path, nargs="*", default=[], help="trees/evaluate.py results files")
    p.add_argument("--to", type=Path, default=Path(__file__).resolve().parent / "checkpoints")
    args = p.parse_args(argv)
    pair = (args.tac, args.vis, args.state)
    alone = [name for name, v in (("--locator", args.locator), ("--td3", args.td3), ("--bc", args.bc)) if v is not None]
    if alone and (len(alone) > 1 or any(a is not None for a in pair)):
        p.error(f"{alone[0]} is given alone (it joins a folder that ships the pair); ship the pair first")
    if not alone and any(a is None for a in pair):
        p.error("--tac, --vis and --state are required (or --locator, --td3 or --bc alone)")
    try:
        if args.bc is not None:
            m = add_bc(args.bc, args.commands, args.to, args.execution)
            e = m["checkpoints"][BC]
            print(f"ship: {args.to / BC}: {e['bytes'] / 1e3:.0f} kB, {e['steps']} steps, "
                  f"{e['dataset']['n_demos']} demonstrations, held-out loss {e['evaluation']['held_out'].get('loss')}")
            print(f"ship: manifest {args.to / MANIFEST}")
            return 0
        if args.td3 is not None:
            m = add_td3(args.td3, args.commands, args.to, args.execution)
            e = m["checkpoints"][TD3]
            print(f"ship: {args.to / TD3}: {e['bytes'] / 1e3:.0f} kB, {e['steps']} steps, safety counts "
                  f"{e['training_safety_counts']}")
            print(f"ship: manifest {args.to / MANIFEST}")
            return 0
        if args.locator is not None:
            m = add_locator(args.locator, args.commands, args.to, args.execution)
            e = m["checkpoints"][LOCATOR]
            print(f"ship: {args.to / LOCATOR}: {e['bytes'] / 1e3:.0f} kB, held out {e['evaluation_held_out']}")
            print(f"ship: manifest {args.to / MANIFEST}")
            return 0
        m = ship(args.tac, args.vis, args.state, args.commands, args.to, args.execution)
    except (FileNotFoundError, KeyError, ValueError) as e:
        p.error(str(e))
    for name, e in m["checkpoints"].items():
        print(f"ship: {args.to / name}: {e['bytes'] / 1e6:.1f} MB, {e['dataset']['n_samples']} samples, "
              f"{e['steps']} steps, held-out {e['evaluation_held_out_grasps']}")
    print(f"ship: manifest {args.to / MANIFEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
