"""Test helper shared by the tiers: the largest difference of two JSON trees."""

from __future__ import annotations

from typing import Any


def max_diff(a: Any, b: Any, path: str = "") -> float:
    """Largest absolute difference of two JSON trees (structure and non-numbers must match)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), path
        return max((max_diff(a[k], b[k], f"{path}.{k}") for k in a), default=0.0)
    if isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        return max((max_diff(x, y, path) for x, y in zip(a, b, strict=True)), default=0.0)
    if isinstance(a, bool) or not isinstance(a, int | float):
        assert a == b, path
        return 0.0
    return abs(float(a) - float(b))
