"""StoreSample: append the sample in flight to a dataset store (``recordings.store``), the collections' recording leaf.

The sample is composed at tick time from blackboard values by a function the collection gives
(``behaviours.align_collection.align_sample``, ``behaviours.insert_collection.insert_sample``), so one
leaf records every dataset kind; the store checks it against the kind's arrays and makes it durable
before ``append`` returns (a killed collection loses at most the sample in flight).
"""
from __future__ import annotations

from typing import Callable, Optional, Sequence

from py_trees.common import Status

from .base import BadInput, Leaf


class StoreSample(Leaf):
    """Append ``compose(*values)`` to ``store``, ``values`` read from the blackboard ``keys``; SUCCESS.

    ``compose`` raises BadInput on a bad value (FAILURE naming it); a store that refuses the sample (a
    missing array, a wrong shape, a full disk) is FAILURE too. ``stored(index, *values)``, when given, runs
    after the sample is stored and returns the feedback message.
    """

    def __init__(self, name: str, store, keys: Sequence[str], compose: Callable[..., dict], *,
                 stored: Optional[Callable[..., str]] = None):
        super().__init__(name)
        self.store, self.keys, self.compose, self.stored = store, tuple(keys), compose, stored
        self.reads(*self.keys)

    def step(self) -> Status:
        values = [self.read(k) for k in self.keys]
        sample = self.compose(*values)
        try:
            index = self.store.append(sample)
        except (ValueError, OSError) as e:
            raise BadInput(f"store.append: {e}") from None
        self.feedback_message = (self.stored(index, *values) if self.stored is not None
                                 else f"sample {index} stored ({len(self.store)} in the store)")
        return Status.SUCCESS
