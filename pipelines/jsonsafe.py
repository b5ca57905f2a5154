"""JSON-safe copies of numerics results: the one conversion used before results are stored or served.

PostgreSQL's ``json`` refuses NaN and ±inf and ``json.dumps`` writes them as non-standard tokens, so
missing or undefined figures become ``null``; numpy scalars become Python numbers.
"""

from __future__ import annotations

import math
from typing import Any


def json_clean(x: Any) -> Any:
    """A copy of ``x`` (dicts, lists, tuples, scalars) that is plain JSON: non-finite floats → None,
    numpy scalars and 0-d arrays → Python scalars, dict keys → str, tuples → lists."""
    if isinstance(x, dict):
        return {str(k): json_clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, str | bytes):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
