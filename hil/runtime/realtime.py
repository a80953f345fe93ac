"""Best-effort real-time settings for a node process: SCHED_FIFO, CPU affinity, no GC pauses.

Each step is tried and reported; a step that is not permitted (no CAP_SYS_NICE, no such
CPU) is skipped and the node runs without it.
"""

from __future__ import annotations

import gc
import os
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any


@dataclass
class RealtimeReport:
    """What :func:`apply_realtime` managed to apply (and why not, for the rest)."""

    sched_fifo_priority: int = 0  # 0: normal scheduling
    affinity: tuple[int, ...] = ()  # () unchanged
    gc_disabled: bool = False
    gc_frozen: bool = False
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def apply_realtime(priority: int = 0, cpus: Sequence[int] | None = None,
                   disable_gc: bool = True) -> RealtimeReport:
    """Try SCHED_FIFO at ``priority`` (when > 0), pin to ``cpus``, disable the cyclic GC."""
    rep = RealtimeReport()
    if priority > 0:
        try:
            lo = os.sched_get_priority_min(os.SCHED_FIFO)
            hi = os.sched_get_priority_max(os.SCHED_FIFO)
            prio = min(max(priority, lo), hi)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
            rep.sched_fifo_priority = prio
        except (OSError, AttributeError) as exc:
            rep.notes.append(f"SCHED_FIFO {priority} not applied: {exc}")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
            rep.affinity = tuple(sorted(os.sched_getaffinity(0)))
        except (OSError, AttributeError, ValueError) as exc:
            rep.notes.append(f"affinity {list(cpus)} not applied: {exc}")
    if disable_gc:
        gc.disable()
        rep.gc_disabled = True
    return rep


def freeze_gc(rep: RealtimeReport | None = None) -> None:
    """After start-up: move every object allocated so far out of the GC's reach."""
    gc.collect()
    gc.freeze()
    if rep is not None:
        rep.gc_frozen = True
