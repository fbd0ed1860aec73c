"""Reading a run record (recordings/README.md, "Run records"): only the committed rows, with names for the nodes.

A convenience over plain zarr, for trees/replay.py and the tests; a record cut by a SIGKILL reads like any other
(its ``status`` says ``running`` and ``ended_cleanly`` is False).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np
import zarr

from recordings import run_layout as L


@dataclass(frozen=True)
class NodeChange:
    """One node whose status changed in a tick."""

    path: str  # 'root/child/.../node'
    status: str  # py_trees Status value: SUCCESS, FAILURE, RUNNING, INVALID
    message: str  # the node's feedback message after the tick

    @property
    def name(self) -> str:
        return self.path.rsplit("/", 1)[-1]


class RunLog:
    """The record at ``path``; ValueError when it is not a run record of this layout."""

    def __init__(self, path):
        self.path = Path(path)
        try:
            self._root = zarr.open_group(self.path, mode="r")
        except (FileNotFoundError, zarr.errors.GroupNotFoundError) as e:
            raise ValueError(f"{self.path}: not a run record ({type(e).__name__})") from None
        self.attrs = dict(self._root.attrs)
        if self.attrs.get("format") != L.FORMAT or self.attrs.get("format_version") != L.FORMAT_VERSION:
            raise ValueError(f"{self.path}: not a run record of format {L.FORMAT} v{L.FORMAT_VERSION}")
        self.metadata: dict = self.attrs["metadata"]
        self.nodes: List[str] = self.attrs["nodes"]
        self.n_ticks: int = self.attrs[L.COMMITTED]["ticks"]
        self.n_queries: int = self.attrs[L.COMMITTED]["queries"]

    @property
    def procedure(self) -> str:
        return self.metadata.get("procedure", "")

    @property
    def ended_cleanly(self) -> bool:
        return bool(self.attrs.get("ended_cleanly"))

    def ticks(self, name: str) -> np.ndarray:
        """The committed rows of the per-tick array ``name`` (ticks/<name>)."""
        return self._root[f"{L.TICKS_GROUP}/{name}"][: self.n_ticks]

    def changes(self) -> List[List[NodeChange]]:
        """Per committed tick, the nodes whose status changed in it."""
        return [[NodeChange(self.nodes[i], status, message) for i, status, message in json.loads(entry)]
                for entry in self.ticks("changes")]

    def has_ground_truth(self) -> bool:
        return L.GROUND_TRUTH_GROUP in self._root

    def ground_truth(self, name: str) -> Optional[np.ndarray]:
        """The committed rows of ground_truth/<name> (a simulated cell's scoring), or None without ground truth."""
        if not self.has_ground_truth():
            return None
        return self._root[f"{L.GROUND_TRUTH_GROUP}/{name}"][: self.n_ticks]

    def queries(self) -> List[dict]:
        """Every committed policy query: its JSON record, with the PNG bytes of its frame under ``frame_png``."""
        records = self._root[f"{L.QUERIES_GROUP}/record"][: self.n_queries]
        pngs = self._root[f"{L.QUERIES_GROUP}/frame_png"][: self.n_queries]
        return [{**json.loads(r), "frame_png": bytes(p)} for r, p in zip(records, pngs)]


def open_run(path) -> RunLog:
    """The run record at ``path`` (see :class:`RunLog`)."""
    return RunLog(path)
