"""The one AliveCounter helper: counter steps between frames, lost turns of the counter
unwrapped by the time between them."""

from __future__ import annotations

import numpy as np

from firmware_py.comm.e2e import COUNTER_MODULO


def counter_steps(counters: np.ndarray, dt_ns: np.ndarray, period_ns: int | None,
                  modulo: int = COUNTER_MODULO) -> np.ndarray:
    """Counter steps between consecutive frames (``len(counters) - 1``).

    A counter modulo ``modulo`` (our 4-bit AliveCounter: 16) only gives the step mod
    ``modulo``; the inter-arrival time ``dt_ns`` says how many turns were lost
    (delta + modulo k closest to dt / period). Without a period (None or 0) the steps
    stay mod ``modulo``.
    """
    delta = np.mod(np.diff(counters), modulo)
    if period_ns is None or period_ns <= 0:
        return delta
    expected = dt_ns / period_ns
    turns = np.maximum(np.round((expected - delta) / modulo), 0)
    return (delta + modulo * turns).astype(np.int64)
