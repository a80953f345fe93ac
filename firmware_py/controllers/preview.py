"""Road-preview feed-forward of the center layer (pure): taps in time, folded onto the history.

The center keeps the last samples of the preview sensor (the two front tracks, one sample
per round, newest last). The road under a corner at ``now + tau`` is the preview
``lag = lookahead / v - tau`` seconds ago for a front corner and ``lag = wheelbase / v +
lookahead / v - tau`` ago for a rear one (the rear wheels meet the front wheels' road
``wheelbase / v`` later, the preview sensor sees ``lookahead`` metres ahead of the front
axle). A feed-forward target is a sum of taps over such ``tau`` (future taps ``tau > 0``
are what the preview buys), each tap read from the history by linear interpolation. For a
fixed speed the taps fold into fixed weights on the history samples, computed once.

A lag below zero (a future the sensor cannot see, e.g. a rear tap beyond the wheelbase
delay at high speed) is clamped to the newest sample; the fraction of tap weight clamped is
reported by :func:`fold_taps` so the caller can say so. :func:`folded_rows` turns
folded filters into one dense matrix over the history window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# a folded filter: ((track 0 = right | 1 = left, history index 0 = newest, weight), ...)
Folded = tuple[tuple[int, int, float], ...]


def fold_taps(tau_s: Sequence[float], own: Sequence[float], opp: Sequence[float], *,
              own_track: int, lag0_s: float, period_s: float, history: int
              ) -> tuple[Folded, float]:
    """Fold taps ``own``/``opp`` (gains on the corner's own and the opposite track at times
    ``now + tau_s``) into weights on history samples; returns ``(folded, clamped_fraction)``.

    ``lag0_s`` is how long ago the preview saw the road now under this corner (front
    ``lookahead / v``, rear ``(wheelbase + lookahead) / v``).
    """
    if len(tau_s) != len(own) or len(tau_s) != len(opp):
        raise ValueError("preview taps: tau, own and opp need the same length")
    acc: dict[tuple[int, int], float] = {}
    clamped = 0.0
    total = 0.0
    for tau, g_own, g_opp in zip(tau_s, own, opp, strict=True):
        m = (lag0_s - tau) / period_s
        total += abs(g_own) + abs(g_opp)
        if m < 0.0:
            clamped += abs(g_own) + abs(g_opp)
            m = 0.0
        k = int(math.floor(m))
        if k + 1 >= history:
            raise ValueError(f"preview tap at tau {tau:.3f} s needs {k + 2} history samples, "
                             f"only {history} kept")
        frac = m - k
        for track, g in ((own_track, g_own), (1 - own_track, g_opp)):
            acc[(track, k)] = acc.get((track, k), 0.0) + g * (1.0 - frac)
            if frac > 0.0:
                acc[(track, k + 1)] = acc.get((track, k + 1), 0.0) + g * frac
    folded = tuple((t, k, w) for (t, k), w in sorted(acc.items()) if w != 0.0)
    return folded, (clamped / total if total > 0.0 else 0.0)


def folded_rows(rows: list[Folded], length: int) -> tuple[tuple[float, ...], ...]:
    """Dense weights over the window ``[right oldest..newest, left oldest..newest]`` of
    ``length`` samples per track: one matrix-vector product applies every filter."""
    out = []
    for f in rows:
        w = [0.0] * (2 * length)
        for track, k, v in f:
            w[track * length + length - 1 - k] += v
        out.append(tuple(w))
    return tuple(out)


def window_length(rows: list[Folded]) -> int:
    """History samples per track the folded filters read."""
    return 1 + max((k for f in rows for _, k, _ in f), default=0)
