"""Small dense linear algebra on tuples of floats: what an ECU target can run.

The controllers here are at most a few dozen states, where plain Python loops over
tuples beat numpy's per-call overhead and stay portable to a small target.
"""

from __future__ import annotations

from collections.abc import Sequence
from math import isfinite
from operator import mul

Vector = tuple[float, ...]
Matrix = tuple[Vector, ...]


def as_matrix(rows: Sequence[Sequence[float]], name: str = "matrix") -> Matrix:
    """Validate a rectangular matrix of finite floats and freeze it as tuples."""
    m = tuple(tuple(float(v) for v in row) for row in rows)
    if m and any(len(row) != len(m[0]) for row in m):
        raise ValueError(f"{name} is not rectangular")
    if not all(is_finite(row) for row in m):
        raise ValueError(f"{name} holds a non-finite value")
    return m


def shape(m: Matrix) -> tuple[int, int]:
    return (len(m), len(m[0]) if m else 0)


def matvec(m: Matrix, v: Sequence[float]) -> Vector:
    """``m @ v``; ``len(v)`` must equal the column count (checked by callers' shapes)."""
    return tuple([sum(map(mul, row, v)) for row in m])


def hstack(a: Matrix, b: Matrix) -> Matrix:
    """``[a | b]`` row by row."""
    return tuple(ra + rb for ra, rb in zip(a, b, strict=True))


def is_finite(v: Sequence[float]) -> bool:
    """All values finite. One sum: NaN and inf propagate through it; a sum that overflows
    (values near 1e308, far beyond any signal here) is reported non-finite, the safe side."""
    return isfinite(sum(v))
