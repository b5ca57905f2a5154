"""Printing a command's result: one JSON line with ``--json``, else the human form."""

from __future__ import annotations

import json
from typing import Any


def emit(obj: Any, as_json: bool, human: str | None = None) -> None:
    """Print ``obj`` (a dict, or a pydantic model) as JSON, or ``human`` (default: ``key: value`` lines)."""
    doc = obj.model_dump(mode="json") if hasattr(obj, "model_dump") else obj
    if as_json:
        print(json.dumps(doc, indent=None, default=str))
    else:
        print(human if human is not None else "\n".join(f"{k}: {v}" for k, v in doc.items()))
