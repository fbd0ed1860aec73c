"""One conversion of parameters, records and metadata to plain JSON, shared by every store and report."""
from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np


def jsonable(v: Any) -> Any:
    """``v`` as JSON values: dataclasses to dicts, tuples to lists, numpy to Python, inf/nan to strings."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: jsonable(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    return repr(v)
