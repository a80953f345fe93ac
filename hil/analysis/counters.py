"""The one AliveCounter helper: counter steps between frames, lost 16-frame turns
unwrapped by the time between them."""

from __future__ import annotations

import numpy as np

from firmware_py.comm.e2e import COUNTER_MODULO


def counter_steps(counters: np.ndarray, dt_ns: np.ndarray, period_ns: int | None
                  ) -> np.ndarray:
    """Counter steps between consecutive frames (``len(counters) - 1``).

    The 4-bit counter only gives the step mod 16; the inter-arrival time ``dt_ns`` says
    how many turns were lost (delta + 16 k closest to dt / period). Without a period
    (None or 0) the steps stay mod 16.
    """
    delta = np.mod(np.diff(counters), COUNTER_MODULO)
    if period_ns is None or period_ns <= 0:
        return delta
    expected = dt_ns / period_ns
    turns = np.maximum(np.round((expected - delta) / COUNTER_MODULO), 0)
    return (delta + COUNTER_MODULO * turns).astype(np.int64)
