"""A result ready for result.json: NaN and inf as null, numpy scalars as Python numbers."""

from __future__ import annotations

import math


def json_safe(value):
    """A result with NaN/inf as null and numpy scalars as Python numbers, ready for json.dumps."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return json_safe(value.item())
    return value
