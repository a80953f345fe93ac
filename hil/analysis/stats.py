"""The one percentile helper of every bench and report: numpy's linear interpolation
between the closest ranks (``numpy.percentile``, method ``linear``), so p50/p99 figures
are comparable across them."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def percentile(values: Sequence[float] | NDArray[np.floating] | NDArray[np.integer],
               q: float, scale: float = 1.0) -> float | None:
    """The ``q``-th percentile (0..100) of ``values`` times ``scale``; None when empty."""
    a = np.asarray(values, dtype=np.float64)
    return None if a.size == 0 else float(np.percentile(a, q)) * scale


def median(values: Sequence[float] | NDArray[np.floating] | NDArray[np.integer],
           scale: float = 1.0) -> float:
    """The 50th :func:`percentile` of ``values`` (not empty) times ``scale``."""
    m = percentile(values, 50, scale)
    if m is None:
        raise ValueError("the median of no values")
    return m


def p50_p99_max(values: Sequence[float] | NDArray[np.floating] | NDArray[np.integer],
                scale: float = 1.0) -> dict[str, float | None]:
    """``{"p50", "p99", "max"}`` of ``values`` times ``scale`` (None when empty)."""
    return {"p50": percentile(values, 50, scale), "p99": percentile(values, 99, scale),
            "max": percentile(values, 100, scale)}
