"""The dataset-writer interface, an in-memory writer for tests, and the RecordSample leaf.

The on-disk format (zarr under ``recordings/``) belongs to the collection work; any object with
``append(sample)`` satisfies :class:`DatasetWriter`.
"""
from __future__ import annotations

import copy
from typing import Any, Mapping, Protocol, runtime_checkable

import numpy as np
from py_trees.common import Status

from .base import BadInput, Leaf


@runtime_checkable
class DatasetWriter(Protocol):
    """Writes one sample at a time (so a killed collection loses at most the sample in flight)."""

    def append(self, sample: Mapping[str, Any]) -> None:
        """Store one sample: field name -> value (arrays, poses, Wrench, label dicts)."""


class InMemoryWriter:
    """A DatasetWriter that keeps deep copies of the samples in a list (tests, dry runs)."""

    def __init__(self):
        self.samples: list[dict] = []

    def append(self, sample: Mapping[str, Any]) -> None:
        self.samples.append(copy.deepcopy(dict(sample)))

    def __len__(self) -> int:
        return len(self.samples)


class RecordSample(Leaf):
    """Read the given blackboard keys and append them as one sample to the writer.

    ``fields`` maps a sample field name to the blackboard key it comes from; ``optional`` names
    fields that may be missing (stored as None). A missing required key is FAILURE naming it.
    """

    def __init__(self, name: str, writer: DatasetWriter, fields: Mapping[str, str], *,
                 optional: tuple = ()):
        super().__init__(name)
        if not hasattr(writer, "append"):
            raise TypeError(f"{name}: writer must have append(sample) (DatasetWriter)")
        if not fields:
            raise ValueError(f"{name}: give at least one field")
        self.writer, self.fields, self.optional = writer, dict(fields), set(optional)
        self.reads(*self.fields.values())
        self.count = 0

    def step(self) -> Status:
        sample = {}
        for field_name, key in self.fields.items():
            try:
                sample[field_name] = self.read(key)
            except BadInput:
                if field_name not in self.optional:
                    raise
                sample[field_name] = None
            v = sample[field_name]
            if isinstance(v, np.ndarray) and v.size == 0:
                raise BadInput(f"field {field_name} (blackboard key {key}) is an empty array")
        try:
            self.writer.append(sample)
        except Exception as e:  # noqa: BLE001
            raise BadInput(f"writer.append raised {type(e).__name__}: {e}") from None
        self.count += 1
        self.feedback_message = f"sample {self.count} written ({', '.join(self.fields)})"
        return Status.SUCCESS
