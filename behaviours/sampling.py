"""Seeded, index-addressable draws of grasp offsets (the collections, the test sets).

Draw ``i`` of a collection depends only on ``(seed, i)``: ``numpy.random.default_rng([seed, i])``.
A resumed collection therefore continues the very sequence the interrupted one was drawing, whatever
was stored before the interruption, and a test can recompute any sample's commanded offset.
"""
from __future__ import annotations

import math
from typing import Optional, Sequence, Tuple

import numpy as np

Range = Tuple[float, float]


def check_range(r: Sequence[float], name: str) -> Range:
    """``r`` as a finite (lo, hi) with lo <= hi, or ValueError naming it."""
    try:
        lo, hi = (float(v) for v in r)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected (lo, hi), got {r!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"{name}: expected finite lo <= hi, got ({lo}, {hi})")
    return lo, hi


def draw_uniform(seed: int, index: int, ranges: Sequence[Range],
                 levels: Optional[Sequence[int]] = None) -> Tuple[float, ...]:
    """Draw ``index`` of the sequence ``seed``: one value per range, uniform in [lo, hi].

    With ``levels`` (one positive int per range), each value is drawn uniformly from that many evenly
    spaced values of its range (both ends included; 1 level = the middle) instead of continuously.
    """
    if int(index) < 0:
        raise ValueError(f"index must be >= 0, got {index!r}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index)])
    u = rng.random(len(ranges))
    out = []
    for k, ((lo, hi), uk) in enumerate(zip(ranges, u)):
        if levels is None:
            out.append(float(lo + (hi - lo) * uk))
            continue
        n = int(levels[k])
        if n < 1:
            raise ValueError(f"levels[{k}] must be >= 1, got {levels[k]!r}")
        j = min(int(uk * n), n - 1)
        out.append(float((lo + hi) / 2 if n == 1 else lo + (hi - lo) * j / (n - 1)))
    return tuple(out)
