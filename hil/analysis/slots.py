"""Each logged frame against its slot, the LET window of :mod:`hil.can.schedule`.

The control instants are not in the log; their phase comes from the time-triggered
message at offset 0 (``BodyPreview``): the earliest of its frames relative to a fixed
period grid (a frame is never earlier than its instant, so the least delayed one is the
best estimate), per chunk of ``PHASE_CHUNK`` frames, with a straight line through the
chunk minima (the log clock and the plant's clock may drift by a few ppm, i.e. a few
tenths of a ms over a minute). A frame's offset is its log time after the instant
before it, modulo the period (in ``[-TOLERANCE_MS, period - TOLERANCE_MS)``: a frame
just before the estimated instant is early, not a period late); it misses its slot
when the offset is outside ``[start_ms, end_ms)`` (``early``: before the start less
``TOLERANCE_MS``, the phase estimate's own uncertainty; ``late``: at or after the end:
its receivers gave it up, a LET miss).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from hil.analysis.stats import p50_p99_max
from hil.can.schedule import Slot, control_period_ms, schedule_table

REFERENCE = "BodyPreview"  # the offset-0 frame the phase is estimated from
PHASE_CHUNK = 50  # reference frames per lower-envelope point (1 s at 50 Hz)
TOLERANCE_MS = 0.25  # early-side tolerance of the slot check


def phase_ns(ref_times_ns: np.ndarray, period_ns: int) -> int | None:
    """Log time of a control instant (None without reference frames), from the least
    delayed reference frame."""
    if ref_times_ns.size == 0:
        return None
    first = int(ref_times_ns[0])
    return first + int(_residuals(ref_times_ns, first, period_ns).min())


def _residuals(t: np.ndarray, first: int, period_ns: int) -> np.ndarray:
    resid = (t.astype(np.int64) - first) % period_ns
    return np.where(resid >= period_ns // 2, resid - period_ns, resid)


def instants_fit(ref_times_ns: np.ndarray, period_ns: int) -> tuple[int, float] | None:
    """(log time of an instant at the first reference frame, drift ns per ns): a line
    through the per-chunk minimum residuals (one chunk: no drift)."""
    if ref_times_ns.size == 0:
        return None
    t = np.asarray(ref_times_ns, dtype=np.int64)
    first = int(t[0])
    resid = _residuals(t, first, period_ns)
    n = max(1, t.size // PHASE_CHUNK)
    if n < 3:
        return first + int(resid.min()), 0.0
    xs, ys = [], []
    for idx in np.array_split(np.arange(t.size), n):
        j = idx[int(np.argmin(resid[idx]))]
        xs.append(float(t[j] - first))
        ys.append(float(resid[j]))
    slope, icpt = np.polyfit(xs, ys, 1)
    return first + int(round(icpt)), float(slope)


def slot_report(times_ns: Mapping[str, np.ndarray], table: dict[str, Slot] | None = None,
                period_ms: int | None = None) -> dict[str, Any]:
    """``report.schedule``: slot offsets and slot misses per message.

    ``times_ns``: log times of each message's frames. Keys: ``period_ms``,
    ``reference``, ``slots.<message>`` (start/end ms, trigger, frames, misses, early,
    late, offset_ms p50/p99/max) and ``total_misses``.
    """
    slots = table if table is not None else schedule_table()
    period = period_ms if period_ms is not None else control_period_ms()
    period_ns = period * 1_000_000
    ref = times_ns.get(REFERENCE, np.zeros(0, dtype=np.int64))
    fit = instants_fit(np.asarray(ref), period_ns)
    out: dict[str, Any] = {"period_ms": period, "reference": REFERENCE,
                           "tolerance_ms": TOLERANCE_MS, "slots": {}, "total_misses": 0}
    if fit is None:
        out["note"] = f"no {REFERENCE} frames: no phase, no slot check"
        return out
    total = 0
    for name, slot in slots.items():
        t = times_ns.get(name)
        entry: dict[str, Any] = slot.as_dict()
        if t is None or len(t) == 0:
            entry.update(frames=0, misses=0, early=0, late=0, offset_ms=p50_p99_max([]))
            out["slots"][name] = entry
            continue
        tt = np.asarray(t, dtype=np.int64)
        phase = fit[0] + np.round((tt - fit[0]) * fit[1]).astype(np.int64)
        # a frame a little before the estimated instant is early, not a period late
        off = (tt - phase + round(TOLERANCE_MS * 1e6)) % period_ns - round(TOLERANCE_MS * 1e6)
        early = int(np.count_nonzero(off < (slot.start_ms - TOLERANCE_MS) * 1e6))
        late = int(np.count_nonzero(off >= slot.end_ms * 1e6))
        entry.update(frames=int(off.size), misses=early + late, early=early, late=late,
                     offset_ms=p50_p99_max(off, 1e-6))
        total += early + late
        out["slots"][name] = entry
    out["total_misses"] = total
    out["drift_ppm"] = fit[1] * 1e6
    return out
