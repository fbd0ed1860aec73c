"""Reader of dataset stores: metadata, length, whole arrays and single samples (see README.md)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import zarr

from recordings import layout
from recordings.specs import ArraySpec


class Dataset:
    """A read-only view of a store that trusts only its committed count (safe while a writer runs)."""

    def __init__(self, path):
        self.path = Path(path)
        if not (self.path / "zarr.json").exists():
            raise FileNotFoundError(f"{self.path}: no dataset store here (no zarr.json)")
        self._root = zarr.open_group(self.path, mode="r")
        attrs = dict(self._root.attrs)
        if attrs.get("format") != layout.FORMAT:
            raise ValueError(f"{self.path}: not a {layout.FORMAT} store (format={attrs.get('format')!r})")
        if attrs.get("format_version") != layout.FORMAT_VERSION:
            raise ValueError(f"{self.path}: layout version {attrs.get('format_version')}, this reader "
                             f"reads {layout.FORMAT_VERSION}")
        self.attrs = attrs
        self.kind: str = attrs["kind"]
        self.dataset_id: str = attrs["dataset_id"]
        self.metadata: dict = attrs["metadata"]
        self.software: dict = attrs["software"]
        self.specs = {k: ArraySpec.from_json(v) for k, v in attrs["arrays"].items()}
        self._n = int(attrs[layout.COMMITTED])
        self._n_rejected = int(attrs[layout.REJECTED_COMMITTED])
        self._arrays = {}

    def __len__(self) -> int:
        return self._n

    def keys(self) -> list:
        """Names of the per-sample arrays."""
        return list(self.specs)

    def read(self, key: str, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Committed samples [start, stop) of one array as numpy (shape (n, *spec.shape))."""
        if key not in self.specs:
            raise KeyError(f"{self.path}: no array {key!r}; arrays are {self.keys()}")
        start, stop, _ = slice(start, stop).indices(self._n)
        spec = self.specs[key]
        if stop <= start:
            return np.empty((0, *spec.shape), dtype=spec.dtype)
        if key not in self._arrays:
            self._arrays[key] = self._root[f"{layout.DATA_GROUP}/{key}"]
        return self._arrays[key][start:stop]

    def __getitem__(self, index: int) -> dict:
        """One sample as a dict of numpy arrays."""
        if not -self._n <= index < self._n:
            raise IndexError(f"{self.path}: sample {index} out of range for {self._n} samples")
        index %= self._n
        return {k: self.read(k, index, index + 1)[0] for k in self.specs}

    @property
    def rejected(self) -> list:
        """The rejected-samples log: a list of {"reason": str, "record": dict}."""
        if self._n_rejected == 0:
            return []
        group = self._root[layout.REJECTED_GROUP]
        reasons = group["reason"][: self._n_rejected]
        records = group["record"][: self._n_rejected]
        return [{"reason": str(r), "record": json.loads(str(j))} for r, j in zip(reasons, records)]

    def __repr__(self) -> str:
        return (f"Dataset({str(self.path)!r}, kind={self.kind!r}, samples={self._n}, "
                f"rejected={self._n_rejected}, arrays={self.keys()})")


def committed_count(path) -> int:
    """The committed samples of the store at ``path`` read from its root attributes alone, 0 when it has none
    yet (e.g. to watch a collection another process is writing)."""
    try:
        return int(json.loads((Path(path) / "zarr.json").read_text())["attributes"][layout.COMMITTED])
    except (OSError, ValueError, KeyError):
        return 0


def open_dataset(path) -> Dataset:
    """Open the dataset store at ``path`` for reading."""
    return Dataset(path)
