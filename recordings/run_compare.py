"""Where two run records part: the first tick at which their node statuses differ (trees/replay.py --rerun-sim)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

from recordings.run_reader import RunLog


@dataclass(frozen=True)
class Divergence:
    """The first tick (1-based) at which the records' node changes differ, and each one's changes there (None:
    that record had ended)."""

    tick: int
    t_s: float
    recorded: Optional[List[str]]
    rerun: Optional[List[str]]


def _statuses(changes) -> List[str]:
    return sorted(f"{c.path}:{c.status}" for c in changes)


def first_divergence(recorded: RunLog, rerun: RunLog) -> Optional[Divergence]:
    """The first tick whose node changes (path and new status; not the messages, which carry measured numbers)
    differ between the two records, or a record ending before the other; None when they agree tick for tick."""
    a, b = recorded.changes(), rerun.changes()
    for i in range(max(len(a), len(b))):
        sa = _statuses(a[i]) if i < len(a) else None
        sb = _statuses(b[i]) if i < len(b) else None
        if sa != sb:
            t = (recorded if i < len(a) else rerun).ticks("t_s")[i]
            return Divergence(i + 1, float(t), sa, sb)
    return None
