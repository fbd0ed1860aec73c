"""What a dataset store holds, printed, and a contact sheet of its images (as robomimic's dataset-info script does
for its users): check a collection before training on it.

    python -m recordings.inspect STORE [--sheet FILE.png] [--samples N]

Prints the store's kind, dataset id, creation time, software, the collection's procedure, cell, seeds and
parameters; its arrays (name, shape, dtype, unit, frame); the committed and rejected samples (reasons counted);
samples per grasp (``grasp_id``, in run order by ``grasp_order`` where the kind has it); min, max and mean of each
scalar float array (labels marked). Writes the contact sheet of N samples spread over the store
(recordings/contact_sheet.py; default STORE/plots/contact_sheet.png, beside the data as trees/replay.py's plots).
Reads with ``recordings.open_dataset``. Exit 0, or 2 when STORE is not a dataset store or an option is bad.
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import List

import numpy as np

from recordings.contact_sheet import GRASP_KEY, image_array, label_arrays, spread_indices, write_contact_sheet
from recordings.dataset import Dataset, open_dataset

#: project: tiles of the contact sheet unless --samples says otherwise
DEFAULT_SAMPLES = 16
#: project: grasps listed one per line; beyond them only the per-grasp counts' summary is printed
MAX_LISTED_GRASPS = 20
ORDER_KEY = "grasp_order"
#: metadata fields printed as one line each (the rest is in the store's zarr.json)
SUMMARY_FIELDS = ("procedure", "paper_name", "refine", "cell", "seeds")


def _value(v) -> str:
    """A metadata value on one line: a dict as its key=value pairs, a dict inside it by its size only (the sim's
    config, say, which the store's zarr.json holds in full)."""
    if isinstance(v, dict):
        return ", ".join(f"{k}={{{len(x)} fields}}" if isinstance(x, dict) else f"{k}={x}" for k, x in v.items())
    return str(v)


def header_lines(ds: Dataset) -> List[str]:
    """Kind, id, creation, software, the collection's summary fields and top-level parameters."""
    meta = ds.metadata or {}
    software = ", ".join(f"{k} {v}" for k, v in ds.software.items())
    lines = [f"store {ds.path}", f"  kind {ds.kind}   dataset_id {ds.dataset_id}   created {ds.attrs.get('created_utc')}"
             f"   resumes {len(ds.attrs.get('resumes') or [])}", f"  software {software}"]
    lines += [f"  {k}: {_value(meta[k])}" for k in SUMMARY_FIELDS if meta.get(k) is not None]
    if meta.get("merged_from"):
        lines.append(f"  merged_from: {len(meta['merged_from'])} stores")
    params = meta.get("parameters") or {}
    lines += ["parameters"] + [f"  {k} = {v}" for k, v in params.items() if not isinstance(v, dict)]
    return lines


def array_lines(ds: Dataset) -> List[str]:
    """One line per array: name, shape with the sample axis, dtype, unit, frame."""
    n = len(ds)
    return ["arrays (name, shape, dtype, unit, frame)"] + [
        f"  {name:<14} {str((n, *spec.shape)):<18} {spec.dtype:<8} {spec.unit:<12} {spec.frame}"
        for name, spec in ds.specs.items()]


def sample_lines(ds: Dataset) -> List[str]:
    """Committed and rejected counts, the rejected reasons counted."""
    rejected = Counter(entry["reason"] for entry in ds.rejected)
    lines = [f"samples: {len(ds)} committed, {sum(rejected.values())} rejected"]
    lines += [f"  rejected {count} x {reason}" for reason, count in rejected.most_common()]
    return lines


def grasp_lines(ds: Dataset) -> List[str]:
    """Samples per grasp: the counts' min, mean, max, and the grasps one per line (in run order where stored)."""
    if GRASP_KEY not in ds.specs or len(ds) == 0:
        return []
    ids = ds.read(GRASP_KEY)
    grasps, counts = np.unique(ids, return_counts=True)
    lines = [f"grasps: {len(grasps)}, samples per grasp min {counts.min()} mean {counts.mean():.1f} max {counts.max()}"]
    per_grasp = dict(zip(grasps.tolist(), counts.tolist()))
    if ORDER_KEY in ds.specs:
        orders = ds.read(ORDER_KEY)
        first = {g: int(orders[ids == g].min()) for g in per_grasp}
        listed = [f"  order {first[g]}: grasp_id {g}, {per_grasp[g]} samples" for g in sorted(per_grasp, key=first.get)]
    else:
        listed = [f"  grasp_id {g}: {c} samples" for g, c in per_grasp.items()]
    lines += listed[:MAX_LISTED_GRASPS]
    if len(listed) > MAX_LISTED_GRASPS:
        lines.append(f"  ... {len(listed) - MAX_LISTED_GRASPS} more grasps")
    return lines


def range_lines(ds: Dataset) -> List[str]:
    """Min, max and mean of each scalar float array over the committed samples; labels marked with *."""
    if len(ds) == 0:
        return []
    labels = set(label_arrays(ds))
    lines = ["ranges (min, max, mean; * a label)"]
    for name, spec in ds.specs.items():
        if spec.shape == () and spec.dtype.startswith("float"):
            v = ds.read(name)
            mark = "*" if name in labels else " "
            lines.append(f" {mark}{name:<14} {v.min():+.6g} {v.max():+.6g} {v.mean():+.6g}  {spec.unit}")
    return lines


def describe(ds: Dataset) -> str:
    """Everything the command prints about a store, before the contact sheet."""
    return "\n".join(header_lines(ds) + array_lines(ds) + sample_lines(ds) + grasp_lines(ds) + range_lines(ds))


def _positive(text: str) -> int:
    n = int(text)
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return n


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m recordings.inspect", description=__doc__.split("\n\n")[0])
    parser.add_argument("store", metavar="STORE", help="a dataset store (recordings/README.md)")
    parser.add_argument("--sheet", metavar="FILE.png", default=None,
                        help="where the contact sheet goes (default STORE/plots/contact_sheet.png)")
    parser.add_argument("--samples", metavar="N", type=_positive, default=DEFAULT_SAMPLES,
                        help=f"tiles on the contact sheet, spread over the store (default {DEFAULT_SAMPLES})")
    args = parser.parse_args(argv)
    try:
        ds = open_dataset(args.store)
    except (OSError, ValueError) as e:  # their messages name the path
        print(f"recordings.inspect: {e}", file=sys.stderr)
        return 2
    except KeyError as e:
        print(f"recordings.inspect: {args.store}: not a dataset store (no attribute {e})", file=sys.stderr)
        return 2
    print(describe(ds))
    if len(ds) == 0 or image_array(ds) is None:
        print("contact sheet: none (no committed sample or no image array)")
        return 0
    indices = spread_indices(len(ds), args.samples)
    path = write_contact_sheet(ds, indices, args.sheet or Path(args.store) / "plots" / "contact_sheet.png")
    print(f"contact sheet: {path} ({len(indices)} samples of {image_array(ds)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
